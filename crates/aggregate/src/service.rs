//! The long-running service: receive from shared memory, score on a thread pool, commit.
//!
//! Threads: the receive loop (iceoryx2 WaitSet, sleeping in the kernel between events) owns
//! the [`Dataset`]; scoring runs on a rayon pool, where each scene is scored in place, turned
//! into its rows and **released** (the sample goes back to the worker's pool), so the number
//! of samples held never depends on how fast files are committed. Scored rows come back over
//! a crossbeam channel and are added and committed by the receive loop between events.

use std::ops::ControlFlow;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, unbounded};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_score::Scorer;
use tessera_transport::{
    ReceiveError, ReceivedScene, RunOutcome, SceneEvent, SceneSubscriber, TransportConfig,
};

use crate::dataset::{Added, Dataset, DatasetConfig, DatasetError, Recovery, SceneRows};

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
}

impl tessera_core::ErrorDomain for AggregateError {
    fn domain(&self) -> tessera_core::Domain {
        match self {
            AggregateError::Dataset(e) => e.domain(),
            _ => tessera_core::Domain::External,
        }
    }
}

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

type Scored = Result<SceneRows, String>;

struct Loop {
    dataset: Dataset,
    tx: Sender<Scored>,
    rx: Receiver<Scored>,
    grid: GridShape,
    cost: CostModel,
    status: Status,
    started: Instant,
    last_scene: Instant,
    last_status: Instant,
    stop: Option<StopReason>,
    error: Option<AggregateError>,
}

impl Loop {
    fn spawn(&mut self, scene: ReceivedScene) {
        let view = scene.view();
        if self.dataset.contains(view.header.scene_id, view.model_version) {
            self.status.duplicates += 1;
            return;
        }
        self.status.scoring += 1;
        let (tx, grid, cost) = (self.tx.clone(), self.grid, self.cost);
        rayon::spawn(move || {
            thread_local! {
                static SCORER: std::cell::RefCell<Option<Scorer>> = const { std::cell::RefCell::new(None) };
            }
            let rows = SCORER.with(|s| {
                let mut s = s.borrow_mut();
                let scorer = s.get_or_insert_with(|| Scorer::new(grid, cost));
                if scorer.shape() != grid {
                    *scorer = Scorer::new(grid, cost);
                }
                let view = scene.view();
                let scores = scorer.score(&view).map_err(|e| e.to_string())?;
                SceneRows::build(&view, &scores).map_err(|e| e.to_string())
            });
            drop(scene); // the sample goes back before the rows are committed
            let _ = tx.send(rows);
        });
    }

    /// Adds every scored scene that came back, then commits what is due.
    fn drain(&mut self, block: bool) -> Result<(), AggregateError> {
        let now = Instant::now();
        loop {
            let next =
                if block && self.status.scoring > 0 { self.rx.recv().ok() } else { self.rx.try_recv().ok() };
            let Some(scored) = next else { break };
            self.status.scoring -= 1;
            match scored {
                Ok(rows) => match self.dataset.add_rows(rows, now) {
                    Added::Accepted => self.status.accepted += 1,
                    Added::Duplicate => self.status.duplicates += 1,
                },
                Err(problem) => {
                    self.status.rejected += 1;
                    tracing::warn!(%problem, "scene refused by the scorer");
                }
            }
        }
        self.dataset.commit_due(now)?;
        Ok(())
    }

    fn refresh(&mut self) {
        self.status.committed = self.dataset.committed_scenes();
        self.status.pending = self.dataset.pending_scenes();
        self.status.rate = self.status.accepted as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
    }
}

/// Runs the aggregator until `--expect` scenes are committed, `--idle-exit` passes without
/// input, or SIGTERM/SIGINT; then drains what is being scored, commits it, and returns.
/// `on_status` is called on every tick (for a status line).
pub fn run(config: AggregateConfig, on_status: &mut dyn FnMut(&Status)) -> Result<Report, AggregateError> {
    let (dataset, recovery) = Dataset::open(config.dataset.clone())?;
    let mut subscriber = SceneSubscriber::open(&config.transport, "aggregator")?;
    let (tx, rx) = unbounded();
    let now = Instant::now();
    let mut l = Loop {
        dataset,
        tx,
        rx,
        grid: config.grid,
        cost: config.cost,
        status: Status::default(),
        started: now,
        last_scene: now,
        last_status: now,
        stop: None,
        error: None,
    };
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
                SceneEvent::Rejected(e) => {
                    l.status.rejected += 1;
                    tracing::warn!(error = %e, "message refused");
                }
                SceneEvent::Sequence(e) => {
                    if matches!(e, tessera_transport::SequenceEvent::Gap { .. }) {
                        l.status.gaps += 1;
                    }
                    tracing::warn!(event = ?e, "sequence");
                }
                SceneEvent::Tick => {}
            }
            if let Err(e) = l.drain(false) {
                l.error = Some(e);
                return ControlFlow::Break(());
            }
            l.refresh();
            if l.last_status.elapsed() >= Duration::from_millis(500) {
                l.last_status = Instant::now();
                on_status(&l.status);
            }
            let reached = config.expect.is_some_and(|n| l.status.committed + l.status.pending >= n);
            if reached {
                l.stop = Some(StopReason::Expected);
            } else if config.idle_exit.is_some_and(|d| l.last_scene.elapsed() >= d) {
                l.stop = Some(StopReason::Idle);
            }
            if l.stop.is_some() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        })?;
        if let Some(e) = l.error.take() {
            return Err(e);
        }
        match outcome {
            RunOutcome::Interrupted => l.stop = Some(StopReason::Interrupted),
            RunOutcome::Terminated => l.stop = Some(StopReason::Terminated),
            RunOutcome::Stopped => {}
        }
    }
    // Drain every scene still being scored, then commit everything.
    l.drain(true)?;
    l.dataset.commit_all()?;
    l.refresh();
    on_status(&l.status);
    Ok(Report { recovery, status: l.status, reason: l.stop.expect("loop ends with a reason") })
}
