//! The aggregator's counters ([`Status`]): filled by the writer thread's counters, reported
//! by the service on every tick. Its own module, so that the service and the writer both
//! use it without importing each other. [`RecentRate`] turns a running count into the
//! status line's scenes per second.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Counters, reported on every tick and at the end.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Status {
    /// Scenes committed in the dataset (including earlier runs).
    pub committed: u64,
    /// Scenes accepted and scored, not yet committed: queued for the writer, in the open
    /// files of a partition, or in a commit under way (waiting for disk space, say).
    pub pending: u64,
    /// Scenes accepted and being scored.
    pub scoring: u64,
    /// New scenes accepted in this run (the scorer's refusals not counted).
    pub accepted: u64,
    /// Messages refused (decode or score errors).
    pub rejected: u64,
    /// Scenes dropped as already committed or pending, with the same content.
    pub duplicates: u64,
    /// Scenes refused as already committed or pending with other content (the first copy
    /// is kept; each is logged with both workers).
    pub conflicts: u64,
    /// Sequence gaps seen.
    pub gaps: u64,
    /// Scenes per second accepted over the last [`RATE_WINDOW`] (or since the start, if
    /// shorter).
    pub rate: f64,
    /// Whether the writer is waiting for disk space (nothing is lost meanwhile: the
    /// workers are back-pressured; see `tessera_store::space`).
    pub waiting_for_space: bool,
}

impl Status {
    /// Scenes accepted in this run and not committed: [`Status::pending`] plus
    /// [`Status::scoring`]. What a failed shutdown reports as lost (they are accepted again
    /// when re-sent).
    pub fn uncommitted(&self) -> u64 {
        self.pending + self.scoring
    }
}

/// The window of [`Status::rate`].
pub const RATE_WINDOW: Duration = Duration::from_secs(10);

/// Samples are kept at most this often (the count is read on every event).
const SAMPLE_EVERY: Duration = Duration::from_millis(100);

/// A rate over a sliding window: fed a running total with the instant it was read, it
/// reports the total's growth per second over the last `window`. The caller supplies the
/// instants (no clock is read here), so it is tested without waiting.
#[derive(Debug, Clone)]
pub struct RecentRate {
    window: Duration,
    samples: VecDeque<(Instant, u64)>,
}

impl RecentRate {
    /// A rate over `window`.
    pub fn new(window: Duration) -> Self {
        Self { window, samples: VecDeque::new() }
    }

    /// Records that the total is `total` at `now`, and returns its growth per second over
    /// the window ending at `now` (0 until two instants are known).
    pub fn observe(&mut self, now: Instant, total: u64) -> f64 {
        if self.samples.back().is_none_or(|&(t, _)| now.saturating_duration_since(t) >= SAMPLE_EVERY) {
            self.samples.push_back((now, total));
        }
        // Keep the newest sample at or before the window's start as the baseline.
        while self.samples.len() > 1 && now.saturating_duration_since(self.samples[1].0) >= self.window {
            self.samples.pop_front();
        }
        let Some(&(since, base)) = self.samples.front() else { return 0.0 };
        // The baseline is the newest sample at least a window old (or the first): the
        // growth since then over its age. Once the stream stops, it falls to 0 within a
        // window.
        let age = now.saturating_duration_since(since);
        if age.is_zero() {
            return 0.0;
        }
        total.saturating_sub(base) as f64 / age.as_secs_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 15, item 12: the status line's scenes/s is the recent rate, not the lifetime
    /// average (which showed 21/s on an idle aggregator).
    #[test]
    fn issue_15_12_the_rate_is_over_a_recent_window_and_falls_to_zero_when_idle() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut r = RecentRate::new(Duration::from_secs(10));
        assert_eq!(r.observe(at(0), 0), 0.0, "one instant is no rate");
        // 100 scenes/s for 20 s, sampled every 250 ms.
        let mut rate = 0.0;
        for i in 1..=80 {
            rate = r.observe(at(i * 250), i * 25);
        }
        assert!((rate - 100.0).abs() < 1e-9, "steady stream: {rate}");
        // Then 10 scenes/s for 10 s: the window holds only the new rate.
        for i in 1..=40 {
            rate = r.observe(at(20_000 + i * 250), 2000 + i * 10 / 4);
        }
        assert!((rate - 10.0).abs() < 1e-9, "after a full window of the slower stream: {rate}");
        // Idle: the lifetime average would still be 2,100 / 40 s ≈ 52/s.
        let idle = r.observe(at(40_000), 2100);
        assert_eq!(idle, 0.0, "ten seconds without a scene");
        assert!(r.samples.len() <= 11 * 4 + 2, "samples stay bounded by the window: {}", r.samples.len());
    }

    #[test]
    fn a_young_service_rates_since_its_start_and_frequent_reads_keep_few_samples() {
        let t0 = Instant::now();
        let mut r = RecentRate::new(Duration::from_secs(10));
        r.observe(t0, 0);
        for us in (1..=2_000_000u64).step_by(1000) {
            r.observe(t0 + Duration::from_micros(us), us / 100_000);
        }
        let rate = r.observe(t0 + Duration::from_secs(2), 20);
        assert!((rate - 10.0).abs() < 1e-9, "{rate}");
        assert!(r.samples.len() <= 21, "{}", r.samples.len());
    }
}
