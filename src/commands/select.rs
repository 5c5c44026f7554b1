//! `tessera select`: the batch job that spends a labeling budget.

use std::io::Write;
use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::{Context, Result};
use clap::Args;
use tessera_active::IterationSpent;
use tessera_config::Config;
use tessera_core::Budget;
use tessera_select::{ProgressEvent, SelectConfig};

use crate::args::{ReserveArgs, StrategyArgs, load_cost_model, overshoot_note};
use crate::progress::ProgressBar;

/// Select the next labeling batch from committed score tables, under a budget.
///
/// Writes <batch_id>.parquet, <batch_id>.jsonl and <batch_id>.summary.json into --out and
/// prints the summary.
#[derive(Debug, Args)]
pub struct SelectArgs {
    /// Dataset directory written by `tessera aggregate`; repeat it to select over the
    /// datasets of several aggregators (one per host) as one pool.
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Budget in cost units (paper: actors).
    #[arg(long, allow_negative_numbers = true)]
    budget: f64,
    #[command(flatten)]
    strategy: StrategyArgs,
    /// Ledger directory of already-labeled regions (never selected again).
    #[arg(long)]
    ledger: Option<PathBuf>,
    /// Active-learning iteration of the batch.
    #[arg(long, default_value_t = 1)]
    iteration: u32,
    /// Batch id (default: derived from strategy, parameters, iteration, seed, model).
    #[arg(long)]
    batch_id: Option<String>,
    /// Cost model (JSON, unknown fields refused; replaces `[cost]` of the configuration,
    /// whose default is 1 per actor).
    #[arg(long)]
    cost_model: Option<PathBuf>,
    /// Top up this iteration: spend what the true costs of the labels already returned (in
    /// --ledger) left of --budget; stops when no candidate fits, and reports any overshoot.
    #[arg(long = "continue", requires = "ledger")]
    top_up: bool,
    /// Output directory for the batch files, or an object store prefix (`s3://BUCKET/PREFIX`;
    /// endpoint and credentials from the AWS_* environment variables).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    reserve: ReserveArgs,
    /// Select by streaming the score tables (per-scene summaries, bounded memory; the same
    /// batch). Default: above `select.stream_above_scenes` scenes, when the strategy can.
    #[arg(long, conflicts_with = "in_memory")]
    streaming: bool,
    /// Load the whole pool into memory, whatever its size.
    #[arg(long)]
    in_memory: bool,
}

impl SelectArgs {
    fn config(&self, cfg: &Config) -> Result<SelectConfig> {
        // A batch of nothing is never what was asked for (an unset or misspelt budget).
        if self.budget <= 0.0 {
            anyhow::bail!("--budget must be greater than 0, got {}", self.budget);
        }
        Ok(SelectConfig {
            data_dir: self.data[0].clone(),
            more_data_dirs: self.data[1..].to_vec(),
            ledger_dir: self.ledger.clone(),
            out_dir: self.out.clone(),
            model_version: self.strategy.model_version.clone(),
            budget: Budget::new(self.budget).context("invalid --budget")?,
            strategy: self.strategy.config(&cfg.select)?,
            seed: self.strategy.seed(&cfg.select),
            iteration: self.iteration,
            batch_id: self.batch_id.clone(),
            cost_model: load_cost_model(self.cost_model.as_ref(), cfg)?,
            reserve: self.reserve.config(&cfg.select)?,
            execution: tessera_select::Execution {
                mode: match (self.streaming, self.in_memory) {
                    (true, _) => tessera_select::ExecutionMode::Streaming,
                    (_, true) => tessera_select::ExecutionMode::InMemory,
                    _ => tessera_select::ExecutionMode::Auto,
                },
                stream_above_scenes: cfg.select.stream_above_scenes,
            },
        })
    }
}

/// Runs `tessera select` with the configuration `cfg` (`[select]`, `[cost]`).
pub fn run(args: SelectArgs, cfg: &Config) -> Result<()> {
    let mut config = args.config(cfg)?;
    if args.top_up {
        let ledger = args.ledger.as_deref().context("--continue needs --ledger")?;
        let (dir, _) = tessera_labels::LedgerDir::open(ledger)?;
        let spent = IterationSpent::of(&dir.read()?, args.iteration);
        let pending = if spent.pending_regions > 0 {
            format!(" ({} regions still awaiting labels, counted at their estimate)", spent.pending_regions)
        } else {
            String::new()
        };
        let over = (spent.cost - args.budget).max(0.0);
        if let Some(note) = overshoot_note(spent.cost, args.budget) {
            eprintln!("select: iteration {}: {note}{pending}", args.iteration);
        }
        let Some(remaining) = spent.remaining(args.budget, &config.cost_model) else {
            writeln!(
                std::io::stdout(),
                "iteration {}: {:.2} of the budget {:.2} is spent{pending}; nothing left to top up (overshoot {over:.2})",
                args.iteration,
                spent.cost,
                args.budget
            )?;
            return Ok(());
        };
        eprintln!(
            "select: iteration {} has spent {:.2} of {:.2}{pending}; topping up {remaining:.2}",
            args.iteration, spent.cost, args.budget
        );
        config.budget = Budget::new(remaining).context("remaining budget")?;
        if config.batch_id.is_none() {
            // Top-ups share their first batch's id; an iteration without one gets the default.
            config.batch_id = spent.next_top_up_id();
        }
    }
    let bar: Mutex<Option<ProgressBar>> = Mutex::new(None);
    let progress = |event: ProgressEvent| {
        let mut bar = bar.lock().unwrap_or_else(|e| e.into_inner());
        match event {
            ProgressEvent::Start { table, rows, .. } => {
                if let Some(done) = bar.take() {
                    done.finish();
                }
                eprintln!("select: reading {table}");
                *bar = Some(ProgressBar::new("rows", rows));
            }
            ProgressEvent::Rows { done, .. } => {
                if let Some(b) = bar.as_mut() {
                    b.update(done);
                }
            }
            ProgressEvent::Selecting { strategy } => {
                if let Some(done) = bar.take() {
                    done.finish();
                }
                eprintln!("select: selecting with {strategy}");
            }
            _ => {}
        }
    };
    let outcome = tessera_select::run(&config, &progress).with_context(|| {
        let names: Vec<String> = args.data.iter().map(|d| d.display().to_string()).collect();
        format!("selecting from {}", names.join(", "))
    })?;
    if let Some(done) = bar.lock().unwrap_or_else(|e| e.into_inner()).take() {
        done.finish();
    }
    // The summary is this command's output (stdout); progress and notes go to stderr.
    writeln!(std::io::stdout(), "{}", outcome.summary).context("writing the summary to stdout")?;
    if outcome.rerun {
        eprintln!(
            "select: batch {} was already written by an identical run (same data, ledger, strategy, budget, seed); nothing to do: {}",
            outcome.batch.batch_id,
            outcome.files.parquet.display()
        );
        return Ok(());
    }
    if let Some(plan) = outcome.summary.reserve.filter(|p| p.basis == tessera_select::Basis::Pilot) {
        eprintln!(
            "select: the ledger has too little history to calibrate the budget reserve: a pilot batch of {:.2} of {:.2}; top up with --continue once its labels return (--no-reserve spends it all)",
            plan.selection_budget, plan.budget
        );
    }
    if outcome.batch.rows.is_empty() {
        eprintln!("select: no candidate fits the budget of {:.2}", config.budget.get());
    }
    eprintln!("select: batch {} written: {}", outcome.batch.batch_id, outcome.files.parquet.display());
    Ok(())
}
