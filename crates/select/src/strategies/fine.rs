//! The paper's fine-grained, cost-aware greedy with the sparsity regularizer M (§3.2, eq. 8).
//!
//! **M = 0** (unconstrained): pure greedy on region value across all scenes: repeatedly the
//! region of highest current `score / max(marginal cost, min_cost)` that fits the budget
//! (a lazy max-heap loaded in value bands found by a radix histogram, so the regions are
//! never sorted; see the crate's `strategies/greedy.rs`).
//!
//! **M > 0**: scenes are taken one at a time, each with its *M-chunk*:
//!
//! 1. Rank the scenes that still have an unlabeled region: by scene score (the paper's
//!    "highest scoring scene": the sum of its unlabeled region scores, [`SceneRanking::Score`])
//!    or by the value of the M-chunk ([`SceneRanking::ChunkValue`]); ties by scene id.
//! 2. A scene's M-chunk: starting from nothing, repeatedly add the scene's region of highest
//!    marginal value (recomputed after every addition: a detection counted by one region
//!    makes its neighbours cheaper; ties by region index) until the chunk covers at least
//!    `min(M, U)` new estimated actors, where `U` is the number of the scene's detections
//!    that were not returned before and touch some region. (A scene with fewer than M
//!    unlabeled actors may thus be selected, with all of them; a scene with none gets a
//!    one-region chunk.) Candidates are the regions with a positive score or with a new
//!    actor; a chunk has at least one region.
//! 3. Walk the scenes in rank order: a chunk whose score is ≤ 0 is skipped; a chunk that
//!    fits the remaining budget is taken whole; one that does not fit is skipped and the walk
//!    continues with the next scene, until every scene was tried.
//! 4. **Fill** (option, default on): with what is left, run the region greedy over the
//!    scenes this batch opened (they meet M already, so any further region keeps the
//!    constraint).
//!
//! Scenes are independent, so every scene's chunk is computed once in parallel; the walk only
//! recomputes the chunks it takes. The scene ranking is consumed through a partial sort.

use std::collections::HashMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tessera_core::CostModel;

use super::greedy::RegionGreedy;
use super::ranked::Ranked;
use super::{
    Missing, Pick, Resolve, SelectContext, Selection, Strategy, StrategyParams, loaded_scores, require_scores,
};
use crate::config::{Criterion, SceneRanking};
use crate::cost::{SceneCoster, Spend, overhead};
use crate::error::{SelectConfigError, StrategyError};
use crate::pool::{Needs, Pool};

/// The fine-grained strategy, and its configuration (`"name": "fine"`). See the
/// module docs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Fine {
    /// Region score.
    pub criterion: Criterion,
    /// Sparsity regularizer: minimum new estimated actors per selected scene (0 = none).
    pub m: u32,
    /// Scene order for `m > 0`.
    pub ranking: SceneRanking,
    /// After every scene was tried, spend what is left on more regions of the scenes this
    /// batch opened (they meet M already).
    pub fill: bool,
}

impl Default for Fine {
    fn default() -> Self {
        Self { criterion: Criterion::Prediction, m: 5, ranking: SceneRanking::Score, fill: true }
    }
}

/// A scene's M-chunk: its cells in selection order with their marginal costs.
#[derive(Debug, Clone, Default)]
pub(crate) struct Chunk {
    pub cells: Vec<u32>,
    pub costs: Vec<f64>,
    pub score: f64,
}

/// Scratch buffers of chunk building (one per thread).
#[derive(Default)]
pub(crate) struct Scratch {
    cost: Vec<f64>,
    uncounted: Vec<u32>,
    affected: Vec<u32>,
    dynamic: Vec<u32>,
}

/// The best "static" cell: unlabeled, unselected, touched by no detection, positive score
/// (highest score, then lowest index). Static cells all cost the same overhead, so their
/// order by value is their order by score.
fn best_static(
    coster: &SceneCoster,
    pool: &Pool,
    scores: &[f32],
    has_dets: impl Fn(usize) -> bool,
) -> Option<u32> {
    let s = coster.scene();
    let mut best: Option<(f32, u32)> = None;
    for (c, &sc) in scores.iter().enumerate() {
        if sc > 0.0
            && best.is_none_or(|(b, _)| sc > b)
            && !has_dets(c)
            && !pool.is_labeled(s, c)
            && !coster.is_selected(c as u32)
        {
            best = Some((sc, c as u32));
        }
    }
    best.map(|(_, c)| c)
}

