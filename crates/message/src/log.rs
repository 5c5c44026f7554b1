//! Prediction logs (`.tpl`): messages framed in a file, exactly as they are published
//! (`schemas/prediction-message.json`, `log_file`).
//!
//! A log is a 16-byte file header (`"TSRALOG\0"`, version, reserved) followed by records of
//! `[u64 payload_len][192-byte header][payload]`, each padded to a multiple of 8. Records are
//! not validated here beyond framing: the reader hands back what was written, and the
//! consumer (`decode`) judges it. A record cut short at the end (a crashed writer) is a
//! [`LogError::TornRecord`] naming its byte offset; the records before it stand.

use std::io::{self, Read, Write};

use crate::encode::OwnedMessage;
use crate::header::{HEADER_SIZE, PredictionHeader};

/// The first eight bytes of every log.
pub const LOG_MAGIC: [u8; 8] = *b"TSRALOG\0";
/// The log format version.
pub const LOG_VERSION: u32 = 1;
/// Largest payload a reader accepts before treating the length as corrupt (1 GiB).
pub const MAX_LOG_PAYLOAD: u64 = 1 << 30;

/// Why a log could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The OS refused a read or write.
    #[error("i/o at byte {offset}: {source}")]
    Io {
        /// Byte offset in the log.
        offset: u64,
        /// The OS error.
        source: io::Error,
    },
    /// The file does not start with the log magic.
    #[error("not a Tessera prediction log (bad magic {found:?})")]
    BadMagic {
        /// The first eight bytes.
        found: [u8; 8],
    },
    /// A log format version this build does not read.
    #[error("unsupported prediction-log version {found} (this build reads {LOG_VERSION})")]
    UnsupportedVersion {
        /// The version found.
        found: u32,
    },
    /// The file ends inside a record.
    #[error("torn record at byte {offset}: the log ends inside it (a writer crashed?)")]
    TornRecord {
        /// Where the record starts.
        offset: u64,
    },
    /// A record's length is implausible or disagrees with its header.
    #[error("record at byte {offset} declares {payload_len} payload bytes, header says {header_len}")]
    BadLength {
        /// Where the record starts.
        offset: u64,
        /// The framing length.
        payload_len: u64,
        /// The header's `payload_len`.
        header_len: u64,
    },
}

impl tessera_core::ErrorDomain for LogError {
    fn domain(&self) -> tessera_core::Domain {
        match self {
            LogError::Io { .. } => tessera_core::Domain::External,
            _ => tessera_core::Domain::User,
        }
    }
}

/// Writes a log.
#[derive(Debug)]
pub struct LogWriter<W: Write> {
    out: W,
    offset: u64,
}

impl<W: Write> LogWriter<W> {
    /// Starts a log (writes the file header).
    pub fn new(mut out: W) -> Result<Self, LogError> {
        let mut head = [0u8; 16];
        head[..8].copy_from_slice(&LOG_MAGIC);
        head[8..12].copy_from_slice(&LOG_VERSION.to_le_bytes());
        out.write_all(&head).map_err(|source| LogError::Io { offset: 0, source })?;
        Ok(Self { out, offset: 16 })
    }

    /// Appends one message: its header and the first `header.payload_len` payload bytes.
    pub fn append(&mut self, header: &PredictionHeader, payload: &[u8]) -> Result<(), LogError> {
        let len = header.payload_len;
        let offset = self.offset;
        if len > payload.len() as u64 {
            return Err(LogError::BadLength { offset, payload_len: payload.len() as u64, header_len: len });
        }
        let pad = (8 - (len % 8)) % 8;
        let io = |source| LogError::Io { offset, source };
        self.out.write_all(&len.to_le_bytes()).map_err(io)?;
        self.out.write_all(header.as_bytes()).map_err(io)?;
        self.out.write_all(&payload[..len as usize]).map_err(io)?;
        self.out.write_all(&[0u8; 8][..pad as usize]).map_err(io)?;
        self.offset += 8 + HEADER_SIZE as u64 + len + pad;
        Ok(())
    }

    /// Flushes and returns the underlying writer.
    pub fn finish(mut self) -> Result<W, LogError> {
        let offset = self.offset;
        self.out.flush().map_err(|source| LogError::Io { offset, source })?;
        Ok(self.out)
    }
}

/// Reads a log record by record.
#[derive(Debug)]
pub struct LogReader<R: Read> {
    input: R,
    offset: u64,
    done: bool,
    /// Payload length of a header returned by `read_header` whose payload is unread.
    pending_payload: Option<u64>,
}

/// Reads exactly `buf.len()` bytes; `Ok(false)` when the input ends first (after any bytes).
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<(bool, usize)> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => return Ok((false, got)),
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok((true, got))
}

/// Reads a part of the record at `offset` that must be there whole: the input ending first
/// is a torn record.
fn read_record_part<R: Read>(r: &mut R, buf: &mut [u8], offset: u64) -> Result<(), LogError> {
    match read_full(r, buf) {
        Ok((true, _)) => Ok(()),
        Ok((false, _)) => Err(LogError::TornRecord { offset }),
        Err(source) => Err(LogError::Io { offset, source }),
    }
}

