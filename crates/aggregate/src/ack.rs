//! Acknowledgements of durable commits: which copy of which scene, from which publisher, is
//! now committed (or a duplicate of a committed scene, or refused for good).
//!
//! The receive thread records every copy it receives — scene, model version, the iceoryx2
//! publisher id (`ReceivedScene::origin`), worker and sequence number — in an [`AckBook`]
//! shared with the writer thread, *before* the copy goes to scoring, so the writer always
//! finds it. The writer resolves each copy through a few hooks ([`AckHook`]) at the points
//! where it already decides a scene's fate, and publishes:
//!
//! * an accepted scene's copies after the commit that made it durable (the commit record is
//!   fsynced and the files renamed): the accepted copy as `Committed`, others as `Duplicate`;
//! * a copy of a scene that is already committed at once, as `Duplicate` (a resend to a
//!   restarted aggregator is answered without waiting for a commit);
//! * a conflict, a copy of a scene the scorer refused, and the refused scene itself at once,
//!   as `Refused`, so that the worker stops resending it and reports it.
//!
//! Publishing never waits (the service's safe overflow is on): workers resend what stays
//! unacknowledged. Acknowledgements are batched for at most [`BATCH`]; an empty message (a
//! heartbeat) goes out every [`HEARTBEAT`] so that workers learn at once that a new aggregator
//! instance is there. A commit request from a worker ([`AckHandle::request_commit`]) makes the
//! writer commit everything pending at its next wake-up.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use tessera_transport::ack::{AckEntry, AckPublisher, AckStatus, merge_runs, new_instance_id};
use tessera_transport::{OpenError, ReceivedScene, TransportConfig};

use crate::dataset::Committed;

/// Longest an acknowledgement waits to be batched with others.
pub const BATCH: Duration = Duration::from_millis(20);
/// Interval of heartbeats (empty acknowledgement messages).
pub const HEARTBEAT: Duration = Duration::from_millis(200);
/// How long the writer keeps the acknowledgement publisher after the final commit, so that
/// workers read the last acknowledgements (iceoryx2 discards what a vanished publisher
/// delivered and a subscriber had not read); they are published twice in that time.
pub const LINGER: Duration = Duration::from_millis(500);

/// How a copy that the writer did not accept was resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CopyOutcome {
    /// Same content as the copy accepted first.
    Duplicate,
    /// Other content: refused.
    Conflict,
    /// The first copy was refused by the scorer.
    OfRefused,
}

#[derive(Debug, Clone, Copy)]
struct Sender {
    origin: u128,
    worker: u32,
    sequence: u64,
    accepted: bool,
}

#[derive(Debug, Default)]
struct Key {
    /// Accepted in this run and not yet committed.
    pending: bool,
    senders: Vec<Sender>,
}

/// Copies received and not yet acknowledged, by model version and scene.
#[derive(Debug, Default)]
pub struct AckBook {
    by_model: HashMap<String, HashMap<u64, Key>>,
}

impl AckBook {
    fn key(&mut self, scene_id: u64, model: &str) -> Option<&mut Key> {
        self.by_model.get_mut(model)?.get_mut(&scene_id)
    }

    fn remove(&mut self, scene_id: u64, model: &str) -> Option<Key> {
        self.by_model.get_mut(model)?.remove(&scene_id)
    }

    /// Copies held (for tests and status).
    pub fn copies(&self) -> usize {
        self.by_model.values().flat_map(|m| m.values()).map(|k| k.senders.len()).sum()
    }
}

/// The receive thread's side.
#[derive(Debug, Clone)]
pub struct AckHandle {
    book: Arc<Mutex<AckBook>>,
    commit_requested: Arc<AtomicBool>,
}

fn lock(book: &Mutex<AckBook>) -> MutexGuard<'_, AckBook> {
    book.lock().unwrap_or_else(|e| e.into_inner())
}

impl AckHandle {
    /// Records a received copy (call before it goes to scoring).
    pub fn received(&self, scene: &ReceivedScene) {
        let view = scene.view();
        let sender = Sender {
            origin: scene.origin(),
            worker: view.header.worker_id,
            sequence: view.header.sequence,
            accepted: false,
        };
        let mut book = lock(&self.book);
        let ids = match book.by_model.get_mut(view.model_version) {
            Some(ids) => ids,
            None => book.by_model.entry(view.model_version.to_owned()).or_default(),
        };
        ids.entry(view.header.scene_id).or_default().senders.push(sender);
    }

    /// A worker asked for a commit.
    pub fn request_commit(&self) {
        self.commit_requested.store(true, Ordering::Release);
    }
}

/// The writer thread's side: resolves copies and publishes.
#[derive(Debug)]
pub struct Acks {
    handle: AckHandle,
    publisher: AckPublisher,
    out: Vec<AckEntry>,
    last_publish: Instant,
}

