//! Replaying prediction logs: a worker that publishes recorded scenes instead of running a
//! model (`tessera worker replay`).
//!
//! Each record is read straight into its loaned sample ([`ScenePublisher::loan_read`]: one
//! copy from the page cache, no zeroing), validated, then sent; with acknowledgements on, the
//! publisher keeps a reference to the record (not a copy) to read it again for a resend
//! ([`crate::resend`]). A record that cannot be read
//! (a torn tail, a bad length) ends its log — the rest of that file is skipped, reported
//! through [`ReplayEvent::Skipped`] — and a record that does not decode is refused
//! ([`ReplayEvent::Refused`]); both are the input's fault, so the replay goes on. A loan, a
//! send or a file that cannot be opened stops it ([`ReplayError`]).

use std::fs::File;
use std::io::{self, BufReader};
use std::path::{Path, PathBuf};

use tessera_core::{Domain, ErrorDomain};
use tessera_message::{DecodeError, LogError, LogReader, PredictionHeader};

use crate::error::{LoanError, SendError};
use crate::publisher::{LoanedBytes, ScenePublisher};
use crate::read_loan::ReadLoanError;
use crate::resend::{LogFile, Resend};

/// The read buffer of a log: the headers come through it, the payloads are read past it.
const READ_BUFFER: usize = 16 << 10;

/// Why the next record of a log could not be read into a loan.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The log's framing: a torn or oversized record, an I/O error between records.
    #[error(transparent)]
    Log(#[from] LogError),
    /// Reading the payload into the loan: the loan failed, or the input ended early.
    #[error(transparent)]
    Read(ReadLoanError),
}

impl ErrorDomain for RecordError {
    fn domain(&self) -> Domain {
        match self {
            RecordError::Log(e) => e.domain(),
            RecordError::Read(e) => e.domain(),
        }
    }
}

/// The payload of the record whose header `log` just read, read straight into a loan of
/// `publisher` (not yet validated: check and send it with [`LoanedBytes::finish`]). After an
/// error the log is not read further.
pub fn loan_payload<'p>(
    publisher: &'p ScenePublisher,
    log: &mut LogReader<BufReader<File>>,
    header: &PredictionHeader,
) -> Result<LoanedBytes<'p>, RecordError> {
    log.read_payload_with(|input| publisher.loan_read(header, input).map_err(RecordError::Read))
}

/// What the replay did with a record: sent it, or skipped it (it carries on after each).
#[derive(Debug)]
pub enum ReplayEvent<'a> {
    /// A record was sent (or, with acknowledgements, kept to be sent when an aggregator is
    /// there).
    Sent {
        /// The scene.
        scene_id: u64,
        /// How long the send took ([`crate::SendReport::waited`]).
        waited: std::time::Duration,
    },
    /// The record at byte `at` of the log could not be read: the rest of the log is skipped.
    Skipped {
        /// The log.
        path: &'a Path,
        /// Byte offset of the record.
        at: u64,
        /// Why.
        error: &'a RecordError,
    },
    /// A record was read but does not decode: it is not sent.
    Refused {
        /// The log.
        path: &'a Path,
        /// Why it does not decode.
        error: &'a DecodeError,
    },
}

/// What a replay published.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReplayReport {
    /// Scenes sent.
    pub sent: u64,
    /// Records refused because they do not decode.
    pub refused: u64,
    /// Logs replayed.
    pub logs: usize,
}

