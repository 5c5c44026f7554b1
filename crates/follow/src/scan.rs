//! Listing the complete logs of a directory.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use tessera_core::{Domain, ErrorDomain};

/// The suffix of a complete log; anything else (e.g. `NAME.tpl.partial`) is being written.
pub const LOG_SUFFIX: &str = ".tpl";

/// A complete log, as listed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogFile {
    /// File name (the checkpoint's key).
    pub name: String,
    /// Full path.
    pub path: PathBuf,
    /// Length in bytes when listed.
    pub len: u64,
    /// Modification time when listed.
    pub modified: Option<SystemTime>,
}

/// Why a directory could not be listed.
#[derive(Debug, thiserror::Error)]
pub enum ScanError {
    /// The directory does not exist.
    #[error("log directory {dir} does not exist")]
    Missing {
        /// The directory.
        dir: PathBuf,
    },
    /// The OS refused to list it or to stat an entry.
    #[error("listing log directory {dir}: {source}")]
    Io {
        /// The directory.
        dir: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

impl ErrorDomain for ScanError {
    fn domain(&self) -> Domain {
        match self {
            ScanError::Missing { .. } => Domain::User,
            ScanError::Io { .. } => Domain::External,
        }
    }
}

/// The complete logs (regular files named `*.tpl`, not hidden) of `dir`, in file-name order.
/// Subdirectories, hidden files and names of other forms are ignored.
pub fn scan(dir: &Path) -> Result<Vec<LogFile>, ScanError> {
    let io = |source: std::io::Error| match source.kind() {
        std::io::ErrorKind::NotFound => ScanError::Missing { dir: dir.to_path_buf() },
        _ => ScanError::Io { dir: dir.to_path_buf(), source },
    };
    let mut logs = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        let Some(name) = entry.file_name().to_str().map(str::to_owned) else { continue };
        if name.starts_with('.') || !name.ends_with(LOG_SUFFIX) || name.len() == LOG_SUFFIX.len() {
            continue;
        }
        let meta = match entry.metadata() {
            Ok(m) => m,
            // Renamed or removed since the listing: the next scan sees where it went.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(io(e)),
        };
        if !meta.is_file() {
            continue;
        }
        logs.push(LogFile { path: entry.path(), len: meta.len(), modified: meta.modified().ok(), name });
    }
    logs.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(logs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_testkit::TempDir;

    #[test]
    fn only_complete_visible_regular_logs_in_name_order() {
        let dir = TempDir::new("follow-scan");
        for name in ["b.tpl", "a.tpl", "c.tpl.partial", ".hidden.tpl", "notes.txt", ".tpl"] {
            std::fs::write(dir.path().join(name), name).unwrap();
        }
        std::fs::create_dir(dir.path().join("sub.tpl")).unwrap();
        let names: Vec<_> = scan(dir.path()).unwrap().into_iter().map(|l| (l.name, l.len)).collect();
        assert_eq!(names, vec![("a.tpl".to_string(), 5), ("b.tpl".to_string(), 5)]);
    }

    #[test]
    fn a_missing_directory_is_named() {
        let dir = TempDir::new("follow-scan-missing");
        let missing = dir.path().join("nope");
        let err = scan(&missing).unwrap_err();
        assert!(matches!(&err, ScanError::Missing { dir } if *dir == missing), "{err}");
        assert_eq!(err.domain(), Domain::User);
    }
}
