//! LearnLoss (Yoo & Kweon 2019, the paper's baseline): the model's predicted loss as the
//! score.
//!
//! Scene level (default, as in the paper): whole scenes valued by their summed predicted
//! loss over cost, exactly like [`Coarse`](super::Coarse) with the predicted-loss column.
//! Region level: the [`Fine`] greedy with the predicted-loss column and the
//! given M. Region predicted loss sums the detections touching the region, so a straddling
//! detection contributes to each region it touches (as the entropies do).

use serde::{Deserialize, Serialize};

use super::coarse::whole_scenes_by_value;
use super::{Fine, SelectContext, Selection, Strategy, StrategyParams, require_scores};
use crate::config::{Criterion, Level, SceneRanking};
use crate::error::StrategyError;
use crate::pool::{Needs, Pool};

/// Predicted loss as the score, and its configuration (`"name": "learnloss"`). See the
/// module docs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnLoss {
    /// Scene or region level.
    pub level: Level,
    /// Sparsity regularizer at region level.
    pub m: u32,
}

impl Default for LearnLoss {
    fn default() -> Self {
        Self { level: Level::Scene, m: 5 }
    }
}

impl Strategy for LearnLoss {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn needs(&self) -> Needs {
        Needs { scores: Some(Criterion::PredictedLoss), embeddings: false }
    }

    // `region_level` stays `false` at either level: `tessera loop` labels LearnLoss's initial
    // set as whole scenes, as it always has (issue 14 kept that; region level may deserve
    // partial scenes).

    fn set_params(&mut self, params: &StrategyParams) {
        self.level = params.level.unwrap_or(self.level);
        self.m = params.m.unwrap_or(self.m);
    }

    fn select(&self, pool: &Pool, ctx: &SelectContext) -> Result<Selection, StrategyError> {
        let scores = require_scores(pool, Self::NAME, Criterion::PredictedLoss)?;
        match self.level {
            Level::Scene => Ok(whole_scenes_by_value(pool, ctx, scores)),
            Level::Region => {
                let fine = Fine {
                    criterion: Criterion::PredictedLoss,
                    m: self.m,
                    ranking: SceneRanking::Score,
                    fill: true,
                };
                fine.select(pool, ctx)
            }
        }
    }
}
