//! How a publisher produces a sent scene again, byte for byte, when it must resend it.
//!
//! **A reference where the worker can produce the scene again, a copy where it cannot.**
//! Keeping a copy of every 482 KB payload until it is acknowledged was most of what
//! acknowledgements cost (a measured profile of `tessera worker replay`: the copy and the
//! page faults of its first fill quadrupled the worker's system time and took those cycles
//! from scoring on the shared cores). Most workers can produce a scene again: a replaying
//! worker reads the same record of the same log ([`Resend::Log`]), the simulator renders the
//! same scene from its seed and index ([`Resend::Source`]). Only a model worker (a PyTorch
//! model, `tessera worker model`) cannot, and keeps a copy ([`Resend::Copy`]).
//!
//! A resend must be byte-identical: the aggregator's content hash classifies it (a
//! duplicate of what it committed, or a conflict). A log is therefore checked before a
//! record is read again: the file the publisher holds open must still have the size and the
//! modification time it had when it was opened, and the record's header must still be the
//! one that was sent; anything else is a [`ReproduceError::Changed`], never a silently
//! different scene. (A log renamed or deleted meanwhile is fine: the publisher reads the
//! file it opened.) What this cannot see is a rewrite of payload bytes alone that also puts
//! the modification time back; the aggregator then refuses the resend as a conflict if it
//! committed the scene, and would take it if it had lost it. A [`SceneSource`] promises
//! determinism itself.

use std::fs::File;
use std::os::unix::fs::{FileExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use tessera_message::{HEADER_SIZE, PredictionHeader};

/// Produces scenes again from a key of the caller's choosing (the simulator: the scene's
/// index in its seeded pool). It must write exactly the bytes first sent under that key.
pub trait SceneSource: Send + Sync + std::fmt::Debug {
    /// Writes the payload of the scene sent under `key` into `payload` (zeroed, as long as
    /// the payload first sent).
    fn reproduce(&self, key: u64, payload: &mut [u8]) -> Result<(), String>;
}

/// How to produce a scene again if it must be resent (see the [module docs](self)).
#[derive(Debug, Clone)]
pub enum Resend {
    /// Keep a copy of the payload until it is acknowledged (a worker that cannot produce the
    /// scene again: a model).
    Copy,
    /// Read the record again from its prediction log.
    Log(LogRecord),
    /// Ask `source` for the scene sent under `key`.
    Source {
        /// The producer.
        source: Arc<dyn SceneSource>,
        /// The scene's key for it.
        key: u64,
    },
}

/// A prediction log opened for replay, with what it looked like when it was opened.
#[derive(Debug)]
pub struct LogFile {
    path: PathBuf,
    file: File,
    identity: Identity,
}

/// What must not change in a log between a send and a resend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Identity {
    len: u64,
    mtime: (i64, i64),
}

impl Identity {
    /// Size and modification time: every write moves the latter (a rename moves only the
    /// change time, and a renamed log is still the same log).
    fn of(m: &std::fs::Metadata) -> Self {
        Self { len: m.len(), mtime: (m.mtime(), m.mtime_nsec()) }
    }
}

impl LogFile {
    /// Keeps `file` (the log at `path`, just opened) for resends, with its current size and
    /// times.
    pub fn new(path: &Path, file: File) -> std::io::Result<Arc<Self>> {
        let identity = Identity::of(&file.metadata()?);
        Ok(Arc::new(Self { path: path.to_owned(), file, identity }))
    }

    /// The log's path when it was opened.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The record whose header starts at byte `record` (after the record's 8-byte length).
    pub fn record(self: &Arc<Self>, record: u64, header: &PredictionHeader) -> LogRecord {
        LogRecord { log: Arc::clone(self), header_at: record + 8, header: *header }
    }
}

/// One record of a [`LogFile`]: where its header is, and the header as read.
#[derive(Debug, Clone)]
pub struct LogRecord {
    log: Arc<LogFile>,
    header_at: u64,
    header: PredictionHeader,
}

