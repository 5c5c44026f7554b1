//! `tessera worker sim|replay|model`: built-in workers publishing scenes over shared memory.
//!
//! With acknowledgements on (the default), a worker exits 0 only once the aggregator has
//! acknowledged every scene it sent as committed; after `--ack-timeout` it exits non-zero
//! naming the scenes still unacknowledged (and any the aggregator refused).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use tessera_observe::WorkerMetrics;
use tessera_transport::replay::{ReplayEvent, replay_dir};
use tessera_transport::{AckError, ScenePublisher, termination_requested};

use crate::args::{SceneRange, SimPool};
use crate::progress::ProgressBar;

/// Publish scenes to the aggregator over shared memory.
#[derive(Debug, Args)]
pub struct WorkerArgs {
    #[command(subcommand)]
    kind: WorkerKind,
    /// Pipeline name (iceoryx2 prefix and service name) [default: transport.service of the
    /// configuration, "tessera"]; the other transport limits are `[transport]`.
    #[arg(long, global = true)]
    service: Option<String>,
    /// This worker's id (unique among the pipeline's workers).
    #[arg(long, global = true, default_value_t = 0)]
    worker_id: u32,
    // The metrics endpoint (see `serve_metrics`).
    /// Serve /metrics (Prometheus text), /healthz and /readyz on HOST:PORT while the worker
    /// runs (port 0: a free port, printed at start). See docs/metrics.md.
    #[arg(long, global = true, value_name = "HOST:PORT")]
    metrics_addr: Option<String>,
    /// Do not wait for commit acknowledgements: exit once every scene reached an aggregator
    /// (a scene an aggregator held uncommitted when it died is then lost). Same as
    /// `transport.acks.enabled = false`.
    #[arg(long, global = true)]
    no_acks: bool,
    /// Seconds to wait for the last acknowledgements (and, while the buffer of
    /// unacknowledged scenes is full, for room in it) before exiting non-zero naming the
    /// unacknowledged scenes. Default: `transport.acks.timeout_ms` (120 s).
    #[arg(long, global = true)]
    ack_timeout: Option<f64>,
    /// Bytes of scenes kept until acknowledged (600 per scene, plus the payload of each one
    /// kept as a copy: `worker model`'s; `sim` and `replay` keep a reference); sending waits
    /// when they are reached. Default: `transport.acks.unacked_bytes` (512 MiB).
    #[arg(long, global = true)]
    unacked_bytes: Option<usize>,
    /// Seconds a single delivery waits for an aggregator (its buffer full, or none there).
    /// With acknowledgements the scene is kept and resent after that; without, the worker
    /// fails. Default: `transport.publish_timeout_ms` (30 s).
    #[arg(long, global = true)]
    publish_timeout: Option<f64>,
}

/// The worker's numbers, served on `--metrics-addr` when given (bound before the publisher
/// opens, so a taken port fails at once). The loops feed it: `sent` per scene, and the
/// acknowledging publisher `set_unacked` / `set_ack_lag`.
fn serve_metrics(addr: Option<&str>, worker_id: u32) -> Result<tessera_observe::WorkerMetrics> {
    let metrics = tessera_observe::WorkerMetrics::new(worker_id);
    if let Some(addr) = addr {
        let endpoint = tessera_observe::Endpoint::bind(addr).context("--metrics-addr")?;
        let at = endpoint.local_addr();
        endpoint.serve(metrics.clone()).context("starting the metrics endpoint")?;
        if crate::cli::json_logs() {
            tracing::info!(target: "tessera::worker", worker = worker_id, addr = %at, "serving /metrics, /healthz and /readyz");
        } else {
            eprintln!("worker {worker_id}: serving /metrics, /healthz and /readyz on http://{at}");
        }
    }
    Ok(metrics)
}

