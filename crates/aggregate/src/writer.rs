//! The writer thread: owns the [`Dataset`], adds every scored scene, encodes and commits.
//!
//! It sleeps on its channel until a scene arrives or the oldest pending partition is due
//! (`--roll-secs`), so an idle aggregator does not wake up. Progress is published through
//! [`Counters`] (atomics) for the receive thread's status line and `--expect` check.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender};

use crate::ack::{AckHook, CopyOutcome};
use crate::dataset::{Added, Dataset, DatasetError, compare};
use crate::keys::Content;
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
    /// Another copy of a scene the receive side had already accepted (committed, pending or
    /// being scored), hashed but not scored: the writer tells a duplicate from a conflict.
    Copy(CopyOf),
}

/// A copy of an already accepted scene: who sent it, and its content hash.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CopyOf {
    /// Scene id.
    pub scene_id: u64,
    /// Model version.
    pub model_version: String,
    /// The worker that sent this copy.
    pub worker: u32,
    /// This copy's sequence number.
    pub sequence: u64,
    /// This copy's content hash.
    pub hash: u64,
}

impl CopyOf {
    /// Logs and counts the copy against the one accepted first (`None`: that one was
    /// refused by the scorer), and tells `acks`.
    fn resolve(&self, first: Option<Content>, counters: &Counters, acks: &mut AckHook) {
        let outcome = self.log(first, counters);
        acks.copy(self.scene_id, &self.model_version, self.worker, self.sequence, outcome);
    }

    fn log(&self, first: Option<Content>, counters: &Counters) -> CopyOutcome {
        let CopyOf { scene_id, model_version, worker, sequence, hash } = self;
        match first.map(|f| (f, compare(f, *hash))) {
            Some((first, Added::Conflict { .. })) => {
                counters.conflicts.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(
                    "conflict: scene {scene_id} (model {model_version}) from worker {worker}, sequence \
                     {sequence}, differs from the copy accepted from worker {} (content {hash:016x}, \
                     accepted {:016x}): refused, the first copy is kept",
                    first.worker,
                    first.hash
                );
                CopyOutcome::Conflict
            }
            Some((first, _)) => {
                counters.duplicates.fetch_add(1, Ordering::Relaxed);
                let from = if first.is_known() {
                    format!("worker {}", first.worker)
                } else {
                    "an earlier run".into()
                };
                tracing::info!(
                    "scene {scene_id} (model {model_version}) from worker {worker}, sequence {sequence}: \
                     dropped as a duplicate of the copy accepted from {from}"
                );
                CopyOutcome::Duplicate
            }
            None => {
                counters.duplicates.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(
                    "scene {scene_id} (model {model_version}) from worker {worker}, sequence {sequence}: \
                     dropped as a duplicate of a copy the scorer refused; send it again if it is corrected"
                );
                CopyOutcome::OfRefused
            }
        }
    }
}

/// Progress shared between the receive, scoring and writer threads.
#[derive(Debug, Default)]
pub struct Counters {
    /// Scenes being scored.
    pub scoring: AtomicU64,
    /// Copies of accepted scenes being hashed.
    pub hashing: AtomicU64,
    /// New scenes the receive side handed to scoring in this run.
    pub admitted: AtomicU64,
    /// Messages scoring tasks have sent to the writer.
    pub sent: AtomicU64,
    /// Messages the writer has handled.
    pub handled: AtomicU64,
    /// Scenes the dataset accepted in this run.
    pub accepted: AtomicU64,
    /// Scenes the scorer refused.
    pub refused: AtomicU64,
    /// Scenes dropped as already committed, pending or being scored, same content.
    pub duplicates: AtomicU64,
    /// Copies refused because their content differs from the accepted one.
    pub conflicts: AtomicU64,
    /// Admitted scenes the dataset itself dropped (duplicates or conflicts the receive side
    /// did not know of).
    pub dropped: AtomicU64,
    /// Scenes committed when the dataset was opened.
    pub committed_at_open: AtomicU64,
    /// Scenes committed (including earlier runs).
    pub committed: AtomicU64,
    /// Scenes accepted, not yet committed.
    pub pending: AtomicU64,
    /// Committed + pending, as one value (the two above change in two steps).
    pub in_dataset: AtomicU64,
    // What only the endpoint reads (see `crate::metrics`).
    /// Rejections by reason, gaps, commit durations, per-worker sequences, phase, heartbeats.
    pub observe: crate::metrics::Observed,
}

