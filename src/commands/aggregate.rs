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
///
/// One aggregator per dataset: a second one on the same --out is refused, naming the PID of
/// the first (the lock is `<out>/_tessera/aggregate.lock`; a killed aggregator leaves none).
///
/// A copy of a scene already committed for the same model version is dropped when its
/// content is the same, and refused as a conflict (logged with both workers) when it is not.
///
/// Recovery: if a committed file was deleted, the dataset does not open and the error names
/// the file and its commit. `tessera aggregate --out <dir> --repair` then forgets every such
/// commit (removing its other files) and says what it forgot; start the aggregator again
/// and re-send those scenes: they are committed once.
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
    /// Repair the dataset instead of aggregating: forget every commit one of whose files is
    /// missing (its other files are removed), so that its scenes can be sent again; report
    /// what was forgotten, and exit.
    #[arg(long)]
    repair: bool,
    /// Do not publish commit acknowledgements (workers started with acknowledgements then
    /// time out); for measuring their cost.
    #[arg(long)]
    no_acks: bool,
}

fn seconds(name: &str, s: f64) -> Result<Duration> {
    Duration::try_from_secs_f64(s)
        .map_err(|_| anyhow::anyhow!("{name} = {s} is not a non-negative number of seconds"))
}

/// `tessera aggregate --repair`.
fn repair(out: &std::path::Path) -> Result<()> {
    let repaired =
        tessera_aggregate::Dataset::repair(out).with_context(|| format!("repairing {}", out.display()))?;
    for (commit, f) in &repaired.forgotten {
        eprintln!(
            "aggregate: forgot commit {commit} ({} scenes): missing {}; removed {}",
            f.scenes,
            f.missing.join(", "),
            if f.removed.is_empty() { "nothing".to_owned() } else { f.removed.join(", ") }
        );
    }
    let scenes: u64 = repaired.forgotten.iter().map(|(_, f)| f.scenes).sum();
    eprintln!(
        "aggregate: repaired {}: {} of {} commits forgotten, {scenes} scenes to send again",
        out.display(),
        repaired.forgotten.len(),
        repaired.commits
    );
    Ok(())
}

/// Runs `tessera aggregate`.
pub fn run(args: AggregateArgs) -> Result<()> {
    if args.repair {
        return repair(&args.out);
    }
    let mut transport = TransportConfig::for_service(&args.service);
    transport.acks.enabled = !args.no_acks;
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
            "aggregate: {} committed, {} pending, {} scoring | {:.0} scenes/s (last {} s) | {} rejected, {} duplicates, {} conflicts, {} gaps{}",
            s.committed,
            s.pending,
            s.scoring,
            s.rate,
            tessera_aggregate::RATE_WINDOW.as_secs(),
            s.rejected,
            s.duplicates,
            s.conflicts,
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
    let s = &report.status;
    eprintln!(
        "aggregate: stopped ({why}); {} scenes committed in {}, {} accepted this run, {} rejected, {} duplicates, {} conflicts",
        s.committed,
        args.out.display(),
        s.accepted,
        s.rejected,
        s.duplicates,
        s.conflicts
    );
    Ok(())
}
