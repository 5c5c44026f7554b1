//! Reading a whole log before any of it is published.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use tessera_core::{Domain, ErrorDomain};
use tessera_message::{DecodeError, LogError, LogReader, OwnedMessage, decode};

/// What a valid log holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogSummary {
    /// Records (scenes) in it, each of which decodes.
    pub records: u64,
    /// Its length in bytes.
    pub len: u64,
}

/// Why a log is refused (and quarantined): its reason file says this.
#[derive(Debug, thiserror::Error)]
pub enum InvalidLog {
    /// The file could not be opened or its length read (it stays; retried on the next scan).
    #[error("opening {path}: {source}")]
    Open {
        /// The log.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The framing is broken: a bad file header, a torn or oversized record.
    #[error("{path}: {source}")]
    Framing {
        /// The log.
        path: PathBuf,
        /// What the log reader found.
        source: LogError,
    },
    /// A record does not decode as a prediction message.
    #[error("{path}: record {record} (at byte {offset}) does not decode: {source}")]
    Record {
        /// The log.
        path: PathBuf,
        /// Its index in the log.
        record: u64,
        /// Its byte offset.
        offset: u64,
        /// The decoder's error.
        source: DecodeError,
    },
    /// The log has a file header and no record.
    #[error("{path}: holds no records")]
    Empty {
        /// The log.
        path: PathBuf,
    },
}

impl InvalidLog {
    /// Whether the log itself is at fault (quarantine it) rather than the OS (retry later).
    pub fn is_the_logs_fault(&self) -> bool {
        !matches!(self, InvalidLog::Open { .. })
            && !matches!(self, InvalidLog::Framing { source: LogError::Io { .. }, .. })
    }
}

impl ErrorDomain for InvalidLog {
    fn domain(&self) -> Domain {
        if self.is_the_logs_fault() { Domain::User } else { Domain::External }
    }
}

/// Reads every record of the log at `path` and decodes it as the aggregator will. A log is
/// published only when this passes, so that a log is sent whole or not at all.
pub fn validate(path: &Path) -> Result<LogSummary, InvalidLog> {
    let open = |source| InvalidLog::Open { path: path.to_path_buf(), source };
    let file = File::open(path).map_err(open)?;
    let len = file.metadata().map_err(open)?.len();
    let framing = |source| InvalidLog::Framing { path: path.to_path_buf(), source };
    let mut log = LogReader::new(BufReader::with_capacity(1 << 16, file)).map_err(framing)?;
    let mut msg = OwnedMessage::zeroed(0);
    let mut records = 0;
    loop {
        let offset = log.offset();
        if !log.read_into(&mut msg).map_err(framing)? {
            break;
        }
        decode(&msg.header, msg.payload()).map_err(|source| InvalidLog::Record {
            path: path.to_path_buf(),
            record: records,
            offset,
            source,
        })?;
        records += 1;
    }
    if records == 0 {
        return Err(InvalidLog::Empty { path: path.to_path_buf() });
    }
    Ok(LogSummary { records, len })
}
