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

/// Which scenes of the seeded pool: `first..first + scenes`.
#[derive(Debug, Args)]
pub struct SceneRange {
    /// Number of scenes.
    #[arg(long)]
    pub scenes: u64,
    /// First scene index (scenes first..first+N of the seeded pool).
    #[arg(long, default_value_t = 0)]
    pub first: u64,
}

impl SceneRange {
    /// The index range, refusing an empty or overflowing one.
    pub fn range(&self) -> Result<std::ops::Range<u64>> {
        if self.scenes == 0 {
            bail!("--scenes must be at least 1");
        }
        let Some(end) = self.first.checked_add(self.scenes) else { bail!("--first + --scenes overflows") };
        Ok(self.first..end)
    }
}

/// Which simulated pool: its seed and configuration, and the model version its simulated
/// outputs carry.
#[derive(Debug, Args)]
pub struct SimPool {
    /// Seed of the simulated pool (same seed, same bytes).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulator configuration (JSON; unknown fields are refused; defaults documented in
    /// `tessera_sim::SimConfig`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override the config's informativeness (1 = uncertainty follows difficulty, 0 = an
    /// uninformative simulated model).
    #[arg(long)]
    pub informativeness: Option<f64>,
    /// Model version written into the prediction messages.
    #[arg(long, default_value = SIM_MODEL_VERSION)]
    pub model_version: String,
}

impl SimPool {
    /// The configured simulator.
    pub fn simulator(&self) -> Result<Simulator> {
        let config = load_config(self.config.as_ref(), self.informativeness)?;
        Simulator::new(config, self.seed).context("invalid simulator configuration")
    }
}

/// Reads a simulator config file, or the defaults.
fn load_config(path: Option<&PathBuf>, informativeness: Option<f64>) -> Result<SimConfig> {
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
    let range = args.range.range()?;
    let sim = args.pool.simulator()?;
    let mut opts = ExportOptions::labels(range.clone(), &args.out);
    opts.predictions = args.predictions;
    opts.model_version = args.pool.model_version.clone();
    let mut progress = Progress::new("scenes", args.range.scenes);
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
