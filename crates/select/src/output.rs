//! The batch of a selection and its summary. The `batches` table, its row type and the
//! batch's files (Parquet, JSONL, summary; published as one unit, the summary last) are
//! `tessera_store::tables::batches`'s; this module builds a [`Batch`] from a selection
//! ([`batch_of`]), its [`Summary`], and writes both ([`write_batch`]).

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};
use tessera_core::{CostModel, Grid, RegionId};
use tessera_store::tables::{Batch, BatchFiles, BatchRow};
use tessera_store::{Location, StoreError};

use crate::config::SelectConfig;
use crate::error::OutputError;
use crate::inputs::BatchInputs;
use crate::ledger::Exclusion;
use crate::pool::Pool;
use crate::reserve::{Basis, ReservePlan};
use crate::strategies::Selection;

/// The batch of a selection: its picks in selection order, with each region's bounds.
pub fn batch_of(pool: &Pool, sel: &Selection, batch_id: &str, iteration: u32, strategy: &str) -> Batch {
    let shape = pool.grid();
    let w = shape.cols() as u32;
    let rows = sel
        .picks
        .iter()
        .map(|p| {
            let s = p.scene as usize;
            let region = RegionId { row: (p.cell / w) as u16, col: (p.cell % w) as u16 };
            let b = Grid::new(pool.extent(s), shape).bounds(region).expect("selected cells lie in the grid");
            BatchRow::new(
                (pool.scenes.id[s], pool.scenes.log[s], pool.scenes.timestamp[s]),
                region,
                b,
                p.est_cost,
                p.score,
            )
            .with_scene_key(pool.scene_key(s))
        })
        .collect();
    Batch {
        batch_id: batch_id.into(),
        iteration,
        strategy: strategy.into(),
        model_version: pool.model_version().into(),
        grid: shape,
        rows,
    }
}

/// Writes the batch's files and its summary into `dir`, as one unit (nothing is overwritten).
pub fn write_batch(batch: &Batch, dir: &Path, summary: &Summary) -> Result<BatchFiles, OutputError> {
    write_batch_at(batch, &Location::Local(dir.to_owned()), summary)
}

/// [`write_batch`] into a local directory or an object store prefix (the same three files,
/// the summary last: `tessera_store::tables::batches_remote`).
pub fn write_batch_at(batch: &Batch, out: &Location, summary: &Summary) -> Result<BatchFiles, OutputError> {
    let mut json = serde_json::to_vec_pretty(summary).expect("a summary serialises");
    json.push(b'\n');
    let written = match out {
        Location::Local(dir) => batch.write(dir, &json),
        Location::Remote(remote) => batch.write_remote(remote, &json),
    };
    written.map_err(|e| match e {
        StoreError::Exists(p) => OutputError::Exists(p),
        e => OutputError::Store(e),
    })
}

/// Estimated actors of a selection, by class (each detection once).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActorsByClass {
    /// All classes.
    pub total: u64,
    /// By class name, every class of the pool's vocabulary (0 included); empty in summaries
    /// written before the class vocabulary, which had `vehicle`, `pedestrian` and `cyclist`
    /// fields beside `total` instead.
    #[serde(default)]
    pub by_class: std::collections::BTreeMap<String, u64>,
}

/// Pool size and exclusion, for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PoolStats {
    /// Scenes of the model version.
    pub scenes: u64,
    /// Scenes with an unlabeled region.
    pub eligible_scenes: u64,
    /// Regions (scenes × H·W).
    pub regions: u64,
    /// Detections.
    pub detections: u64,
}

/// What a batch spends and covers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Batch id.
    pub batch_id: String,
    /// Iteration.
    pub iteration: u32,
    /// Strategy name.
    pub strategy: String,
    /// Strategy parameters as configured.
    pub parameters: serde_json::Value,
    /// Model version.
    pub model_version: String,
    /// Grid shape.
    pub grid: String,
    /// Seed.
    pub seed: u64,
    /// Cost model of the estimate.
    pub cost_model: CostModel,
    /// Budget.
    pub budget: f64,
    /// Estimated spend (≤ budget): the model's estimate, the batch's `est_cost` summed.
    pub estimated_spend: f64,
    /// What the selection charged against its budget: the estimate plus the reserve's
    /// per-region overhead (`reserve.per_region_overhead`); ≤ `reserve.selection_budget`.
    /// 0 in summaries written before the reserve.
    #[serde(default)]
    pub charged_spend: f64,
    /// How the budget reserve set the selection budget (module `reserve`); absent in
    /// summaries written before it.
    #[serde(default)]
    pub reserve: Option<ReservePlan>,
    /// The probability, under the ledger's calibration, that the batch's true cost overshoots
    /// `budget` (whatever the reserve mode); `None` without a calibration (no history).
    #[serde(default)]
    pub overshoot_risk: Option<f64>,
    /// Budget left.
    pub remaining: f64,
    /// Scenes with at least one region in the batch.
    pub scenes_touched: u64,
    /// Of those, scenes no earlier batch had opened.
    pub scenes_new: u64,
    /// Regions in the batch.
    pub regions: u64,
    /// Estimated new actors (detections not returned before), by class.
    pub expected_actors: ActorsByClass,
    /// Sum of the rows' scores.
    pub total_score: f64,
    /// Candidates tried that did not fit.
    pub skipped: u64,
    /// The pool.
    pub pool: PoolStats,
    /// What the ledger excluded.
    pub exclusion: Exclusion,
    /// Everything the batch was determined by (an identical rerun compares them).
    pub inputs: BatchInputs,
    /// The dataset directories the batch was selected from, as given (`--data`, in order);
    /// empty in summaries written before several datasets could be combined.
    #[serde(default)]
    pub datasets: Vec<std::path::PathBuf>,
}

