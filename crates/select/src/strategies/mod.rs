//! The selection strategies of the paper (§3 and §4's baselines), behind one trait.
//!
//! Every strategy is a [`Strategy`]: a pure function of the pool (with the ledger applied),
//! the budget, the cost model and the seed, returning the regions to label in selection
//! order with their marginal estimated cost. Common rules:
//!
//! * **Budget.** An item (a region, a scene's chunk, a whole scene) is taken only if the
//!   running spend plus its cost stays within the budget ([`Spend`]); an item that does not
//!   fit is skipped and the walk goes on with the next, until every candidate was tried. The
//!   estimate therefore never exceeds the budget, and what is left is smaller than the cost
//!   of every candidate skipped at the end.
//! * **Objective.** The value-driven strategies (fine, coarse, learnloss) never take an item
//!   whose score is ≤ 0: it cannot raise the objective and would only spend budget.
//! * **Ties** are broken by scene id ascending, then region index (`row · W + col`)
//!   ascending; scene order is the pool's index order, which is sorted by scene id.
//! * **Randomness** comes only from the seed (SplitMix64 streams keyed by purpose and
//!   scene id), so a strategy is deterministic for a seed.
//!
//! A strategy is defined once: its file holds its configuration struct (serde, unknown fields
//! refused, missing ones from its `Default`), which is the strategy itself ([`Strategy`]:
//! selection, the data it needs, the ranges it checks, the CLI parameters it takes), and one
//! line of `StrategyConfig`'s list (`config.rs`) gives it its name.

pub mod coarse;
pub mod coreset;
pub mod fine;
mod greedy;
pub mod learnloss;
pub mod random;
mod ranked;

pub use coarse::Coarse;
pub use coreset::{CoreSet, sq_dist};
pub use fine::Fine;
pub use learnloss::LearnLoss;
pub use random::{RandomRegions, RandomScenes};

use tessera_core::{Budget, CostModel};

use crate::config::{Criterion, Level, SceneRanking};
use crate::cost::{SceneCoster, Spend};
use crate::error::{SelectConfigError, StrategyError};
use crate::pool::{Needs, Pool};

/// What every strategy is given besides the pool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectContext {
    /// Budget to spend (for a top-up: what remains).
    pub budget: Budget,
    /// Cost model of the estimate.
    pub cost_model: CostModel,
    /// Seed of every random choice.
    pub seed: u64,
}

/// One region chosen for labeling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pick {
    /// Scene index in the pool.
    pub scene: u32,
    /// Row-major cell index.
    pub cell: u32,
    /// Marginal estimated cost when it was added.
    pub est_cost: f64,
    /// The strategy's score of the region (0 for the random strategies; the scene's distance
    /// to its nearest centre for Core-Set).
    pub score: f64,
}

/// A strategy's answer: the regions in selection order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Selection {
    /// The picks, in selection order.
    pub picks: Vec<Pick>,
    /// Candidates (scenes or chunks) that were tried and did not fit the budget.
    pub skipped: u64,
}

impl Selection {
    /// Estimated spend: the marginal costs summed in selection order.
    pub fn spend(&self) -> f64 {
        self.picks.iter().fold(0.0, |s, p| s + p.est_cost)
    }

    /// Total score.
    pub fn score(&self) -> f64 {
        self.picks.iter().map(|p| p.score).sum()
    }
}

/// A selection strategy: its configuration struct (serde, unknown fields refused, defaults
/// from `Default`), listed once in [`StrategyConfig`](crate::StrategyConfig). Only
/// [`select`](Strategy::select) and [`name`](Strategy::name) are required.
pub trait Strategy: Send + Sync {
    /// Chooses regions of `pool` within `ctx.budget`.
    fn select(&self, pool: &Pool, ctx: &SelectContext) -> Result<Selection, StrategyError>;

    /// The name written in batches and the ledger: the strategy's `NAME`, its tag in
    /// [`StrategyConfig`](crate::StrategyConfig).
    fn name(&self) -> &'static str;

    /// What the pool must be loaded with.
    fn needs(&self) -> Needs {
        Needs::default()
    }

    /// Whether the strategy selects parts of scenes rather than whole scenes (`tessera loop`
    /// labels the initial set X_L^(0) as partial scenes for those, the paper's setup).
    fn region_level(&self) -> bool {
        false
    }

    /// Checks every parameter's range.
    fn validate(&self) -> Result<(), SelectConfigError> {
        Ok(())
    }

    /// Takes the parameters of `params` the strategy has; ignores the others.
    fn set_params(&mut self, params: &StrategyParams) {
        let _ = params;
    }
}

/// Parameters set by name from outside a configuration file (the CLI's flags), shared by the
/// strategies that have them: each takes its own ([`Strategy::set_params`]) and ignores the
/// rest; `None` keeps the strategy's value.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StrategyParams {
    /// Region score (fine, coarse).
    pub criterion: Option<Criterion>,
    /// Sparsity regularizer M (fine, learnloss).
    pub m: Option<u32>,
    /// Scene order for `m > 0` (fine).
    pub ranking: Option<SceneRanking>,
    /// Fraction of each scene's regions (random-regions).
    pub density: Option<f64>,
    /// Scene or region level (learnloss).
    pub level: Option<Level>,
}