#[derive(Debug, Subcommand)]
enum WorkerKind {
    /// Publish the simulator's scenes first..first+N of the seeded pool (simulated outputs,
    /// not a trained model). Several can run at once with disjoint ranges.
    Sim {
        #[command(flatten)]
        range: SceneRange,
        #[command(flatten)]
        pool: SimPool,
    },
    /// Publish the simulator's scenes with a learned model's prediction outputs (mixture
    /// weights, predicted loss, scene embedding; detections stay simulated).
    Model(crate::commands::worker_model::ModelArgs),
    /// Publish the prediction logs (*.tpl) of a directory, in file-name order; with
    /// `--follow`, every log that appears in it until SIGTERM.
    Replay {
        /// Directory of prediction logs.
        #[arg(long = "data", value_name = "DIR")]
        dir: PathBuf,
        /// Keep publishing logs as they appear, checkpointing each once all its scenes are
        /// acknowledged as committed (a restart re-sends nothing committed) and quarantining
        /// torn or invalid ones. A log is complete once it has its final `*.tpl` name: write
        /// it as `NAME.tpl.partial` (any other name) and rename it.
        #[arg(long)]
        follow: bool,
        /// With `--follow`: seconds between two scans of the directory (file events wake it
        /// sooner).
        #[arg(long, default_value_t = 1.0, requires = "follow")]
        poll_interval: f64,
        /// With `--follow`: no file events, scans only (network filesystems, where other
        /// hosts' writes raise no event).
        #[arg(long, requires = "follow")]
        poll_only: bool,
        /// With `--follow`: the checkpoint file (default `DIR/.tessera-follow/checkpoint.json`).
        #[arg(long, requires = "follow")]
        checkpoint: Option<PathBuf>,
        /// With `--follow`: where refused logs go, each with a `.reason.json` (default
        /// `DIR/.tessera-follow/quarantine`; must be on DIR's filesystem).
        #[arg(long, requires = "follow")]
        quarantine: Option<PathBuf>,
    },
}

fn seconds(flag: &str, s: f64) -> Result<Duration> {
    Duration::try_from_secs_f64(s)
        .map_err(|_| anyhow::anyhow!("{flag} {s} is not a non-negative number of seconds"))
}

/// Runs `tessera worker` with the configuration `cfg` (`[transport]`, acknowledgements
/// included; each flag overrides its key).
pub fn run(args: WorkerArgs, cfg: &tessera_config::Config) -> Result<()> {
    // --- config wiring (h-config): `[transport]` of the configuration, flags over it.
    let mut transport = cfg.transport.clone();
    if let Some(service) = &args.service {
        transport.service = service.clone();
    }
    if let Some(s) = args.publish_timeout {
        transport.publish_timeout_ms = seconds("--publish-timeout", s)?.as_millis().max(1) as u64;
    }
    if let Some(s) = args.ack_timeout {
        transport.acks.timeout_ms = seconds("--ack-timeout", s)?.as_millis().max(1) as u64;
    }
    if let Some(b) = args.unacked_bytes {
        transport.acks.unacked_bytes = b;
    }
    transport.acks.enabled &= !args.no_acks;
    let ack_timeout = transport.acks.timeout();
    transport.validate().context("invalid transport options (--service, --unacked-bytes, timeouts)")?;
    // --- end of config wiring.
    let metrics = serve_metrics(args.metrics_addr.as_deref(), args.worker_id)?;
    let publisher =
        ScenePublisher::open(&transport, args.worker_id).context("opening the prediction service")?;
    metrics.set_ready(true);
    match args.kind {
        WorkerKind::Sim { range, pool } => {
            // The simulator's model has its three classes; another [classes] list is an error.
            tessera_sim::SimClass::check_vocabulary(&cfg.classes()?)?;
            let scenes = range.range()?;
            let sim = std::sync::Arc::new(pool.simulator()?);
            let model_version = &pool.model_version;
            // Deterministic: a resend renders the scene again instead of keeping a copy.
            let source = std::sync::Arc::new(crate::publish::SimSource::new(
                sim.clone(),
                args.worker_id,
                model_version,
            ));
            let mut progress = ProgressBar::new("scenes", range.scenes);
            for (n, i) in scenes.clone().enumerate() {
                let report = crate::publish::send_scene(
                    &publisher,
                    sim.config(),
                    sim.seed(),
                    &sim.scene(i),
                    args.worker_id,
                    model_version,
                    i,
                    source.resend(i),
                )?;
                metrics.sent(report.waited);
                feed_acks(&publisher, &metrics);
                progress.update(n as u64 + 1);
            }
            progress.finish();
            if crate::cli::json_logs() {
                tracing::info!(target: "tessera::worker", worker = args.worker_id, first = scenes.start,
                    end = scenes.end, "published simulated scenes");
            } else {
                eprintln!(
                    "worker {}: published simulated scenes {}..{}",
                    args.worker_id, scenes.start, scenes.end
                );
            }
        }
        WorkerKind::Model(m) => {
            crate::commands::worker_model::publish(&publisher, args.worker_id, m, &metrics)?
        }
        WorkerKind::Replay { dir, follow: true, poll_interval, poll_only, checkpoint, quarantine } => {
            if !transport.acks.enabled {
                anyhow::bail!(
                    "--follow checkpoints the logs the aggregator acknowledged: it cannot run with \
                     acknowledgements off (--no-acks, transport.acks.enabled = false)"
                );
            }
            let config = crate::commands::follow::config(
                &dir,
                poll_interval,
                poll_only,
                checkpoint.as_deref(),
                quarantine.as_deref(),
            )?;
            return crate::commands::follow::follow(
                &publisher,
                args.worker_id,
                config,
                ack_timeout,
                &metrics,
            );
        }
        WorkerKind::Replay { dir, .. } => replay(&publisher, &dir, &metrics)?,
    }
    if transport.acks.enabled {
        wait_acked(&publisher, args.worker_id, ack_timeout, &metrics)?;
    }
    Ok(())
}