/// The replay stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The directory could not be listed.
    #[error("reading {}", dir.display())]
    ReadDir {
        /// The directory.
        dir: PathBuf,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// The directory holds no `*.tpl` file.
    #[error("{} holds no prediction logs (*.tpl)", dir.display())]
    NoLogs {
        /// The directory.
        dir: PathBuf,
    },
    /// A log could not be opened.
    #[error("opening {}", path.display())]
    Open {
        /// The log.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// A log's file header is not a prediction log's (bad magic, unsupported version).
    #[error("{}", path.display())]
    LogHeader {
        /// The log.
        path: PathBuf,
        /// What is wrong with it.
        #[source]
        source: LogError,
    },
    /// No loan for a scene (shared memory exhausted, every loan taken, too large).
    #[error("loaning for scene {scene_id}")]
    Loan {
        /// The scene.
        scene_id: u64,
        /// Why.
        #[source]
        source: LoanError,
    },
    /// A loaned scene could not be finished for a reason other than its contents.
    #[error("scene {scene_id}")]
    Finish {
        /// The scene.
        scene_id: u64,
        /// Why.
        #[source]
        source: LoanError,
    },
    /// A scene did not reach the subscribers.
    #[error("sending scene {scene_id}")]
    Send {
        /// The scene.
        scene_id: u64,
        /// Why.
        #[source]
        source: SendError,
    },
}

impl ErrorDomain for ReplayError {
    fn domain(&self) -> Domain {
        match self {
            ReplayError::ReadDir { .. } | ReplayError::Open { .. } => Domain::External,
            ReplayError::NoLogs { .. } | ReplayError::LogHeader { .. } => Domain::User,
            ReplayError::Loan { source, .. } | ReplayError::Finish { source, .. } => source.domain(),
            ReplayError::Send { source, .. } => source.domain(),
        }
    }
}

/// The prediction logs (`*.tpl`) of `dir`, in file-name order; none is an error.
pub fn logs_in(dir: &Path) -> Result<Vec<PathBuf>, ReplayError> {
    let read_dir = |source| ReplayError::ReadDir { dir: dir.to_owned(), source };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(read_dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "tpl"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(ReplayError::NoLogs { dir: dir.to_owned() });
    }
    Ok(files)
}

/// Publishes every record of the prediction logs of `dir` ([`logs_in`]) through
/// `publisher`, telling `on` what it sends and what it skips (see the [module docs](self)).
pub fn replay_dir(
    publisher: &ScenePublisher,
    dir: &Path,
    on: &mut dyn FnMut(ReplayEvent<'_>),
) -> Result<ReplayReport, ReplayError> {
    let files = logs_in(dir)?;
    let mut report = ReplayReport { logs: files.len(), ..ReplayReport::default() };
    for path in &files {
        let one = replay_file(publisher, path, on)?;
        report.sent += one.sent;
        report.refused += one.refused;
    }
    Ok(report)
}

/// Publishes every record of the prediction log at `path` through `publisher`, telling `on`
/// what it sends and what it skips (see the [module docs](self)).
pub fn replay_file(
    publisher: &ScenePublisher,
    path: &Path,
    on: &mut dyn FnMut(ReplayEvent<'_>),
) -> Result<ReplayReport, ReplayError> {
    let mut report = ReplayReport { logs: 1, ..ReplayReport::default() };
    let open = |source| ReplayError::Open { path: path.to_owned(), source };
    let file = File::open(path).map_err(open)?;
    // The same open file, for resends by reference (no copy of any payload is kept).
    let again = LogFile::new(path, file.try_clone().map_err(open)?).map_err(open)?;
    let mut log = LogReader::new(BufReader::with_capacity(READ_BUFFER, file))
        .map_err(|source| ReplayError::LogHeader { path: path.to_owned(), source })?;
    loop {
        let header = match log.read_header() {
            Ok(Some(header)) => header,
            Ok(None) => break,
            Err(e) => {
                on(ReplayEvent::Skipped { path, at: log.offset(), error: &RecordError::Log(e) });
                break;
            }
        };
        let scene_id = header.scene_id;
        let record = again.record(log.offset(), &header);
        let loan = match loan_payload(publisher, &mut log, &header) {
            Ok(loan) => loan,
            Err(RecordError::Read(ReadLoanError::Loan(source))) => {
                return Err(ReplayError::Loan { scene_id, source });
            }
            Err(error) => {
                on(ReplayEvent::Skipped { path, at: log.offset(), error: &error });
                break;
            }
        };
        let filled = match loan.finish() {
            Ok(f) => f,
            Err(LoanError::Invalid(error)) => {
                report.refused += 1;
                on(ReplayEvent::Refused { path, error: &error });
                continue;
            }
            Err(source) => return Err(ReplayError::Finish { scene_id, source }),
        };
        let sent =
            filled.send_with(Resend::Log(record)).map_err(|source| ReplayError::Send { scene_id, source })?;
        report.sent += 1;
        on(ReplayEvent::Sent { scene_id, waited: sent.waited });
    }
    Ok(report)
}
