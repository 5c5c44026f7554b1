//! The long-running service: receive from shared memory, score on a thread pool, encode and
//! commit on a writer thread.
//!
//! Three kinds of thread, each doing one thing, joined by crossbeam channels:
//!
//! * **receive** (the caller's thread): the iceoryx2 WaitSet loop, asleep in the kernel
//!   between events. It hands every new scene to rayon to be scored, and every copy of one
//!   it has already seen (committed, pending or being scored) to rayon to be hashed only, so
//!   that the writer can tell a duplicate (same content: dropped) from a conflict (other
//!   content: refused). It never encodes or writes. Refusals and sequence events are logged
//!   once, by the subscriber; the service counts them.
//! * **score** (the rayon pool): each scene is scored where it lies in shared memory, the
//!   few fields the tables need are copied into a recycled [`ScoredScene`], and the sample
//!   is **released** at once, so the samples held never depend on how fast files are
//!   written.
//! * **write** (one thread, [`writer`]): owns the [`Dataset`]; gathers scored scenes into
//!   per-partition batches, encodes them into the open files, commits what is due, and
//!   returns spent records to the [`Recycler`].
//!
//! Shutdown: receive stops, waits for scoring to finish, and drops its sender; the writer
//! sees the channel close, commits everything and returns.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, bounded, unbounded};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_score::Scorer;
use tessera_transport::{
    ReceiveError, ReceivedScene, RunOutcome, SceneEvent, SceneSubscriber, TransportConfig,
};

use crate::ack::{AckHandle, AckHook, Acks};
use crate::dataset::{Dataset, DatasetConfig, DatasetError, Recovery};
use crate::keys::SceneKeys;
use crate::metrics::{Metrics, Phase, reason};
use crate::scored::Recycler;
use crate::status::{RATE_WINDOW, RecentRate, Status};
use crate::writer::{CopyOf, Counters, Scored, writer};
use tessera_message::DecodeErrorKind;

/// Scored scenes the writer may have queued (a few batches' worth, ~25 MB).
const WRITER_BACKLOG: usize = 1024;

/// Everything `tessera aggregate` needs.
#[derive(Debug, Clone)]
pub struct AggregateConfig {
    /// How to open the prediction transport.
    pub transport: TransportConfig,
    /// Where and how to commit.
    pub dataset: DatasetConfig,
    /// Region grid.
    pub grid: GridShape,
    /// Cost model for estimated costs.
    pub cost: CostModel,
    /// Stop once this many scenes are committed in the dataset (counting earlier runs).
    pub expect: Option<u64>,
    /// Stop after this long without a scene.
    pub idle_exit: Option<Duration>,
}

/// Why the service stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum AggregateError {
    /// The dataset could not be opened or committed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] tessera_transport::OpenError),
    /// Receiving failed.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    /// The writer thread panicked (a bug; the dataset stays consistent: nothing
    /// uncommitted is visible).
    #[error("the aggregator's writer thread panicked")]
    WriterPanicked,
    /// The dataset failed (the disk stayed full until shutdown, say) with scenes accepted
    /// but not committed — being scored, queued for the writer, in open files or in the
    /// commit that failed: they are not in the dataset, and a restarted aggregator accepts
    /// them again, exactly once, when they are re-published.
    #[error("{pending} accepted scenes were not committed: {source}")]
    Uncommitted {
        /// Scenes accepted and not committed.
        pending: u64,
        /// Why.
        #[source]
        source: DatasetError,
    },
}

impl tessera_core::ErrorDomain for AggregateError {
    fn domain(&self) -> tessera_core::Domain {
        match self {
            AggregateError::Dataset(e) | AggregateError::Uncommitted { source: e, .. } => e.domain(),
            _ => tessera_core::Domain::External,
        }
    }
}

/// How the service ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// What opening the dataset repaired.
    pub recovery: Recovery,
    /// Final counters.
    pub status: Status,
    /// Why it stopped.
    pub reason: StopReason,
}