/// Builds the M-chunk of the coster's scene (see the module docs), leaving it selected in
/// the coster.
///
/// Only the cells touched by a detection change value as the chunk grows; they are
/// evaluated at every step, together with the best static cell (recomputed only when it is
/// taken), instead of scanning all H·W cells per step.
pub(crate) fn build_chunk(
    coster: &mut SceneCoster,
    pool: &Pool,
    cm: &CostModel,
    scores: &[f32],
    m: u32,
    scratch: &mut Scratch,
) -> Chunk {
    let hw = coster.hw() as usize;
    let s = coster.scene();
    let target = m.min(coster.unlabeled_actors());
    scratch.cost.resize(hw, 0.0);
    scratch.uncounted.resize(hw, 0);
    coster.actor_costs_into(&mut scratch.cost);
    coster.uncounted_into(&mut scratch.uncounted);
    scratch.dynamic.clear();
    scratch.dynamic.extend(coster.touched_cells());
    scratch.dynamic.retain(|&c| !pool.is_labeled(s, c as usize));
    let touched = |c: usize, dynamic: &[u32]| dynamic.binary_search(&(c as u32)).is_ok();
    let mut stat = best_static(coster, pool, scores, |c| touched(c, &scratch.dynamic));
    let mut chunk = Chunk::default();
    while chunk.cells.is_empty() || coster.new_actors() < target {
        let ov = overhead(cm, coster.opened());
        let mut best: Option<(f64, u32)> = None;
        let candidates = scratch.dynamic.iter().copied().chain(stat);
        for c in candidates {
            let cu = c as usize;
            let sc = scores[cu];
            if (sc <= 0.0 && scratch.uncounted[cu] == 0) || coster.is_selected(c) {
                continue;
            }
            let v = cm.value(sc as f64, ov + scratch.cost[cu]);
            if best.is_none_or(|(bv, bc)| v > bv || (v == bv && c < bc)) {
                best = Some((v, c));
            }
        }
        let Some((_, c)) = best else { break };
        scratch.affected.clear();
        let marginal = coster.select(cm, c, |a| scratch.affected.push(a));
        for &a in &scratch.affected {
            scratch.cost[a as usize] = coster.actor_cost(a);
            scratch.uncounted[a as usize] = coster.uncounted(a);
        }
        if stat == Some(c) {
            stat = best_static(coster, pool, scores, |c| touched(c, &scratch.dynamic));
        }
        chunk.cells.push(c);
        chunk.costs.push(marginal);
        chunk.score += scores[c as usize] as f64;
    }
    chunk
}

/// A scene's place in the walk.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SceneKey {
    /// The scene's walk index.
    pub scene: u32,
    pub key: f64,
    pub chunk: ChunkPlan,
}

/// What the walk knows of a scene's chunk before it builds it.
#[derive(Debug, Clone, Copy)]
pub(crate) enum ChunkPlan {
    /// Built up front (the `ChunkValue` ranking needs it): its cost, score and length.
    Built { cost: f64, score: f64, len: u32 },
    /// Not built yet (`Score` ranking, see [`Fine::keys`]): no chunk of the scene costs less
    /// than this (see [`chunk_cost_floor`]).
    Floor(f64),
    /// The `Score` ranking's plan with the chunk's cost known too (the streaming path builds
    /// every chunk in its per-scene pass): the walk decides as with [`ChunkPlan::Floor`] — the
    /// floor first, then the cost it would have built — without the scene's data.
    Known { floor: f64, cost: f64 },
}

/// How [`Fine::scene_key`] plans a scene's chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Plan {
    /// [`ChunkPlan::Floor`].
    Floor,
    /// [`ChunkPlan::Built`].
    Built,
    /// [`ChunkPlan::Known`].
    Known,
}

/// What the walk over the chunks leaves for the fill: the selection so far, the spend, and
/// the state of every scene it opened (by walk index).
pub(crate) struct Walked {
    pub sel: Selection,
    pub spend: Spend,
    pub states: HashMap<u32, SceneCoster>,
    pub opened: Vec<u32>,
}

