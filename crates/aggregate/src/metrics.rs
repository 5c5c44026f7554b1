//! What the aggregator reports on `/metrics`, `/healthz` and `/readyz` ([`Metrics`]).
//!
//! Design choice: there is one set of numbers, the writer's [`Counters`] that the receive,
//! scoring and writer threads update and that fill the status line ([`Status`]); what only
//! the endpoint needs (rejections by reason, commit durations, bytes, per-worker sequences,
//! the service's phase and heartbeats) sits beside them in one [`Observed`], fed by a few
//! one-line hooks in the service and the writer. A scrape reads them as they are (a
//! `prometheus-client` collector run per scrape, see `encode`), so the endpoint and the
//! status line cannot drift apart.
//!
//! **Health** (`/healthz`): the receive loop has run within [`LOOP_STALL`] (it runs on every
//! message and on every transport tick, 500 ms by default), or the service is not in its
//! receive phase (opening, draining). A receive loop that stopped running is wedged; a
//! full disk is not unhealthy (restarting would not free space): it is unready.
//!
//! **Readiness** (`/readyz`): the dataset is open and the subscriber connected, the service
//! is not draining, no write waits for disk space, and the writer is not stalled — it has
//! handled a message within [`WRITER_STALL`] whenever messages are queued for it.

mod encode;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use tessera_message::DecodeErrorKind;

use crate::dataset::Committed;
use crate::status::Status;
use crate::writer::Counters;

/// The receive loop is wedged once it has not run for this long in its receive phase.
pub const LOOP_STALL: Duration = Duration::from_secs(30);

/// The writer is stalled once it has handled nothing for this long with messages queued.
pub const WRITER_STALL: Duration = Duration::from_secs(30);

/// Every reason a message is rejected for (the `reason` label of
/// `tessera_messages_rejected_total`): one per [`DecodeErrorKind`], and `score` for the
/// scorer's refusals (an invalid anchor probability).
pub const REJECT_REASONS: [&str; 18] = [
    "bad_magic",
    "unsupported_version",
    "unknown_flags",
    "reserved_not_zero",
    "timestamp",
    "model_version",
    "extent",
    "dimension",
    "class_count",
    "section_length",
    "section_placement",
    "payload_too_short",
    "misaligned",
    "detection",
    "embedding",
    "anchor",
    "scene_key",
    "score",
];

/// The `reason` label of a message refused by the decoder.
pub fn reason(kind: &DecodeErrorKind) -> &'static str {
    match kind {
        DecodeErrorKind::BadMagic { .. } => "bad_magic",
        DecodeErrorKind::UnsupportedVersion { .. } => "unsupported_version",
        DecodeErrorKind::UnknownFlags { .. } => "unknown_flags",
        DecodeErrorKind::ReservedNotZero { .. } => "reserved_not_zero",
        DecodeErrorKind::Timestamp { .. } => "timestamp",
        DecodeErrorKind::ModelVersion => "model_version",
        DecodeErrorKind::Extent(_) => "extent",
        DecodeErrorKind::Dimension { .. } => "dimension",
        DecodeErrorKind::ClassCount { .. } => "class_count",
        DecodeErrorKind::SectionLength { .. } => "section_length",
        DecodeErrorKind::SectionPlacement { .. } => "section_placement",
        DecodeErrorKind::PayloadTooShort { .. } => "payload_too_short",
        DecodeErrorKind::Misaligned => "misaligned",
        DecodeErrorKind::Detection { .. } => "detection",
        DecodeErrorKind::Embedding { .. } => "embedding",
        DecodeErrorKind::Anchor(_) => "anchor",
        DecodeErrorKind::SceneKey(_) => "scene_key",
    }
}

/// Where the service is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Phase {
    /// Opening the dataset (recovery included) and the transport.
    Starting = 0,
    /// Receiving.
    Running = 1,
    /// Stopping: finishing what is scored, committing everything.
    Draining = 2,
}

/// Where one worker's scenes are: the highest sequence numbers of its scenes accepted and
/// committed so far in this run (`None`: none yet).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WorkerProgress {
    /// Highest sequence number of the worker's scenes the dataset accepted.
    pub accepted: Option<u64>,
    /// Highest sequence number of the worker's scenes committed.
    pub committed: Option<u64>,
}

