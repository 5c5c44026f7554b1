//! Per-worker sequence tracking: gaps, duplicates and restarts (pure: no I/O, no clock).
//!
//! Every publisher numbers its scenes 0, 1, 2, ... in the header. The subscriber feeds each
//! received `(worker, origin, sequence)` to a [`SequenceTracker`], where `origin` identifies
//! the publishing port (iceoryx2's unique publisher id). A new origin for a known worker is a
//! restarted worker — reported once as a [`SequenceEvent::Restart`], after which its numbers
//! from 0 are in order again — rather than a storm of duplicates.

use std::collections::HashMap;

/// Something other than the next expected number arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SequenceEvent {
    /// Numbers `expected..got` were skipped: those scenes were lost.
    Gap {
        /// The worker.
        worker: u32,
        /// The number that should have come.
        expected: u64,
        /// The number that came.
        got: u64,
    },
    /// A number below the next expected one, from the same publisher: a repeat.
    Duplicate {
        /// The worker.
        worker: u32,
        /// The repeated number.
        sequence: u64,
        /// The number that should have come.
        expected: u64,
    },
    /// The worker's messages now come from another publisher: it restarted.
    Restart {
        /// The worker.
        worker: u32,
        /// The number that was expected from the old publisher.
        expected: u64,
        /// The first number from the new one (0 for a clean restart).
        got: u64,
    },
    /// The first message seen from a worker has a number above 0: the subscriber joined a
    /// running worker. Informational; not a loss.
    Joined {
        /// The worker.
        worker: u32,
        /// Its first number seen.
        first: u64,
    },
}

impl SequenceEvent {
    /// Whether this event means scenes were lost or repeated (gaps and duplicates).
    pub fn is_anomaly(&self) -> bool {
        matches!(self, SequenceEvent::Gap { .. } | SequenceEvent::Duplicate { .. })
    }
}

/// Counts of what the tracker has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SequenceCounts {
    /// Gap events.
    pub gaps: u64,
    /// Scenes missing in all gaps.
    pub missing: u64,
    /// Duplicate events.
    pub duplicates: u64,
    /// Worker restarts.
    pub restarts: u64,
}

#[derive(Debug, Clone, Copy)]
struct Worker {
    origin: u128,
    next: u64,
}

/// Tracks the next expected sequence number of each worker.
#[derive(Debug, Default, Clone)]
pub struct SequenceTracker {
    workers: HashMap<u32, Worker>,
    counts: SequenceCounts,
}

impl SequenceTracker {
    /// An empty tracker.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records one message; returns the anomaly it shows, if any.
    pub fn observe(&mut self, worker: u32, origin: u128, sequence: u64) -> Option<SequenceEvent> {
        let Some(w) = self.workers.get_mut(&worker) else {
            self.workers.insert(worker, Worker { origin, next: sequence.saturating_add(1) });
            return (sequence != 0).then_some(SequenceEvent::Joined { worker, first: sequence });
        };
        let expected = w.next;
        if w.origin != origin {
            *w = Worker { origin, next: sequence.saturating_add(1) };
            self.counts.restarts += 1;
            return Some(SequenceEvent::Restart { worker, expected, got: sequence });
        }
        if sequence == expected {
            w.next = sequence.saturating_add(1);
            None
        } else if sequence > expected {
            w.next = sequence.saturating_add(1);
            self.counts.gaps += 1;
            self.counts.missing += sequence - expected;
            Some(SequenceEvent::Gap { worker, expected, got: sequence })
        } else {
            self.counts.duplicates += 1;
            Some(SequenceEvent::Duplicate { worker, sequence, expected })
        }
    }

    /// Records a message whose header cannot be trusted (its magic is wrong, so its worker
    /// id and sequence number are garbage) from the publisher `origin`. iceoryx2 sets the
    /// origin, not the header, so the message is attributed to the worker that publisher
    /// belongs to and takes the number that worker's next message would have had: it was
    /// delivered (and refused), not lost, and the next message is not reported as a gap.
    /// From an origin no worker has used yet, nothing is recorded (that worker's first
    /// readable message is then a `Joined`, not a gap).
    pub fn observe_unreadable(&mut self, origin: u128) {
        if let Some(w) = self.workers.values_mut().find(|w| w.origin == origin) {
            w.next = w.next.saturating_add(1);
        }
    }

