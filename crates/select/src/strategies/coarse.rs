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
    Missing, Resolve, SelectContext, Selection, Strategy, StrategyParams, cost_cells, loaded_scores,
    require_scores, take_set, unlabeled_cells,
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

/// A scene's place in the whole-scene walk: `(value, scene, score, cost)`.
pub(crate) type WholeKey = (f64, u32, f64, f64);

/// The whole-scene key of scene `s` (its walk index is set by the caller).
pub(crate) fn whole_scene_key(pool: &Pool, ctx: &SelectContext, scores: &[f32], s: usize) -> WholeKey {
    let (score, cost) = scene_totals(pool, ctx, Some(scores), s);
    (ctx.cost_model.value(score, cost), s as u32, score, cost)
}

/// Walks whole scenes best first by `(value desc, scene asc)`; used by coarse and learnloss.
pub(crate) fn whole_scenes_by_value(pool: &Pool, ctx: &SelectContext, scores: &[f32]) -> Selection {
    let mut keys: Vec<WholeKey> = (0..pool.len())
        .into_par_iter()
        .filter(|&s| pool.is_eligible(s))
        .map(|s| whole_scene_key(pool, ctx, scores, s))
        .collect();
    walk_whole_scenes(&mut keys, pool, ctx).expect("an in-memory pool holds every scene")
}

/// The walk of [`whole_scenes_by_value`] over precomputed keys, opening scenes through `src`.
pub(crate) fn walk_whole_scenes(
    keys: &mut [WholeKey],
    src: &impl Resolve,
    ctx: &SelectContext,
) -> Result<Selection, Missing> {
    let cm = &ctx.cost_model;
    let ranked =
        Ranked::new(keys, 1024, |a: &WholeKey, b: &WholeKey| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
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
        let Some((pool, i)) = src.resolve(s) else {
            src.miss(s)?;
            spend.spent += cost;
            continue;
        };
        let (scores, hw) = (loaded_scores(pool), pool.hw());
        let cells = unlabeled_cells(pool, i);
        let costs = cost_cells(pool, cm, i, &cells);
        take_set(&mut sel, &mut spend, s as usize, &cells, &costs, |c| scores[i * hw + c as usize] as f64);
    }
    Ok(sel)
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