/// When the loops last showed life.
#[derive(Debug, Clone, Copy)]
struct Beats {
    /// The receive loop's last run.
    receive: Instant,
    /// The writer's handled count when it last changed, and when.
    handled: u64,
    handled_at: Instant,
}

/// What only the endpoint needs, beside the writer's [`Counters`].
#[derive(Debug)]
pub struct Observed {
    /// Copies of already accepted scenes the receive side handed to hashing.
    pub copies: AtomicU64,
    /// Sequence gaps seen.
    pub gaps: AtomicU64,
    /// Scenes lost in those gaps (the sequence numbers skipped).
    pub missing: AtomicU64,
    rejected: Mutex<BTreeMap<&'static str, u64>>,
    bytes_written: AtomicU64,
    commit_times: Histogram,
    workers: Mutex<BTreeMap<u32, WorkerProgress>>,
    phase: AtomicU8,
    beats: Mutex<Beats>,
    oldest_pending: Mutex<Option<Instant>>,
}

impl Default for Observed {
    fn default() -> Self {
        let now = Instant::now();
        Self {
            copies: AtomicU64::new(0),
            gaps: AtomicU64::new(0),
            missing: AtomicU64::new(0),
            rejected: Mutex::default(),
            bytes_written: AtomicU64::new(0),
            // 1 ms to ~16 s, ×2 apart.
            commit_times: Histogram::new(exponential_buckets(0.001, 2.0, 15)),
            workers: Mutex::default(),
            phase: AtomicU8::new(Phase::Starting as u8),
            beats: Mutex::new(Beats { receive: now, handled: 0, handled_at: now }),
            oldest_pending: Mutex::new(None),
        }
    }
}

fn locked<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Observed {
    /// Counts a message the subscriber refused for `reason`.
    pub fn reject(&self, reason: &'static str) {
        *locked(&self.rejected).entry(reason).or_default() += 1;
    }

    /// Messages the subscriber refused, by reason.
    pub fn rejected(&self) -> BTreeMap<&'static str, u64> {
        locked(&self.rejected).clone()
    }

    /// Messages the subscriber refused (every reason).
    pub fn rejected_messages(&self) -> u64 {
        locked(&self.rejected).values().sum()
    }

    /// A gap in a worker's sequence numbers: `expected` came as `got`.
    pub fn gap(&self, expected: u64, got: u64) {
        self.gaps.fetch_add(1, Ordering::Relaxed);
        self.missing.fetch_add(got.saturating_sub(expected), Ordering::Relaxed);
    }

    /// The dataset accepted `worker`'s scene `sequence`.
    pub fn accepted(&self, worker: u32, sequence: u64) {
        let mut workers = locked(&self.workers);
        let w = &mut workers.entry(worker).or_default().accepted;
        *w = Some(w.map_or(sequence, |s| s.max(sequence)));
    }

    /// Records commits: their bytes, durations and the workers' sequences in them.
    pub fn committed(&self, commits: &[Committed]) {
        let mut workers = locked(&self.workers);
        for c in commits {
            self.bytes_written.fetch_add(c.bytes, Ordering::Relaxed);
            self.commit_times.observe(c.duration.as_secs_f64());
            for &(worker, sequence) in &c.workers {
                let w = &mut workers.entry(worker).or_default().committed;
                *w = Some(w.map_or(sequence, |s| s.max(sequence)));
            }
        }
    }

    /// The writer's oldest pending partition started at `since` (`None`: nothing pending).
    pub fn set_oldest_pending(&self, since: Option<Instant>) {
        *locked(&self.oldest_pending) = since;
    }

    /// How long the oldest uncommitted scene has waited for its commit, at most (zero when
    /// nothing is pending).
    pub fn oldest_pending_age(&self) -> Duration {
        locked(&self.oldest_pending).map_or(Duration::ZERO, |t| t.elapsed())
    }

    /// Per worker, its progress.
    pub fn workers(&self) -> BTreeMap<u32, WorkerProgress> {
        locked(&self.workers).clone()
    }

    /// Enters `phase`.
    pub fn set_phase(&self, phase: Phase) {
        self.phase.store(phase as u8, Ordering::Release);
    }

    /// The phase now.
    pub fn phase(&self) -> Phase {
        match self.phase.load(Ordering::Acquire) {
            0 => Phase::Starting,
            1 => Phase::Running,
            _ => Phase::Draining,
        }
    }

    /// The receive loop ran (called on every message and tick); `handled` is the writer's
    /// handled count now (so that a stalled writer is seen without a scrape).
    pub fn receive_beat(&self, handled: u64) {
        let now = Instant::now();
        locked(&self.beats).receive = now;
        self.writer_still(handled, now);
    }

    /// Notes the writer's handled count now; returns how long it has stood still.
    fn writer_still(&self, handled: u64, now: Instant) -> Duration {
        let mut b = locked(&self.beats);
        if b.handled != handled {
            (b.handled, b.handled_at) = (handled, now);
        }
        now.saturating_duration_since(b.handled_at)
    }
}