impl Counters {
    /// Fills the counters of a status line (all but the rate and the gaps).
    ///
    /// What is accepted and not committed is counted from the run's totals — admitted,
    /// minus refused by the scorer, minus dropped by the dataset, minus committed — so that
    /// scenes in the writer's queue, in open files and in a commit under way (waiting for
    /// disk space, say) are all in it, wherever they are.
    pub fn fill(&self, status: &mut Status) {
        let refused = self.refused.load(Ordering::Acquire);
        let dropped = self.dropped.load(Ordering::Acquire);
        status.committed = self.committed.load(Ordering::Acquire);
        let committed_now = status.committed.saturating_sub(self.committed_at_open.load(Ordering::Relaxed));
        status.scoring = self.scoring.load(Ordering::Acquire);
        status.accepted = self.admitted.load(Ordering::Acquire).saturating_sub(refused + dropped);
        status.pending = status.accepted.saturating_sub(committed_now + status.scoring);
        status.rejected = self.observe.rejected_messages() + refused;
        status.gaps = self.observe.gaps.load(Ordering::Relaxed);
        status.duplicates = self.duplicates.load(Ordering::Relaxed);
        status.conflicts = self.conflicts.load(Ordering::Relaxed);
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
    mut acks: AckHook,
) -> Result<(), DatasetError> {
    let mut copies = Copies::default();
    let result = write_loop(&mut dataset, &rx, &forget, counters, recycler, &mut copies, &mut acks);
    // Unblock anyone waiting for the writer, whatever happened.
    counters.handled.store(u64::MAX, Ordering::Release);
    if result.is_ok() {
        acks.finish();
    }
    result
}

/// Copies whose first copy has not reached the writer yet (it is still being scored: a
/// copy is only hashed, so it can overtake it), by (scene id, model version).
#[derive(Debug, Default)]
struct Copies(HashMap<(u64, String), Vec<CopyOf>>);

impl Copies {
    /// Resolves the copies waiting for `(scene_id, model_version)` against its first copy.
    fn resolve(
        &mut self,
        scene_id: u64,
        model_version: &str,
        first: Option<Content>,
        counters: &Counters,
        acks: &mut AckHook,
    ) {
        if self.0.is_empty() {
            return;
        }
        for copy in self.0.remove(&(scene_id, model_version.to_owned())).unwrap_or_default() {
            copy.resolve(first, counters, acks);
        }
    }
}

fn write_loop(
    dataset: &mut Dataset,
    rx: &Receiver<Scored>,
    forget: &Sender<(u64, String)>,
    counters: &Counters,
    recycler: &Recycler,
    copies: &mut Copies,
    acks: &mut AckHook,
) -> Result<(), DatasetError> {
    loop {
        let due = match (dataset.next_due(), acks.deadline()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        let next = match due {
            Some(due) => rx.recv_deadline(due),
            None => rx.recv().map_err(|_| RecvTimeoutError::Disconnected),
        };
        let now = Instant::now();
        let handled = !matches!(next, Err(RecvTimeoutError::Timeout));
        match next {
            Ok(Scored::Scene(scene)) => {
                let added = dataset.add_scored(&scene, now)?;
                if added == Added::Accepted {
                    counters.accepted.fetch_add(1, Ordering::Relaxed);
                    counters.observe.accepted(scene.header.worker_id, scene.header.sequence);
                    let h = &scene.header;
                    acks.accepted(h.scene_id, &scene.model_version, h.worker_id, h.sequence);
                } else {
                    counters.dropped.fetch_add(1, Ordering::Release);
                    let h = &scene.header;
                    let copy = CopyOf {
                        scene_id: h.scene_id,
                        model_version: scene.model_version.clone(),
                        worker: h.worker_id,
                        sequence: h.sequence,
                        hash: scene.content_hash,
                    };
                    copy.resolve(dataset.content(h.scene_id, &scene.model_version), counters, acks);
                }
                let first = dataset.content(scene.scene_id(), &scene.model_version);
                copies.resolve(scene.scene_id(), &scene.model_version, first, counters, acks);
                recycler.give(scene);
            }
            Ok(Scored::Refused { scene_id, model_version, problem }) => {
                counters.refused.fetch_add(1, Ordering::Release);
                tracing::warn!("scene {scene_id} (model {model_version}) refused by the scorer: {problem}");
                acks.refused(scene_id, &model_version);
                let first = dataset.content(scene_id, &model_version);
                copies.resolve(scene_id, &model_version, first, counters, acks);
                let _ = forget.send((scene_id, model_version));
            }
            Ok(Scored::Copy(copy)) => match dataset.content(copy.scene_id, &copy.model_version) {
                Some(first) => copy.resolve(Some(first), counters, acks),
                None => copies.0.entry((copy.scene_id, copy.model_version.clone())).or_default().push(copy),
            },
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        let mut committed = dataset.commit_due(now)?;
        if acks.take_commit_request() {
            committed.extend(dataset.commit_all()?); // a worker waits for acknowledgements
        }
        counters.observe.committed(&committed);
        publish(dataset, counters);
        acks.committed(&committed);
        acks.flush(Instant::now(), !committed.is_empty());
        if handled {
            counters.handled.fetch_add(1, Ordering::Release);
        }
    }
    // Every first copy has reached the writer by now (each scoring task sends one message).
    for copy in std::mem::take(&mut copies.0).into_values().flatten() {
        copy.resolve(None, counters, acks);
    }
    let committed = dataset.commit_all()?;
    counters.observe.committed(&committed);
    publish(dataset, counters);
    acks.committed(&committed);
    Ok(())
}

fn publish(dataset: &Dataset, counters: &Counters) {
    let (committed, pending) = (dataset.committed_scenes(), dataset.pending_scenes());
    counters.committed.store(committed, Ordering::Release);
    counters.pending.store(pending, Ordering::Release);
    counters.in_dataset.store(committed + pending, Ordering::Release);
    counters.observe.set_oldest_pending(dataset.oldest_pending());
}
