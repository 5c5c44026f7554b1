//! The one way Tessera makes a file visible: written under a hidden in-progress name in the
//! destination's directory, flushed, `fsync`ed, renamed into place, the directory `fsync`ed.
//!
//! [`AtomicFile`] is that primitive for any bytes (a stream: `impl Write`); [`write_atomic`]
//! is the one-call form for bytes already in memory; [`ParquetFile`](crate::ParquetFile) is
//! built on it. Every step waits out a full disk ([`Patient`], [`patiently`]). A file can also
//! be *staged* — complete and durable under its in-progress name — so that a caller
//! publishing several files as one unit (the aggregator's partitions, a selector batch) can
//! record them first and publish them after ([`StagedFile::publish`], idempotent).
//!
//! Destinations may be given in any form: bare (`out.parquet`, in the working directory),
//! relative or absolute.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::StoreError;
use crate::space::{Patient, patiently};

/// Prefix of files being written. Hidden from DuckDB, Polars, pyarrow and Spark readers (a
/// leading dot), and in-progress names end in `.tmp`, so no `*.parquet` glob matches them.
pub const IN_PROGRESS_PREFIX: &str = ".inprogress-";

pub(crate) fn io<'p>(action: &'static str, path: &'p Path) -> impl FnOnce(std::io::Error) -> StoreError + 'p {
    move |source| StoreError::Io { action, path: path.to_owned(), source }
}

/// The directory a path lies in: its parent, or `.` for a bare file name.
pub fn dir_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    }
}

/// The default in-progress name of `dest` for this process.
fn temp_name(dest: &Path) -> String {
    let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    format!("{IN_PROGRESS_PREFIX}{}-{name}.tmp", std::process::id())
}

/// A file being written under its in-progress name. Nothing is visible under the final name
/// before [`commit`](Self::commit) (or [`stage`](Self::stage) then
/// [`StagedFile::publish`]) returns; dropping it removes the in-progress file.
pub struct AtomicFile {
    temp: PathBuf,
    dest: PathBuf,
    writer: Option<BufWriter<Patient<File>>>,
}

impl std::fmt::Debug for AtomicFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AtomicFile").field("temp", &self.temp).field("dest", &self.dest).finish()
    }
}

impl AtomicFile {
    /// Starts `dest` (its directory is created if needed). Fails if `dest` exists: committed
    /// files are never overwritten.
    pub fn create(dest: impl Into<PathBuf>) -> Result<Self, StoreError> {
        let dest = dest.into();
        let temp = dir_of(&dest).join(temp_name(&dest));
        Self::create_at(dest, temp, false)
    }

    /// Like [`create`](Self::create) for a file that will replace the one at `dest`
    /// ([`StagedFile::replace`]): an existing destination is not an error.
    pub fn create_replacing(dest: impl Into<PathBuf>) -> Result<Self, StoreError> {
        let dest = dest.into();
        let temp = dir_of(&dest).join(temp_name(&dest));
        Self::create_at(dest, temp, true)
    }

    /// Like [`create`](Self::create), with the in-progress name chosen by the caller (it must
    /// start with [`IN_PROGRESS_PREFIX`]), so that a commit log can name it before it is
    /// published.
    pub fn create_named(dest: impl Into<PathBuf>, temp_name: &str) -> Result<Self, StoreError> {
        debug_assert!(temp_name.starts_with(IN_PROGRESS_PREFIX));
        let dest = dest.into();
        let temp = dir_of(&dest).join(temp_name);
        Self::create_at(dest, temp, false)
    }

    fn create_at(dest: PathBuf, temp: PathBuf, replacing: bool) -> Result<Self, StoreError> {
        let dir = dir_of(&dest);
        patiently("creating directory", &dir, || fs::create_dir_all(&dir))
            .map_err(io("creating directory", &dir))?;
        if !replacing && dest.exists() {
            return Err(StoreError::Exists(dest));
        }
        let file = patiently("creating", &temp, || File::create(&temp)).map_err(io("creating", &temp))?;
        let writer = BufWriter::with_capacity(1 << 20, Patient::new(file, &temp));
        Ok(Self { temp, dest, writer: Some(writer) })
    }

