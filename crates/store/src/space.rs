//! Writing through a full disk: wait for space, never commit anything partial.
//!
//! When the file system is full (`ENOSPC`, `EDQUOT`), a write that fails has written
//! nothing more than it reports, so the same bytes can be offered again once space returns.
//! Every write of Tessera's files goes through [`Patient`], which does exactly that, with a
//! backoff from 10 ms to 1 s, instead of failing the file (and with it everything accepted
//! but not yet committed). Files stay under their in-progress names meanwhile, so readers see
//! nothing partial, and the aggregator, whose writer waits, stops taking scenes: its workers
//! are back-pressured. Creating a file or directory waits the same way
//! ([`patiently`]). `fsync` is not retried: after a failed `fsync` the kernel may have
//! dropped the unwritten pages, so a second `fsync` could report success for lost data.
//!
//! Waiting is process-wide (a full disk is a property of the machine): [`waiting_for_space`]
//! says whether some write is waiting, for status lines, and [`give_up_waiting`] makes every
//! waiting and future write fail with its error instead (shutdown: stop waiting, report what
//! could not be committed).

use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

static GIVE_UP: AtomicBool = AtomicBool::new(false);
static WAITING: AtomicU64 = AtomicU64::new(0);
static WAITS: AtomicU64 = AtomicU64::new(0);

const FIRST_PAUSE: Duration = Duration::from_millis(10);
const LONGEST_PAUSE: Duration = Duration::from_secs(1);

/// Whether a write is waiting for space now.
pub fn waiting_for_space() -> bool {
    WAITING.load(Ordering::Acquire) > 0
}

/// How many times a write has started waiting for space in this process.
pub fn space_waits() -> u64 {
    WAITS.load(Ordering::Relaxed)
}

/// From now on, a write that finds the disk full fails with its error instead of waiting
/// (and those waiting fail within a second).
pub fn give_up_waiting() {
    GIVE_UP.store(true, Ordering::Release);
}

/// Whether an error means "the file system is full" (`ENOSPC`, or `EDQUOT`: over quota).
pub fn is_full(e: &io::Error) -> bool {
    matches!(e.kind(), io::ErrorKind::StorageFull | io::ErrorKind::QuotaExceeded)
}

/// Runs `op` until it succeeds or fails with anything but a full disk; while the disk is
/// full, waits and retries (unless [`give_up_waiting`] was called). `what` and `path` name
/// the operation in the log.
pub fn patiently<T>(what: &str, path: &Path, op: impl FnMut() -> io::Result<T>) -> io::Result<T> {
    patiently_unless(&GIVE_UP, what, path, op)
}

fn patiently_unless<T>(
    give_up: &AtomicBool,
    what: &str,
    path: &Path,
    mut op: impl FnMut() -> io::Result<T>,
) -> io::Result<T> {
    let mut pause = FIRST_PAUSE;
    let mut waiting = false;
    let result = loop {
        match op() {
            Err(e) if is_full(&e) && !give_up.load(Ordering::Acquire) => {
                if !waiting {
                    waiting = true;
                    WAITING.fetch_add(1, Ordering::AcqRel);
                    WAITS.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(path = %path.display(), error = %e, "{what}: the disk is full; waiting for space");
                }
                std::thread::sleep(pause);
                pause = (pause * 2).min(LONGEST_PAUSE);
            }
            other => break other,
        }
    };
    if waiting {
        WAITING.fetch_sub(1, Ordering::AcqRel);
        if result.is_ok() {
            tracing::warn!(path = %path.display(), "{what}: space returned; resuming");
        }
    }
    result
}

/// A writer that waits out a full disk (see the [module docs](self)).
#[derive(Debug)]
pub struct Patient<W> {
    inner: W,
    path: PathBuf,
    give_up: &'static AtomicBool,
}

impl<W> Patient<W> {
    /// Wraps `inner`, which writes `path`.
    pub fn new(inner: W, path: impl Into<PathBuf>) -> Self {
        Self { inner, path: path.into(), give_up: &GIVE_UP }
    }

    /// The wrapped writer.
    pub fn get_ref(&self) -> &W {
        &self.inner
    }

    /// The wrapped writer, unwrapped.
    pub fn into_inner(self) -> W {
        self.inner
    }
}

impl<W: Write> Write for Patient<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let Self { inner, path, give_up } = self;
        patiently_unless(give_up, "writing", path, || inner.write(buf))
    }

    fn flush(&mut self) -> io::Result<()> {
        let Self { inner, path, give_up } = self;
        patiently_unless(give_up, "flushing", path, || inner.flush())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Accepts at most `room` bytes, then reports a full disk until `room` is raised.
    struct Disk {
        written: Vec<u8>,
        room: usize,
        refusals: usize,
        grow_after: usize,
    }

    impl Write for Disk {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            if self.written.len() >= self.room {
                self.refusals += 1;
                if self.refusals == self.grow_after {
                    self.room = usize::MAX; // space returns
                }
                return Err(io::ErrorKind::StorageFull.into());
            }
            let n = buf.len().min(self.room - self.written.len());
            self.written.extend_from_slice(&buf[..n]);
            Ok(n)
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    fn patient(disk: Disk, give_up: &'static AtomicBool) -> Patient<Disk> {
        Patient { inner: disk, path: PathBuf::from("disk"), give_up }
    }

    #[test]
    fn a_full_disk_is_waited_out_and_every_byte_is_written_once() {
        static NEVER: AtomicBool = AtomicBool::new(false);
        let data: Vec<u8> = (0..10_000u32).map(|i| (i * 7) as u8).collect();
        let mut w = patient(Disk { written: Vec::new(), room: 3_000, refusals: 0, grow_after: 3 }, &NEVER);
        w.write_all(&data).unwrap();
        let disk = w.into_inner();
        assert_eq!(disk.written, data, "the bytes, in order, exactly once");
        assert_eq!(disk.refusals, 3, "it retried until space returned");
    }

    #[test]
    fn after_giving_up_a_full_disk_is_the_error_it_is() {
        static GIVEN_UP: AtomicBool = AtomicBool::new(true);
        let mut w = patient(Disk { written: Vec::new(), room: 10, refusals: 0, grow_after: 0 }, &GIVEN_UP);
        let e = w.write_all(&[1u8; 100]).unwrap_err();
        assert!(is_full(&e), "{e}");
        assert_eq!(w.get_ref().written.len(), 10);
        assert_eq!(w.get_ref().refusals, 1, "no retry once given up");
    }

    #[test]
    fn other_errors_are_not_retried() {
        let mut calls = 0;
        let r: io::Result<()> = patiently("opening", Path::new("x"), || {
            calls += 1;
            Err(io::ErrorKind::PermissionDenied.into())
        });
        assert_eq!(r.unwrap_err().kind(), io::ErrorKind::PermissionDenied);
        assert_eq!(calls, 1);
    }
}
