//! Following a directory of prediction logs: `tessera worker replay --follow`.
//!
//! # Design
//!
//! **The directory listing is the truth; file events only wake the scan.** Every pass lists
//! the directory ([`scan`]) and compares it with the checkpoint, so nothing depends on an
//! event arriving. Events (inotify through the `notify` crate) make a new log show up at
//! once; without them — a network filesystem, an exhausted inotify limit, or
//! [`WatchMode::Poll`] — the scan runs every [`FollowConfig::poll`] instead. An event that is
//! lost, merged or spurious costs one scan, never a log.
//!
//! **A log is complete when it has its final name.** A writer writes `NAME.tpl.partial` (any
//! name that does not end in `.tpl`) and renames it to `NAME.tpl` once it is closed; a rename
//! is atomic, so a `.tpl` file is never seen half-written. The follower opens nothing else.
//! A `.tpl` file that breaks the rule anyway (a torn last record, a record that does not
//! decode) is caught by [`validate`], which reads the whole log before a single scene of it
//! is published: such a log is moved to the quarantine directory with a reason file
//! ([`Quarantine`]), whole, and nothing of it is sent. A log is published all or nothing.
//!
//! **A log is checkpointed once every scene of it is acknowledged as committed.** The
//! [`Checkpoint`] records logs by name and length; it is written atomically after each
//! acknowledged log, so a restarted follower re-sends nothing committed. A log published
//! but not yet acknowledged when the process died is sent again, whole; the aggregator
//! drops the copies it already committed as duplicates (same content), so every scene is
//! committed once. Entries of logs that left the directory are pruned, so the checkpoint
//! stays as large as the directory. A checkpointed log whose length changed was rewritten
//! after its scenes were committed: it is quarantined, not re-sent.
//!
//! The crate does no transport: the caller publishes the records of each log [`Follower`]
//! hands out, and tells it when they are acknowledged ([`Follower::acknowledged`]).

mod checkpoint;
mod quarantine;
mod scan;
mod validate;
mod watch;

use std::path::{Path, PathBuf};
use std::time::Duration;

pub use checkpoint::{CHECKPOINT_VERSION, Checkpoint, CheckpointError, LogMark};
pub use quarantine::{Quarantine, QuarantineError};
pub use scan::{LOG_SUFFIX, LogFile, ScanError, scan};
pub use validate::{InvalidLog, LogSummary, validate};
pub use watch::{DirWatch, MIN_SCAN_INTERVAL, WatchMode};

/// Name of the follower's state directory inside the followed directory.
pub const STATE_DIR: &str = ".tessera-follow";
/// Default scan interval.
pub const DEFAULT_POLL: Duration = Duration::from_secs(1);

/// Where a follower reads, keeps its checkpoint and puts what it refuses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FollowConfig {
    /// The directory of prediction logs.
    pub dir: PathBuf,
    /// The checkpoint file (default `<dir>/.tessera-follow/checkpoint.json`).
    pub checkpoint: PathBuf,
    /// Where refused logs go (default `<dir>/.tessera-follow/quarantine`).
    pub quarantine: PathBuf,
    /// Longest time between two scans.
    pub poll: Duration,
    /// File events, or scanning on the interval only.
    pub mode: WatchMode,
}

impl FollowConfig {
    /// The defaults for `dir`: state under `<dir>/.tessera-follow/`, a 1 s scan interval,
    /// file events.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        let dir = dir.into();
        let state = dir.join(STATE_DIR);
        Self {
            checkpoint: state.join("checkpoint.json"),
            quarantine: state.join("quarantine"),
            dir,
            poll: DEFAULT_POLL,
            mode: WatchMode::Events,
        }
    }
}

mod follower;
pub use follower::{Follower, FollowerError, Next};

/// `path` relative to nothing: the last component, for messages.
pub(crate) fn file_name(path: &Path) -> String {
    path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}