/// Why the service stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// `--expect` scenes are committed.
    Expected,
    /// `--idle-exit` passed without a scene.
    Idle,
    /// SIGINT.
    Interrupted,
    /// SIGTERM.
    Terminated,
}

/// The receive side's state.
struct Loop {
    seen: SceneKeys,
    tx: Sender<Scored>,
    forget: Receiver<(u64, String)>,
    done: (Sender<()>, Receiver<()>),
    counters: Arc<Counters>,
    recycler: Recycler,
    grid: GridShape,
    cost: CostModel,
    /// The configured class vocabulary: a scene of another class count is refused.
    classes: tessera_core::ClassVocabulary,
    status: Status,
    rate: RecentRate,
    last_scene: Instant,
    last_status: Instant,
    stop: Option<StopReason>,
    /// Records every copy for acknowledgements (when they are on).
    acks: Option<AckHandle>,
}

impl Loop {
    fn spawn(&mut self, scene: ReceivedScene) {
        if let Some(acks) = &self.acks {
            acks.received(&scene);
        }
        for (scene_id, model_version) in self.forget.try_iter() {
            self.seen.remove(scene_id, &model_version); // refused by the scorer: a corrected resend is welcome
        }
        let view = scene.view();
        if view.dims.anchor_classes as usize != self.classes.len() {
            self.refuse_class_count(&view);
            return;
        }
        if !self.seen.insert(view.header.scene_id, view.model_version) {
            self.spawn_copy(scene);
            return;
        }
        self.counters.admitted.fetch_add(1, Ordering::Release);
        self.counters.scoring.fetch_add(1, Ordering::Relaxed);
        let (tx, done, counters) = (self.tx.clone(), self.done.0.clone(), Arc::clone(&self.counters));
        let (recycler, grid, cost) = (self.recycler.clone(), self.grid, self.cost);
        rayon::spawn(move || {
            thread_local! {
                static SCORER: std::cell::RefCell<Option<Scorer>> = const { std::cell::RefCell::new(None) };
            }
            let mut scored = recycler.take();
            let result = SCORER.with(|s| {
                let mut s = s.borrow_mut();
                let scorer = s.get_or_insert_with(|| Scorer::new(grid, cost));
                if scorer.shape() != grid {
                    *scorer = Scorer::new(grid, cost);
                }
                scored.fill(scorer, &scene.view())
            });
            let message = match result {
                Ok(()) => Scored::Scene(scored),
                Err(e) => {
                    let view = scene.view();
                    Scored::Refused {
                        scene_id: view.header.scene_id,
                        model_version: view.model_version.to_owned(),
                        problem: e.to_string(),
                    }
                }
            };
            drop(scene); // the sample goes back before any row is written
            counters.sent.fetch_add(1, Ordering::Release);
            let _ = tx.send(message);
            counters.scoring.fetch_sub(1, Ordering::Release);
            let _ = done.send(());
        });
    }

    /// Refuses a scene whose class count is not the vocabulary's ([`DecodeErrorKind::ClassCount`]):
    /// counted under its reason, and handed to the writer as refused (so that its worker's
    /// acknowledgement says so).
    fn refuse_class_count(&self, view: &tessera_message::SceneView<'_>) {
        let h = view.header;
        let kind = DecodeErrorKind::ClassCount {
            found: view.dims.anchor_classes,
            expected: self.classes.len(),
            vocabulary: self.classes.to_string(),
        };
        self.counters.observe.reject(reason(&kind));
        let e = tessera_message::DecodeError {
            scene_id: h.scene_id,
            worker_id: h.worker_id,
            sequence: h.sequence,
            kind,
        };
        let refused = Scored::Refused {
            scene_id: h.scene_id,
            model_version: view.model_version.to_owned(),
            problem: e.to_string(),
        };
        // Accounted as a scene admitted and sent to the writer, like one the scorer refuses.
        self.counters.admitted.fetch_add(1, Ordering::Release);
        self.counters.sent.fetch_add(1, Ordering::Release);
        let _ = self.tx.send(refused);
    }

