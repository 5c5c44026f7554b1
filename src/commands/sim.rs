//! `tessera sim`: write a simulated pool — ground-truth labels, and on request the simulated
//! predictions as prediction logs.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use tessera_sim::export::{ExportOptions, export};
use tessera_sim::{SIM_MODEL_VERSION, SimConfig, Simulator};

use crate::progress::Progress;

/// Write a simulated pool (simulated data, not real): labels as Parquet, predictions as logs.
///
/// Ground-truth labels go to OUT/labels/*.parquet (the `labels` table); with --predictions the
/// simulated model outputs go to OUT/predictions/*.tpl (the prediction-log format), and a
/// manifest of seed and configuration to OUT/sim.json.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Number of scenes.
    #[arg(long)]
    scenes: u64,
    /// Seed of the simulated pool (same seed, same bytes).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// First scene index (scenes first..first+N of the seeded pool).
    #[arg(long, default_value_t = 0)]
    first: u64,
    /// Output directory (labels/ and predictions/ are created inside).
    #[arg(long)]
    out: PathBuf,
    /// Also write the simulated predictions (with anchor maps: ~0.5 MB per scene).
    #[arg(long)]
    predictions: bool,
    /// Simulator configuration (JSON; unknown fields are refused; defaults documented in
    /// `tessera_sim::SimConfig`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override the config's informativeness (1 = uncertainty follows difficulty, 0 = an
    /// uninformative simulated model).
    #[arg(long)]
    informativeness: Option<f64>,
    /// Model version written into the prediction messages.
    #[arg(long, default_value = SIM_MODEL_VERSION)]
    model_version: String,
}

/// Reads a simulator config file, or the defaults.
pub fn load_config(path: Option<&PathBuf>, informativeness: Option<f64>) -> Result<SimConfig> {
    let mut config = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading simulator config {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("simulator config {}", p.display()))?
        }
        None => SimConfig::default(),
    };
    if let Some(i) = informativeness {
        config.informativeness = i;
    }
    Ok(config)
}

/// Runs `tessera sim`.
pub fn run(args: SimArgs) -> Result<()> {
    if args.scenes == 0 {
        bail!("--scenes must be at least 1");
    }
    let Some(end) = args.first.checked_add(args.scenes) else { bail!("--first + --scenes overflows") };
    let config = load_config(args.config.as_ref(), args.informativeness)?;
    let sim = Simulator::new(config.clone(), args.seed).context("invalid simulator configuration")?;
    let mut opts = ExportOptions::labels(args.first..end, &args.out);
    opts.predictions = args.predictions;
    opts.model_version = args.model_version;
    let mut progress = Progress::new("scenes", args.scenes);
    let summary = export(&sim, &opts, &mut |done| progress.update(done))?;
    let elapsed = progress.finish();
    let manifest = serde_json::json!({
        "simulator": "tessera-sim (simulated scenes, labels and model outputs; not real data)",
        "seed": args.seed,
        "first": args.first,
        "scenes": args.scenes,
        "actors": summary.actors,
        "config": config,
        "label_files": summary.label_files,
        "prediction_files": summary.prediction_files,
    });
    let manifest_path = args.out.join("sim.json");
    std::fs::write(&manifest_path, serde_json::to_string_pretty(&manifest)? + "\n")
        .with_context(|| format!("writing {}", manifest_path.display()))?;
    eprintln!(
        "simulated {} scenes ({} ground-truth actors) in {:.1} s -> {} ({} label files{})",
        summary.scenes,
        summary.actors,
        elapsed.as_secs_f64(),
        args.out.display(),
        summary.label_files.len(),
        if args.predictions {
            format!(", {} prediction logs", summary.prediction_files.len())
        } else {
            String::new()
        },
    );
    Ok(())
}