    /// The in-progress path.
    pub fn temp_path(&self) -> &Path {
        &self.temp
    }

    /// The final path.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// Flushes and `fsync`s the file under its in-progress name, without publishing it.
    pub fn stage(mut self) -> Result<StagedFile, StoreError> {
        let buffered = self.writer.take().expect("writer present until staged");
        let file = buffered
            .into_inner()
            .map_err(|e| StoreError::Io {
                action: "flushing",
                path: self.temp.clone(),
                source: e.into_error(),
            })?
            .into_inner();
        let staged = (|| {
            file.sync_all().map_err(io("syncing", &self.temp))?;
            let bytes = file.metadata().map_err(io("reading metadata of", &self.temp))?.len();
            Ok(StagedFile { temp: self.temp.clone(), dest: self.dest.clone(), bytes })
        })();
        if staged.is_err() {
            let _ = fs::remove_file(&self.temp);
        }
        staged
    }

    /// Stages the file and publishes it under its final name.
    pub fn commit(self) -> Result<CommittedFile, StoreError> {
        self.stage()?.publish()
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.writer.as_mut().expect("writer present until staged").write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.writer.as_mut().expect("writer present until staged").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        // An unstaged file (an error or a panic on the way) never becomes visible.
        if self.writer.is_some() {
            let _ = fs::remove_file(&self.temp);
        }
    }
}

/// A complete, durable file under its in-progress name (see [`AtomicFile::stage`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StagedFile {
    /// The in-progress path.
    pub temp: PathBuf,
    /// Where it will be published.
    pub dest: PathBuf,
    /// Bytes on disk.
    pub bytes: u64,
}

/// A file that has been committed: complete, durable and visible under its final name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CommittedFile {
    /// Final path.
    pub path: PathBuf,
    /// Bytes on disk.
    pub bytes: u64,
}

impl StagedFile {
    /// Renames the file into place and makes the rename durable. Idempotent: a file already
    /// published (the temp gone, the destination present) is reported as published.
    pub fn publish(self) -> Result<CommittedFile, StoreError> {
        if !self.temp.exists() && self.dest.exists() {
            return Ok(CommittedFile { path: self.dest, bytes: self.bytes });
        }
        if self.dest.exists() {
            return Err(StoreError::Exists(self.dest));
        }
        patiently("renaming into place", &self.dest, || fs::rename(&self.temp, &self.dest))
            .map_err(io("renaming into place", &self.dest))?;
        sync_dir(&dir_of(&self.dest))?;
        Ok(CommittedFile { path: self.dest, bytes: self.bytes })
    }

    /// Renames the file into place over whatever is there (a state file that is replaced
    /// whole, such as a checkpoint: readers see the old or the new one, never a mix) and
    /// makes the rename durable.
    pub fn replace(self) -> Result<CommittedFile, StoreError> {
        patiently("renaming into place", &self.dest, || fs::rename(&self.temp, &self.dest))
            .map_err(io("renaming into place", &self.dest))?;
        sync_dir(&dir_of(&self.dest))?;
        Ok(CommittedFile { path: self.dest, bytes: self.bytes })
    }

    /// Removes the staged file (a unit that will not be published).
    pub fn discard(self) {
        let _ = fs::remove_file(&self.temp);
    }
}