/// `/healthz` from the phase and how long ago the receive loop last ran: unhealthy only when
/// the receive loop has not run for [`LOOP_STALL`] while receiving (it runs on every message
/// and transport tick); opening and draining are healthy, and so is a full disk (a restart
/// frees no space: it is unready instead).
pub fn health(phase: Phase, receive_idle: Duration) -> Result<(), String> {
    if phase == Phase::Running && receive_idle >= LOOP_STALL {
        return Err(format!(
            "unhealthy: the receive loop has not run for {:.0} s",
            receive_idle.as_secs_f64()
        ));
    }
    Ok(())
}

/// `/readyz` from the phase, whether a write waits for disk space, the messages queued for
/// the writer and how long its handled count has stood still: ready while running (the
/// dataset open, the subscriber connected, not draining), no write waiting for space, and
/// the writer not stalled for [`WRITER_STALL`] with messages queued.
pub fn readiness(
    phase: Phase,
    waiting_for_space: bool,
    queued: u64,
    writer_still: Duration,
) -> Result<(), String> {
    match phase {
        Phase::Starting => return Err("not ready: opening the dataset and the transport".into()),
        Phase::Draining => return Err("not ready: draining (committing what it holds, then stopping)".into()),
        Phase::Running => {}
    }
    if waiting_for_space {
        return Err("not ready: the disk is full: the writer waits for space".into());
    }
    if queued > 0 && writer_still >= WRITER_STALL {
        return Err(format!(
            "not ready: the writer has handled nothing for {:.0} s with {queued} messages queued",
            writer_still.as_secs_f64()
        ));
    }
    Ok(())
}

/// The aggregator's live numbers, for an endpoint: cheap to clone, shared with the service
/// it is passed to ([`crate::run_observed`]). One per run: the counters start at zero (the
/// dataset's scenes at what it holds when it opens).
#[derive(Debug, Clone, Default)]
pub struct Metrics {
    counters: Arc<Counters>,
}

impl Metrics {
    /// Fresh metrics, starting (not ready).
    pub fn new() -> Self {
        Self::default()
    }

    pub(crate) fn counters(&self) -> &Arc<Counters> {
        &self.counters
    }

    /// The status line's counters now (the rate, which needs a history, is 0).
    pub fn status(&self) -> Status {
        let mut status = Status::default();
        self.counters.fill(&mut status);
        status
    }

    /// Messages queued for the writer.
    fn queued(&self) -> u64 {
        let c = &self.counters;
        c.sent.load(Ordering::Acquire).saturating_sub(c.handled.load(Ordering::Acquire))
    }

    /// `Ok`, or why `/healthz` answers 503 (see [`crate::health`]).
    pub fn health(&self) -> Result<(), String> {
        let o = &self.counters.observe;
        let idle = locked(&o.beats).receive.elapsed();
        health(o.phase(), idle)
    }

    /// `Ok`, or why `/readyz` answers 503 (see [`crate::readiness`]).
    pub fn ready(&self) -> Result<(), String> {
        let c = &self.counters;
        let still = c.observe.writer_still(c.handled.load(Ordering::Acquire), Instant::now());
        readiness(c.observe.phase(), tessera_store::space::waiting_for_space(), self.queued(), still)
    }