impl Summary {
    /// The summary of a selection made under `config` from `inputs`.
    pub fn new(
        pool: &Pool,
        sel: &Selection,
        batch: &Batch,
        config: &SelectConfig,
        exclusion: Exclusion,
        inputs: BatchInputs,
    ) -> Self {
        let (seed, cost_model, budget) = (config.seed, config.cost_model, config.budget.get());
        let parameters = inputs.strategy.clone();
        let mut cells: std::collections::BTreeMap<u32, Vec<u32>> = Default::default();
        for p in &sel.picks {
            cells.entry(p.scene).or_default().push(p.cell);
        }
        let mut per_class = vec![0u64; pool.classes().len()];
        let mut total = 0;
        let dets = pool.detections();
        let mut scenes_new = 0;
        for (&s, cs) in cells.iter_mut() {
            cs.sort_unstable();
            let s = s as usize;
            if !pool.is_opened(s) {
                scenes_new += 1;
            }
            for d in dets.of_scene(s) {
                if !pool.labeled().detection(d)
                    && dets.cells_of(d).iter().any(|c| cs.binary_search(c).is_ok())
                {
                    per_class[dets.class[d].index()] += 1;
                    total += 1;
                }
            }
        }
        let by_class = pool.classes().names().map(str::to_owned).zip(per_class).collect();
        let actors = ActorsByClass { total, by_class };
        let spend = sel.spend();
        Summary {
            batch_id: batch.batch_id.clone(),
            iteration: batch.iteration,
            strategy: batch.strategy.clone(),
            parameters,
            model_version: batch.model_version.clone(),
            grid: batch.grid.to_string(),
            seed,
            cost_model,
            budget,
            estimated_spend: spend,
            charged_spend: spend,
            reserve: None,
            overshoot_risk: None,
            remaining: budget - spend,
            scenes_touched: cells.len() as u64,
            scenes_new,
            regions: sel.picks.len() as u64,
            expected_actors: actors,
            total_score: sel.score(),
            skipped: sel.skipped,
            pool: PoolStats {
                scenes: pool.len() as u64,
                eligible_scenes: (0..pool.len()).filter(|&s| pool.is_eligible(s)).count() as u64,
                regions: (pool.len() * pool.hw()) as u64,
                detections: dets.class.len() as u64,
            },
            exclusion,
            inputs,
            datasets: pool.datasets().to_vec(),
        }
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "batch {} (iteration {}, strategy {}, model {})",
            self.batch_id, self.iteration, self.strategy, self.model_version
        )?;
        writeln!(f, "  parameters      {}", self.parameters)?;
        writeln!(
            f,
            "  budget          {:.2}   estimated spend {:.2}   remaining {:.2}",
            self.budget, self.estimated_spend, self.remaining
        )?;
        writeln!(
            f,
            "  regions         {} in {} scenes ({} new) on a {} grid",
            self.regions, self.scenes_touched, self.scenes_new, self.grid
        )?;
        if let Some(r) = &self.reserve {
            let risk = match self.overshoot_risk {
                Some(p) => format!("{:.1} %", 100.0 * p),
                None => "unknown (no history)".into(),
            };
            let how = match r.basis {
                Basis::Off => "off".to_owned(),
                Basis::Pilot => {
                    format!("pilot (too little history): {:.2} of {:.2}", r.selection_budget, r.budget)
                }
                Basis::Calibrated => format!(
                    "calibrated at {:.4}: {:.2} of {:.2}, {:.4} per region",
                    r.batch_quantile, r.selection_budget, r.budget, r.per_region_overhead
                ),
            };
            writeln!(
                f,
                "  reserve         {how}; charged {:.2}; risk of overshooting {risk}",
                self.charged_spend
            )?;
        }
        let a = &self.expected_actors;
        let by: Vec<String> = a.by_class.iter().map(|(c, n)| format!("{c} {n}")).collect();
        writeln!(f, "  expected actors {} ({})", a.total, by.join(", "))?;
        writeln!(
            f,
            "  total score     {:.4}   candidates skipped (over budget) {}",
            self.total_score, self.skipped
        )?;
        if self.datasets.len() > 1 {
            let names: Vec<String> = self.datasets.iter().map(|d| d.display().to_string()).collect();
            writeln!(f, "  datasets        {}", names.join(", "))?;
        }
        write!(
            f,
            "  pool            {} scenes ({} eligible), {} regions, {} detections; ledger excluded {} regions, {} scenes dropped out",
            self.pool.scenes,
            self.pool.eligible_scenes,
            self.pool.regions,
            self.pool.detections,
            self.exclusion.regions,
            self.exclusion.scenes_dropped
        )
    }
}
