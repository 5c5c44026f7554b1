//! Random baselines: `random-scenes` (whole scenes) and `random-regions` (density r).
//!
//! Both draw one seeded random order of the scenes that still have an unlabeled region
//! (a uniform shuffle, stream `"random-scenes"` of the seed) and walk it, taking each scene's
//! set if it fits the budget and skipping it otherwise, until every scene was tried — so both
//! spend the same budget, and what is left is less than the cost of any scene skipped.
//! `random-scenes` takes every unlabeled region of a scene; `random-regions` takes a uniform
//! random `k = max(1, round(r · U))` of its `U` unlabeled regions (stream `"random-regions"`
//! keyed by the scene id, so a scene's sample does not depend on the walk). With `r = 1`
//! the two are identical. Rows are in region order within a scene and carry score 0.

use serde::{Deserialize, Serialize};

use super::coarse::scene_totals;
use super::{
    Missing, Resolve, SelectContext, Selection, Strategy, StrategyParams, cost_cells, take_set,
    unlabeled_cells,
};
use crate::cost::Spend;
use crate::error::{SelectConfigError, StrategyError};
use crate::pool::Pool;
use crate::rng::Rng;

/// Random whole scenes, and its configuration (`"name": "random-scenes"`, no parameters).
/// See the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RandomScenes;

/// Random scenes, a random fraction `density` of each, and its configuration
/// (`"name": "random-regions"`). See the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomRegions {
    /// Fraction `r` of each scene's unlabeled regions, in `(0, 1]`.
    pub density: f64,
}

impl Default for RandomRegions {
    fn default() -> Self {
        Self { density: 0.25 }
    }
}

/// Regions drawn from a scene with `unlabeled` free regions at density `r`.
pub fn regions_at_density(unlabeled: usize, r: f64) -> usize {
    ((r * unlabeled as f64).round() as usize).clamp(1, unlabeled.max(1))
}

/// The eligible scenes in the walk's random order (walk indices `0..eligible.len()` map to
/// the scenes in `eligible`, ascending scene ids).
pub(crate) fn random_order(seed: u64, eligible: Vec<u32>) -> Vec<u32> {
    let mut order = eligible;
    let n = order.len();
    Rng::new(seed, "random-scenes", 0).partial_shuffle(&mut order, n);
    order
}

/// The regions of scene `s` the walk would take at `density`, ascending.
pub(crate) fn random_cells(pool: &Pool, ctx: &SelectContext, density: f64, s: usize) -> Vec<u32> {
    let mut cells = unlabeled_cells(pool, s);
    if density < 1.0 {
        let k = regions_at_density(cells.len(), density);
        Rng::new(ctx.seed, "random-regions", pool.scenes.id[s]).partial_shuffle(&mut cells, k);
        cells.truncate(k);
        cells.sort_unstable();
    }
    cells
}

/// What the random walk knows of a scene without its data: at density 1 the cost of the whole
/// scene (the walk's pre-check, exactly); below, the sum of its set's marginal costs and their
/// number (so that a set that cannot fit is known without its costs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SetCost {
    /// The cost.
    pub cost: f64,
    /// Marginal costs summed into it.
    pub terms: u32,
}

/// The [`SetCost`] of scene `s`.
pub(crate) fn set_cost(pool: &Pool, ctx: &SelectContext, density: f64, s: usize) -> SetCost {
    if density >= 1.0 {
        return SetCost { cost: scene_totals(pool, ctx, None, s).1, terms: 0 };
    }
    let cells = random_cells(pool, ctx, density, s);
    let costs = cost_cells(pool, &ctx.cost_model, s, &cells);
    SetCost { cost: costs.iter().sum(), terms: costs.len() as u32 }
}

fn walk(pool: &Pool, ctx: &SelectContext, density: f64) -> Selection {
    let eligible: Vec<u32> = (0..pool.len() as u32).filter(|&s| pool.is_eligible(s as usize)).collect();
    let order = random_order(ctx.seed, eligible);
    let cost = |s: u32| set_cost(pool, ctx, density, s as usize);
    walk_random(&order, pool, ctx, density, cost).expect("an in-memory pool holds every scene")
}

/// The random walk over `order` (walk indices), opening scenes through `src`; `cost` is
/// asked only for scenes `src` does not hold and, at density 1, for the pre-check.
pub(crate) fn walk_random(
    order: &[u32],
    src: &impl Resolve,
    ctx: &SelectContext,
    density: f64,
    cost: impl Fn(u32) -> SetCost,
) -> Result<Selection, Missing> {
    let cm = &ctx.cost_model;
    let mut sel = Selection::default();
    let mut spend = Spend::new(ctx.budget.get());
    let slack = 1e-9 * spend.budget.abs().max(1.0);
    for &s in order {
        let whole = density >= 1.0;
        if whole && spend.spent + cost(s).cost > spend.budget + slack {
            sel.skipped += 1;
            continue;
        }
        let Some((pool, i)) = src.resolve(s) else {
            let c = cost(s);
            // Summed in another order than the walk's, so only a clear miss is decided here.
            let margin = 4.0 * (c.terms as f64 + 2.0) * f64::EPSILON;
            if !whole && (spend.spent + c.cost) * (1.0 - margin) > spend.budget {
                sel.skipped += 1;
                continue;
            }
            src.miss(s)?;
            if spend.spent + c.cost <= spend.budget {
                spend.spent += c.cost;
            }
            continue;
        };
        let cells = random_cells(pool, ctx, density, i);
        let costs = cost_cells(pool, cm, i, &cells);
        take_set(&mut sel, &mut spend, s as usize, &cells, &costs, |_| 0.0);
    }
    Ok(sel)
}

impl Strategy for RandomScenes {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn select(&self, pool: &Pool, ctx: &SelectContext) -> Result<Selection, StrategyError> {
        Ok(walk(pool, ctx, 1.0))
    }
}

impl Strategy for RandomRegions {
    fn name(&self) -> &'static str {
        Self::NAME
    }

    fn region_level(&self) -> bool {
        true
    }

    fn validate(&self) -> Result<(), SelectConfigError> {
        if !(self.density > 0.0 && self.density <= 1.0) {
            return Err(SelectConfigError::OutOfRange {
                name: "density",
                value: self.density,
                requirement: "in (0, 1]",
            });
        }
        Ok(())
    }

    fn set_params(&mut self, params: &StrategyParams) {
        self.density = params.density.unwrap_or(self.density);
    }

    fn select(&self, pool: &Pool, ctx: &SelectContext) -> Result<Selection, StrategyError> {
        Ok(walk(pool, ctx, self.density))
    }
}
