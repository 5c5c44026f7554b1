//! `tessera aggregate`: the long-running scoring service.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use tessera_aggregate::{AggregateConfig, DatasetConfig, Metrics, Status, StopReason};
use tessera_config::Config;
use tessera_core::geometry::GridShape;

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
    /// Dataset directory (scenes/, regions/, detections/, _tessera/) [default:
    /// aggregate.out of the configuration; one of the two is required].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Region grid HxW (rows along y, columns along x); 1x1 is whole scenes [default:
    /// grid.rows x grid.cols, 20x20].
    #[arg(long)]
    grid: Option<GridShape>,
    /// Pipeline name (iceoryx2 prefix and service name) [default: transport.service,
    /// "tessera"]; the other transport limits are `[transport]` of the configuration.
    #[arg(long)]
    service: Option<String>,
    /// Stop once this many scenes are committed in the dataset (counting earlier runs).
    #[arg(long)]
    expect: Option<u64>,
    /// Stop after this many seconds without a scene.
    #[arg(long)]
    idle_exit: Option<f64>,
    /// Commit a partition's file after this many scenes [default: aggregate.roll_scenes, 2048].
    #[arg(long)]
    roll_scenes: Option<usize>,
    /// Commit a partition's file after this many seconds [default: aggregate.roll_secs, 30].
    #[arg(long)]
    roll_secs: Option<f64>,
    /// Most scenes held uncommitted over all partitions (bounds memory); beyond it the
    /// oldest partitions are committed early [default: aggregate.max_pending, 8192].
    #[arg(long)]
    max_pending: Option<usize>,
    /// Cost model (JSON, unknown fields refused; replaces `[cost]` of the configuration,
    /// whose default is 1 per actor).
    #[arg(long)]
    cost_model: Option<PathBuf>,
    /// Repair the dataset instead of aggregating: forget every commit one of whose files is
    /// missing (its other files are removed), so that its scenes can be sent again; report
    /// what was forgotten, and exit.
    #[arg(long)]
    repair: bool,
    /// Serve /metrics (Prometheus text), /healthz and /readyz on HOST:PORT (port 0: a free
    /// port, printed at start). See docs/metrics.md.
    #[arg(long, value_name = "HOST:PORT")]
    metrics_addr: Option<String>,
    /// Do not publish commit acknowledgements (workers started with acknowledgements then
    /// time out); for measuring their cost.
    #[arg(long)]
    no_acks: bool,
}

/// The aggregator's numbers on the endpoint.
struct Probes(Metrics);

impl tessera_observe::Probes for Probes {
    fn metrics(&self) -> String {
        self.0.render()
    }
    fn health(&self) -> Result<(), String> {
        self.0.health()
    }
    fn ready(&self) -> Result<(), String> {
        self.0.ready()
    }
}

/// Binds `--metrics-addr` (before the dataset opens, so a taken port fails at once) and
/// serves `metrics` on it.
fn serve_metrics(addr: &str, metrics: &Metrics) -> Result<()> {
    let endpoint = tessera_observe::Endpoint::bind(addr).context("--metrics-addr")?;
    let at = endpoint.local_addr();
    endpoint.serve(Probes(metrics.clone())).context("starting the metrics endpoint")?;
    if crate::cli::json_logs() {
        tracing::info!(target: "tessera::aggregate", addr = %at, "serving /metrics, /healthz and /readyz");
    } else {
        eprintln!("aggregate: serving /metrics, /healthz and /readyz on http://{at}");
    }
    Ok(())
}

/// The status line (an event with the same numbers under `--log-format json`).
fn status_line(s: &Status) {
    if crate::cli::json_logs() {
        tracing::info!(
            target: "tessera::aggregate",
            committed = s.committed,
            pending = s.pending,
            scoring = s.scoring,
            rate = s.rate,
            rejected = s.rejected,
            duplicates = s.duplicates,
            conflicts = s.conflicts,
            gaps = s.gaps,
            waiting_for_space = s.waiting_for_space,
            "status"
        );
        return;
    }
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

/// Runs `tessera aggregate` with the configuration `cfg`: each flag not given takes its
/// key's value (`[transport]`, `[aggregate]`, `[grid]`, `[cost]`).
pub fn run(args: AggregateArgs, cfg: &Config) -> Result<()> {
    let out = match (&args.out, cfg.aggregate.out.as_str()) {
        (Some(out), _) => out.clone(),
        (None, "") => {
            anyhow::bail!("no dataset directory: give --out, or set aggregate.out in the configuration")
        }
        (None, out) => PathBuf::from(out),
    };
    if args.repair {
        return repair(&out);
    }
    let mut transport = cfg.transport.clone();
    if let Some(service) = &args.service {
        transport.service = service.clone();
        transport.validate().context("invalid --service")?;
    }
    transport.acks.enabled = !args.no_acks;
    let mut dataset = DatasetConfig::new(&out);
    dataset.classes = cfg.classes().context("classes.names in the configuration")?;
    dataset.roll_scenes = args.roll_scenes.unwrap_or(cfg.aggregate.roll_scenes).max(1);
    dataset.roll_age = seconds("--roll-secs", args.roll_secs.unwrap_or(cfg.aggregate.roll_secs))?;
    dataset.max_pending_scenes = args.max_pending.unwrap_or(cfg.aggregate.max_pending).max(1);
    let grid = match args.grid {
        Some(grid) => grid,
        None => cfg.grid_shape().context("grid in the configuration")?,
    };
    let config = AggregateConfig {
        transport,
        dataset,
        grid,
        cost: load_cost_model(args.cost_model.as_ref(), cfg)?,
        expect: args.expect,
        idle_exit: args.idle_exit.map(|s| seconds("--idle-exit", s)).transpose()?,
    };
    let metrics = Metrics::new();
    if let Some(addr) = &args.metrics_addr {
        serve_metrics(addr, &metrics)?;
    }
    let report = tessera_aggregate::run_observed(config, &metrics, &mut status_line)
        .with_context(|| format!("aggregating into {}", out.display()))?;
    let r = &report.recovery;
    let (why, s) = (stop_reason(report.reason), &report.status);
    if crate::cli::json_logs() {
        tracing::info!(
            target: "tessera::aggregate",
            reason = why,
            committed = s.committed,
            accepted = s.accepted,
            rejected = s.rejected,
            duplicates = s.duplicates,
            conflicts = s.conflicts,
            rolled_forward = r.rolled_forward,
            removed_in_progress = r.removed_in_progress,
            torn_record = r.torn_record,
            out = %out.display(),
            "stopped"
        );
        return Ok(());
    }
    if r.rolled_forward + r.removed_in_progress > 0 || r.torn_record {
        eprintln!(
            "aggregate: recovery rolled {} files forward, removed {} in-progress files{}",
            r.rolled_forward,
            r.removed_in_progress,
            if r.torn_record { ", truncated a torn commit record" } else { "" }
        );
    }
    eprintln!(
        "aggregate: stopped ({why}); {} scenes committed in {}, {} accepted this run, {} rejected, {} duplicates, {} conflicts",
        s.committed,
        out.display(),
        s.accepted,
        s.rejected,
        s.duplicates,
        s.conflicts
    );
    Ok(())
}

fn stop_reason(reason: StopReason) -> &'static str {
    match reason {
        StopReason::Expected => "expected scenes committed",
        StopReason::Idle => "idle",
        StopReason::Interrupted => "interrupted",
        StopReason::Terminated => "terminated",
    }
}
