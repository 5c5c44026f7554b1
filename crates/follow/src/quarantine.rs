//! The quarantine: where refused logs go, each with a reason file.

use std::path::{Path, PathBuf};

use tessera_core::{Domain, ErrorDomain};

/// The quarantine directory. A refused log `NAME.tpl` is moved (renamed, not copied) to
/// `<quarantine>/NAME.tpl` — `NAME.tpl.1`, `.2`, … if that name is taken — and its reason is
/// written next to it as `<that name>.reason.json`:
/// `{"log": "NAME.tpl", "from": "<dir>", "reason": "…", "len": …, "quarantined_at_unix_s": …}`.
/// The reason file is written first, so a log in the quarantine always has one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Quarantine {
    dir: PathBuf,
}

/// Why a log could not be quarantined (it stays where it was and is retried on the next scan).
#[derive(Debug, thiserror::Error)]
pub enum QuarantineError {
    /// Creating the quarantine directory, writing the reason or moving the log failed.
    #[error("quarantining {log} into {dir}: {action}: {source}")]
    Io {
        /// The log.
        log: PathBuf,
        /// The quarantine directory.
        dir: PathBuf,
        /// What failed.
        action: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The quarantine is on another filesystem than the log (a rename cannot move it).
    #[error(
        "quarantine {dir} is on another filesystem than {log}: choose a quarantine directory on the log \
         directory's filesystem"
    )]
    OtherFilesystem {
        /// The log.
        log: PathBuf,
        /// The quarantine directory.
        dir: PathBuf,
    },
    /// Writing the reason file failed.
    #[error("writing the quarantine reason: {0}")]
    Reason(#[from] tessera_store::StoreError),
}

impl ErrorDomain for QuarantineError {
    fn domain(&self) -> Domain {
        match self {
            QuarantineError::OtherFilesystem { .. } => Domain::User,
            _ => Domain::External,
        }
    }
}

impl Quarantine {
    /// The quarantine at `dir` (created when the first log is quarantined).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Moves `log` into the quarantine with `reason`; returns its new path.
    pub fn put(&self, log: &Path, reason: &str) -> Result<PathBuf, QuarantineError> {
        let io = |action, source| QuarantineError::Io {
            log: log.to_path_buf(),
            dir: self.dir.clone(),
            action,
            source,
        };
        std::fs::create_dir_all(&self.dir).map_err(|e| io("creating the directory", e))?;
        let name = crate::file_name(log);
        let dest = (0..)
            .map(|n| if n == 0 { self.dir.join(&name) } else { self.dir.join(format!("{name}.{n}")) })
            .find(|p| !p.exists() && !reason_path(p).exists())
            .expect("some suffix is free");
        let len = std::fs::metadata(log).map_err(|e| io("reading its length", e))?.len();
        let at = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        let from = log.parent().map(|p| p.display().to_string()).unwrap_or_default();
        let json = serde_json::json!({
            "log": name, "from": from, "reason": reason, "len": len, "quarantined_at_unix_s": at,
        });
        let reason_file = reason_path(&dest);
        tessera_store::write_atomic(&reason_file, &serde_json::to_vec_pretty(&json).expect("json"))?;
        if let Err(e) = std::fs::rename(log, &dest) {
            let _ = std::fs::remove_file(&reason_file);
            return Err(if e.kind() == std::io::ErrorKind::CrossesDevices {
                QuarantineError::OtherFilesystem { log: log.to_path_buf(), dir: self.dir.clone() }
            } else {
                io("moving the log", e)
            });
        }
        tessera_store::sync_dir(&self.dir)?;
        if let Some(parent) = log.parent() {
            tessera_store::sync_dir(parent)?;
        }
        Ok(dest)
    }
}

/// The reason file of a quarantined log.
fn reason_path(quarantined: &Path) -> PathBuf {
    let mut s = quarantined.as_os_str().to_owned();
    s.push(".reason.json");
    PathBuf::from(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_testkit::TempDir;

    #[test]
    fn a_quarantined_log_moves_with_its_reason_and_names_do_not_collide() {
        let dir = TempDir::new("follow-quarantine");
        let q = Quarantine::new(dir.path().join("q"));
        for round in 0..2 {
            let log = dir.path().join("a.tpl");
            std::fs::write(&log, vec![7u8; 10 + round]).unwrap();
            let moved = q.put(&log, &format!("torn record at byte {round}")).unwrap();
            assert!(!log.exists());
            let expected = if round == 0 { "a.tpl" } else { "a.tpl.1" };
            assert_eq!(moved, dir.path().join("q").join(expected));
            assert_eq!(std::fs::read(&moved).unwrap().len(), 10 + round);
            let reason: serde_json::Value =
                serde_json::from_slice(&std::fs::read(reason_path(&moved)).unwrap()).unwrap();
            assert_eq!(reason["log"], "a.tpl");
            assert_eq!(reason["reason"], format!("torn record at byte {round}"));
            assert_eq!(reason["len"], 10 + round as u64);
        }
    }

    #[test]
    fn a_missing_log_is_an_error_and_leaves_no_reason_file() {
        let dir = TempDir::new("follow-quarantine-missing");
        let q = Quarantine::new(dir.path().join("q"));
        let err = q.put(&dir.path().join("gone.tpl"), "x").unwrap_err();
        assert!(matches!(err, QuarantineError::Io { .. }), "{err}");
        assert_eq!(std::fs::read_dir(q.dir()).unwrap().count(), 0);
    }
}
