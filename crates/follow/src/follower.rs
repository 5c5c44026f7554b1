//! The follower: hands out each complete, valid, not yet acknowledged log once.

use std::collections::BTreeMap;
use std::time::Duration;

use tessera_core::{Domain, ErrorDomain};

use crate::FollowConfig;
use crate::checkpoint::{Checkpoint, CheckpointError, LogMark};
use crate::quarantine::{Quarantine, QuarantineError};
use crate::scan::{LogFile, ScanError, scan};
use crate::validate::{LogSummary, validate};
use crate::watch::{DirWatch, WatchMode};

/// Why following stopped.
#[derive(Debug, thiserror::Error)]
pub enum FollowerError {
    /// The directory cannot be listed.
    #[error(transparent)]
    Scan(#[from] ScanError),
    /// The checkpoint cannot be read or written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A refused log cannot be quarantined.
    #[error(transparent)]
    Quarantine(#[from] QuarantineError),
}

impl ErrorDomain for FollowerError {
    fn domain(&self) -> Domain {
        match self {
            FollowerError::Scan(e) => e.domain(),
            FollowerError::Checkpoint(e) => e.domain(),
            FollowerError::Quarantine(e) => e.domain(),
        }
    }
}

/// What [`Follower::next`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Next {
    /// A log to publish: complete, every record decodes, not acknowledged before.
    Log(LogFile, LogSummary),
    /// Nothing new (it waited for a change first).
    Idle,
}

/// Follows one directory (see the crate docs).
#[derive(Debug)]
pub struct Follower {
    config: FollowConfig,
    checkpoint: Checkpoint,
    quarantine: Quarantine,
    watch: DirWatch,
    /// Logs handed out and not yet acknowledged.
    open: BTreeMap<String, LogFile>,
    quarantined: u64,
}

impl Follower {
    /// Starts following `config.dir` (which must exist) from its checkpoint.
    pub fn open(config: FollowConfig) -> Result<Self, FollowerError> {
        scan(&config.dir)?;
        let checkpoint = Checkpoint::load(&config.checkpoint)?;
        let watch = DirWatch::new(&config.dir, config.mode, config.poll);
        let quarantine = Quarantine::new(config.quarantine.clone());
        Ok(Self { config, checkpoint, quarantine, watch, open: BTreeMap::new(), quarantined: 0 })
    }

    /// The mode in use (events may have fallen back to polling).
    pub fn mode(&self) -> WatchMode {
        self.watch.mode()
    }

    /// The checkpoint as it stands.
    pub fn checkpoint(&self) -> &Checkpoint {
        &self.checkpoint
    }

    /// Logs quarantined so far by this follower.
    pub fn quarantined(&self) -> u64 {
        self.quarantined
    }

    /// Logs handed out and not yet acknowledged.
    pub fn open_logs(&self) -> impl Iterator<Item = &LogFile> {
        self.open.values()
    }

    /// The next log to publish, in file-name order, validating it first and quarantining
    /// what is refused; when there is none, waits up to `max_wait` for a change and returns
    /// [`Next::Idle`].
    pub fn next(&mut self, max_wait: Duration) -> Result<Next, FollowerError> {
        for log in scan(&self.config.dir)? {
            if self.open.contains_key(&log.name) {
                continue;
            }
            if let Some(mark) = self.checkpoint.get(&log.name) {
                if mark.len != log.len {
                    let reason = format!(
                        "changed after its {} scenes were acknowledged as committed ({} bytes then, {} now): \
                         a complete log must not be rewritten; publish new scenes in a new log",
                        mark.scenes, mark.len, log.len
                    );
                    self.refuse(&log, &reason)?;
                }
                continue;
            }
            match validate(&log.path) {
                Ok(summary) => {
                    self.open.insert(log.name.clone(), log.clone());
                    return Ok(Next::Log(log, summary));
                }
                Err(e) if e.is_the_logs_fault() => self.refuse(&log, &e.to_string())?,
                // The OS, not the log: try again on the next scan.
                Err(e) => tracing::warn!("{e}; retrying on the next scan"),
            }
        }
        self.watch.wait(max_wait);
        Ok(Next::Idle)
    }

    /// Records that every scene of `log` (`scenes` of them) is acknowledged as committed:
    /// the checkpoint is written before this returns, so a restart does not send it again.
    pub fn acknowledged(&mut self, log: &LogFile, scenes: u64) -> Result<(), FollowerError> {
        self.checkpoint.insert(&log.name, LogMark { len: log.len, scenes });
        let present: std::collections::BTreeSet<String> =
            scan(&self.config.dir)?.into_iter().map(|l| l.name).collect();
        let pruned = self.checkpoint.retain(|name| present.contains(name) || name == log.name);
        if pruned > 0 {
            tracing::info!("checkpoint: forgot {pruned} logs no longer in {}", self.config.dir.display());
        }
        self.checkpoint.save(&self.config.checkpoint)?;
        self.open.remove(&log.name);
        Ok(())
    }

    /// Moves a handed-out `log` to the quarantine with `reason` (the caller found a fault
    /// while publishing it).
    pub fn quarantine(&mut self, log: &LogFile, reason: &str) -> Result<(), FollowerError> {
        self.open.remove(&log.name);
        self.refuse(log, reason)
    }

    fn refuse(&mut self, log: &LogFile, reason: &str) -> Result<(), FollowerError> {
        let to = self.quarantine.put(&log.path, reason)?;
        self.quarantined += 1;
        tracing::warn!("quarantined {} as {}: {reason}", log.name, to.display());
        Ok(())
    }
}
