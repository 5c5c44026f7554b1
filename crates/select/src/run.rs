//! The batch job the CLI calls: load, exclude, select, verify, write — or nothing, when an
//! identical run wrote the batch already.

use std::collections::HashMap;

use tessera_core::{Budget, CostModel};

use tessera_store::tables::{
    Batch, BatchFiles, read_batch, read_committed_batch_remote, remote_files, remote_summary,
};
use tessera_store::{Location, TableReadError};

use crate::config::{ExecutionMode, SelectConfig};
use crate::cost::SceneCoster;
use crate::error::{SelectConfigError, SelectError};
use crate::files::{Progress, ProgressEvent};
use crate::inputs::BatchInputs;
use crate::ledger::{Exclusion, Ledger};
use crate::output::{Summary, batch_of, write_batch_at};
use crate::pool::Pool;
use crate::reserve::{Calibration, ReservePlan};
use crate::strategies::{self, SelectContext, Selection, Strategy};

/// What a job produced.
#[derive(Debug, Clone)]
pub struct SelectOutcome {
    /// The batch.
    pub batch: Batch,
    /// Its summary (also written as `<batch_id>.summary.json`; `Display` for humans).
    pub summary: Summary,
    /// The batch's files.
    pub files: BatchFiles,
    /// Whether an identical run (same [`BatchInputs`]) had written the batch already, so
    /// nothing was selected or written.
    pub rerun: bool,
}

/// Loads the pool a configuration asks for and applies its ledger.
pub fn load_pool(config: &SelectConfig, progress: Progress<'_>) -> Result<(Pool, Exclusion), SelectError> {
    load(config, progress).map(|(pool, exclusion, _)| (pool, exclusion))
}

fn read_ledger(config: &SelectConfig) -> Result<Ledger, SelectError> {
    Ok(match &config.ledger_dir {
        Some(dir) => Ledger::read(dir)?,
        None => Ledger::empty(),
    })
}

fn load(config: &SelectConfig, progress: Progress<'_>) -> Result<(Pool, Exclusion, Ledger), SelectError> {
    let needs = config.strategy.needs();
    let mut pool =
        Pool::load_datasets(&config.data_dirs(), config.model_version.as_deref(), needs, progress)?;
    let ledger = read_ledger(config)?;
    let exclusion = pool.exclude(&ledger, progress)?;
    Ok((pool, exclusion, ledger))
}

/// Runs the configured strategy on a loaded pool with the whole budget and the cost model as
/// given (no reserve), and checks the result's invariants.
pub fn select(pool: &Pool, config: &SelectConfig, progress: Progress<'_>) -> Result<Selection, SelectError> {
    let ctx = SelectContext { budget: config.budget, cost_model: config.cost_model, seed: config.seed };
    select_in(pool, config, &ctx, progress)
}

fn select_in(
    pool: &Pool,
    config: &SelectConfig,
    ctx: &SelectContext,
    progress: Progress<'_>,
) -> Result<Selection, SelectError> {
    let strategy = &config.strategy;
    progress(ProgressEvent::Selecting { strategy: strategy.name() });
    let sel = strategy.select(pool, ctx)?;
    strategies::verify(pool, ctx, strategy.name(), &sel)?;
    Ok(sel)
}

/// Selects under the budget reserve ([`ReservePlan`], module `reserve`): the strategy spends
/// the plan's selection budget, charging its per-region overhead through the cost model;
/// the picks are then priced back with the cost model as given (the batch's `est_cost`, the
/// model's estimate). Returns the plan, the selection (estimated costs) and its charge.
pub fn select_with_reserve(
    pool: &Pool,
    ledger: &Ledger,
    config: &SelectConfig,
    progress: Progress<'_>,
) -> Result<(ReservePlan, Selection, f64), SelectError> {
    let (plan, ctx) = reserve_context(ledger, config)?;
    let sel = select_in(pool, config, &ctx, progress)?;
    let charged = sel.spend();
    Ok((plan, reprice(pool, &config.cost_model, sel), charged))
}