/// Where a walk finds the data of a scene it must open: the pool holding the scene and its
/// index there. An in-memory [`Pool`] holds every scene of the walk (walk index = pool index);
/// the streaming path's holds only the scenes it expects the walk to take, and tells the walk
/// what to do with any other ([`Resolve::miss`]).
pub(crate) trait Resolve {
    /// The pool holding walk scene `s`, and the scene's index there, if loaded.
    fn resolve(&self, s: u32) -> Option<(&Pool, usize)>;

    /// Walk scene `s` is needed but not loaded: `Err` stops the walk; `Ok` lets it go on
    /// speculatively (it records `s` and charges the scene's summarised cost).
    fn miss(&self, s: u32) -> Result<(), Missing> {
        Err(Missing(s))
    }
}

impl Resolve for Pool {
    fn resolve(&self, s: u32) -> Option<(&Pool, usize)> {
        Some((self, s as usize))
    }
}

/// A walk needed the data of a scene its [`Resolve`] does not hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Missing(pub u32);

/// The region scores of a pool a value walk resolved a scene in (checked for the criterion
/// before the walk).
pub(crate) fn loaded_scores(pool: &Pool) -> &[f32] {
    pool.scores.as_deref().expect("a value walk's pools hold region scores")
}

/// The pool's region scores, which must have been loaded for `criterion`.
pub(crate) fn require_scores<'p>(
    pool: &'p Pool,
    strategy: &'static str,
    criterion: Criterion,
) -> Result<&'p [f32], StrategyError> {
    match (&pool.scores, pool.criterion) {
        (Some(s), Some(c)) if c == criterion => Ok(s),
        _ => Err(StrategyError::MissingData { strategy, what: "region scores of its criterion" }),
    }
}

/// Adds `cells` (ascending) of scene `s` to a fresh coster: their marginal costs in order.
pub(crate) fn cost_cells(pool: &Pool, cm: &CostModel, s: usize, cells: &[u32]) -> Vec<f64> {
    let mut coster = SceneCoster::new(pool, cm, s);
    cells.iter().map(|&c| coster.select(cm, c, |_| {})).collect()
}

/// The unlabeled cells of scene `s`, ascending.
pub(crate) fn unlabeled_cells(pool: &Pool, s: usize) -> Vec<u32> {
    (0..pool.hw() as u32).filter(|&c| !pool.is_labeled(s, c as usize)).collect()
}

/// Takes `cells` of scene `s` if their marginal costs fit: appends picks, returns whether.
pub(crate) fn take_set(
    sel: &mut Selection,
    spend: &mut Spend,
    s: usize,
    cells: &[u32],
    costs: &[f64],
    score: impl Fn(u32) -> f64,
) -> bool {
    match spend.try_spend(costs.iter().copied()) {
        Some(total) => {
            spend.spent = total;
            for (&cell, &est_cost) in cells.iter().zip(costs) {
                sel.picks.push(Pick { scene: s as u32, cell, est_cost, score: score(cell) });
            }
            true
        }
        None => {
            sel.skipped += 1;
            false
        }
    }
}

/// Checks a selection's invariants independently of the strategy: no region twice, none
/// labeled before, every scene's marginal costs summing to its set cost recomputed from the
/// detections, and the total within the budget.
pub fn verify(
    pool: &Pool,
    ctx: &SelectContext,
    strategy: &'static str,
    sel: &Selection,
) -> Result<(), StrategyError> {
    let fail = |detail: String| Err(StrategyError::Internal { strategy, detail });
    let spend = sel.spend();
    if spend > ctx.budget.get() {
        return fail(format!("estimated spend {spend} exceeds the budget {}", ctx.budget.get()));
    }
    let mut by_scene: std::collections::BTreeMap<u32, (Vec<u32>, f64)> = Default::default();
    for p in &sel.picks {
        let e = by_scene.entry(p.scene).or_default();
        e.0.push(p.cell);
        e.1 += p.est_cost;
    }
    let cm = &ctx.cost_model;
    for (s, (mut cells, marginal_sum)) in by_scene {
        let s = s as usize;
        let n = cells.len();
        cells.sort_unstable();
        cells.dedup();
        if cells.len() != n {
            return fail(format!("scene {} has a region selected twice", pool.scenes.id[s]));
        }
        if let Some(&c) = cells.iter().find(|&&c| pool.is_labeled(s, c as usize)) {
            return fail(format!("scene {} region {c} was labeled already", pool.scenes.id[s]));
        }
        let dets = pool.detections();
        let mut cost = n as f64 * cm.per_region + if pool.is_opened(s) { 0.0 } else { cm.per_scene };
        for d in dets.of_scene(s) {
            if !pool.labeled().detection(d) && dets.cells_of(d).iter().any(|c| cells.binary_search(c).is_ok())
            {
                cost += cm.actor_cost(dets.class[d]);
            }
        }
        if (cost - marginal_sum).abs() > 1e-9 * cost.abs().max(1.0) {
            return fail(format!(
                "scene {}: marginal costs sum to {marginal_sum}, the set costs {cost}",
                pool.scenes.id[s]
            ));
        }
    }
    Ok(())
}
