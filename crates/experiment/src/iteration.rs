//! One method's labeling steps: the initial set X_L^(0) and an iteration (select under the
//! budget, the simulated oracle answers, the ledger records the true cost, top-ups spend what
//! the true cost left) are `tessera-active`'s, the orchestration `tessera loop` runs; the
//! labels of the ledger come back through the partial-supervision manifest.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use tessera_active::{LoopContext, label_initial_set, run_iteration};
use tessera_core::CostModel;
use tessera_labels::{GroundTruth, LedgerDir, build_manifest};
use tessera_select::{Pool, StrategyConfig};

use crate::ExperimentError;

/// What one method's labeling works on.
pub struct Labeling<'a> {
    /// The scored dataset selection reads.
    pub dataset: &'a Path,
    /// The pool read from it (extents, grid, model version).
    pub pool: &'a Pool,
    /// The simulated oracle's ground truth.
    pub truth: &'a GroundTruth,
    /// The method's ledger.
    pub ledger: &'a LedgerDir,
    /// Where batch files go.
    pub batches: PathBuf,
    /// The strategy.
    pub strategy: StrategyConfig,
    /// Seed of the random choices.
    pub seed: u64,
    /// Cost model of estimates and true costs.
    pub cost_model: CostModel,
}

impl Labeling<'_> {
    /// `tessera-active`'s context for this labeling and a budget per iteration.
    fn context(&self, budget: f64) -> LoopContext<'_> {
        LoopContext {
            dataset: self.dataset,
            pool: self.pool,
            truth: self.truth,
            ledger: self.ledger,
            batches: self.batches.clone(),
            strategy: self.strategy.clone(),
            budget,
            seed: self.seed,
            cost_model: self.cost_model,
            // The committed run (docs/experiments/learned-model) was made without the budget
            // reserve; keeping it off keeps that run reproducible.
            reserve: tessera_select::ReserveConfig::Off,
        }
    }

    /// Spends `budget` in iteration `iteration`: a batch, then top-ups
    /// ([`tessera_active::run_iteration`], the loop of `tessera loop`); the true cost.
    pub fn iterate(&self, iteration: u32, budget: f64) -> Result<f64, ExperimentError> {
        Ok(run_iteration(&self.context(budget), iteration)?.true_cost)
    }

    /// Labels X_L^(0): `actors` actors as whole scenes, or a quarter of each scene's regions
    /// for region-level strategies (the paper's set-up; [`tessera_active::label_initial_set`]);
    /// its true cost.
    pub fn initial(&self, actors: u64) -> Result<f64, ExperimentError> {
        Ok(label_initial_set(&self.context(0.0), actors)?)
    }
}

/// What the ledger holds, through the manifest: per labeled scene its labeled track ids;
/// and the scenes, regions and true cost.
pub struct Labeled {
    /// Scene id → labeled track ids (the manifest's `track_ids`).
    pub tracks: BTreeMap<u64, BTreeSet<u64>>,
    /// Labeled regions.
    pub regions: usize,
    /// True cost spent.
    pub cost: f64,
}

/// Reads the ledger and builds its manifest (the anchor grid is the simulator's).
pub fn labeled(ledger: &LedgerDir, pool: &Pool, anchors: (u16, u16)) -> Result<Labeled, ExperimentError> {
    let state = ledger.read()?;
    let rows = build_manifest(&state, |id| pool.extent_of(id), anchors.0, anchors.1)?;
    let regions = rows.iter().map(|r| r.labeled_regions() as usize).sum();
    let tracks = rows.into_iter().map(|r| (r.scene_id, r.track_ids.into_iter().collect())).collect();
    let cost = state.spend().values().map(|s| s.true_cost).sum();
    Ok(Labeled { tracks, regions, cost })
}
