//! Publishing the report's directory whole or not at all.
//!
//! Every file is written (and `fsync`ed) into a hidden sibling directory of `--out`, which is
//! then renamed into place: a reader finds the old report, the new one, or (for the instant
//! between two renames when one is replaced) none — never a mixture or a partial one. An
//! existing report with the very same files is left alone ([`Written::Unchanged`]); an
//! existing report that differs is replaced (moved aside, the new one renamed in, the old one
//! removed). A directory that is not a report (no `report.json`) and not empty is refused. A
//! run killed midway leaves only a hidden `.<name>.tmp-<pid>` sibling, never a visible report;
//! the next run removes those of processes no longer alive.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What [`write_report`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Written {
    /// The directory did not exist (or was empty); the report was created.
    Created,
    /// A different report was there; it was replaced.
    Replaced,
    /// The same report was there, byte for byte; nothing was written.
    Unchanged,
}

/// Why the report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The output exists, is not empty, and holds no `report.json`: not a previous report.
    #[error("{0} exists and is not a previous report (no report.json); choose another --out")]
    NotAReport(PathBuf),
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// Writing a file failed.
    #[error(transparent)]
    Store(#[from] tessera_store::StoreError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
    move |source| WriteError::Io { path: path.to_owned(), source }
}

/// Every regular file under `dir`, by path relative to it (`/`-separated).
fn files_of(dir: &Path) -> Result<BTreeMap<String, Vec<u8>>, WriteError> {
    let mut out = BTreeMap::new();
    let mut stack = vec![(dir.to_owned(), String::new())];
    while let Some((d, prefix)) = stack.pop() {
        for entry in std::fs::read_dir(&d).map_err(io(&d))? {
            let entry = entry.map_err(io(&d))?;
            let name = format!("{prefix}{}", entry.file_name().to_string_lossy());
            let path = entry.path();
            if path.is_dir() {
                stack.push((path, format!("{name}/")));
            } else {
                out.insert(name, std::fs::read(&path).map_err(io(&path))?);
            }
        }
    }
    Ok(out)
}

/// Removes the hidden `.<name>.tmp-<pid>` / `.<name>.old-<pid>` siblings that killed runs left,
/// those whose process is gone (`/proc/<pid>` missing).
fn remove_stale(parent: &Path, name: &str) -> Result<(), WriteError> {
    let prefixes = [format!(".{name}.tmp-"), format!(".{name}.old-")];
    for entry in std::fs::read_dir(parent).map_err(io(parent))? {
        let entry = entry.map_err(io(parent))?;
        let file = entry.file_name().to_string_lossy().into_owned();
        let Some(pid) = prefixes.iter().find_map(|p| file.strip_prefix(p.as_str())) else { continue };
        if pid.parse::<u32>().is_ok() && !Path::new("/proc").join(pid).exists() {
            let path = entry.path();
            std::fs::remove_dir_all(&path).map_err(io(&path))?;
        }
    }
    Ok(())
}

/// Writes `files` as the directory `out`, whole or not at all.
pub fn write_report(files: &BTreeMap<String, Vec<u8>>, out: &Path) -> Result<Written, WriteError> {
    let existed = out.exists();
    if existed {
        let old = files_of(out)?;
        if &old == files {
            return Ok(Written::Unchanged);
        }
        if !old.is_empty() && !old.contains_key("report.json") {
            return Err(WriteError::NotAReport(out.to_owned()));
        }
    }
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(io(&parent))?;
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "report".into());
    let pid = std::process::id();
    remove_stale(&parent, &name)?;
    let temp = parent.join(format!(".{name}.tmp-{pid}"));
    if temp.exists() {
        std::fs::remove_dir_all(&temp).map_err(io(&temp))?;
    }
    for (rel, bytes) in files {
        let path = temp.join(rel);
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(io(d))?;
        }
        tessera_store::write_atomic(&path, bytes)?;
    }
    if existed {
        let aside = parent.join(format!(".{name}.old-{pid}"));
        std::fs::rename(out, &aside).map_err(io(out))?;
        std::fs::rename(&temp, out).map_err(io(out))?;
        std::fs::remove_dir_all(&aside).map_err(io(&aside))?;
    } else {
        std::fs::rename(&temp, out).map_err(io(out))?;
    }
    tessera_store::sync_dir(&parent)?;
    Ok(if existed { Written::Replaced } else { Written::Created })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files(text: &str) -> BTreeMap<String, Vec<u8>> {
        [("index.html", text), ("report.json", "{}"), ("plots/a.svg", "<svg/>")]
            .into_iter()
            .map(|(k, v)| (k.to_owned(), v.as_bytes().to_vec()))
            .collect()
    }

    #[test]
    fn created_then_unchanged_then_replaced_and_never_mixed() {
        let dir = tessera_testkit::TempDir::new("report-out");
        let out = dir.path().join("r");
        assert_eq!(write_report(&files("one"), &out).unwrap(), Written::Created);
        assert_eq!(write_report(&files("one"), &out).unwrap(), Written::Unchanged);
        assert_eq!(write_report(&files("two"), &out).unwrap(), Written::Replaced);
        assert_eq!(files_of(&out).unwrap(), files("two"));
        // Nothing is left beside it.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["r"]);
    }

    #[test]
    fn what_a_killed_run_left_is_removed_and_a_live_ones_kept() {
        let dir = tessera_testkit::TempDir::new("report-out");
        // PIDs above the kernel's maximum (4,194,304) are never alive.
        let dead = dir.path().join(".r.tmp-4294967295");
        let live = dir.path().join(format!(".r.tmp-{}", std::process::id()));
        std::fs::create_dir_all(dead.join("plots")).unwrap();
        std::fs::create_dir_all(&live).unwrap();
        write_report(&files("one"), &dir.path().join("r")).unwrap();
        assert!(!dead.exists());
        // Our own PID's temp was reused and renamed into place.
        assert!(!live.exists());
        let other = dir.path().join(".r.tmp-1");
        std::fs::create_dir_all(&other).unwrap();
        write_report(&files("two"), &dir.path().join("r")).unwrap();
        assert!(other.exists(), "PID 1 is alive: its directory is kept");
    }

    #[test]
    fn a_directory_that_is_not_a_report_is_refused() {
        let dir = tessera_testkit::TempDir::new("report-out");
        let out = dir.path().join("mine");
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join("thesis.tex"), "x").unwrap();
        assert!(matches!(write_report(&files("one"), &out), Err(WriteError::NotAReport(_))));
        assert_eq!(std::fs::read(out.join("thesis.tex")).unwrap(), b"x");
    }
}