/// Publishes staged files as one unit, in order: the last one is the unit's commit point
/// (readers that need the whole unit look for it). If one fails, those not yet published
/// are removed and the error returned; the published ones stay (the unit is incomplete
/// without its last file, and a rerun publishing the same files is idempotent).
pub fn publish_all(files: Vec<StagedFile>) -> Result<Vec<CommittedFile>, StoreError> {
    let mut out = Vec::with_capacity(files.len());
    let mut rest = files.into_iter();
    while let Some(f) = rest.next() {
        match f.publish() {
            Ok(c) => out.push(c),
            Err(e) => {
                rest.for_each(StagedFile::discard);
                return Err(e);
            }
        }
    }
    Ok(out)
}

/// Writes `bytes` to `dest` atomically (see the module docs).
pub fn write_atomic(dest: impl Into<PathBuf>, bytes: &[u8]) -> Result<CommittedFile, StoreError> {
    stage_bytes(dest, bytes)?.publish()
}

/// Writes `bytes` to `dest` atomically, replacing the file there if any ([`StagedFile::replace`]).
pub fn replace_atomic(dest: impl Into<PathBuf>, bytes: &[u8]) -> Result<CommittedFile, StoreError> {
    stage_into(AtomicFile::create_replacing(dest)?, bytes)?.replace()
}

/// Writes `bytes` to `dest`'s in-progress name and stages it.
pub fn stage_bytes(dest: impl Into<PathBuf>, bytes: &[u8]) -> Result<StagedFile, StoreError> {
    stage_into(AtomicFile::create(dest)?, bytes)
}

fn stage_into(mut f: AtomicFile, bytes: &[u8]) -> Result<StagedFile, StoreError> {
    let temp = f.temp.clone();
    f.write_all(bytes).map_err(io("writing", &temp))?;
    f.stage()
}

/// Removes the in-progress files of `dest` that writers no longer running left behind (an
/// in-progress name carries its writer's process id; one still running keeps its file).
/// Returns how many were removed. Without `/proc` no process can be told dead: none is.
pub fn remove_stale_in_progress(dest: &Path) -> Result<usize, StoreError> {
    let dir = dir_of(dest);
    let Some(name) = dest.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return Ok(0);
    };
    let entries = match fs::read_dir(&dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(StoreError::Io { action: "listing", path: dir, source: e }),
    };
    let proc = Path::new("/proc");
    let mut removed = 0;
    for entry in entries {
        let entry = entry.map_err(io("listing", &dir))?;
        let file = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = file.strip_prefix(IN_PROGRESS_PREFIX) else { continue };
        let Some((pid, tail)) = rest.split_once('-') else { continue };
        if tail != format!("{name}.tmp") || !pid.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        if proc.is_dir() && !proc.join(pid).exists() {
            let path = entry.path();
            fs::remove_file(&path).map_err(io("removing", &path))?;
            tracing::warn!(path = %path.display(), "removed a file a killed writer left in progress");
            removed += 1;
        }
    }
    Ok(removed)
}

/// `fsync`s a directory so that a rename in it is durable.
pub fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(io("syncing directory", dir))
}

/// Removes in-progress files left in `dir` (and its subdirectories) by a crashed writer.
/// Returns how many were removed.
pub fn clean_in_progress(dir: &Path) -> Result<usize, StoreError> {
    let mut removed = 0;
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(StoreError::Io { action: "listing", path: dir.to_owned(), source: e }),
    };
    for entry in entries {
        let entry = entry.map_err(io("listing", dir))?;
        let path = entry.path();
        let kind = entry.file_type().map_err(io("inspecting", &path))?;
        if kind.is_dir() {
            removed += clean_in_progress(&path)?;
        } else if entry.file_name().to_string_lossy().starts_with(IN_PROGRESS_PREFIX) {
            fs::remove_file(&path).map_err(io("removing", &path))?;
            removed += 1;
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bare_file_name_lies_in_the_working_directory() {
        assert_eq!(dir_of(Path::new("bare.parquet")), PathBuf::from("."));
        assert_eq!(dir_of(Path::new("a/b.parquet")), PathBuf::from("a"));
        assert_eq!(dir_of(Path::new("/x/b.parquet")), PathBuf::from("/x"));
    }
}
