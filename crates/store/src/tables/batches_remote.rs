//! A batch's three files on an object store ([`Remote`]): the same objects, names and bytes
//! as in a local directory ([`super::batches`]), written as one unit.
//!
//! An object is visible whole once its upload completes, so no in-progress names are needed;
//! what makes the three files one unit is their order and the commit point: `<id>.parquet`,
//! then `<id>.jsonl`, then `<id>.summary.json`, each put-if-absent. A reader refuses a batch
//! whose summary is missing ([`read_committed_batch_remote`]).
//!
//! A writer never deletes: objects it finds without a summary may be a killed writer's or
//! those of a writer still uploading, and an object store cannot tell the two apart without a
//! lease. An object with exactly the bytes this writer would put is taken as its own (a rerun
//! of the same selection after a crash: selection is deterministic, so it completes the
//! batch); one with other bytes refuses the write ([`StoreError::Uncommitted`], naming it). So two
//! writers of one batch id race on the put-if-absent of its Parquet file, the loser is
//! refused, and what is there is always one writer's whole batch.

use std::path::{Path, PathBuf};

use bytes::Bytes;
use tessera_schema::Table;

use super::batches::{Batch, BatchFiles, batch_from};
use crate::{Remote, StoreError, TableReadError, parquet_bytes, read_parquet_bytes};

/// The names of a batch's three objects in its prefix.
fn names(batch_id: &str) -> [String; 3] {
    [format!("{batch_id}.parquet"), format!("{batch_id}.jsonl"), format!("{batch_id}.summary.json")]
}

/// The batch's files as URIs (for messages and summaries).
pub fn remote_files(remote: &Remote, batch_id: &str) -> BatchFiles {
    BatchFiles::in_dir(Path::new(remote.url()), batch_id)
}

impl Batch {
    /// Writes the batch's three objects into `remote` as one unit (see the module docs):
    /// the Parquet file, the JSONL file, then `summary` (the commit point).
    pub fn write_remote(&self, remote: &Remote, summary: &[u8]) -> Result<BatchFiles, StoreError> {
        let [parquet, jsonl, summary_name] = names(&self.batch_id);
        if remote.exists(&summary_name)? {
            return Err(StoreError::Exists(PathBuf::from(remote.url_of(&summary_name))));
        }
        let pq = parquet_bytes(Table::Batches, &self.to_record_batches()?, &remote.url_of(&parquet))?;
        let mut lines = Vec::new();
        self.write_jsonl(&mut lines).map_err(|source| StoreError::Io {
            action: "encoding",
            path: PathBuf::from(remote.url_of(&jsonl)),
            source,
        })?;
        let put = |name: &str, bytes: Vec<u8>, torn: bool| {
            remote.put_new(name, Bytes::from(bytes)).map_err(|e| match e {
                crate::RemoteError::Exists(url) if torn => StoreError::Uncommitted(PathBuf::from(url)),
                crate::RemoteError::Exists(url) => StoreError::Exists(PathBuf::from(url)),
                e => StoreError::Remote(e),
            })
        };
        put(&parquet, pq, true)?;
        put(&jsonl, lines, true)?;
        put(&summary_name, summary.to_vec(), false)?;
        Ok(remote_files(remote, &self.batch_id))
    }
}

/// The committed summary of batch `batch_id` in `remote` (`None`: not committed there).
pub fn remote_summary(remote: &Remote, batch_id: &str) -> Result<Option<Bytes>, TableReadError> {
    Ok(remote.get(&names(batch_id)[2])?)
}

/// Reads batch `batch_id` from `remote`, refusing one that was never committed (its summary,
/// the commit point, is missing).
pub fn read_committed_batch_remote(remote: &Remote, batch_id: &str) -> Result<Batch, TableReadError> {
    let [parquet, _, summary] = names(batch_id);
    let url = PathBuf::from(remote.url_of(&parquet));
    if !remote.exists(&summary)? {
        return Err(TableReadError::Incomplete {
            path: url,
            missing: PathBuf::from(remote.url_of(&summary)),
        });
    }
    let bytes = remote.get(&parquet)?.ok_or_else(|| TableReadError::Io {
        action: "reading",
        path: url.clone(),
        source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such object"),
    })?;
    batch_from(&url, read_parquet_bytes(&url, bytes)?)
}

/// The batch a `--batch` argument names: a local `<id>.parquet` (read as
/// [`super::read_committed_batch`] reads it) or an object store URI `s3://…/<id>.parquet`.
pub fn read_committed_batch_at(batch: &Path) -> Result<Batch, TableReadError> {
    let file = batch.file_name().unwrap_or_default();
    let remote = match crate::Location::of_path(batch.parent().unwrap_or(Path::new("")))? {
        crate::Location::Local(dir) => return super::read_committed_batch(&dir.join(file)),
        crate::Location::Remote(remote) => remote,
    };
    let batch_id = file.to_str().and_then(|f| f.strip_suffix(".parquet"));
    let Some(batch_id) = batch_id else {
        return Err(TableReadError::Invalid {
            path: batch.to_owned(),
            row: 0,
            problem: "a batch is named by its <batch_id>.parquet".into(),
        });
    };
    read_committed_batch_remote(&remote, batch_id)
}