impl LogRecord {
    /// Reads the record's payload again into `payload` (its length), after checking that the
    /// log is unchanged.
    pub fn read_into(&self, payload: &mut [u8]) -> Result<(), ReproduceError> {
        let log = &self.log;
        let changed = |what: String| ReproduceError::Changed {
            path: log.path.clone(),
            offset: self.header_at - 8,
            what,
        };
        let read_error = |e: std::io::Error| ReproduceError::Read {
            path: log.path.clone(),
            offset: self.header_at - 8,
            problem: e.to_string(),
        };
        let now = Identity::of(&log.file.metadata().map_err(read_error)?);
        if now != log.identity {
            return Err(changed(format!(
                "size {} -> {} bytes, modification time {}.{:09} -> {}.{:09}",
                log.identity.len,
                now.len,
                log.identity.mtime.0,
                log.identity.mtime.1,
                now.mtime.0,
                now.mtime.1
            )));
        }
        let mut header = [0u8; HEADER_SIZE];
        log.file.read_exact_at(&mut header, self.header_at).map_err(read_error)?;
        if &header != self.header.as_bytes() {
            return Err(changed("the record's header differs from the one sent".into()));
        }
        if payload.len() as u64 != self.header.payload_len {
            return Err(changed(format!(
                "{} payload bytes asked for, the record has {}",
                payload.len(),
                self.header.payload_len
            )));
        }
        log.file.read_exact_at(payload, self.header_at + HEADER_SIZE as u64).map_err(read_error)
    }
}

/// A scene kept by reference could not be produced again: it is not resent (and stays
/// unacknowledged).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReproduceError {
    /// The log changed since it was opened: what it holds now is not what was sent.
    #[error(
        "{} changed since it was replayed ({what}): the record at byte {offset} cannot be sent again as it \
         was; restore the log or replay it anew",
        path.display()
    )]
    Changed {
        /// The log.
        path: PathBuf,
        /// Byte offset of the record.
        offset: u64,
        /// What differs.
        what: String,
    },
    /// Reading the log again failed.
    #[error("{}: reading the record at byte {offset} again: {problem}", path.display())]
    Read {
        /// The log.
        path: PathBuf,
        /// Byte offset of the record.
        offset: u64,
        /// The I/O error.
        problem: String,
    },
    /// A [`SceneSource`] could not produce the scene again.
    #[error("producing the scene of key {key} again: {problem}")]
    Source {
        /// The key.
        key: u64,
        /// The source's reason.
        problem: String,
    },
}

impl tessera_core::ErrorDomain for ReproduceError {
    fn domain(&self) -> tessera_core::Domain {
        match self {
            ReproduceError::Changed { .. } => tessera_core::Domain::User,
            ReproduceError::Read { .. } | ReproduceError::Source { .. } => tessera_core::Domain::External,
        }
    }
}

/// What the buffer of unacknowledged scenes keeps of one scene's payload.
#[derive(Debug)]
pub(crate) enum Held {
    /// The bytes.
    Copy(Vec<u8>),
    /// A record of a log.
    Log(LogRecord),
    /// A source and key.
    Source(Arc<dyn SceneSource>, u64),
}

impl Held {
    /// Payload bytes held (a reference holds none).
    pub(crate) fn bytes(&self) -> usize {
        match self {
            Held::Copy(v) => v.len(),
            Held::Log(_) | Held::Source(..) => 0,
        }
    }

    /// The payload's length: the copy's, else what the scene's `header` announces.
    pub(crate) fn payload_len(&self, header: &PredictionHeader) -> usize {
        match self {
            Held::Copy(v) => v.len(),
            Held::Log(_) | Held::Source(..) => usize::try_from(header.payload_len).unwrap_or(usize::MAX),
        }
    }