    /// Hashes a copy of an already accepted scene on rayon and hands it to the writer,
    /// which drops it as a duplicate or refuses it as a conflict.
    fn spawn_copy(&self, scene: ReceivedScene) {
        self.counters.observe.copies.fetch_add(1, Ordering::Relaxed);
        self.counters.hashing.fetch_add(1, Ordering::Relaxed);
        let (tx, done, counters) = (self.tx.clone(), self.done.0.clone(), Arc::clone(&self.counters));
        rayon::spawn(move || {
            let view = scene.view();
            let copy = CopyOf {
                scene_id: view.header.scene_id,
                model_version: view.model_version.to_owned(),
                worker: view.header.worker_id,
                sequence: view.header.sequence,
                hash: crate::content::content_hash(&view),
            };
            drop(scene);
            counters.sent.fetch_add(1, Ordering::Release);
            let _ = tx.send(Scored::Copy(copy));
            counters.hashing.fetch_sub(1, Ordering::Release);
            let _ = done.send(());
        });
    }

    /// Blocks until no scene is being scored or hashed.
    fn wait_for_scoring(&self) {
        let busy = |c: &Counters| c.scoring.load(Ordering::Acquire) + c.hashing.load(Ordering::Acquire);
        while busy(&self.counters) > 0 {
            let _ = self.done.1.recv_timeout(Duration::from_millis(50));
        }
    }

    fn refresh(&mut self) {
        self.counters.observe.receive_beat(self.counters.handled.load(Ordering::Acquire));
        self.counters.fill(&mut self.status);
        self.status.rate = self.rate.observe(Instant::now(), self.status.accepted);
    }

    /// Whether `--expect` is met: once the scenes seen (committed at open + new ones) reach
    /// `n`, waits until they are scored and added, then asks the dataset (committed +
    /// pending): a scene the scorer refused does not count.
    fn expected(&mut self, n: u64) -> bool {
        if (self.seen.len() as u64) < n {
            return false;
        }
        self.wait_for_scoring();
        self.counters.wait_for_writer();
        self.counters.in_dataset.load(Ordering::Acquire) >= n
    }
}

/// Runs the aggregator until `--expect` scenes are committed, `--idle-exit` passes without
/// input, or SIGTERM/SIGINT; then finishes scoring what it holds, commits it, and returns.
/// `on_status` is called on every tick (for a status line).
pub fn run(config: AggregateConfig, on_status: &mut dyn FnMut(&Status)) -> Result<Report, AggregateError> {
    run_observed(config, &Metrics::new(), on_status)
}

