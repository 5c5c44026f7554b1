//! LearnLoss (Yoo & Kweon 2019, the paper's baseline): the model's predicted loss as the
//! score.
//!
//! Scene level (default, as in the paper): whole scenes valued by their summed predicted
//! loss over cost, exactly like [`Coarse`](super::Coarse) with the predicted-loss column.
//! Region level: the [`Fine`] greedy with the predicted-loss column and the
//! given M. Region predicted loss sums the detections touching the region, so a straddling
//! detection contributes to each region it touches (as the entropies do).

use super::coarse::whole_scenes_by_value;
use super::{Fine, SelectContext, Selection, Strategy, require_scores};
use crate::config::{Criterion, Level, SceneRanking};
use crate::error::StrategyError;
use crate::pool::{Needs, Pool};

/// Predicted loss as the score. See the [module docs](self).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LearnLoss {
    /// Scene or region level.
    pub level: Level,
    /// Sparsity regularizer at region level.
    pub m: u32,
}

impl Strategy for LearnLoss {
    fn name(&self) -> &'static str {
        "learnloss"
    }

    fn needs(&self) -> Needs {
        Needs { scores: Some(Criterion::PredictedLoss), embeddings: false }
    }

    fn select(&self, pool: &Pool, ctx: &SelectContext) -> Result<Selection, StrategyError> {
        let scores = require_scores(pool, "learnloss", Criterion::PredictedLoss)?;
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
