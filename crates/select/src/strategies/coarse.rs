//! Coarse-grained selection: whole scenes by value (the paper's `Coarse-Grained` baseline).
//!
//! A scene is treated as one region: its score is the sum of its unlabeled regions' scores,
//! its cost the estimated cost of all its unlabeled regions together (each unlabeled
//! detection once, `per_region` per region handed out, `per_scene` if not opened before),
//! its value `score / max(cost, min_cost)`. Scenes are taken in value order (ties by scene
//! id) while they fit, skipping those that do not; scenes with score ≤ 0 are never taken.
//! Every unlabeled region of a taken scene becomes a batch row, in region order, with its
//! marginal cost (the first row carries `per_scene`). On a 1×1 grid this is exactly `fine`
//! with M = 0, or with `ranking = chunk-value`.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::ranked::Ranked;
use super::{
    SelectContext, Selection, Strategy, StrategyParams, cost_cells, require_scores, take_set, unlabeled_cells,
};
use crate::config::Criterion;
use crate::cost::Spend;
use crate::error::{SelectConfigError, StrategyError};
use crate::pool::{Needs, Pool};

/// Whole scenes by value, and its configuration (`"name": "coarse"`). See the
/// module docs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Coarse {
    /// Region score, summed over the scene.
    pub criterion: Criterion,
}

/// Score and estimated cost of taking every unlabeled region of scene `s`.
pub(crate) fn scene_totals(pool: &Pool, ctx: &SelectContext, scores: Option<&[f32]>, s: usize) -> (f64, f64) {
    let cm = &ctx.cost_model;
    let hw = pool.hw();
    let free = hw - pool.labeled().count(s) as usize;
    let mut cost = free as f64 * cm.per_region + if pool.is_opened(s) { 0.0 } else { cm.per_scene };
    let dets = pool.detections();
    for d in dets.of_scene(s) {
        if !pool.labeled().detection(d) && !dets.cells_of(d).is_empty() {
            cost += cm.actor_cost(dets.class[d]);
        }
    }
    let score = scores
        .map_or(0.0, |sc| (0..hw).filter(|&c| !pool.is_labeled(s, c)).map(|c| sc[s * hw + c] as f64).sum());
    (score, cost)
}

/// Walks whole scenes best first by `(value desc, scene asc)`; used by coarse and learnloss.
pub(crate) fn whole_scenes_by_value(pool: &Pool, ctx: &SelectContext, scores: &[f32]) -> Selection {
    let cm = &ctx.cost_model;
    let hw = pool.hw();
    let keys: Vec<(f64, u32, f64, f64)> = (0..pool.len() as u32)
        .into_par_iter()
        .filter(|&s| pool.is_eligible(s as usize))
        .map(|s| {
            let (score, cost) = scene_totals(pool, ctx, Some(scores), s as usize);
            (cm.value(score, cost), s, score, cost)
        })
        .collect();
    let ranked = Ranked::new(keys, 1024, |a: &(f64, u32, f64, f64), b: &(f64, u32, f64, f64)| {
        b.0.total_cmp(&a.0).then(a.1.cmp(&b.1))
    });
    let mut sel = Selection::default();
    let mut spend = Spend::new(ctx.budget.get());
    let slack = 1e-9 * spend.budget.abs().max(1.0);
    for (_, s, score, cost) in ranked {
        if score <= 0.0 {
            continue;
        }
        if spend.spent + cost > spend.budget + slack {
            sel.skipped += 1;
            continue;
        }
        let s = s as usize;
        let cells = unlabeled_cells(pool, s);
        let costs = cost_cells(pool, cm, s, &cells);
        take_set(&mut sel, &mut spend, s, &cells, &costs, |c| scores[s * hw + c as usize] as f64);
    }
    sel
}

impl Strategy for Coarse {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn needs(&self) -> Needs {
        Needs { scores: Some(self.criterion), embeddings: false }
    }

    fn validate(&self) -> Result<(), SelectConfigError> {
        self.criterion.validate()
    }

    fn set_params(&mut self, params: &StrategyParams) {
        self.criterion = params.criterion.unwrap_or(self.criterion);
    }

    fn select(&self, pool: &Pool, ctx: &SelectContext) -> Result<Selection, StrategyError> {
        let scores = require_scores(pool, Self::NAME, self.criterion)?;
        Ok(whole_scenes_by_value(pool, ctx, scores))
    }
}
