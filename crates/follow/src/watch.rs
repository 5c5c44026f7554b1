//! Waking up when the directory changes: file events, with the scan interval as the floor.

use std::path::Path;
use std::sync::mpsc::{Receiver, sync_channel};
use std::time::Duration;

use notify::{RecommendedWatcher, RecursiveMode, Watcher};

/// The shortest time between two scans, however many events arrive.
pub const MIN_SCAN_INTERVAL: Duration = Duration::from_millis(50);

/// How a follower learns that the directory changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WatchMode {
    /// File events (inotify on Linux), and a scan every interval in case one is missed.
    #[default]
    Events,
    /// A scan every interval only: for network filesystems, where events from other hosts
    /// never arrive.
    Poll,
}

/// A directory watch: [`DirWatch::wait`] returns on a change or after the interval.
#[derive(Debug)]
pub struct DirWatch {
    watcher: Option<RecommendedWatcher>,
    wake: Receiver<()>,
    poll: Duration,
    mode: WatchMode,
}

impl DirWatch {
    /// Watches `dir`. If file events are asked for but cannot be had (the inotify limit, a
    /// filesystem without them), says so once and polls.
    pub fn new(dir: &Path, mode: WatchMode, poll: Duration) -> Self {
        let (tx, wake) = sync_channel(1);
        let watcher = match mode {
            WatchMode::Poll => None,
            WatchMode::Events => {
                let watch = || -> notify::Result<RecommendedWatcher> {
                    let mut w = notify::recommended_watcher(move |event: notify::Result<notify::Event>| {
                        // Opening and reading files (the follower's own scans and
                        // validation) raise access events: they are no change.
                        if event.is_ok_and(|e| matches!(e.kind, notify::EventKind::Access(_))) {
                            return;
                        }
                        let _ = tx.try_send(()); // one pending wake-up is enough
                    })?;
                    w.watch(dir, RecursiveMode::NonRecursive)?;
                    Ok(w)
                };
                match watch() {
                    Ok(w) => Some(w),
                    Err(e) => {
                        tracing::warn!(
                            "no file events for {} ({e}); scanning it every {:?} instead",
                            dir.display(),
                            poll
                        );
                        None
                    }
                }
            }
        };
        let mode = if watcher.is_some() { WatchMode::Events } else { WatchMode::Poll };
        Self { watcher, wake, poll, mode }
    }

    /// The mode in use (events may have fallen back to polling).
    pub fn mode(&self) -> WatchMode {
        self.mode
    }

    /// Waits for a change, at most `max` and at most the scan interval, and at least
    /// [`MIN_SCAN_INTERVAL`] (a burst of events costs one scan, never a busy loop).
    pub fn wait(&self, max: Duration) {
        let max = max.min(self.poll);
        if self.watcher.is_none() {
            std::thread::sleep(max);
            return;
        }
        let start = std::time::Instant::now();
        let _ = self.wake.recv_timeout(max);
        if let Some(rest) = MIN_SCAN_INTERVAL.min(max).checked_sub(start.elapsed()) {
            std::thread::sleep(rest);
        }
        while self.wake.try_recv().is_ok() {} // the wake-ups that came meanwhile
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;
    use tessera_testkit::TempDir;

    #[test]
    fn an_event_wakes_the_wait_before_the_interval() {
        let dir = TempDir::new("follow-watch");
        let watch = DirWatch::new(dir.path(), WatchMode::Events, Duration::from_secs(600));
        assert_eq!(watch.mode(), WatchMode::Events, "inotify works on this machine's temp dir");
        let path = dir.path().join("a.tpl");
        let writer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(100));
            std::fs::write(path, b"x").unwrap();
        });
        let start = Instant::now();
        watch.wait(Duration::from_secs(600));
        // Woken by the event: far sooner than the 600 s interval (a watchdog, not a timing).
        assert!(start.elapsed() < Duration::from_secs(300));
        writer.join().unwrap();
    }

    #[test]
    fn polling_waits_the_interval() {
        let dir = TempDir::new("follow-watch-poll");
        let watch = DirWatch::new(dir.path(), WatchMode::Poll, Duration::from_millis(20));
        assert_eq!(watch.mode(), WatchMode::Poll);
        let start = Instant::now();
        watch.wait(Duration::from_secs(600));
        assert!(start.elapsed() >= Duration::from_millis(20));
    }
}
