//! The checkpoint: which logs are fully acknowledged as committed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tessera_core::{Domain, ErrorDomain};

/// The checkpoint file's format version.
pub const CHECKPOINT_VERSION: u32 = 1;

/// A log whose every scene was acknowledged as committed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogMark {
    /// Its length in bytes when it was published.
    pub len: u64,
    /// Scenes it held.
    pub scenes: u64,
}

/// The logs of a directory that are done, by file name; kept in a JSON file
/// (`{"version": 1, "logs": {"a.tpl": {"len": …, "scenes": …}}}`) replaced atomically.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    version: u32,
    logs: BTreeMap<String, LogMark>,
}

impl Default for Checkpoint {
    fn default() -> Self {
        Self { version: CHECKPOINT_VERSION, logs: BTreeMap::new() }
    }
}

/// Why the checkpoint could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file exists but cannot be read.
    #[error("reading checkpoint {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not a checkpoint (hand-edited, or another program's): it is not replaced,
    /// so that nothing already acknowledged is forgotten; move it away to start over.
    #[error("checkpoint {path} is not a valid checkpoint: {problem}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// Writing the new checkpoint failed (the old one stands).
    #[error("writing checkpoint: {0}")]
    Write(#[from] tessera_store::StoreError),
}

impl ErrorDomain for CheckpointError {
    fn domain(&self) -> Domain {
        match self {
            CheckpointError::Corrupt { .. } => Domain::User,
            CheckpointError::Read { .. } | CheckpointError::Write(_) => Domain::External,
        }
    }
}

impl Checkpoint {
    /// Reads the checkpoint at `path`; a file that does not exist is an empty checkpoint (the
    /// first run).
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok(Self::default());
            }
            Err(source) => return Err(CheckpointError::Read { path: path.to_path_buf(), source }),
        };
        let corrupt = |problem: String| CheckpointError::Corrupt { path: path.to_path_buf(), problem };
        let c: Checkpoint = serde_json::from_slice(&bytes).map_err(|e| corrupt(e.to_string()))?;
        if c.version != CHECKPOINT_VERSION {
            return Err(corrupt(format!("version {} (this build reads {CHECKPOINT_VERSION})", c.version)));
        }
        Ok(c)
    }

    /// Writes the checkpoint to `path` atomically (creating its directory).
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| {
                CheckpointError::Write(tessera_store::StoreError::Io {
                    action: "creating",
                    path: dir.to_path_buf(),
                    source,
                })
            })?;
        }
        let json = serde_json::to_vec_pretty(self).expect("a checkpoint serializes");
        tessera_store::replace_atomic(path, &json)?;
        Ok(())
    }

    /// The mark of log `name`, if it is done.
    pub fn get(&self, name: &str) -> Option<LogMark> {
        self.logs.get(name).copied()
    }

    /// Marks log `name` done.
    pub fn insert(&mut self, name: &str, mark: LogMark) {
        self.logs.insert(name.to_owned(), mark);
    }

    /// Forgets the logs for which `keep` is false (logs that left the directory).
    pub fn retain(&mut self, mut keep: impl FnMut(&str) -> bool) -> usize {
        let before = self.logs.len();
        self.logs.retain(|name, _| keep(name));
        before - self.logs.len()
    }

    /// Logs marked done.
    pub fn len(&self) -> usize {
        self.logs.len()
    }

    /// Whether no log is marked done.
    pub fn is_empty(&self) -> bool {
        self.logs.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_testkit::TempDir;

    #[test]
    fn a_missing_checkpoint_is_empty_and_a_saved_one_reads_back() {
        let dir = TempDir::new("follow-checkpoint");
        let path = dir.path().join("state/checkpoint.json");
        let mut c = Checkpoint::load(&path).unwrap();
        assert!(c.is_empty());
        c.insert("a.tpl", LogMark { len: 10, scenes: 2 });
        c.save(&path).unwrap();
        c.insert("b.tpl", LogMark { len: 20, scenes: 3 });
        c.save(&path).unwrap(); // replaces
        let back = Checkpoint::load(&path).unwrap();
        assert_eq!(back, c);
        assert_eq!(back.get("b.tpl"), Some(LogMark { len: 20, scenes: 3 }));
        let leftovers: Vec<_> = std::fs::read_dir(path.parent().unwrap()).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "no in-progress file is left behind");
    }

    #[test]
    fn a_corrupt_or_future_checkpoint_is_refused_not_reset() {
        let dir = TempDir::new("follow-checkpoint-bad");
        let path = dir.path().join("checkpoint.json");
        std::fs::write(&path, b"{\"version\": 1, \"logs\": {\"a.tpl\": {\"len\": -1}}}").unwrap();
        assert!(matches!(Checkpoint::load(&path), Err(CheckpointError::Corrupt { .. })));
        std::fs::write(&path, b"{\"version\": 9, \"logs\": {}}").unwrap();
        let err = Checkpoint::load(&path).unwrap_err();
        assert!(err.to_string().contains("version 9"), "{err}");
        assert_eq!(err.domain(), Domain::User);
    }

    #[test]
    fn retain_prunes_logs_that_left() {
        let mut c = Checkpoint::default();
        c.insert("a.tpl", LogMark { len: 1, scenes: 1 });
        c.insert("b.tpl", LogMark { len: 1, scenes: 1 });
        assert_eq!(c.retain(|n| n == "b.tpl"), 1);
        assert_eq!(c.len(), 1);
    }
}
