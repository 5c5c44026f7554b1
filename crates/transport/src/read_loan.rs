//! A loan filled by reading a file straight into shared memory: the replay path.
//!
//! A replaying worker's work per scene is moving 480 KB from the page cache into its loan.
//! Zeroing the loan first (so that a safe `&mut [u8]` can be handed to `Read`) was the larger
//! half of that work: a profile of `tessera worker replay`
//! put `memset` at 51 % of its CPU and the kernel's copy at 27 %. Here the bytes are read
//! with `read(2)` into the uninitialised loan, which the kernel fully writes, so the loan is
//! initialised by the read itself.

use std::fs::File;
use std::io::{self, BufRead, BufReader};
use std::os::fd::AsRawFd;

use tessera_core::{Domain, ErrorDomain};
use tessera_message::PredictionHeader;

use crate::error::LoanError;
use crate::publisher::{LoanedBytes, ScenePublisher};

/// Reading a scene's payload into a loan failed.
#[derive(Debug, thiserror::Error)]
pub enum ReadLoanError {
    /// The loan itself failed (too large, every loan taken, shared memory).
    #[error(transparent)]
    Loan(#[from] LoanError),
    /// The input failed or ended before the payload was complete.
    #[error("scene {scene_id}: reading its {len}-byte payload: {source}")]
    Read {
        /// The scene.
        scene_id: u64,
        /// Payload bytes the header announced.
        len: usize,
        /// The I/O error (`UnexpectedEof` when the input ended first).
        #[source]
        source: io::Error,
    },
}

impl ErrorDomain for ReadLoanError {
    fn domain(&self) -> Domain {
        match self {
            ReadLoanError::Loan(e) => e.domain(),
            ReadLoanError::Read { .. } => Domain::External,
        }
    }
}

impl ScenePublisher {
    /// A loan of `header.payload_len` bytes read from `input`, positioned at the payload,
    /// straight into uninitialised shared memory: one copy from the page cache, no zeroing.
    /// Bytes `input` holds buffered are copied first, the rest is read from its file. Check
    /// and send it as any [`LoanedBytes`] ([`LoanedBytes::finish`]). On an error the loan is
    /// returned and `input`'s position is unspecified.
    pub fn loan_read(
        &self,
        header: &PredictionHeader,
        input: &mut BufReader<File>,
    ) -> Result<LoanedBytes<'_>, ReadLoanError> {
        let scene_id = header.scene_id;
        let len = Self::announced_len(header);
        self.check_size(scene_id, len)?;
        let mut sample = self.loan_uninit(scene_id, len)?;
        let dst = sample.payload_mut();
        debug_assert_eq!(dst.len(), len, "a loan of len bytes");
        let mut got = 0;
        let buffered = input.buffer();
        let n = buffered.len().min(len);
        // SAFETY: `dst` is the loan's `len` bytes, in shared memory (no overlap with the
        // reader's buffer), and `n <= len`.
        unsafe { std::ptr::copy_nonoverlapping(buffered.as_ptr(), dst.as_mut_ptr().cast::<u8>(), n) };
        input.consume(n);
        got += n;
        let fd = input.get_ref().as_raw_fd();
        while got < len {
            let rest = &mut dst[got..];
            // SAFETY: `rest` is valid for writes of `rest.len()` bytes; `read(2)` writes at
            // most that many and reports how many.
            let r = unsafe { libc::read(fd, rest.as_mut_ptr().cast(), rest.len()) };
            match r {
                0 => {
                    let source = io::ErrorKind::UnexpectedEof.into();
                    return Err(ReadLoanError::Read { scene_id, len, source });
                }
                r if r > 0 => got += r as usize,
                _ => {
                    let source = io::Error::last_os_error();
                    if source.kind() != io::ErrorKind::Interrupted {
                        return Err(ReadLoanError::Read { scene_id, len, source });
                    }
                }
            }
        }
        // SAFETY: every one of the `len` bytes was written above, by the copy of the
        // buffered prefix or by `read(2)`.
        let mut sample = unsafe { sample.assume_init() };
        self.stamp(&mut sample, header);
        Ok(LoanedBytes { publisher: self, sample })
    }
}