/// The reserve's plan from the ledger, and the context the strategy selects in under it.
fn reserve_context(
    ledger: &Ledger,
    config: &SelectConfig,
) -> Result<(ReservePlan, SelectContext), SelectError> {
    let calibration = Calibration::from_ledger(ledger, config.strategy.name(), &config.cost_model)?;
    let plan = ReservePlan::plan(&config.reserve, config.budget.get(), calibration);
    let ctx = SelectContext {
        budget: Budget::new(plan.selection_budget).map_err(SelectConfigError::from)?,
        cost_model: plan.charging(&config.cost_model),
        seed: config.seed,
    };
    Ok((plan, ctx))
}

/// Whether `config` selects by streaming ([`Execution`]): forced either way, or, by default,
/// when the strategy can and the pool has more scenes than the threshold (counted from the
/// scenes files' footers, before anything is loaded).
fn streams(config: &SelectConfig) -> Result<bool, SelectError> {
    Ok(match config.execution.mode {
        ExecutionMode::InMemory => false,
        ExecutionMode::Streaming => true,
        ExecutionMode::Auto => {
            crate::stream::streamable(&config.strategy)
                && crate::read::scene_count(&config.data_dirs(), config.model_version.as_deref())?
                    > config.execution.stream_above_scenes
        }
    })
}

/// The selection's marginal costs under `cm`, each scene's regions added in selection order.
fn reprice(pool: &Pool, cm: &CostModel, mut sel: Selection) -> Selection {
    let mut costers: HashMap<u32, SceneCoster> = HashMap::new();
    for p in &mut sel.picks {
        let coster = costers.entry(p.scene).or_insert_with(|| SceneCoster::new(pool, cm, p.scene as usize));
        p.est_cost = coster.select(cm, p.cell, |_| {});
    }
    sel
}

/// The model version a configuration selects over, when the dataset alone tells it (the one
/// asked for, or the only one present); `None` leaves the error to [`Pool::load`].
fn resolved_model(config: &SelectConfig) -> Result<Option<String>, SelectError> {
    if let Some(v) = &config.model_version {
        return Ok(Some(v.clone()));
    }
    let versions = crate::read::model_versions_of(&config.data_dirs())?;
    Ok((versions.len() == 1).then(|| versions[0].clone()))
}

/// The batch `batch_id` if an earlier run wrote it completely: with the same inputs it is
/// this run's result; with other inputs the id clashes.
fn existing(
    out: &Location,
    batch_id: &str,
    inputs: &BatchInputs,
) -> Result<Option<SelectOutcome>, SelectError> {
    let (files, bytes) = match out {
        Location::Local(dir) => {
            let files = BatchFiles::in_dir(dir, batch_id);
            if !files.is_complete() {
                return Ok(None);
            }
            let bytes = std::fs::read(&files.summary).map_err(|source| TableReadError::Io {
                action: "reading",
                path: files.summary.clone(),
                source,
            })?;
            (files, bytes)
        }
        Location::Remote(remote) => {
            let Some(bytes) = remote_summary(remote, batch_id)? else { return Ok(None) };
            (remote_files(remote, batch_id), bytes.to_vec())
        }
    };
    let summary: Summary = serde_json::from_slice(&bytes).map_err(|e| TableReadError::Invalid {
        path: files.summary.clone(),
        row: 0,
        problem: format!("not a batch summary of this version: {e}"),
    })?;
    let fields = summary.inputs.differences(inputs);
    if !fields.is_empty() {
        return Err(SelectError::Clash { batch_id: batch_id.to_owned(), path: files.summary, fields });
    }
    let read = match out {
        Location::Local(_) => read_batch(&files.parquet),
        Location::Remote(remote) => read_committed_batch_remote(remote, batch_id),
    };
    let batch = match read {
        Ok(batch) => batch,
        // A batch of no rows has no identity in its Parquet file; its summary has it.
        Err(TableReadError::Empty(_)) => Batch {
            batch_id: summary.batch_id.clone(),
            iteration: summary.iteration,
            strategy: summary.strategy.clone(),
            model_version: summary.model_version.clone(),
            grid: summary.grid.parse().map_err(|e: tessera_core::GridError| TableReadError::Invalid {
                path: files.summary.clone(),
                row: 0,
                problem: format!("grid: {e}"),
            })?,
            rows: Vec::new(),
        },
        Err(e) => return Err(e.into()),
    };
    Ok(Some(SelectOutcome { batch, summary, files, rerun: true }))
}

