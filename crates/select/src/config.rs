//! What a selection job is asked to do: [`SelectConfig`] and the strategy parameters.
//!
//! Every struct refuses unknown fields, so a misspelt parameter in a configuration file is an
//! error rather than a silently ignored default. Example (JSON):
//!
//! ```json
//! { "data_dir": "/data/pool", "ledger_dir": "/data/ledger", "out_dir": "/data/batches",
//!   "budget": 20000, "seed": 7, "iteration": 1,
//!   "strategy": { "name": "fine", "criterion": "prediction", "m": 5 } }
//! ```

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use tessera_core::{Budget, CostModel};

use crate::error::ConfigError;

/// The region score `S(x_R)` of the fine and coarse strategies (paper §3.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Criterion {
    /// Prediction entropy `H_P` summed over the detections touching the region (eq. 11).
    #[default]
    Prediction,
    /// Detection entropy `H_D` summed over the anchors in the region (eq. 10).
    Detection,
    /// `w · prediction + (1 − w) · detection`, with `w` in `[0, 1]`.
    Mix(f64),
    /// The model's predicted loss summed over the detections touching the region (LearnLoss).
    PredictedLoss,
}

impl Criterion {
    /// Name used in summaries and batch ids.
    pub fn label(&self) -> String {
        match self {
            Criterion::Prediction => "prediction".into(),
            Criterion::Detection => "detection".into(),
            Criterion::Mix(w) => format!("mix({w})"),
            Criterion::PredictedLoss => "predicted-loss".into(),
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        if let Criterion::Mix(w) = *self
            && !(0.0..=1.0).contains(&w)
        {
            return Err(ConfigError::OutOfRange {
                name: "criterion.mix",
                value: w,
                requirement: "in [0, 1]",
            });
        }
        Ok(())
    }
}

/// How the fine strategy orders scenes (M > 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SceneRanking {
    /// The paper's: highest scene score first (sum of the scene's unlabeled region scores).
    #[default]
    Score,
    /// Highest value of the scene's M-chunk first (chunk score / chunk cost).
    ChunkValue,
}

/// At which level LearnLoss selects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Level {
    /// Whole scenes, valued like `coarse` (the paper's baseline).
    #[default]
    Scene,
    /// Regions, selected like `fine` with the given `m`.
    Region,
}

fn default_m() -> u32 {
    5
}
fn default_true() -> bool {
    true
}
fn default_density() -> f64 {
    0.25
}

/// A strategy and its parameters, tagged by `name`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "kebab-case", deny_unknown_fields)]
pub enum StrategyConfig {
    /// The paper's fine-grained greedy with the sparsity regularizer ([`Fine`](crate::Fine)).
    Fine {
        /// Region score.
        #[serde(default)]
        criterion: Criterion,
        /// Sparsity regularizer: minimum new estimated actors per selected scene (0 = none).
        #[serde(default = "default_m")]
        m: u32,
        /// Scene order for `m > 0`.
        #[serde(default)]
        ranking: SceneRanking,
        /// After every scene was tried, spend what is left on more regions of the scenes this
        /// batch opened (they meet M already).
        #[serde(default = "default_true")]
        fill: bool,
    },
    /// Whole scenes by value ([`Coarse`](crate::Coarse)).
    Coarse {
        /// Region score, summed over the scene.
        #[serde(default)]
        criterion: Criterion,
    },
    /// Random whole scenes ([`RandomScenes`](crate::RandomScenes)).
    RandomScenes,
    /// Random scenes, a random fraction of each ([`RandomRegions`](crate::RandomRegions)).
    RandomRegions {
        /// Fraction `r` of each scene's unlabeled regions, in `(0, 1]`.
        #[serde(default = "default_density")]
        density: f64,
    },
    /// Predicted loss as the score ([`LearnLoss`](crate::LearnLoss)).
    Learnloss {
        /// Scene or region level.
        #[serde(default)]
        level: Level,
        /// Sparsity regularizer at region level.
        #[serde(default = "default_m")]
        m: u32,
    },
    /// k-center greedy on scene embeddings ([`CoreSet`](crate::CoreSet)).
    Coreset,
}

impl Default for StrategyConfig {
    fn default() -> Self {
        StrategyConfig::Fine {
            criterion: Criterion::default(),
            m: default_m(),
            ranking: SceneRanking::default(),
            fill: true,
        }
    }
}

impl StrategyConfig {
    /// The strategy's name as written in batches and the ledger.
    pub fn name(&self) -> &'static str {
        match self {
            StrategyConfig::Fine { .. } => "fine",
            StrategyConfig::Coarse { .. } => "coarse",
            StrategyConfig::RandomScenes => "random-scenes",
            StrategyConfig::RandomRegions { .. } => "random-regions",
            StrategyConfig::Learnloss { .. } => "learnloss",
            StrategyConfig::Coreset => "coreset",
        }
    }

    /// The score column the strategy reads from the regions table, if any.
    pub fn criterion(&self) -> Option<Criterion> {
        match self {
            StrategyConfig::Fine { criterion, .. } | StrategyConfig::Coarse { criterion } => Some(*criterion),
            StrategyConfig::Learnloss { .. } => Some(Criterion::PredictedLoss),
            _ => None,
        }
    }

    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if let Some(c) = self.criterion() {
            c.validate()?;
        }
        if let StrategyConfig::RandomRegions { density } = *self
            && !(density > 0.0 && density <= 1.0)
        {
            return Err(ConfigError::OutOfRange {
                name: "density",
                value: density,
                requirement: "in (0, 1]",
            });
        }
        Ok(())
    }
}

/// A whole selection job, as the CLI (or a configuration file) gives it to [`run`](crate::run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectConfig {
    /// Dataset directory with `scenes/`, `regions/`, `detections/` hive partitions.
    pub data_dir: PathBuf,
    /// Ledger directory (`*.parquet` of the `ledger` table); absent or `None` = nothing labeled.
    #[serde(default)]
    pub ledger_dir: Option<PathBuf>,
    /// Where the batch files are written.
    pub out_dir: PathBuf,
    /// Model version to select over; `None` = the only one present.
    #[serde(default)]
    pub model_version: Option<String>,
    /// Budget in cost units. For a top-up (`--continue`), the budget still remaining.
    pub budget: Budget,
    /// Strategy and parameters.
    #[serde(default)]
    pub strategy: StrategyConfig,
    /// Seed of every random choice.
    #[serde(default)]
    pub seed: u64,
    /// Active-learning iteration the batch belongs to.
    #[serde(default)]
    pub iteration: u32,
    /// Batch id; `None` = derived from (strategy, iteration, seed, model version).
    #[serde(default)]
    pub batch_id: Option<String>,
    /// Cost model of the estimate.
    #[serde(default)]
    pub cost_model: CostModel,
}

impl SelectConfig {
    /// Checks the strategy parameters, the cost model and the batch id.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.strategy.validate()?;
        self.cost_model.validate()?;
        if let Some(id) = &self.batch_id {
            tessera_core::BatchId::new(id.as_str())?;
        }
        Ok(())
    }
}
