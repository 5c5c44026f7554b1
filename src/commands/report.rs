//! `tessera report`: one self-contained HTML page (plus an SVG of every figure) of what each
//! strategy bought, from the dataset, the ledgers and, optionally, an experiment's results.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use tessera_report::{Sources, Written};

/// Draw what each strategy bought: selection statistics, bird's-eye views, spend per
/// iteration, the comparison table, and an experiment's learning curves and Table 1.
///
/// Writes OUT/index.html (works offline: inline CSS and SVG, no script), OUT/plots/*.svg,
/// OUT/views/*.svg and OUT/report.json (every number drawn). The directory appears whole or
/// not at all; an identical rerun leaves it as it is and says so.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Dataset directory (the aggregator's score tables); repeat for several aggregators.
    #[arg(long)]
    data: Vec<PathBuf>,
    /// Ledger directory of one strategy; repeat to compare strategies side by side. Budgets
    /// are read from the batch summaries in the ledger's sibling `batches/`, when present.
    #[arg(long)]
    ledger: Vec<PathBuf>,
    /// Ground-truth directory (the `labels` table, as `tessera sim` writes to OUT/labels):
    /// the views then draw every actor, not only those returned.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Map directory (the `map` table, as `tessera sim` writes to OUT/map): the views then
    /// draw each scene's streets under it. It must cover every scene drawn.
    #[arg(long)]
    map: Option<PathBuf>,
    /// An experiment's output directory (`tessera experiment --out`): adds its learning
    /// curves and Table 1.
    #[arg(long)]
    experiment: Option<PathBuf>,
    /// Output directory (created, or a previous report's, which is replaced).
    #[arg(long)]
    out: PathBuf,
    /// Bird's-eye views, per strategy, of the scenes whose regions it labeled score highest.
    #[arg(long, default_value_t = 1)]
    top_scenes: usize,
    /// Bird's-eye views of scenes drawn at random from the pool (seeded).
    #[arg(long, default_value_t = 2)]
    random_scenes: usize,
    /// Seed of the random scenes.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The page's title.
    #[arg(long, default_value = "Tessera report")]
    title: String,
}

/// Runs `tessera report`.
pub fn run(args: ReportArgs) -> Result<()> {
    let sources = Sources {
        data: args.data,
        ledgers: args.ledger,
        truth: args.truth,
        map: args.map,
        experiment: args.experiment,
        top_scenes: args.top_scenes,
        random_scenes: args.random_scenes,
        seed: args.seed,
    };
    let (_, written) = tessera_report::generate(&sources, &args.title, Vec::new(), &args.out)?;
    eprintln!("report: {}", announce(&args.out, written).display());
    Ok(())
}

/// What `tessera_report::generate` did, as a line on stderr; the page's path.
fn announce(out: &std::path::Path, written: Written) -> PathBuf {
    match written {
        Written::Unchanged => {
            eprintln!("report: {} already holds this very report; nothing written", out.display())
        }
        Written::Replaced => eprintln!("report: replaced the previous report in {}", out.display()),
        Written::Created => {}
    }
    out.join("index.html")
}
