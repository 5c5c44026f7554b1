//! The writer thread: owns the [`Dataset`], adds every scored scene, encodes and commits.
//!
//! It sleeps on its channel until a scene arrives or the oldest pending partition is due
//! (`--roll-secs`), so an idle aggregator does not wake up. Progress is published through
//! [`Counters`] (atomics) for the receive thread's status line and `--expect` check.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender};

use crate::dataset::{Added, Dataset, DatasetError};
use crate::scored::{Recycler, ScoredScene};
use crate::status::Status;

/// What a scoring task hands the writer.
#[derive(Debug)]
pub enum Scored {
    /// A scored scene (boxed: the header alone is 192 bytes, and records are recycled).
    Scene(Box<ScoredScene>),
    /// The scorer refused the scene (an invalid probability, say).
    Refused {
        /// Scene id.
        scene_id: u64,
        /// Model version.
        model_version: String,
        /// Why.
        problem: String,
    },
}

/// Progress shared between the receive, scoring and writer threads.
#[derive(Debug, Default)]
pub struct Counters {
    /// Scenes being scored.
    pub scoring: AtomicU64,
    /// Messages scoring tasks have sent to the writer.
    pub sent: AtomicU64,
    /// Messages the writer has handled.
    pub handled: AtomicU64,
    /// Scenes the dataset accepted in this run.
    pub accepted: AtomicU64,
    /// Scenes the scorer refused.
    pub refused: AtomicU64,
    /// Scenes dropped as already committed, pending or being scored (most by the receive
    /// side, before scoring).
    pub duplicates: AtomicU64,
    /// Scenes committed (including earlier runs).
    pub committed: AtomicU64,
    /// Scenes accepted, not yet committed.
    pub pending: AtomicU64,
    /// Committed + pending, as one value (the two above change in two steps).
    pub in_dataset: AtomicU64,
}

impl Counters {
    /// Fills the counters of a status line.
    pub fn fill(&self, status: &mut Status, refused_messages: u64, started: Instant) {
        status.committed = self.committed.load(Ordering::Acquire);
        status.pending = self.pending.load(Ordering::Acquire);
        status.scoring = self.scoring.load(Ordering::Relaxed);
        status.accepted = self.accepted.load(Ordering::Relaxed);
        status.rejected = refused_messages + self.refused.load(Ordering::Relaxed);
        status.duplicates = self.duplicates.load(Ordering::Relaxed);
        status.rate = status.accepted as f64 / started.elapsed().as_secs_f64().max(1e-9);
        status.waiting_for_space = tessera_store::space::waiting_for_space();
    }

    /// Blocks until the writer has handled every message sent to it (a few ms at most: it
    /// only adds rows), has stopped, or is waiting for disk space.
    pub fn wait_for_writer(&self) {
        while self.handled.load(Ordering::Acquire) < self.sent.load(Ordering::Acquire)
            && !tessera_store::space::waiting_for_space()
        {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

/// The writer loop. Ends when every sender is gone (then commits everything) or on the
/// first dataset error. `forget` receives the keys of refused scenes, so the receive side
/// accepts a corrected resend.
pub fn writer(
    mut dataset: Dataset,
    rx: Receiver<Scored>,
    forget: Sender<(u64, String)>,
    counters: &Counters,
    recycler: &Recycler,
) -> Result<(), DatasetError> {
    let result = write_loop(&mut dataset, &rx, &forget, counters, recycler);
    // Unblock anyone waiting for the writer, whatever happened.
    counters.handled.store(u64::MAX, Ordering::Release);
    result
}

fn write_loop(
    dataset: &mut Dataset,
    rx: &Receiver<Scored>,
    forget: &Sender<(u64, String)>,
    counters: &Counters,
    recycler: &Recycler,
) -> Result<(), DatasetError> {
    loop {
        let next = match dataset.next_due() {
            Some(due) => rx.recv_deadline(due),
            None => rx.recv().map_err(|_| RecvTimeoutError::Disconnected),
        };
        let now = Instant::now();
        let handled = !matches!(next, Err(RecvTimeoutError::Timeout));
        match next {
            Ok(Scored::Scene(scene)) => {
                match dataset.add_scored(&scene, now)? {
                    Added::Accepted => counters.accepted.fetch_add(1, Ordering::Relaxed),
                    Added::Duplicate => counters.duplicates.fetch_add(1, Ordering::Relaxed),
                };
                recycler.give(scene);
            }
            Ok(Scored::Refused { scene_id, model_version, problem }) => {
                counters.refused.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(scene_id, %model_version, %problem, "scene refused by the scorer");
                let _ = forget.send((scene_id, model_version));
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        dataset.commit_due(now)?;
        publish(dataset, counters);
        if handled {
            counters.handled.fetch_add(1, Ordering::Release);
        }
    }
    dataset.commit_all()?;
    publish(dataset, counters);
    Ok(())
}

fn publish(dataset: &Dataset, counters: &Counters) {
    let (committed, pending) = (dataset.committed_scenes(), dataset.pending_scenes());
    counters.committed.store(committed, Ordering::Release);
    counters.pending.store(pending, Ordering::Release);
    counters.in_dataset.store(committed + pending, Ordering::Release);
}
