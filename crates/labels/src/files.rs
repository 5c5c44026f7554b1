//! File plumbing shared by the modules: reading whole Parquet files, listing a directory's
//! visible `*.parquet` files, and committing a Parquet file of a schema outside
//! [`tessera_schema::Table`] atomically (the manifest), exactly as tessera-store does.

use std::fs::{self, File};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use arrow_schema::SchemaRef;
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use tessera_core::{Domain, ErrorDomain};
use tessera_store::{IN_PROGRESS_PREFIX, StoreError, sync_dir};

/// Why a file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file system refused an operation.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done.
        action: &'static str,
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The Parquet decoder or encoder failed.
    #[error("parquet {path}: {source}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The error.
        source: parquet::errors::ParquetError,
    },
    /// tessera-store refused a write.
    #[error(transparent)]
    Store(#[from] StoreError),
}

impl ErrorDomain for FileError {
    fn domain(&self) -> Domain {
        match self {
            FileError::Store(e) => e.domain(),
            _ => Domain::External,
        }
    }
}

pub(crate) fn io<'p>(action: &'static str, path: &'p Path) -> impl FnOnce(std::io::Error) -> FileError + 'p {
    move |source| FileError::Io { action, path: path.to_owned(), source }
}

/// Every record batch of a Parquet file.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, FileError> {
    let pq = |source| FileError::Parquet { path: path.to_owned(), source };
    let file = File::open(path).map_err(io("opening", path))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(pq)?
        .with_batch_size(64 * 1024)
        .build()
        .map_err(pq)?;
    reader.map(|b| b.map_err(|e| pq(e.into()))).collect()
}

/// Visible (`.`/`_` prefixes skipped) `*.parquet` files directly in `dir`, sorted; a missing
/// directory has none.
pub fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>, FileError> {
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(FileError::Io { action: "listing", path: dir.to_owned(), source: e }),
    };
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(io("listing", dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if !name.starts_with(['.', '_']) && name.ends_with(".parquet") && entry.path().is_file() {
            out.push(entry.path());
        }
    }
    out.sort();
    Ok(out)
}

/// Writes `batch` to `dest` under a hidden in-progress name, fsyncs, renames into place and
/// fsyncs the directory. Fails if `dest` exists.
pub fn commit_parquet(dest: &Path, schema: SchemaRef, batch: &RecordBatch) -> Result<u64, FileError> {
    let dir = dest.parent().map(Path::to_owned).unwrap_or_else(|| PathBuf::from("."));
    fs::create_dir_all(&dir).map_err(io("creating directory", &dir))?;
    if dest.exists() {
        return Err(StoreError::Exists(dest.to_owned()).into());
    }
    let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let temp = dir.join(format!("{IN_PROGRESS_PREFIX}{}-{name}.tmp", std::process::id()));
    let result = (|| {
        let pq = |source| FileError::Parquet { path: temp.clone(), source };
        let file = File::create(&temp).map_err(io("creating", &temp))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(1).map_err(pq)?))
            .set_created_by(format!("tessera {}", env!("CARGO_PKG_VERSION")))
            .build();
        let mut w = ArrowWriter::try_new(BufWriter::new(file), schema, Some(props)).map_err(pq)?;
        w.write(batch).map_err(pq)?;
        let file = w.into_inner().map_err(pq)?.into_inner().map_err(|e| FileError::Io {
            action: "flushing",
            path: temp.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(io("syncing", &temp))?;
        Ok(file.metadata().map_err(io("reading metadata of", &temp))?.len())
    })();
    let bytes = match result {
        Ok(b) => b,
        Err(e) => {
            let _ = fs::remove_file(&temp);
            return Err(e);
        }
    };
    fs::rename(&temp, dest).map_err(io("renaming into place", dest))?;
    sync_dir(&dir)?;
    Ok(bytes)
}
