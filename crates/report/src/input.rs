//! What a report is drawn from, as plain data: the loading edge ([`crate::load`]) fills it,
//! the figures ([`crate::stats`]) only read it, so tests build it by hand.

use std::collections::BTreeMap;

use tessera_core::Grid;
use tessera_store::LabelRow;
use tessera_store::tables::ledger::LedgerEntry;

/// One strategy's ledger: what it asked for, what came back, and its budgets.
#[derive(Debug, Clone, PartialEq)]
pub struct StrategyInput {
    /// Strategy name (the ledger rows' `strategy`; the directory's name when they disagree).
    pub name: String,
    /// Every ledger row (one per labeled region).
    pub entries: Vec<LedgerEntry>,
    /// Every returned label (an actor touching two requested regions appears twice).
    pub labels: Vec<LabelRow>,
    /// The budget of each iteration, from the batch summaries beside the ledger (empty when
    /// there are none).
    pub budgets: BTreeMap<u32, f64>,
    /// The class vocabulary the labels' classes are ids of (the dataset's).
    pub classes: tessera_core::ClassVocabulary,
}

/// One detection of the pool (`detections` table), as much as the report needs.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionRow {
    /// Detection id within its scene.
    pub det_id: u32,
    /// Class name.
    pub class: String,
    /// Detector confidence.
    pub score: f32,
    /// Box.
    pub bbox: tessera_core::RotatedBox,
    /// H_P of its mixture weights (nat).
    pub pred_entropy: f32,
    /// Row-major indices of every region its box touches.
    pub cells: Vec<u32>,
}

/// One scene of the pool.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneInput {
    /// Its extent and region grid.
    pub grid: Grid,
    /// Every region's score (H_P summed over the detections touching it), row-major.
    pub scores: Vec<f32>,
    /// Its detections.
    pub detections: Vec<DetectionRow>,
}

/// One row of an experiment's `results.parquet` (one trained model), the columns the report
/// draws.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentRow {
    /// `active` or `density`.
    pub experiment: String,
    /// Method key.
    pub method: String,
    /// Seed.
    pub seed: u64,
    /// Iteration (0: the initial set).
    pub iteration: u32,
    /// Labeled actors so far.
    pub labeled_actors: u64,
    /// Every float column by name (`mean_ade`, `moving_mean_ade`, `left_mean_ade`, …).
    pub values: BTreeMap<String, f64>,
}

/// Everything one report shows.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportInput {
    /// One entry per `--ledger`, in the order given.
    pub strategies: Vec<StrategyInput>,
    /// The pool, by scene id.
    pub scenes: BTreeMap<u64, SceneInput>,
    /// Ground truth of the scenes the views draw, by scene id (`None`: no ground truth was
    /// given; the views then draw what the batches returned).
    pub truth: Option<BTreeMap<u64, Vec<LabelRow>>>,
    /// The street maps of the scenes the views draw (`None`: no map was given; the views
    /// then draw no streets).
    pub maps: Option<tessera_store::tables::SceneMaps>,
    /// The experiment's results, when given.
    pub experiment: Option<Vec<ExperimentRow>>,
    /// The dataset's class vocabulary (the ground truth's classes are ids of it).
    pub classes: tessera_core::ClassVocabulary,
}