/// The whole job: validate the configuration, load the pool (only the columns the strategy
/// needs), apply the ledger, calibrate the budget reserve from it, select, verify, and write
/// the batch into `out_dir`. Large pools are selected by streaming the tables instead of
/// loading them (`config.execution`, module `stream`): the same batch, in bounded memory.
///
/// The batch id defaults to [`BatchInputs::batch_id`]. If a run with the same inputs wrote
/// the batch already, nothing is done ([`SelectOutcome::rerun`]); if a batch of that id was
/// made from other inputs, [`SelectError::Clash`] names them. What a killed run left — its
/// in-progress files, or a batch without its summary (the commit point) — is removed first.
///
/// A top-up after labels returned (`--continue`) is the same call with `budget` = what is
/// left and a ledger that holds the first part: those regions are excluded, their actors
/// cost nothing and their scenes are opened already.
pub fn run(config: &SelectConfig, progress: Progress<'_>) -> Result<SelectOutcome, SelectError> {
    config.validate()?;
    let out = Location::of_path(&config.out_dir).map_err(|e| SelectError::Output(e.into()))?;
    let early = match resolved_model(config)? {
        Some(model) => Some(BatchInputs::of(config, &model)?),
        None => None,
    };
    let id_of = |inputs: &BatchInputs| {
        config.batch_id.clone().unwrap_or_else(|| inputs.batch_id(config.strategy.name()))
    };
    if let Some(inputs) = &early
        && let Some(done) = existing(&out, &id_of(inputs), inputs)?
    {
        tracing::info!(batch = %done.batch.batch_id, "batch already written by an identical run");
        return Ok(done);
    }
    let (pool, exclusion, plan, sel, charged, stats) = if streams(config)? {
        let ledger = read_ledger(config)?;
        let (plan, ctx) = reserve_context(&ledger, config)?;
        let s = crate::stream::select_streaming(config, &ledger, &ctx, progress)?;
        strategies::verify(&s.pool, &ctx, config.strategy.name(), &s.selection)?;
        let charged = s.selection.spend();
        let sel = reprice(&s.pool, &config.cost_model, s.selection);
        (s.pool, s.exclusion, plan, sel, charged, Some(s.pool_stats))
    } else {
        let (pool, exclusion, ledger) = load(config, progress)?;
        let (plan, sel, charged) = select_with_reserve(&pool, &ledger, config, progress)?;
        (pool, exclusion, plan, sel, charged, None)
    };
    let inputs = match early {
        Some(inputs) => inputs,
        None => BatchInputs::of(config, pool.model_version())?,
    };
    let batch_id = id_of(&inputs);
    let batch = batch_of(&pool, &sel, &batch_id, config.iteration, config.strategy.name());
    let mut summary = Summary::new(&pool, &sel, &batch, config, exclusion, inputs);
    if let Some(stats) = stats {
        summary.pool = stats; // the streamed pool holds the batch's scenes only
    }
    summary.charged_spend = charged;
    summary.overshoot_risk = plan.overshoot_risk(charged, summary.regions);
    summary.reserve = Some(plan);
    let files = write_batch_at(&batch, &out, &summary)?;
    tracing::info!(batch = %batch_id, regions = summary.regions, spend = summary.estimated_spend, "batch written");
    Ok(SelectOutcome { batch, summary, files, rerun: false })
}
