//! The commit log: the aggregator's memory of what it has committed, and the commit point of
//! every multi-file commit.
//!
//! `_tessera/commits.jsonl` holds one JSON record per commit, appended and `fsync`ed
//! *after* the commit's files are durable under their in-progress names and *before* they are
//! renamed into place. Recovery therefore rolls every recorded commit forward (renames are
//! idempotent) and deletes every in-progress file no record names. A record torn by a crash
//! (the last line, incomplete) never committed anything: it is truncated away.

use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// One file of a commit.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileRecord {
    /// Table name.
    pub table: String,
    /// In-progress path, relative to the dataset root.
    pub temp: String,
    /// Final path, relative to the dataset root.
    pub dest: String,
    /// Rows.
    pub rows: u64,
}

/// One commit: its files and the scenes they hold, by model version.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommitRecord {
    /// Commit number, from 0, consecutive.
    pub commit: u64,
    /// The files.
    pub files: Vec<FileRecord>,
    /// Scene ids per model version.
    pub scenes: BTreeMap<String, Vec<u64>>,
    /// Per model version, `[content hash, worker]` of each scene, in the order of
    /// `scenes` (see [`crate::content_hash`]). Absent in commits written before content
    /// hashes were recorded: their scenes are remembered without a hash (a later copy is
    /// a duplicate, never a conflict).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub content: BTreeMap<String, Vec<[u64; 2]>>,
    /// Set by `tessera aggregate --repair` ([`crate::Dataset::repair`]): the commit's files
    /// went missing, so its scenes were forgotten (`files` and `scenes` are empty) and may be
    /// sent again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub forgotten: Option<Forgotten>,
}

/// What a repair forgot of a commit whose files went missing.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Forgotten {
    /// The commit's files that were missing (relative to the dataset root).
    pub missing: Vec<String>,
    /// The commit's other files, removed (their rows would otherwise be there twice once
    /// the scenes are sent again).
    pub removed: Vec<String>,
    /// Scenes the commit held.
    pub scenes: u64,
}

impl CommitRecord {
    /// A commit of `files` holding `scenes` and their `content`, both per model version.
    pub fn new(
        commit: u64,
        files: Vec<FileRecord>,
        scenes: BTreeMap<String, Vec<u64>>,
        content: BTreeMap<String, Vec<[u64; 2]>>,
    ) -> Self {
        Self { commit, files, scenes, content, forgotten: None }
    }

    /// Scenes the commit holds.
    pub fn scene_count(&self) -> u64 {
        self.scenes.values().map(|ids| ids.len() as u64).sum()
    }
}

/// Why the commit log could not be read or appended.
#[derive(Debug, thiserror::Error)]
pub enum CommitLogError {
    /// The file system refused.
    #[error("commit log {path}: {source}")]
    Io {
        /// The log.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Making the repaired log's rename durable (`CommitLog::rewrite`) failed.
    #[error("rewriting commit log {path}")]
    Rewrite {
        /// The log.
        path: PathBuf,
        /// Why.
        #[source]
        source: tessera_store::StoreError,
    },
    /// A complete line in the middle of the log does not parse: the log was damaged by
    /// something other than a crash (a crash can only tear the last line).
    #[error("commit log {path} is damaged at line {line}: {problem}")]
    Damaged {
        /// The log.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The parse error or the numbering problem.
        problem: String,
    },
}

impl tessera_core::ErrorDomain for CommitLogError {
    fn domain(&self) -> tessera_core::Domain {
        tessera_core::Domain::External
    }
}

/// The open commit log.
#[derive(Debug)]
pub struct CommitLog {
    path: PathBuf,
    file: File,
    next: u64,
}

/// The log's path inside a dataset root.
pub fn log_path(root: &Path) -> PathBuf {
    root.join("_tessera").join("commits.jsonl")
}

impl CommitLog {
    /// Opens (or creates) the log of the dataset at `root`, returning every committed record.
    /// A torn last line is truncated away; `torn` reports whether there was one.
    pub fn open(root: &Path) -> Result<(CommitLog, Vec<CommitRecord>, bool), CommitLogError> {
        let path = log_path(root);
        let io = |source| CommitLogError::Io { path: path.clone(), source };
        fs::create_dir_all(path.parent().expect("log has a parent")).map_err(io)?;
        let mut file = OpenOptions::new().read(true).append(true).create(true).open(&path).map_err(io)?;
        let mut text = Vec::new();
        file.read_to_end(&mut text).map_err(io)?;
        let mut records = Vec::new();
        let mut good_end = 0usize;
        let mut torn = false;
        let mut start = 0usize;
        let mut line_no = 0usize;
        while start < text.len() {
            line_no += 1;
            let Some(nl) = text[start..].iter().position(|&b| b == b'\n') else {
                torn = true; // no newline: the crash came mid-append
                break;
            };
            let line = &text[start..start + nl];
            let damaged =
                |problem: String| CommitLogError::Damaged { path: path.clone(), line: line_no, problem };
            let record: CommitRecord = serde_json::from_slice(line).map_err(|e| damaged(e.to_string()))?;
            for (model, ids) in &record.scenes {
                let n = record.content.get(model).map_or(ids.len(), Vec::len);
                if n != ids.len() {
                    return Err(damaged(format!(
                        "{} scenes but {n} content hashes for model version {model:?}",
                        ids.len()
                    )));
                }
            }
            if record.commit != records.len() as u64 {
                return Err(damaged(format!(
                    "commit {} where {} was expected",
                    record.commit,
                    records.len()
                )));
            }
            records.push(record);
            start += nl + 1;
            good_end = start;
        }
        if torn {
            file.set_len(good_end as u64).map_err(io)?;
            file.sync_all().map_err(io)?;
        }
        file.seek(SeekFrom::End(0)).map_err(io)?;
        let next = records.len() as u64;
        Ok((CommitLog { path, file, next }, records, torn))
    }

    /// Replaces the whole log of the dataset at `root` with `records` (a repair), atomically:
    /// the new log is written beside it, made durable and renamed over it, so a crash leaves
    /// one or the other.
    pub fn rewrite(root: &Path, records: &[CommitRecord]) -> Result<(), CommitLogError> {
        let path = log_path(root);
        let temp = path.with_extension("jsonl.repair");
        let io = |source| CommitLogError::Io { path: temp.clone(), source };
        let mut text = Vec::new();
        for r in records {
            serde_json::to_writer(&mut text, r).expect("commit records serialise");
            text.push(b'\n');
        }
        let mut file = File::create(&temp).map_err(io)?;
        tessera_store::space::Patient::new(&mut file, &temp).write_all(&text).map_err(io)?;
        file.sync_all().map_err(io)?;
        fs::rename(&temp, &path).map_err(io)?;
        tessera_store::sync_dir(path.parent().expect("log has a parent"))
            .map_err(|source| CommitLogError::Rewrite { path, source })
    }

    /// The number the next commit gets.
    pub fn next_commit(&self) -> u64 {
        self.next
    }

    /// Appends a record and makes it durable: the commit point.
    pub fn append(&mut self, record: &CommitRecord) -> Result<(), CommitLogError> {
        debug_assert_eq!(record.commit, self.next);
        let mut line = serde_json::to_vec(record).expect("commit records serialise");
        line.push(b'\n');
        let io = |source| CommitLogError::Io { path: self.path.clone(), source };
        // A full disk is waited out write by write (`tessera_store::space`): the record is
        // never left half-written by it.
        tessera_store::space::Patient::new(&mut self.file, &self.path).write_all(&line).map_err(io)?;
        self.file.sync_data().map_err(io)?;
        self.next += 1;
        Ok(())
    }
}
