//! The initial labeled set `X_L^(0)` (paper §4: 40,000 actors before the first selection).
//!
//! Seeded-random, like the paper's: the pool's scenes are shuffled (SplitMix64 stream
//! `"initial"` of the seed) and walked, each contributing either **all** its regions
//! ([`InitialMode::Scenes`], for the scene-level strategies) or a uniform random fraction
//! `density` of them ([`InitialMode::Regions`], `k = max(1, round(density · H·W))`, stream
//! `"initial-regions"` keyed by the scene id, for region-level strategies), until the actors
//! those regions return reach `target_actors`. Actor counts follow the oracle's rule
//! (`cells_touched`) on the ground truth given — the simulator's; with real data, pass the
//! model's detections as that "ground truth" and the target becomes an estimate.
//!
//! The result is an ordinary [`Batch`] (iteration 0, strategy `"initial"`, score 0,
//! `est_cost` the marginal cost in row order) that goes through the oracle, ingest and the
//! ledger like any other.

use std::collections::BTreeSet;

use tessera_core::geometry::GridShape;
use tessera_core::rng::Rng;
use tessera_core::{CostModel, Domain, ErrorDomain, Extent, Grid, RegionId};
use tessera_store::tables::{Batch, BatchRow};

use crate::ground_truth::GroundTruth;

/// A scene of the pool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialScene {
    /// Scene.
    pub scene_id: u64,
    /// Drive log.
    pub log_id: u64,
    /// Capture time (µs, UTC).
    pub timestamp: i64,
    /// Extent.
    pub extent: Extent,
}

/// Whole scenes or a fraction of each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InitialMode {
    /// Every region of each chosen scene.
    Scenes,
    /// A random fraction `density` in `(0, 1]` of each chosen scene's regions.
    Regions {
        /// Fraction of regions.
        density: f64,
    },
}

/// How to draw the initial set.
#[derive(Debug, Clone, PartialEq)]
pub struct InitialConfig {
    /// Actors to reach (paper: 40,000).
    pub target_actors: u64,
    /// Scenes or regions.
    pub mode: InitialMode,
    /// Grid shape.
    pub grid: GridShape,
    /// Seed.
    pub seed: u64,
    /// Model version written in the batch (the one the next selection will score with).
    pub model_version: String,
    /// Batch id.
    pub batch_id: String,
    /// Cost model of `est_cost`.
    pub cost_model: CostModel,
}

/// The initial batch and what it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct InitialSet {
    /// The batch (iteration 0, strategy `"initial"`).
    pub batch: Batch,
    /// Actors its regions return.
    pub actors: u64,
    /// Scenes used.
    pub scenes: u64,
}

/// Why an initial set could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InitialError {
    /// `density` is outside `(0, 1]`.
    #[error("initial density {0} must be in (0, 1]")]
    Density(f64),
    /// The ground truth does not cover a pool scene.
    #[error("the ground truth does not cover scene {0}")]
    UnknownScene(u64),
    /// The pool has fewer actors than the target.
    #[error("the pool returns {available} actors in all, fewer than the target {target}")]
    NotEnoughActors {
        /// Actors of the whole pool at this density.
        available: u64,
        /// The target.
        target: u64,
    },
}

impl ErrorDomain for InitialError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

/// Draws the initial set. See the module docs.
pub fn initial_set(
    scenes: &[InitialScene],
    truth: &GroundTruth,
    config: &InitialConfig,
) -> Result<InitialSet, InitialError> {
    if let InitialMode::Regions { density } = config.mode
        && !(density > 0.0 && density <= 1.0)
    {
        return Err(InitialError::Density(density));
    }
    let mut order: Vec<InitialScene> = scenes.to_vec();
    order.sort_by_key(|s| s.scene_id);
    let n = order.len();
    Rng::new(config.seed, "initial", 0).partial_shuffle(&mut order, n);
    let cm = &config.cost_model;
    let hw = config.grid.len();
    let mut rows = Vec::new();
    let (mut actors, mut used) = (0u64, 0u64);
    let mut touched = Vec::new();
    for s in &order {
        if actors >= config.target_actors {
            break;
        }
        let grid = Grid::new(s.extent, config.grid);
        let mut cells: Vec<u32> = (0..hw as u32).collect();
        if let InitialMode::Regions { density } = config.mode {
            let k = ((density * hw as f64).round() as usize).clamp(1, hw);
            Rng::new(config.seed, "initial-regions", s.scene_id).partial_shuffle(&mut cells, k);
            cells.truncate(k);
            cells.sort_unstable();
        }
        let chosen: BTreeSet<u32> = cells.iter().copied().collect();
        let mut cost = vec![0.0; cells.len()];
        let gt = truth.scene(s.scene_id).ok_or(InitialError::UnknownScene(s.scene_id))?;
        for a in gt {
            grid.cells_touched(&a.bbox, &mut touched);
            let first = touched.iter().map(|&r| grid.index(r).expect("in grid")).find(|i| chosen.contains(i));
            if let Some(i) = first {
                cost[cells.binary_search(&i).expect("chosen")] += cm.actor_cost(a.class);
                actors += 1;
            }
        }
        used += 1;
        for (k, &cell) in cells.iter().enumerate() {
            let region: RegionId = grid.region(cell).expect("in grid");
            let b = grid.bounds(region).expect("in grid");
            let est_cost = cost[k] + cm.per_region + if k == 0 { cm.per_scene } else { 0.0 };
            rows.push(BatchRow::new((s.scene_id, s.log_id, s.timestamp), region, b, est_cost, 0.0));
        }
    }
    if actors < config.target_actors {
        return Err(InitialError::NotEnoughActors { available: actors, target: config.target_actors });
    }
    let batch = Batch {
        batch_id: config.batch_id.clone(),
        iteration: 0,
        strategy: "initial".into(),
        model_version: config.model_version.clone(),
        grid: config.grid,
        rows,
    };
    Ok(InitialSet { batch, actors, scenes: used })
}
