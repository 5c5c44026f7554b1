//! One active-learning iteration of the paper's Algorithm 1 for a strategy: select under the
//! budget, answer with the simulated oracle, learn the true cost, record it in the ledger, and
//! top up with what the true cost left until nothing fits ([`run_iteration`]); and the
//! initial labeled set X_L^(0) ([`label_initial_set`]).

use std::path::{Path, PathBuf};

use tessera_core::{Budget, CostModel};
use tessera_labels::{
    GroundTruth, InitialConfig, InitialMode, InitialScene, LedgerDir, Recorded, Request, from_answer,
    initial_set, oracle_answer,
};
use tessera_select::{Pool, ReserveConfig, SelectConfig, Strategy, StrategyConfig, no_progress};

use crate::error::ActiveError;
use crate::spent::IterationSpent;

type Result<T> = std::result::Result<T, ActiveError>;

/// What a strategy loop works on.
pub struct LoopContext<'a> {
    /// The scored dataset.
    pub dataset: &'a Path,
    /// The pool read from it (extents, grid, model version).
    pub pool: &'a Pool,
    /// Full ground truth of the pool (the simulated oracle answers from it).
    pub truth: &'a GroundTruth,
    /// The strategy's ledger.
    pub ledger: &'a LedgerDir,
    /// Where batch files go.
    pub batches: PathBuf,
    /// Strategy and parameters.
    pub strategy: StrategyConfig,
    /// Budget per iteration.
    pub budget: f64,
    /// Seed.
    pub seed: u64,
    /// Cost model of estimates and true costs.
    pub cost_model: CostModel,
    /// The budget reserve of every batch (`tessera_select::ReserveConfig`): the first batch
    /// is selected short of the budget so that its true cost stays within it; the top-ups
    /// fill toward the budget with true costs, each with its own reserve.
    pub reserve: ReserveConfig,
}

/// What one iteration spent.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IterationReport {
    /// Batches (the first and its top-ups).
    pub batches: u32,
    /// Estimated cost of what was selected.
    pub estimated: f64,
    /// True cost of what came back.
    pub true_cost: f64,
    /// The iteration's budget.
    pub budget: f64,
    /// What the ledger records the iteration spent in all (true costs; estimates of regions
    /// still awaiting labels): this run's batches and any recorded before it.
    pub spent: f64,
}

impl IterationReport {
    /// How far the iteration's spend exceeds its budget: `max(0, spent − budget)`.
    pub fn overshoot(&self) -> f64 {
        (self.spent - self.budget).max(0.0)
    }

    /// Whether the iteration spent more than its budget.
    pub fn overshot(&self) -> bool {
        self.spent > self.budget
    }
}

/// Most batches per iteration: the first and its top-ups (each spends what the previous
/// one's true cost left).
pub const MAX_PARTS: usize = 4;

/// Runs iteration `iteration`: a batch, then top-ups until the budget is spent or nothing fits
/// (the ledger's [`IterationSpent::remaining`], the rule of `tessera select --continue`), at
/// most [`MAX_PARTS`] batches, each selected under `ctx.reserve`. The report's
/// [`IterationReport::overshoot`] says by how much the true spend exceeded the budget. Batch `part` (the iteration's batches in the ledger so far: 0
/// for the first) is `<strategy>-it<iteration>-part<part>`, selected with seed
/// `seed + 1000 · iteration + part`.
pub fn run_iteration(ctx: &LoopContext<'_>, iteration: u32) -> Result<IterationReport> {
    let mut report = IterationReport { budget: ctx.budget, ..IterationReport::default() };
    let name = ctx.strategy.name();
    for _ in 0..MAX_PARTS {
        let spent = IterationSpent::of(&ctx.ledger.read()?, iteration);
        report.spent = spent.cost;
        let Some(remaining) = spent.remaining(ctx.budget, &ctx.cost_model) else { break };
        let part = spent.batches as u64;
        let config = SelectConfig {
            data_dir: ctx.dataset.to_owned(),
            more_data_dirs: Vec::new(),
            ledger_dir: Some(ctx.ledger.path().to_owned()),
            out_dir: ctx.batches.clone(),
            model_version: Some(ctx.pool.model_version().to_owned()),
            budget: Budget::new(remaining)?,
            strategy: ctx.strategy.clone(),
            seed: ctx.seed + iteration as u64 * 1000 + part,
            iteration,
            batch_id: Some(format!("{name}-it{iteration}-part{part}")),
            cost_model: ctx.cost_model,
            reserve: ctx.reserve,
            execution: Default::default(),
        };
        let outcome = tessera_select::run(&config, &no_progress)
            .map_err(|source| ActiveError::Select { strategy: name, source })?;
        if outcome.batch.rows.is_empty() {
            break;
        }
        report.batches += 1;
        report.estimated += outcome.summary.estimated_spend;
        report.true_cost += label(ctx, &Request::from_batch(&outcome.batch, |id| ctx.pool.extent_of(id))?)?;
    }
    report.spent = IterationSpent::of(&ctx.ledger.read()?, iteration).cost;
    Ok(report)
}

/// Answers a request with the simulated oracle and records it; returns its true cost.
fn label(ctx: &LoopContext<'_>, request: &Request) -> Result<f64> {
    let answer = oracle_answer(request, ctx.truth)?;
    let returned = from_answer(&answer, request, ctx.pool.classes())?;
    Ok(match ctx.ledger.ingest(request, &returned, &ctx.cost_model, tessera_labels::now_us())? {
        Recorded::Appended { cost, .. } => cost.total,
        Recorded::AlreadyIngested { .. } => 0.0,
    })
}

/// Labels the initial set X_L^(0) (iteration 0): `target_actors` actors as whole scenes for
/// scene-level strategies, as a quarter of each scene's regions for region-level ones
/// ([`Strategy::region_level`]; the paper's setup). Returns its true cost; nothing is done if
/// the ledger already has rows.
pub fn label_initial_set(ctx: &LoopContext<'_>, target_actors: u64) -> Result<f64> {
    if target_actors == 0 || !ctx.ledger.read()?.entries.is_empty() {
        return Ok(0.0);
    }
    let s = ctx.pool.scenes();
    let scenes: Vec<InitialScene> = (0..s.id.len())
        .map(|i| InitialScene {
            scene_id: s.id[i],
            log_id: s.log[i],
            timestamp: s.timestamp[i],
            extent: ctx.pool.extent(i),
        })
        .collect();
    let config = InitialConfig {
        target_actors,
        mode: if ctx.strategy.region_level() {
            InitialMode::Regions { density: 0.25 }
        } else {
            InitialMode::Scenes
        },
        grid: ctx.pool.grid(),
        seed: ctx.seed,
        model_version: ctx.pool.model_version().to_owned(),
        batch_id: format!("{}-initial", ctx.strategy.name()),
        cost_model: ctx.cost_model,
    };
    let set = initial_set(&scenes, ctx.truth, &config)?;
    label(ctx, &Request::from_batch(&set.batch, |id| ctx.pool.extent_of(id))?)
}