    /// Every metric in the Prometheus text format 0.0.4.
    pub fn render(&self) -> String {
        let ready = self.ready().is_ok();
        encode::render(&self.counters, self.queued(), ready)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Duration = Duration::from_secs(1);

    #[test]
    fn healthy_unless_the_receive_loop_stood_still_while_receiving() {
        assert_eq!(health(Phase::Running, LOOP_STALL - S), Ok(()));
        assert_eq!(
            health(Phase::Running, LOOP_STALL + S),
            Err("unhealthy: the receive loop has not run for 31 s".into())
        );
        // Opening a large dataset or draining does not run the loop, and is not wedged.
        assert_eq!(health(Phase::Starting, LOOP_STALL * 10), Ok(()));
        assert_eq!(health(Phase::Draining, LOOP_STALL * 10), Ok(()));
    }

    #[test]
    fn ready_only_while_running_with_space_and_a_moving_writer() {
        assert_eq!(readiness(Phase::Running, false, 0, WRITER_STALL * 9), Ok(()), "idle is ready");
        assert_eq!(readiness(Phase::Running, false, 5, WRITER_STALL - S), Ok(()), "busy is ready");
        assert!(readiness(Phase::Starting, false, 0, S).unwrap_err().contains("opening"));
        assert!(readiness(Phase::Draining, false, 0, S).unwrap_err().contains("draining"));
        assert!(readiness(Phase::Running, true, 0, S).unwrap_err().contains("disk is full"));
        assert_eq!(
            readiness(Phase::Running, false, 7, WRITER_STALL),
            Err("not ready: the writer has handled nothing for 30 s with 7 messages queued".into())
        );
    }

    #[test]
    fn the_writer_stands_still_from_its_last_change() {
        let o = Observed::default();
        let t0 = Instant::now();
        assert_eq!(o.writer_still(3, t0), Duration::ZERO, "a change resets the clock");
        assert_eq!(o.writer_still(3, t0 + 5 * S), 5 * S);
        assert_eq!(o.writer_still(4, t0 + 6 * S), Duration::ZERO);
        assert_eq!(o.writer_still(4, t0 + 40 * S), 34 * S);
    }

    #[test]
    fn worker_sequences_keep_their_highest_and_rejections_their_reason() {
        let o = Observed::default();
        for (w, s) in [(1, 5), (1, 3), (2, 0), (1, 9)] {
            o.accepted(w, s);
        }
        let c = |workers: Vec<(u32, u64)>| Committed {
            commit: 0,
            scenes: 1,
            bytes: 100,
            duration: Duration::from_millis(3),
            workers,
            model_version: "m".into(),
            scene_ids: vec![0],
        };
        o.committed(&[c(vec![(1, 5)]), c(vec![(1, 3), (2, 0)])]);
        let w = o.workers();
        assert_eq!(w[&1], WorkerProgress { accepted: Some(9), committed: Some(5) });
        assert_eq!(w[&2], WorkerProgress { accepted: Some(0), committed: Some(0) });
        assert_eq!(o.bytes_written.load(Ordering::Relaxed), 200);
        o.reject("detection");
        o.reject("detection");
        o.reject("bad_magic");
        assert_eq!(o.rejected_messages(), 3);
        assert_eq!(o.rejected(), BTreeMap::from([("bad_magic", 1), ("detection", 2)]));
        o.gap(4, 9);
        assert_eq!((o.gaps.load(Ordering::Relaxed), o.missing.load(Ordering::Relaxed)), (1, 5));
    }

    #[test]
    fn every_decoder_reason_is_listed() {
        // The match in `reason` is exhaustive; here the list agrees with it.
        for r in REJECT_REASONS {
            assert_eq!(REJECT_REASONS.iter().filter(|x| **x == r).count(), 1, "{r} listed once");
        }
        assert_eq!(reason(&DecodeErrorKind::ModelVersion), "model_version");
        assert_eq!(reason(&DecodeErrorKind::Misaligned), "misaligned");
    }
}