impl Acks {
    /// Opens the acknowledgement publisher of `transport` for a new aggregator instance.
    pub fn open(transport: &TransportConfig) -> Result<(Acks, AckHandle), OpenError> {
        let publisher = AckPublisher::open(transport, new_instance_id())?;
        tracing::info!(instance = format_args!("{:016x}", publisher.instance()), "acknowledging commits");
        let handle =
            AckHandle { book: Arc::new(Mutex::new(AckBook::default())), commit_requested: Arc::default() };
        // The first heartbeat goes out at once: workers learn the new instance before its
        // first scene arrives.
        let now = Instant::now();
        let last_publish = now.checked_sub(HEARTBEAT).unwrap_or(now);
        let acks = Acks { handle: handle.clone(), publisher, out: Vec::new(), last_publish };
        Ok((acks, handle))
    }

    fn emit(&mut self, s: &Sender, status: AckStatus) {
        self.out.push(AckEntry {
            origin: s.origin,
            worker_id: s.worker,
            status,
            first_sequence: s.sequence,
            count: 1,
        });
    }
}

/// The writer's hooks; each does nothing when acknowledgements are off.
#[derive(Debug)]
pub struct AckHook(pub Option<Acks>);

impl AckHook {
    /// The dataset accepted the copy (worker, sequence) of a scene: it is pending.
    pub fn accepted(&mut self, scene_id: u64, model: &str, worker: u32, sequence: u64) {
        let Some(a) = &self.0 else { return };
        let mut book = lock(&a.handle.book);
        if let Some(k) = book.key(scene_id, model) {
            k.pending = true;
            if let Some(s) = k.senders.iter_mut().find(|s| s.worker == worker && s.sequence == sequence) {
                s.accepted = true;
            }
        }
    }

    /// A copy (worker, sequence) was resolved against the accepted one.
    pub fn copy(&mut self, scene_id: u64, model: &str, worker: u32, sequence: u64, outcome: CopyOutcome) {
        let Some(a) = &mut self.0 else { return };
        let mut book = lock(&a.handle.book);
        let Some(k) = book.key(scene_id, model) else { return };
        let status = match outcome {
            CopyOutcome::Duplicate if k.pending => return, // acknowledged with the commit
            CopyOutcome::Duplicate => AckStatus::Duplicate,
            CopyOutcome::Conflict | CopyOutcome::OfRefused => AckStatus::Refused,
        };
        let Some(i) =
            k.senders.iter().position(|s| !s.accepted && s.worker == worker && s.sequence == sequence)
        else {
            return;
        };
        let s = k.senders.swap_remove(i);
        if k.senders.is_empty() && !k.pending {
            book.remove(scene_id, model);
        }
        drop(book);
        a.emit(&s, status);
    }

    /// The scorer refused the scene: every copy held is refused.
    pub fn refused(&mut self, scene_id: u64, model: &str) {
        let Some(a) = &mut self.0 else { return };
        let key = lock(&a.handle.book).remove(scene_id, model);
        for s in key.map(|k| k.senders).unwrap_or_default() {
            a.emit(&s, AckStatus::Refused);
        }
    }

    /// These commits are durable: acknowledge every copy of their scenes.
    pub fn committed(&mut self, commits: &[Committed]) {
        let Some(a) = &mut self.0 else { return };
        let mut book = lock(&a.handle.book);
        let mut senders = Vec::new();
        for c in commits {
            for &id in &c.scene_ids {
                senders.extend(book.remove(id, &c.model_version).map(|k| k.senders).unwrap_or_default());
            }
        }
        drop(book);
        for s in senders {
            a.emit(&s, if s.accepted { AckStatus::Committed } else { AckStatus::Duplicate });
        }
    }

    /// Whether a worker asked for a commit since the last call.
    pub fn take_commit_request(&self) -> bool {
        self.0.as_ref().is_some_and(|a| a.handle.commit_requested.swap(false, Ordering::AcqRel))
    }

    /// When the writer must wake up next for acknowledgements (a batch or a heartbeat).
    pub fn deadline(&self) -> Option<Instant> {
        let a = self.0.as_ref()?;
        Some(a.last_publish + if a.out.is_empty() { HEARTBEAT } else { BATCH })
    }

    /// Publishes what is gathered if `force`, or once due; a heartbeat when due.
    pub fn flush(&mut self, now: Instant, force: bool) {
        let Some(due) = self.deadline() else { return };
        let a = self.0.as_mut().expect("deadline() is Some");
        if !(now >= due || force && !a.out.is_empty()) {
            return;
        }
        merge_runs(&mut a.out);
        a.publisher.publish(&a.out);
        a.out.clear();
        a.last_publish = now;
    }

    /// After the final commit: publishes what is left, waits half of [`LINGER`], publishes
    /// it again and waits the other half before the publisher goes.
    pub fn finish(&mut self) {
        let Some(a) = &mut self.0 else { return };
        merge_runs(&mut a.out);
        let last = std::mem::take(&mut a.out);
        for _ in 0..2 {
            a.publisher.publish(&last);
            std::thread::sleep(LINGER / 2);
        }
    }
}