/// A lower bound of the cost of scene `s`'s M-chunk, without building it: the chunk opens
/// the scene (or adds a region to an opened one) and covers at least `min(M, U)` new actors
/// (`U`: the scene's detections not returned before that touch some region), each costing
/// at least the cheapest class. (An unreturned detection touches no labeled region, so its
/// cells stay candidates until it is covered: `build_chunk` always reaches `min(M, U)`.)
/// Shaded by a relative 1e-12 so that rounding in the chunk's own sum cannot put it above.
fn chunk_cost_floor(pool: &Pool, cm: &CostModel, s: usize, m: u32) -> f64 {
    let dets = pool.detections();
    let unlabeled =
        dets.of_scene(s).filter(|&d| !pool.labeled().detection(d) && !dets.cells_of(d).is_empty()).count()
            as u32;
    let cheapest = pool.classes().ids().map(|c| cm.actor_cost(c)).fold(f64::INFINITY, f64::min);
    let floor = overhead(cm, pool.is_opened(s)) + m.min(unlabeled) as f64 * cheapest;
    floor * (1.0 - 1e-12)
}

impl Fine {
    fn unconstrained(&self, pool: &Pool, ctx: &SelectContext, scores: &[f32]) -> Selection {
        let mut sel = Selection::default();
        let mut spend = Spend::new(ctx.budget.get());
        let scope: Vec<u32> = (0..pool.len() as u32).collect();
        let mut greedy = RegionGreedy { pool, cm: &ctx.cost_model, scores, states: HashMap::new() };
        greedy.run(&scope, &mut spend, &mut sel);
        sel
    }

    /// Every eligible scene's key. With the `Score` ranking and no negative score, chunks are
    /// not built here: the key is the scene's score, a scene with key 0 has no chunk worth
    /// taking (its chunk's score is 0), and the walk builds only the chunks it may take —
    /// the others are skipped on their cost floor exactly where their chunk's cost would
    /// have skipped them. (At paper scale this built ~100,000 chunks for ~4,000 taken.)
    fn keys(&self, pool: &Pool, cm: &CostModel, scores: &[f32], lazy: bool) -> Vec<SceneKey> {
        let eligible: Vec<u32> = (0..pool.len() as u32).filter(|&s| pool.is_eligible(s as usize)).collect();
        let plan = if lazy { Plan::Floor } else { Plan::Built };
        eligible
            .par_iter()
            .map_init(Scratch::default, |scratch, &s| {
                self.scene_key(pool, cm, scores, s as usize, plan, scratch)
            })
            .collect()
    }

    /// The key of scene `s` (walk index `s`; the streaming path renumbers it).
    pub(crate) fn scene_key(
        &self,
        pool: &Pool,
        cm: &CostModel,
        scores: &[f32],
        s: usize,
        plan: Plan,
        scratch: &mut Scratch,
    ) -> SceneKey {
        let hw = pool.hw();
        let sc = &scores[s * hw..(s + 1) * hw];
        let scene_score = || match pool.is_opened(s) {
            false => sc.iter().map(|&x| x as f64).sum::<f64>(),
            true => (0..hw).filter(|&c| !pool.is_labeled(s, c)).map(|c| sc[c] as f64).sum::<f64>(),
        };
        if plan == Plan::Floor {
            let chunk = ChunkPlan::Floor(chunk_cost_floor(pool, cm, s, self.m));
            return SceneKey { scene: s as u32, key: scene_score(), chunk };
        }
        let mut coster = SceneCoster::new(pool, cm, s);
        let chunk = build_chunk(&mut coster, pool, cm, sc, self.m, scratch);
        let (cost, score) = (chunk.costs.iter().sum::<f64>(), chunk.score);
        if plan == Plan::Known {
            let floor = chunk_cost_floor(pool, cm, s, self.m);
            return SceneKey { scene: s as u32, key: scene_score(), chunk: ChunkPlan::Known { floor, cost } };
        }
        let key = match self.ranking {
            SceneRanking::Score => scene_score(),
            SceneRanking::ChunkValue => cm.value(score, cost),
        };
        SceneKey {
            scene: s as u32,
            key,
            chunk: ChunkPlan::Built { cost, score, len: chunk.cells.len() as u32 },
        }
    }
}

impl Strategy for Fine {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn needs(&self) -> Needs {
        Needs { scores: Some(self.criterion), embeddings: false }
    }

    fn region_level(&self) -> bool {
        true
    }

    fn validate(&self) -> Result<(), SelectConfigError> {
        self.criterion.validate()
    }

    fn set_params(&mut self, params: &StrategyParams) {
        self.criterion = params.criterion.unwrap_or(self.criterion);
        self.m = params.m.unwrap_or(self.m);
        self.ranking = params.ranking.unwrap_or(self.ranking);
    }