    /// The next number expected from `worker` (`None` if never seen).
    pub fn expected(&self, worker: u32) -> Option<u64> {
        self.workers.get(&worker).map(|w| w.next)
    }

    /// Workers seen so far.
    pub fn workers(&self) -> usize {
        self.workers.len()
    }

    /// What has been counted.
    pub fn counts(&self) -> SequenceCounts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::SequenceEvent::*;
    use super::*;

    #[test]
    fn in_order_streams_of_several_workers_are_clean() {
        let mut t = SequenceTracker::new();
        for s in 0..100 {
            for w in 0..4 {
                assert_eq!(t.observe(w, w as u128 + 10, s), None);
            }
        }
        assert_eq!(t.counts(), SequenceCounts::default());
        assert_eq!(t.expected(3), Some(100));
        assert_eq!(t.workers(), 4);
    }

    #[test]
    fn gaps_and_duplicates_are_reported_with_their_numbers() {
        let mut t = SequenceTracker::new();
        assert_eq!(t.observe(1, 7, 0), None);
        assert_eq!(t.observe(1, 7, 1), None);
        assert_eq!(t.observe(1, 7, 5), Some(Gap { worker: 1, expected: 2, got: 5 }));
        assert_eq!(t.observe(1, 7, 6), None);
        assert_eq!(t.observe(1, 7, 3), Some(Duplicate { worker: 1, sequence: 3, expected: 7 }));
        assert_eq!(t.observe(1, 7, 6), Some(Duplicate { worker: 1, sequence: 6, expected: 7 }));
        assert_eq!(t.observe(1, 7, 0), Some(Duplicate { worker: 1, sequence: 0, expected: 7 }));
        assert_eq!(t.observe(1, 7, 7), None);
        assert_eq!(t.counts(), SequenceCounts { gaps: 1, missing: 3, duplicates: 3, restarts: 0 });
    }

    #[test]
    fn a_restarted_worker_is_one_restart_not_a_duplicate_storm() {
        let mut t = SequenceTracker::new();
        for s in 0..50 {
            t.observe(2, 100, s);
        }
        assert_eq!(t.observe(2, 200, 0), Some(Restart { worker: 2, expected: 50, got: 0 }));
        for s in 1..50 {
            assert_eq!(t.observe(2, 200, s), None, "sequence {s} after the restart");
        }
        assert_eq!(t.counts(), SequenceCounts { restarts: 1, ..Default::default() });
    }

    /// Issue 15, item 3: a refused message whose header is unreadable (bad magic) is
    /// followed by no spurious gap: it took its publisher's next number.
    #[test]
    fn issue_15_3_an_unreadable_message_is_not_followed_by_a_gap() {
        let mut t = SequenceTracker::new();
        assert_eq!(t.observe(4, 70, 0), None);
        t.observe_unreadable(70); // sequence 1, refused
        assert_eq!(t.observe(4, 70, 2), None, "2 follows the refused message");
        t.observe_unreadable(99); // a publisher no worker has used: nothing to attribute
        assert_eq!(t.observe(4, 70, 3), None);
        assert_eq!(
            t.observe(4, 70, 5),
            Some(Gap { worker: 4, expected: 4, got: 5 }),
            "a real gap still is one"
        );
        assert_eq!(t.counts(), SequenceCounts { gaps: 1, missing: 1, ..Default::default() });
    }

    #[test]
    fn joining_a_running_worker_is_not_a_gap() {
        let mut t = SequenceTracker::new();
        assert_eq!(t.observe(9, 1, 41), Some(Joined { worker: 9, first: 41 }));
        assert!(!Joined { worker: 9, first: 41 }.is_anomaly());
        assert_eq!(t.observe(9, 1, 42), None);
        assert_eq!(t.counts(), SequenceCounts::default());
    }
}