impl<R: Read> LogReader<R> {
    /// Opens a log (reads and checks the file header).
    pub fn new(mut input: R) -> Result<Self, LogError> {
        let mut head = [0u8; 16];
        let (full, _) =
            read_full(&mut input, &mut head).map_err(|source| LogError::Io { offset: 0, source })?;
        let magic: [u8; 8] = head[..8].try_into().expect("8 bytes");
        if !full || magic != LOG_MAGIC {
            return Err(LogError::BadMagic { found: magic });
        }
        let version = u32::from_le_bytes(head[8..12].try_into().expect("4 bytes"));
        if version != LOG_VERSION {
            return Err(LogError::UnsupportedVersion { found: version });
        }
        Ok(Self { input, offset: 16, done: false, pending_payload: None })
    }

    /// Byte offset of the next record.
    pub fn offset(&self) -> u64 {
        self.offset
    }

    /// Reads the next record into `msg`, reusing its buffer (no allocation once it is large
    /// enough). `Ok(false)` at the end of the log. After an error the log is not read
    /// further (the iterator stops the same way).
    pub fn read_into(&mut self, msg: &mut OwnedMessage) -> Result<bool, LogError> {
        if self.done {
            return Ok(false);
        }
        self.read_record(msg)
    }

    fn read_record(&mut self, msg: &mut OwnedMessage) -> Result<bool, LogError> {
        let Some(header) = self.read_header()? else { return Ok(false) };
        msg.resize(header.payload_len as usize);
        self.read_payload(msg.payload_mut())?;
        msg.header = header;
        Ok(true)
    }

    /// Reads the next record's header (`None` at the end of the log); its payload must be
    /// read next with [`Self::read_payload`] into a buffer of `payload_len` bytes — the
    /// caller's own, e.g. a loaned shared-memory sample, so that the bytes are copied once.
    /// (Give the reader a small buffer, a few KiB: `BufReader` reads large requests straight
    /// into the caller's buffer.)
    ///
    /// # Panics
    ///
    /// If the previous header's payload was not read (a caller bug).
    pub fn read_header(&mut self) -> Result<Option<PredictionHeader>, LogError> {
        assert!(self.pending_payload.is_none(), "read_header before the last payload was read");
        if self.done {
            return Ok(None);
        }
        let r = self.read_header_inner();
        match &r {
            Ok(Some(h)) => self.pending_payload = Some(h.payload_len),
            _ => self.done = true,
        }
        r
    }

    fn read_header_inner(&mut self) -> Result<Option<PredictionHeader>, LogError> {
        let offset = self.offset;
        let io = |source| LogError::Io { offset, source };
        let mut len = [0u8; 8];
        match read_full(&mut self.input, &mut len).map_err(io)? {
            (false, 0) => return Ok(None),
            (false, _) => return Err(LogError::TornRecord { offset }),
            (true, _) => {}
        }
        let payload_len = u64::from_le_bytes(len);
        let mut header = [0u8; HEADER_SIZE];
        read_record_part(&mut self.input, &mut header, offset)?;
        let header = PredictionHeader::from_bytes(&header);
        if payload_len != header.payload_len || payload_len > MAX_LOG_PAYLOAD {
            return Err(LogError::BadLength { offset, payload_len, header_len: header.payload_len });
        }
        Ok(Some(header))
    }

    /// Reads the payload of the record whose header [`Self::read_header`] just returned
    /// into `out`, which must be exactly `payload_len` bytes long.
    ///
    /// # Panics
    ///
    /// If no header is pending or `out` has another length (a caller bug).
    pub fn read_payload(&mut self, out: &mut [u8]) -> Result<(), LogError> {
        let len = self.pending_payload.expect("read_payload follows read_header");
        assert_eq!(out.len() as u64, len, "read_payload needs a buffer of payload_len bytes");
        let offset = self.offset;
        self.read_payload_with(|input| read_record_part(input, out, offset))
    }

    /// Like [`Self::read_payload`], but the payload is read by `read`, given the input
    /// positioned at it, which must consume exactly `payload_len` bytes (for example straight
    /// into uninitialised shared memory). Its error is returned as it is, and the log is not
    /// read further after it.
    ///
    /// # Panics
    ///
    /// If no header is pending (a caller bug).
    pub fn read_payload_with<T, E: From<LogError>>(
        &mut self,
        read: impl FnOnce(&mut R) -> Result<T, E>,
    ) -> Result<T, E> {
        let len = self.pending_payload.take().expect("read_payload follows read_header");
        let offset = self.offset;
        let value = read(&mut self.input).inspect_err(|_| self.done = true)?;
        let pad = (8 - (len % 8)) % 8;
        let mut padding = [0u8; 8];
        read_record_part(&mut self.input, &mut padding[..pad as usize], offset)
            .inspect_err(|_| self.done = true)?;
        self.offset += 8 + HEADER_SIZE as u64 + len + pad;
        Ok(value)
    }
}

impl<R: Read> Iterator for LogReader<R> {
    type Item = Result<OwnedMessage, LogError>;

    /// The next record; after an error (a torn tail, a bad length) the reader stops.
    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let mut msg = OwnedMessage::zeroed(0);
        match self.read_into(&mut msg) {
            Ok(true) => Some(Ok(msg)),
            Ok(false) => None,
            Err(e) => Some(Err(e)),
        }
    }
}
