//! `tessera worker model --checkpoint FILE`: a worker publishing the **learned** model's
//! outputs. Scenes and detections are the simulator's (detection stays simulated); each
//! detection's mixture weights and predicted loss and the scene embedding are the learned
//! model's (`tessera_learn::learned_scene`), written by the simulator's own message writer,
//! so the aggregator scores them like any worker's.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use tessera_learn::{LEARNED_MODEL_VERSION, checkpoint, learned_scene};
use tessera_transport::{Resend, ScenePublisher};

use crate::args::SceneRange;
use crate::progress::ProgressBar;

/// Arguments of `tessera worker model`.
#[derive(Debug, Args)]
pub struct ModelArgs {
    /// The learned model (a `tessera-learn` safetensors checkpoint).
    #[arg(long)]
    checkpoint: PathBuf,
    #[command(flatten)]
    range: SceneRange,
    /// Seed of the simulated pool whose scenes are predicted.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulator configuration (JSON), as for `tessera worker sim`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Model version written into the prediction messages.
    #[arg(long, default_value = LEARNED_MODEL_VERSION)]
    model_version: String,
}

/// Publishes scenes `first..first+N` with the learned model's outputs.
/// `metrics` counts the scenes sent and shows the unacknowledged ones.
pub fn publish(
    publisher: &ScenePublisher,
    worker_id: u32,
    args: ModelArgs,
    metrics: &tessera_observe::WorkerMetrics,
) -> Result<()> {
    let model = checkpoint::load(&args.checkpoint)?;
    let config = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading simulator config {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("simulator config {}", p.display()))?
        }
        None => tessera_sim::SimConfig::default(),
    };
    let sim = tessera_sim::Simulator::new(config, args.seed).context("invalid simulator configuration")?;
    let scenes = args.range.range()?;
    let mut progress = ProgressBar::new("scenes", args.range.scenes);
    for (n, i) in scenes.clone().enumerate() {
        let scene = learned_scene(&model, &sim.scene(i)).with_context(|| format!("predicting scene {i}"))?;
        let report = crate::publish::send_scene(
            publisher,
            sim.config(),
            args.seed,
            &scene,
            worker_id,
            &args.model_version,
            i,
            Resend::Copy, // the model's outputs: kept, not computed again
        )?;
        metrics.sent(report.waited);
        crate::commands::worker::feed_acks(publisher, metrics);
        progress.update(n as u64 + 1);
    }
    progress.finish();
    if crate::cli::json_logs() {
        tracing::info!(target: "tessera::worker", worker = worker_id, first = scenes.start, end = scenes.end,
            checkpoint = %args.checkpoint.display(), "published scenes with the learned model (detections simulated)");
    } else {
        eprintln!(
            "worker {worker_id}: published scenes {}..{} with the learned model {} (detections simulated)",
            scenes.start,
            scenes.end,
            args.checkpoint.display()
        );
    }
    Ok(())
}