/// [`run`], reporting through `metrics` (for `/metrics`, `/healthz` and `/readyz`; see
/// [`crate::health`] and [`crate::readiness`] for what the probes check).
pub fn run_observed(
    config: AggregateConfig,
    metrics: &Metrics,
    on_status: &mut dyn FnMut(&Status),
) -> Result<Report, AggregateError> {
    let (dataset, recovery) = Dataset::open(config.dataset.clone())?;
    let seen = dataset.keys();
    let committed_at_open = dataset.committed_scenes();
    let counters = Arc::clone(metrics.counters());
    counters.committed.store(committed_at_open, Ordering::Relaxed);
    counters.committed_at_open.store(committed_at_open, Ordering::Relaxed);
    counters.in_dataset.store(committed_at_open, Ordering::Relaxed);
    let recycler = Recycler::new(64);
    // Bounded, so that a writer that cannot keep up (or waits for disk space) stops the
    // scoring tasks, which hold their shared-memory samples, which back-pressures the
    // workers: memory stays flat and nothing accepted is dropped.
    let (tx, rx) = bounded(WRITER_BACKLOG);
    let (forget_tx, forget) = unbounded();
    let (hook, ack_handle) = match config.transport.acks.enabled {
        true => Acks::open(&config.transport).map(|(a, h)| (AckHook(Some(a)), Some(h)))?,
        false => (AckHook(None), None),
    };
    let writer = {
        let (counters, recycler) = (Arc::clone(&counters), recycler.clone());
        std::thread::Builder::new()
            .name("tessera-writer".into())
            .spawn(move || writer(dataset, rx, forget_tx, &counters, &recycler, hook))
            .expect("the writer thread starts")
    };
    let now = Instant::now();
    let mut l = Loop {
        seen,
        tx,
        forget,
        done: unbounded(),
        counters,
        recycler,
        grid: config.grid,
        cost: config.cost,
        classes: config.dataset.classes,
        status: Status::default(),
        rate: RecentRate::new(RATE_WINDOW),
        last_scene: now,
        last_status: now,
        stop: None,
        acks: ack_handle,
    };
    let received = receive(&config, &mut l, &writer, on_status);
    l.counters.observe.set_phase(Phase::Draining);
    if matches!(l.stop, Some(StopReason::Interrupted | StopReason::Terminated)) {
        // Asked to stop: a write waiting for disk space fails instead of holding shutdown
        // (what it held is reported as not committed).
        tessera_store::space::give_up_waiting();
    }
    // Finish what is being scored, then close the channel: the writer commits everything.
    l.wait_for_scoring();
    let Loop { tx, counters, mut status, stop, .. } = l;
    drop(tx);
    let written = writer.join().map_err(|_| AggregateError::WriterPanicked)?;
    received?;
    counters.fill(&mut status);
    written.map_err(|source| match status.uncommitted() {
        0 => AggregateError::Dataset(source),
        pending => AggregateError::Uncommitted { pending, source },
    })?;
    on_status(&status);
    Ok(Report { recovery, status, reason: stop.expect("the loop ends with a reason") })
}

/// The receive loop: until a stop reason, or an error (the writer's failure included).
fn receive(
    config: &AggregateConfig,
    l: &mut Loop,
    writer: &std::thread::JoinHandle<Result<(), DatasetError>>,
    on_status: &mut dyn FnMut(&Status),
) -> Result<(), AggregateError> {
    let mut subscriber = SceneSubscriber::open(&config.transport, "aggregator")?;
    l.counters.observe.set_phase(Phase::Running);
    l.refresh();
    if config.expect.is_some_and(|n| l.status.committed >= n) {
        l.stop = Some(StopReason::Expected);
    }
    while l.stop.is_none() {
        let outcome = subscriber.run(|event| {
            match event {
                SceneEvent::Scene(scene) => {
                    l.last_scene = Instant::now();
                    l.spawn(scene);
                }
                // Both are logged by the subscriber, once; here they are counted.
                SceneEvent::Rejected(e) => l.counters.observe.reject(reason(&e.kind)),
                SceneEvent::Sequence(e) => {
                    if let tessera_transport::SequenceEvent::Gap { expected, got, .. } = e {
                        l.counters.observe.gap(expected, got);
                    }
                }
                SceneEvent::Tick => {}
                SceneEvent::CommitRequested => {
                    if let Some(acks) = &l.acks {
                        acks.request_commit();
                    }
                }
            }
            if writer.is_finished() {
                return ControlFlow::Break(()); // it failed: `run` reports why
            }
            l.refresh();
            if l.last_status.elapsed() >= Duration::from_millis(500) {
                l.last_status = Instant::now();
                on_status(&l.status);
            }
            if config.expect.is_some_and(|n| l.expected(n)) {
                l.stop = Some(StopReason::Expected);
            } else if config.idle_exit.is_some_and(|d| l.last_scene.elapsed() >= d) {
                l.stop = Some(StopReason::Idle);
            }
            if l.stop.is_some() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        })?;
        if writer.is_finished() {
            l.stop.get_or_insert(StopReason::Terminated);
            return Ok(());
        }
        match outcome {
            RunOutcome::Interrupted => l.stop = Some(StopReason::Interrupted),
            RunOutcome::Terminated => l.stop = Some(StopReason::Terminated),
            RunOutcome::Stopped => {}
        }
    }
    Ok(())
}