    /// Writes the payload into `out` (of [`Self::payload_len`]); `out` is zeroed for a source.
    pub(crate) fn fill(&self, out: &mut [u8]) -> Result<(), ReproduceError> {
        match self {
            Held::Copy(v) => {
                out.copy_from_slice(v);
                Ok(())
            }
            Held::Log(r) => r.read_into(out),
            Held::Source(s, key) => {
                s.reproduce(*key, out).map_err(|problem| ReproduceError::Source { key: *key, problem })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::io::{Seek, SeekFrom, Write};

    use tessera_message::LogWriter;

    use super::*;

    fn header(scene_id: u64, len: usize) -> PredictionHeader {
        let mut h = PredictionHeader::zeroed();
        h.scene_id = scene_id;
        h.payload_len = len as u64;
        h
    }

    /// A log of two records; returns its path and the byte offset of each record.
    fn two_records(dir: &Path) -> (PathBuf, Vec<(PredictionHeader, Vec<u8>, u64)>) {
        let path = dir.join("a.tpl");
        let records: Vec<(PredictionHeader, Vec<u8>)> = vec![
            (header(1, 20), (0..20).collect()),
            (header(2, 13), (100..113).collect()), // padded to 16
        ];
        let mut w = LogWriter::new(File::create(&path).unwrap()).unwrap();
        for (h, p) in &records {
            w.append(h, p).unwrap();
        }
        w.finish().unwrap();
        // By the format (16-byte file header; records of [u64 len][header][payload], padded
        // to 8): independent of the reader.
        let first = 16u64;
        let second = first + 8 + HEADER_SIZE as u64 + 24;
        let out = records.into_iter().zip([first, second]).map(|((h, p), at)| (h, p, at)).collect();
        (path, out)
    }

    #[test]
    fn a_record_read_again_is_byte_identical_even_after_a_rename() {
        let dir = tessera_testkit::TempDir::new("resend-log");
        let (path, records) = two_records(&dir.0);
        let log = LogFile::new(&path, File::open(&path).unwrap()).unwrap();
        std::fs::rename(&path, dir.0.join("moved.tpl")).unwrap();
        for (h, payload, at) in records.iter().rev() {
            let held = Held::Log(log.record(*at, h));
            assert_eq!(held.bytes(), 0, "a reference holds no payload bytes");
            let mut out = vec![0xEE; payload.len()];
            held.fill(&mut out).unwrap();
            assert_eq!(&out, payload);
        }
    }

    #[test]
    fn a_log_changed_under_the_publisher_is_a_typed_error() {
        let dir = tessera_testkit::TempDir::new("resend-changed");
        let (path, records) = two_records(&dir.0);
        let log = LogFile::new(&path, File::open(&path).unwrap()).unwrap();
        let (h, payload, at) = &records[0];
        // Same size, one payload byte different; the modification time moves (set it
        // explicitly: the kernel's coarse clock could give the same tick).
        let mut f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        f.seek(SeekFrom::Start(at + 8 + HEADER_SIZE as u64)).unwrap();
        f.write_all(&[0xFF]).unwrap();
        let later = std::time::SystemTime::now() + std::time::Duration::from_secs(5);
        f.set_modified(later).unwrap();
        drop(f);
        let mut out = vec![0; payload.len()];
        let err = log.record(*at, h).read_into(&mut out).unwrap_err();
        assert!(matches!(&err, ReproduceError::Changed { offset, .. } if offset == at), "{err}");
        assert!(err.to_string().contains("a.tpl changed since it was replayed"), "{err}");
    }

    #[test]
    fn a_record_whose_header_is_not_the_one_sent_is_refused() {
        let dir = tessera_testkit::TempDir::new("resend-header");
        let (path, records) = two_records(&dir.0);
        let log = LogFile::new(&path, File::open(&path).unwrap()).unwrap();
        // Record 1's header claimed at record 0's offset (a caller mix-up or a rewritten log).
        let (_, payload, at) = &records[0];
        let mut out = vec![0; payload.len()];
        let err = log.record(*at, &records[1].0).read_into(&mut out).unwrap_err();
        assert!(matches!(&err, ReproduceError::Changed { what, .. } if what.contains("header")), "{err}");
    }
}
