//! The batch job the CLI calls: load, exclude, select, verify, write.

use std::path::Path;

use crate::config::SelectConfig;
use crate::error::SelectError;
use crate::files::{Progress, ProgressEvent};
use crate::ledger::{Exclusion, Ledger};
use crate::output::{Summary, batch_of, write_batch};
use crate::pool::Pool;
use crate::strategies::{self, SelectContext, Selection, Strategy};
use tessera_core::rng::fnv1a;
use tessera_store::tables::{Batch, BatchFiles};

/// What a job produced.
#[derive(Debug, Clone)]
pub struct SelectOutcome {
    /// The batch.
    pub batch: Batch,
    /// Its summary (also written as `<batch_id>.summary.json`; `Display` for humans).
    pub summary: Summary,
    /// The files written.
    pub files: BatchFiles,
}

/// The batch id used when none is given: `<strategy>-it<iteration>-<16 hex digits>`, the
/// digits an FNV-1a hash of the strategy with its parameters, the iteration, the seed and
/// the model version. A top-up (`--continue`) of the same iteration must pass its own id.
pub fn default_batch_id(config: &SelectConfig, model_version: &str) -> String {
    let params = serde_json::to_string(&config.strategy).unwrap_or_default();
    let key = format!("{params}|{}|{}|{model_version}", config.iteration, config.seed);
    format!("{}-it{}-{:016x}", config.strategy.name(), config.iteration, fnv1a(key.as_bytes()))
}

/// Loads the pool a configuration asks for and applies its ledger.
pub fn load_pool(config: &SelectConfig, progress: Progress<'_>) -> Result<(Pool, Exclusion), SelectError> {
    let needs = config.strategy.needs();
    let mut pool = Pool::load(&config.data_dir, config.model_version.as_deref(), needs, progress)?;
    let ledger = match &config.ledger_dir {
        Some(dir) => Ledger::read(dir)?,
        None => Ledger::empty(),
    };
    let exclusion = pool.exclude(&ledger, progress)?;
    Ok((pool, exclusion))
}

/// Runs the configured strategy on a loaded pool and checks the result's invariants.
pub fn select(pool: &Pool, config: &SelectConfig, progress: Progress<'_>) -> Result<Selection, SelectError> {
    let strategy = &config.strategy;
    let ctx = SelectContext { budget: config.budget, cost_model: config.cost_model, seed: config.seed };
    progress(ProgressEvent::Selecting { strategy: strategy.name() });
    let sel = strategy.select(pool, &ctx)?;
    strategies::verify(pool, &ctx, strategy.name(), &sel)?;
    Ok(sel)
}

/// The whole job: validate the configuration, load the pool (only the columns the strategy
/// needs), apply the ledger, select, verify, and write the batch into `out_dir`.
///
/// A top-up after labels returned (`--continue`) is the same call with `budget` = what is
/// left and a ledger that holds the first part: those regions are excluded, their actors
/// cost nothing and their scenes are opened already.
pub fn run(config: &SelectConfig, progress: Progress<'_>) -> Result<SelectOutcome, SelectError> {
    config.validate()?;
    let (pool, exclusion) = load_pool(config, progress)?;
    let sel = select(&pool, config, progress)?;
    let batch_id = config.batch_id.clone().unwrap_or_else(|| default_batch_id(config, pool.model_version()));
    let batch = batch_of(&pool, &sel, &batch_id, config.iteration, config.strategy.name());
    let summary = Summary::new(
        &pool,
        &sel,
        &batch,
        serde_json::to_value(&config.strategy).unwrap_or(serde_json::Value::Null),
        config.seed,
        config.cost_model,
        config.budget.get(),
        exclusion,
    );
    let files = write_batch(&batch, Path::new(&config.out_dir), &summary)?;
    tracing::info!(batch = %batch_id, regions = summary.regions, spend = summary.estimated_spend, "batch written");
    Ok(SelectOutcome { batch, summary, files })
}
