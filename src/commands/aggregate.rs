//! `tessera aggregate`: the long-running scoring service.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use tessera_aggregate::{AggregateConfig, DatasetConfig, StopReason};
use tessera_core::geometry::GridShape;
use tessera_transport::TransportConfig;

use crate::args::load_cost_model;

/// Receive scene predictions from shared memory, score every region, commit Parquet.
///
/// Runs until SIGTERM/SIGINT (then drains, commits and exits 0), until --expect scenes are
/// committed, or until --idle-exit seconds pass without a scene.
#[derive(Debug, Args)]
pub struct AggregateArgs {
    /// Dataset directory (scenes/, regions/, detections/, _tessera/).
    #[arg(long)]
    out: PathBuf,
    /// Region grid HxW (rows along y, columns along x); 1x1 is whole scenes.
    #[arg(long, default_value = "20x20")]
    grid: GridShape,
    /// Pipeline name (iceoryx2 prefix and service name).
    #[arg(long, default_value = "tessera")]
    service: String,
    /// Stop once this many scenes are committed in the dataset (counting earlier runs).
    #[arg(long)]
    expect: Option<u64>,
    /// Stop after this many seconds without a scene.
    #[arg(long)]
    idle_exit: Option<f64>,
    /// Commit a partition's file after this many scenes.
    #[arg(long, default_value_t = 2048)]
    roll_scenes: usize,
    /// Commit a partition's file after this many seconds.
    #[arg(long, default_value_t = 30.0)]
    roll_secs: f64,
    /// Most scenes held uncommitted over all partitions (bounds memory); beyond it the
    /// oldest partitions are committed early.
    #[arg(long, default_value_t = 8192)]
    max_pending: usize,
    /// Cost model (JSON, unknown fields refused); default: 1 per actor.
    #[arg(long)]
    cost_model: Option<PathBuf>,
}

fn seconds(name: &str, s: f64) -> Result<Duration> {
    Duration::try_from_secs_f64(s)
        .map_err(|_| anyhow::anyhow!("{name} = {s} is not a non-negative number of seconds"))
}

/// Runs `tessera aggregate`.
pub fn run(args: AggregateArgs) -> Result<()> {
    let transport = TransportConfig::for_service(&args.service);
    transport.validate().context("invalid --service")?;
    let mut dataset = DatasetConfig::new(&args.out);
    dataset.roll_scenes = args.roll_scenes.max(1);
    dataset.roll_age = seconds("--roll-secs", args.roll_secs)?;
    dataset.max_pending_scenes = args.max_pending.max(1);
    let config = AggregateConfig {
        transport,
        dataset,
        grid: args.grid,
        cost: load_cost_model(args.cost_model.as_ref())?,
        expect: args.expect,
        idle_exit: args.idle_exit.map(|s| seconds("--idle-exit", s)).transpose()?,
    };
    let report = tessera_aggregate::run(config, &mut |s| {
        eprintln!(
            "aggregate: {} committed, {} pending, {} scoring | {:.0} scenes/s | {} rejected, {} duplicates, {} gaps{}",
            s.committed,
            s.pending,
            s.scoring,
            s.rate,
            s.rejected,
            s.duplicates,
            s.gaps,
            if s.waiting_for_space { " | the disk is full: waiting for space" } else { "" }
        );
    })
    .with_context(|| format!("aggregating into {}", args.out.display()))?;
    let r = &report.recovery;
    if r.rolled_forward + r.removed_in_progress > 0 || r.torn_record {
        eprintln!(
            "aggregate: recovery rolled {} files forward, removed {} in-progress files{}",
            r.rolled_forward,
            r.removed_in_progress,
            if r.torn_record { ", truncated a torn commit record" } else { "" }
        );
    }
    let why = match report.reason {
        StopReason::Expected => "expected scenes committed",
        StopReason::Idle => "idle",
        StopReason::Interrupted => "interrupted",
        StopReason::Terminated => "terminated",
    };
    eprintln!(
        "aggregate: stopped ({why}); {} scenes committed in {}, {} accepted this run",
        report.status.committed,
        args.out.display(),
        report.status.accepted
    );
    Ok(())
}
