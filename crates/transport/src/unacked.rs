//! A publisher's scenes sent but not yet acknowledged (pure: no I/O, no clock of its own).
//!
//! Each entry holds the scene's header and what it takes to produce its payload again
//! ([`crate::resend`]): a reference (a log record, a source's key) where the worker can, a copy
//! of the payload where it cannot (a PyTorch model). The buffer is bounded in the bytes it
//! really holds: per entry its header and bookkeeping ([`UNACKED_ENTRY_BYTES`]), plus the payload
//! when it is a copy; [`Unacked::fits`] says whether one more scene fits, and the publisher
//! waits for acknowledgements until it does.
//!
//! A resent scene is byte-identical but takes a **new sequence number**, so that each
//! publisher's numbers stay consecutive and the aggregator's sequence tracker sees neither a
//! gap nor a repeat. An entry remembers every number it was sent under: an acknowledgement of
//! any of them (a late one for an earlier copy included) settles it.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::time::{Duration, Instant};

use tessera_message::PredictionHeader;

use crate::ack::{AckEntry, AckStatus};
use crate::resend::{Held, Resend};

/// Bytes an entry of the buffer of unacknowledged scenes costs besides a copied payload: the
/// entry itself (its header, its reference or the copy's handle, its times) and 128 bytes for
/// its list of sequence numbers and its nodes in the buffer's three indexes. A scene kept by
/// reference weighs this much in the bound.
pub const UNACKED_ENTRY_BYTES: usize = size_of::<Entry>() + 128;
// The entry holds the sent header and, for a log record, the header as read.
const _: () = assert!(UNACKED_ENTRY_BYTES > 2 * tessera_message::HEADER_SIZE);

/// A scene the publisher reports on: its id and the sequence numbers it was sent under.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneRef {
    /// The scene.
    pub scene_id: u64,
    /// Every sequence number it was sent under (empty: never delivered).
    pub sequences: Vec<u64>,
}

impl std::fmt::Display for SceneRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.sequences.as_slice() {
            [] => write!(f, "scene {} (never delivered)", self.scene_id),
            [s] => write!(f, "scene {} (sequence {s})", self.scene_id),
            s => write!(f, "scene {} (sequences {s:?})", self.scene_id),
        }
    }
}

#[derive(Debug)]
struct Entry {
    header: PredictionHeader,
    held: Held,
    sequences: Vec<u64>,
    /// When it was kept (its acknowledgement lag is counted from there).
    kept: Instant,
    /// When it was last delivered (`None`: it must be sent, or sent again).
    last_sent: Option<Instant>,
    /// The aggregator instance known when it was last delivered (0: none known yet).
    instance: u64,
}

/// Outcome counts of the acknowledgements applied so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AckCounts {
    /// Scenes acknowledged as committed.
    pub committed: u64,
    /// Scenes acknowledged as duplicates of committed ones.
    pub duplicates: u64,
    /// Scenes refused (conflict, scorer).
    pub refused: u64,
}

/// Refused scenes kept by name (the rest are counted).
const REFUSED_KEPT: usize = 64;

/// The buffer (see the module docs).
#[derive(Debug)]
pub(crate) struct Unacked {
    entries: BTreeMap<u64, Entry>,
    by_sequence: HashMap<u64, u64>,
    /// Entries to send (or send again) now: never delivered, delivered to a previous
    /// aggregator instance, or unacknowledged past the resend interval.
    unsent: BTreeSet<u64>,
    /// No delivered entry outside `unsent` was delivered before this (a lower bound): until
    /// `resend` after it, no scan for timed-out entries is needed. `None`: none delivered.
    scan_after: Option<Instant>,
    bytes: usize,
    limit: usize,
    next_id: u64,
    /// Payload buffers of settled entries, kept for reuse: a fresh one costs a page fault
    /// and the kernel's zeroing on every page. Kept while entries and spares together stay
    /// within the bound, so the buffer's memory never exceeds it.
    spare: Vec<Vec<u8>>,
    spare_bytes: usize,
    counts: AckCounts,
    refused: Vec<SceneRef>,
}

impl Unacked {
    /// An empty buffer of at most `limit` bytes.
    pub fn new(limit: usize) -> Self {
        Self {
            entries: BTreeMap::new(),
            by_sequence: HashMap::new(),
            unsent: BTreeSet::new(),
            scan_after: None,
            bytes: 0,
            limit,
            next_id: 0,
            spare: Vec::new(),
            spare_bytes: 0,
            counts: AckCounts::default(),
            refused: Vec::new(),
        }
    }

