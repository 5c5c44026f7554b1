//! The aggregator's counters ([`Status`]): filled by the writer thread's counters, reported
//! by the service on every tick. Its own module, so that the service and the writer both
//! use it without importing each other.

/// Counters, reported on every tick and at the end.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Status {
    /// Scenes committed in the dataset (including earlier runs).
    pub committed: u64,
    /// Scenes accepted, not yet committed.
    pub pending: u64,
    /// Scenes being scored.
    pub scoring: u64,
    /// Scenes accepted in this run.
    pub accepted: u64,
    /// Messages refused (decode or score errors).
    pub rejected: u64,
    /// Scenes dropped as already committed or pending.
    pub duplicates: u64,
    /// Sequence gaps seen.
    pub gaps: u64,
    /// Scenes per second accepted over the run.
    pub rate: f64,
    /// Whether the writer is waiting for disk space (nothing is lost meanwhile: the
    /// workers are back-pressured; see `tessera_store::space`).
    pub waiting_for_space: bool,
}