    fn select(&self, pool: &Pool, ctx: &SelectContext) -> Result<Selection, StrategyError> {
        let scores = require_scores(pool, Self::NAME, self.criterion)?;
        if self.m == 0 {
            return Ok(self.unconstrained(pool, ctx, scores));
        }
        let lazy = self.ranking == SceneRanking::Score && scores.par_iter().all(|&x| x >= 0.0);
        Ok(self.walk(pool, ctx, scores, lazy))
    }
}

impl Fine {
    /// Steps 1–4 of the module docs for `m > 0`; `lazy` builds chunks only in the walk (see
    /// [`Fine::keys`]), with the same result.
    fn walk(&self, pool: &Pool, ctx: &SelectContext, scores: &[f32], lazy: bool) -> Selection {
        let mut keys = self.keys(pool, &ctx.cost_model, scores, lazy);
        let walked = self.walk_chunks(&mut keys, pool, ctx).expect("an in-memory pool holds every scene");
        self.fill(pool, ctx, scores, walked)
    }

    /// Steps 1–3 over precomputed keys, opening scenes through `src`. The scene states are
    /// those of the pools `src` resolved the scenes in.
    pub(crate) fn walk_chunks(
        &self,
        keys: &mut [SceneKey],
        src: &impl Resolve,
        ctx: &SelectContext,
    ) -> Result<Walked, Missing> {
        let cm = &ctx.cost_model;
        let first_block = 1024;
        let ranked = Ranked::new(keys, first_block, |a: &SceneKey, b: &SceneKey| {
            b.key.total_cmp(&a.key).then(a.scene.cmp(&b.scene))
        });
        let mut sel = Selection::default();
        let mut spend = Spend::new(ctx.budget.get());
        let mut states = HashMap::new();
        let mut opened = Vec::new();
        let mut scratch = Scratch::default();
        let slack = 1e-9 * spend.budget.abs().max(1.0);
        for k in ranked {
            let (worthless, cost) = match k.chunk {
                ChunkPlan::Built { cost, score, len } => (len == 0 || score <= 0.0, cost),
                ChunkPlan::Floor(floor) | ChunkPlan::Known { floor, .. } => (k.key <= 0.0, floor),
            };
            if worthless {
                continue;
            }
            if spend.spent + cost > spend.budget + slack {
                sel.skipped += 1;
                continue;
            }
            // The cost the walk would build next, when known: skip where it would skip.
            let known = match k.chunk {
                ChunkPlan::Built { cost, .. } | ChunkPlan::Known { cost, .. } => Some(cost),
                ChunkPlan::Floor(_) => None,
            };
            if known.is_some_and(|cost| spend.spent + cost > spend.budget + slack) {
                sel.skipped += 1;
                continue;
            }
            let Some((pool, i)) = src.resolve(k.scene) else {
                src.miss(k.scene)?;
                let cost = known.unwrap_or(cost);
                if spend.spent + cost <= spend.budget {
                    spend.spent += cost;
                }
                continue;
            };
            let hw = pool.hw();
            let scores = &loaded_scores(pool)[i * hw..(i + 1) * hw];
            let mut coster = SceneCoster::new(pool, cm, i);
            let chunk = build_chunk(&mut coster, pool, cm, scores, self.m, &mut scratch);
            // Only a floor was checked above: skip where the chunk's cost, known up front,
            // would have skipped it (a chunk built up front is the same chunk, and passes).
            if spend.spent + chunk.costs.iter().sum::<f64>() > spend.budget + slack {
                sel.skipped += 1;
                continue;
            }
            match spend.try_spend(chunk.costs.iter().copied()) {
                Some(total) => {
                    spend.spent = total;
                    for (&cell, &est_cost) in chunk.cells.iter().zip(&chunk.costs) {
                        let score = scores[cell as usize] as f64;
                        sel.picks.push(Pick { scene: k.scene, cell, est_cost, score });
                    }
                    states.insert(k.scene, coster);
                    opened.push(k.scene);
                }
                None => sel.skipped += 1,
            }
        }
        Ok(Walked { sel, spend, states, opened })
    }

    /// Step 4 on `pool`, whose indices the walk's were (`scores`: its region scores).
    pub(crate) fn fill(&self, pool: &Pool, ctx: &SelectContext, scores: &[f32], walked: Walked) -> Selection {
        let Walked { mut sel, mut spend, states, mut opened } = walked;
        if self.fill && !opened.is_empty() {
            opened.sort_unstable();
            let mut greedy = RegionGreedy { pool, cm: &ctx.cost_model, scores, states };
            greedy.run(&opened, &mut spend, &mut sel);
        }
        sel
    }
}

#[cfg(test)]
#[path = "fine_tests.rs"]
mod tests;