    fn cost(copied: usize) -> usize {
        copied + UNACKED_ENTRY_BYTES
    }

    /// Whether a scene whose payload is kept as `copied` bytes (0 for a reference) fits now
    /// (always when the buffer is empty).
    pub fn fits(&self, copied: usize) -> bool {
        self.entries.is_empty() || self.bytes + Self::cost(copied) <= self.limit
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// The bound.
    pub fn limit(&self) -> usize {
        self.limit
    }

    /// Scenes held.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether every scene is settled.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Outcomes so far.
    pub fn counts(&self) -> AckCounts {
        self.counts
    }

    /// The refused scenes (the first [`REFUSED_KEPT`]).
    pub fn refused(&self) -> &[SceneRef] {
        &self.refused
    }

    /// Keeps a scene, not yet delivered, as `how` says (a copy of `payload`, or a
    /// reference); returns its entry id.
    pub fn insert(&mut self, header: &PredictionHeader, payload: &[u8], how: Resend) -> u64 {
        let held = match how {
            Resend::Copy => {
                let mut copy = self.spare.pop().unwrap_or_default();
                self.spare_bytes -= copy.capacity();
                copy.clear();
                copy.extend_from_slice(payload);
                Held::Copy(copy)
            }
            Resend::Log(record) => Held::Log(record),
            Resend::Source { source, key } => Held::Source(source, key),
        };
        self.bytes += Self::cost(held.bytes());
        let id = self.next_id;
        self.next_id += 1;
        let entry = Entry {
            header: *header,
            held,
            sequences: Vec::new(),
            kept: Instant::now(),
            last_sent: None,
            instance: 0,
        };
        self.entries.insert(id, entry);
        self.unsent.insert(id);
        id
    }

    /// Records that entry `id` was delivered as `sequence` at `now` to aggregator `instance`.
    pub fn sent(&mut self, id: u64, sequence: u64, now: Instant, instance: u64) {
        if let Some(e) = self.entries.get_mut(&id) {
            e.sequences.push(sequence);
            e.last_sent = Some(now);
            e.instance = instance;
            self.by_sequence.insert(sequence, id);
            self.unsent.remove(&id);
            self.scan_after.get_or_insert(now);
        }
    }

    /// The header of entry `id` and what produces its payload, to send it again.
    pub fn get(&self, id: u64) -> Option<(&PredictionHeader, &Held)> {
        self.entries.get(&id).map(|e| (&e.header, &e.held))
    }

    /// Applies an acknowledgement of this publisher's scenes; returns how many it settled.
    pub fn ack(&mut self, a: &AckEntry) -> usize {
        let mut settled = 0;
        for s in a.first_sequence..a.first_sequence.saturating_add(u64::from(a.count)) {
            let Some(id) = self.by_sequence.remove(&s) else { continue };
            let Some(e) = self.entries.remove(&id) else { continue };
            self.unsent.remove(&id);
            for other in &e.sequences {
                self.by_sequence.remove(other);
            }
            self.bytes -= Self::cost(e.held.bytes());
            match a.status {
                AckStatus::Committed => self.counts.committed += 1,
                AckStatus::Duplicate => self.counts.duplicates += 1,
                AckStatus::Refused => {
                    self.counts.refused += 1;
                    if self.refused.len() < REFUSED_KEPT {
                        self.refused.push(SceneRef { scene_id: e.header.scene_id, sequences: e.sequences });
                    }
                }
            }
            if let Held::Copy(payload) = e.held
                && self.bytes + self.spare_bytes + payload.capacity() <= self.limit
            {
                self.spare_bytes += payload.capacity();
                self.spare.push(payload);
            }
            settled += 1;
        }
        settled
    }

    /// A new aggregator instance appeared: every entry last delivered to another one is due
    /// again (what a killed aggregator held uncommitted is gone). So are entries delivered
    /// before any instance was known: they may have gone to one that died before its first
    /// heartbeat reached this publisher (if they went to this one, the resend is a duplicate,
    /// acknowledged with the scene). Returns how many became due.
    pub fn new_instance(&mut self, instance: u64) -> usize {
        let mut n = 0;
        for (&id, e) in self.entries.iter_mut() {
            if e.last_sent.is_some() && e.instance != instance {
                e.last_sent = None;
                self.unsent.insert(id);
                n += 1;
            }
        }
        n
    }

    /// Entries to send now, oldest first: never delivered, delivered to a previous instance,
    /// or delivered more than `resend` ago without an acknowledgement (these are found by a
    /// scan of the buffer, at most once per eighth of `resend`: so a lost acknowledgement's
    /// scene is resent within 1.125 × `resend`, and a send costs no scan).
    pub fn due(&mut self, now: Instant, resend: Duration) -> Vec<u64> {
        if self.scan_after.is_some_and(|t| now.saturating_duration_since(t) >= resend) {
            let mut earliest: Option<Instant> = None;
            for (&id, e) in self.entries.iter_mut() {
                let Some(t) = e.last_sent else { continue };
                if now.saturating_duration_since(t) >= resend {
                    e.last_sent = None;
                    self.unsent.insert(id);
                } else {
                    earliest = Some(earliest.map_or(t, |x| x.min(t)));
                }
            }
            let no_sooner = now.checked_sub(resend - resend / 8).unwrap_or(now);
            self.scan_after = earliest.map(|t| t.max(no_sooner));
        }
        self.unsent.iter().copied().collect()
    }

    /// Whether some entry is due now (see [`Self::due`]), in constant time.
    pub fn any_due(&self, now: Instant, resend: Duration) -> bool {
        !self.unsent.is_empty() || self.scan_after.is_some_and(|t| now.saturating_duration_since(t) >= resend)
    }

    /// How long the oldest unsettled scene has waited for its acknowledgement (zero when
    /// none waits).
    pub fn oldest_wait(&self, now: Instant) -> Duration {
        self.entries.values().next().map_or(Duration::ZERO, |e| now.saturating_duration_since(e.kept))
    }

    /// The first `n` unsettled scenes, oldest first.
    pub fn first(&self, n: usize) -> Vec<SceneRef> {
        self.entries
            .values()
            .take(n)
            .map(|e| SceneRef { scene_id: e.header.scene_id, sequences: e.sequences.clone() })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(scene_id: u64) -> PredictionHeader {
        let mut h = PredictionHeader::zeroed();
        h.scene_id = scene_id;
        h
    }

    fn ack(status: AckStatus, first: u64, count: u32) -> AckEntry {
        AckEntry { origin: 1, worker_id: 1, status, first_sequence: first, count }
    }

    #[test]
    fn the_bound_counts_what_is_held_and_always_admits_one_scene() {
        let mut u = Unacked::new(2 * (100 + UNACKED_ENTRY_BYTES));
        assert!(u.fits(10_000), "an empty buffer takes any scene");
        u.insert(&header(1), &[1; 100], Resend::Copy);
        assert!(u.fits(100));
        assert!(!u.fits(101));
        u.insert(&header(2), &[2; 100], Resend::Copy);
        assert_eq!((u.len(), u.bytes()), (2, 2 * (100 + UNACKED_ENTRY_BYTES)));
        assert!(!u.fits(0), "not even a reference fits a full buffer");
        // A scene kept by reference weighs its entry alone, however large its payload.
        let mut r = Unacked::new(3 * UNACKED_ENTRY_BYTES);
        let source: std::sync::Arc<dyn crate::resend::SceneSource> = std::sync::Arc::new(Fixed);
        for key in 0..3 {
            assert!(r.fits(0));
            r.insert(&header(key), &[0; 100_000], Resend::Source { source: source.clone(), key });
        }
        assert_eq!((r.len(), r.bytes()), (3, 3 * UNACKED_ENTRY_BYTES));
        assert!(!r.fits(0));
        let (_, held) = r.get(1).expect("entry 1");
        let mut out = vec![0; 4];
        held.fill(&mut out).unwrap();
        assert_eq!(out, [1, 1, 1, 1], "the source was asked for key 1");
    }

    /// A source that fills a payload with its key.
    #[derive(Debug)]
    struct Fixed;

    impl crate::resend::SceneSource for Fixed {
        fn reproduce(&self, key: u64, payload: &mut [u8]) -> Result<(), String> {
            payload.fill(key as u8);
            Ok(())
        }
    }

    #[test]
    fn an_ack_of_any_sequence_a_scene_was_sent_under_settles_it_once() {
        let t0 = Instant::now();
        let mut u = Unacked::new(1 << 20);
        let a = u.insert(&header(10), &[0; 8], Resend::Copy);
        let b = u.insert(&header(11), &[0; 8], Resend::Copy);
        u.sent(a, 0, t0, 7);
        u.sent(b, 1, t0, 7);
        u.sent(a, 2, t0, 9); // resent to instance 9 under a new number
        assert_eq!(u.get(a).map(|(h, p)| (h.scene_id, p.bytes())), Some((10, 8)));
        assert_eq!(u.ack(&ack(AckStatus::Committed, 0, 1)), 1, "the first copy's ack settles it");
        assert_eq!(u.ack(&ack(AckStatus::Duplicate, 2, 1)), 0, "the resend's ack finds nothing left");
        assert_eq!(u.ack(&ack(AckStatus::Refused, 1, 5)), 1);
        assert!(u.is_empty());
        assert_eq!(u.bytes(), 0);
        assert_eq!(u.counts(), AckCounts { committed: 1, duplicates: 0, refused: 1 });
        assert_eq!(u.refused(), &[SceneRef { scene_id: 11, sequences: vec![1] }]);
    }

    #[test]
    fn a_lost_acknowledgement_is_found_after_the_interval_by_a_scan_at_most_every_eighth_of_it() {
        let (t0, resend) = (Instant::now(), Duration::from_secs(10));
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut u = Unacked::new(1 << 20);
        let ids: Vec<u64> = (0..3).map(|i| u.insert(&header(i), &[0; 4], Resend::Copy)).collect();
        assert_eq!(u.due(t0, resend), ids, "never delivered: due at once");
        u.sent(ids[0], 0, at(0), 1);
        u.sent(ids[1], 1, at(100), 1);
        u.sent(ids[2], 2, at(5_000), 1);
        assert!(!u.any_due(at(9_999), resend));
        assert!(u.any_due(at(10_000), resend));
        assert_eq!(u.due(at(10_000), resend), vec![ids[0]], "only the first timed out");
        u.sent(ids[0], 3, at(10_000), 1);
        // The second timed out at 10.1 s, but the scan at 10 s allows the next one only at
        // 11.25 s (an eighth of the interval later).
        assert!(!u.any_due(at(11_249), resend));
        assert!(u.any_due(at(11_250), resend));
        assert_eq!(u.due(at(11_250), resend), vec![ids[1]]);
        u.sent(ids[1], 4, at(11_250), 1);
        // Next: the third, sent at 5 s (later than the no-sooner bound of 12.5 s - 10 s).
        assert!(!u.any_due(at(14_999), resend));
        assert_eq!(u.due(at(15_000), resend), vec![ids[2]]);
        u.sent(ids[2], 5, at(15_000), 1);
        assert_eq!(u.ack(&ack(AckStatus::Committed, 3, 3)), 3);
        assert!(u.due(at(60_000), resend).is_empty() && !u.any_due(at(60_000), resend));
    }

    #[test]
    fn a_new_instance_makes_what_others_may_have_held_due_and_the_interval_the_rest() {
        let t0 = Instant::now();
        let resend = Duration::from_secs(10);
        let mut u = Unacked::new(1 << 20);
        let ids: Vec<u64> = (0..4).map(|i| u.insert(&header(i), &[0; 4], Resend::Copy)).collect();
        u.sent(ids[0], 0, t0, 0); // before any heartbeat
        u.sent(ids[1], 1, t0, 5);
        u.sent(ids[2], 2, t0, 6);
        // ids[3] never delivered
        assert_eq!(u.due(t0, resend), vec![ids[3]]);
        assert_eq!(u.new_instance(6), 2, "the ones sent to instance 5 and to none known");
        assert_eq!(u.due(t0, resend), vec![ids[0], ids[1], ids[3]]);
        assert!(u.any_due(t0, resend));
        assert_eq!(u.due(t0 + resend, resend), ids, "after the interval, everything unacknowledged");
        assert_eq!(u.first(2).iter().map(|s| s.scene_id).collect::<Vec<_>>(), vec![0, 1]);
        assert_eq!(u.first(1)[0].to_string(), "scene 0 (sequence 0)");
        let later = Instant::now() + resend;
        assert!(u.oldest_wait(later) >= resend, "the oldest entry was kept before `later - resend`");
        assert_eq!(Unacked::new(1).oldest_wait(later), Duration::ZERO, "none waits");
    }
}