/// Longest single wait for acknowledgements: the metrics are fed, and SIGTERM seen, once per step.
const ACK_STEP: Duration = Duration::from_secs(1);

/// Feeds the acknowledging publisher's numbers (unacknowledged scenes, the oldest one's wait)
/// to the worker's metrics; nothing with acknowledgements off.
pub fn feed_acks(publisher: &ScenePublisher, metrics: &WorkerMetrics) {
    if let (Some((unacked, _bytes)), Some(lag)) = (publisher.unacked(), publisher.ack_lag()) {
        metrics.set_unacked(unacked as u64);
        metrics.set_ack_lag(lag);
    }
}

/// Waits until every scene sent is acknowledged as committed, in steps of [`ACK_STEP`] that
/// feed the metrics; SIGTERM/SIGINT ends the wait with the error naming what is unacknowledged.
fn wait_acked(
    publisher: &ScenePublisher,
    worker_id: u32,
    timeout: Duration,
    metrics: &WorkerMetrics,
) -> Result<()> {
    let start = std::time::Instant::now();
    let report = loop {
        feed_acks(publisher, metrics);
        let step = ACK_STEP.min(timeout.saturating_sub(start.elapsed()));
        match publisher.wait_acked(step) {
            Ok(report) => break report,
            Err(AckError::Incomplete { unacked, first_unacked, refused, first_refused, .. }) => {
                let stop = termination_requested();
                if unacked > 0 && !stop && start.elapsed() < timeout {
                    continue;
                }
                feed_acks(publisher, metrics);
                let waited = start.elapsed();
                let e = AckError::Incomplete { unacked, first_unacked, refused, first_refused, waited };
                let why = if stop { ": stopped by a signal" } else { "" };
                return Err(e).with_context(|| format!("worker {worker_id}{why}"));
            }
            Err(e) => return Err(e).with_context(|| format!("worker {worker_id}")),
        }
    };
    feed_acks(publisher, metrics);
    let c = report.counts;
    if crate::cli::json_logs() {
        tracing::info!(target: "tessera::worker", worker = worker_id, committed = c.committed,
            duplicates = c.duplicates, resent = report.resent, instances = report.instances,
            "every scene acknowledged");
    } else {
        eprintln!(
            "worker {worker_id}: every scene acknowledged: {} committed, {} already committed (duplicates), \
             {} resent, {} aggregator instance(s)",
            c.committed, c.duplicates, report.resent, report.instances
        );
    }
    Ok(())
}

/// Replays the logs of `dir`, counting what it sends in `metrics` and reporting what it
/// skips on stderr.
fn replay(publisher: &ScenePublisher, dir: &Path, metrics: &WorkerMetrics) -> Result<()> {
    let json = crate::cli::json_logs();
    let report = replay_dir(publisher, dir, &mut |event| match event {
        ReplayEvent::Sent { waited, .. } => {
            metrics.sent(waited);
            feed_acks(publisher, metrics);
        }
        ReplayEvent::Skipped { path, at, error } if json => {
            tracing::warn!(target: "tessera::worker", path = %path.display(), at, error = %error,
                "record unreadable; continuing with the next file")
        }
        ReplayEvent::Skipped { path, at, error } => {
            eprintln!(
                "worker: {}: record at byte {at}: {error}; continuing with the next file",
                path.display()
            )
        }
        ReplayEvent::Refused { path, error } if json => {
            tracing::warn!(target: "tessera::worker", path = %path.display(), error = %error, "record refused; skipped")
        }
        ReplayEvent::Refused { path, error } => eprintln!("worker: {}: {error}; skipped", path.display()),
    })?;
    if json {
        tracing::info!(target: "tessera::worker", sent = report.sent, logs = report.logs,
            refused = report.refused, "replayed");
    } else {
        eprintln!(
            "worker: replayed {} scenes from {} logs ({} refused)",
            report.sent, report.logs, report.refused
        );
    }
    Ok(())
}
