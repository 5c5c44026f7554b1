//! `tessera sim`: write a simulated pool — ground-truth labels, and on request the simulated
//! predictions as prediction logs.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use tessera_sim::{ExportOptions, export};

use crate::args::{SceneRange, SimPool};
use crate::progress::ProgressBar;

/// Write a simulated pool (simulated data, not real): labels as Parquet, predictions as logs.
///
/// Ground-truth labels go to OUT/labels/*.parquet (the `labels` table); with --predictions the
/// simulated model outputs go to OUT/predictions/*.tpl (the prediction-log format), and a
/// manifest of seed and configuration to OUT/sim.json.
#[derive(Debug, Args)]
pub struct SimArgs {
    #[command(flatten)]
    range: SceneRange,
    #[command(flatten)]
    pool: SimPool,
    /// Output directory (labels/ and predictions/ are created inside).
    #[arg(long)]
    out: PathBuf,
    /// Also write the simulated predictions (with anchor maps: ~0.5 MB per scene).
    #[arg(long)]
    predictions: bool,
}

/// Runs `tessera sim`.
pub fn run(args: SimArgs) -> Result<()> {
    let range = args.range.range()?;
    let sim = args.pool.simulator()?;
    let mut opts = ExportOptions::labels(range.clone(), &args.out);
    opts.predictions = args.predictions;
    opts.model_version = args.pool.model_version.clone();
    let mut progress = ProgressBar::new("scenes", args.range.scenes);
    let summary = export(&sim, &opts, &mut |done| progress.update(done))?;
    let elapsed = progress.finish();
    let manifest = serde_json::json!({
        "simulator": "tessera-sim (simulated scenes, labels and model outputs; not real data)",
        "seed": args.pool.seed,
        "first": range.start,
        "scenes": args.range.scenes,
        "actors": summary.actors,
        "config": sim.config(),
        "label_files": summary.label_files,
        "map_files": summary.map_files,
        "map_elements": summary.map_elements,
        "prediction_files": summary.prediction_files,
    });
    let manifest_path = args.out.join("sim.json");
    tessera_store::write_atomic(&manifest_path, (serde_json::to_string_pretty(&manifest)? + "\n").as_bytes())
        .with_context(|| format!("writing {}", manifest_path.display()))?;
    eprintln!(
        "simulated {} scenes ({} ground-truth actors, {} map elements) in {:.1} s -> {} ({} label files, {} map files{})",
        summary.scenes,
        summary.actors,
        summary.map_elements,
        elapsed.as_secs_f64(),
        args.out.display(),
        summary.label_files.len(),
        summary.map_files.len(),
        if args.predictions {
            format!(", {} prediction logs", summary.prediction_files.len())
        } else {
            String::new()
        },
    );
    Ok(())
}
