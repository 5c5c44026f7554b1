//! One method's labeling steps through the library crates: the initial set X_L^(0), an
//! iteration (select under the budget, the simulated oracle answers, the ledger records the
//! true cost, top-ups spend what the true cost left), and the labels of the ledger through
//! the partial-supervision manifest. The same orchestration as `tessera loop`'s
//! (`src/active_loop.rs`), in a library so the experiment can call it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use tessera_core::{Budget, CostModel};
use tessera_labels::{
    GroundTruth, InitialConfig, InitialMode, InitialScene, LedgerDir, Recorded, Request, from_answer,
    initial_set, manifest, oracle,
};
use tessera_select::{Pool, SelectConfig, StrategyConfig, no_progress};

use crate::ExperimentError;

/// Most top-ups per iteration (each spends what the previous part's true cost left).
const MAX_PARTS: u64 = 4;

/// What one method's labeling works on.
pub struct Labeling<'a> {
    /// The scored dataset selection reads.
    pub dataset: &'a Path,
    /// Its model version.
    pub model_version: &'a str,
    /// The pool read from it (extents, grid).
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
    /// Spends `budget` in iteration `iteration`: a batch, then top-ups; the true cost.
    pub fn iterate(&self, iteration: u32, budget: f64) -> Result<f64, ExperimentError> {
        let mut spent = 0.0;
        let name = self.strategy.name();
        for part in 0..MAX_PARTS {
            let remaining = budget - spent;
            if remaining < self.cost_model.min_cost.min(1.0) {
                break;
            }
            let config = SelectConfig {
                data_dir: self.dataset.to_owned(),
                ledger_dir: Some(self.ledger.path().to_owned()),
                out_dir: self.batches.clone(),
                model_version: Some(self.model_version.to_owned()),
                budget: Budget::new(remaining)?,
                strategy: self.strategy.clone(),
                seed: self.seed.wrapping_add(iteration as u64 * 1000 + part),
                iteration,
                batch_id: Some(format!("{name}-it{iteration}-part{part}")),
                cost_model: self.cost_model,
            };
            let outcome = tessera_select::run(&config, &no_progress)?;
            if outcome.batch.rows.is_empty() {
                break;
            }
            spent += self.label(&Request::from_pool(&outcome.batch, self.pool)?)?;
        }
        Ok(spent)
    }

    /// Labels X_L^(0): `actors` actors as whole scenes, or a quarter of each scene's regions
    /// for region-level methods (the paper's set-up); its true cost.
    pub fn initial(&self, actors: u64, region_level: bool) -> Result<f64, ExperimentError> {
        let s = self.pool.scenes();
        let scenes: Vec<InitialScene> = (0..s.id.len())
            .map(|i| InitialScene {
                scene_id: s.id[i],
                log_id: s.log[i],
                timestamp: s.timestamp[i],
                extent: self.pool.extent(i),
            })
            .collect();
        let config = InitialConfig {
            target_actors: actors,
            mode: if region_level { InitialMode::Regions { density: 0.25 } } else { InitialMode::Scenes },
            grid: self.pool.grid(),
            seed: self.seed,
            model_version: self.model_version.to_owned(),
            batch_id: format!("{}-initial", self.strategy.name()),
            cost_model: self.cost_model,
        };
        let set = initial_set(&scenes, self.truth, &config)?;
        self.label(&Request::from_pool(&set.batch, self.pool)?)
    }

    fn label(&self, request: &Request) -> Result<f64, ExperimentError> {
        let answer = oracle::answer(request, self.truth)?;
        let returned = from_answer(&answer, request)?;
        Ok(match self.ledger.ingest(request, &returned, &self.cost_model, tessera_labels::now_us())? {
            Recorded::Appended { cost, .. } => cost.total,
            Recorded::AlreadyIngested { .. } => 0.0,
        })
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
    let rows =
        manifest::build(&state, |id| pool.scene_index(id).map(|s| pool.extent(s)), anchors.0, anchors.1)?;
    let regions = rows.iter().map(|r| r.labeled_regions() as usize).sum();
    let tracks = rows.into_iter().map(|r| (r.scene_id, r.track_ids.into_iter().collect())).collect();
    let cost = state.spend().values().map(|s| s.true_cost).sum();
    Ok(Labeled { tracks, regions, cost })
}
