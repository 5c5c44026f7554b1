//! `tessera worker replay --follow`: publish every prediction log that appears in a
//! directory, and checkpoint each once the aggregator acknowledged all of its scenes.
//!
//! One log at a time: the follower (`tessera_follow`) hands out a complete, validated log;
//! every record is sent; then the worker waits for the acknowledgements (asking the
//! aggregator to commit early, so this costs a commit, not a roll interval) and writes the
//! checkpoint. A log whose scenes the aggregator refused (a conflict with what it committed,
//! or the scorer) is moved to the quarantine with their names. While no aggregator commits,
//! the worker keeps the log's scenes and waits, saying so every `--ack-timeout`; SIGTERM or
//! SIGINT stops it between steps, and a log not yet acknowledged is sent again by the next
//! run (the aggregator drops the copies it had committed).

use std::time::Duration;

use anyhow::{Context, Result};
use tessera_follow::{FollowConfig, Follower, Next, WatchMode};
use tessera_transport::replay::{ReplayEvent, replay_file};
use tessera_transport::{AckError, ScenePublisher, termination_requested};

/// Longest wait for a new log before checking for SIGTERM again.
const IDLE_STEP: Duration = Duration::from_millis(500);
/// Longest wait for acknowledgements before checking for SIGTERM again.
const ACK_STEP: Duration = Duration::from_secs(1);

/// Follows `config.dir` until SIGTERM/SIGINT. `metrics` (the worker's `--metrics-addr`
/// endpoint) counts the scenes sent and shows the unacknowledged ones and how long the current
/// log has waited for its acknowledgements.
pub fn follow(
    publisher: &ScenePublisher,
    worker_id: u32,
    config: FollowConfig,
    ack_timeout: Duration,
    metrics: &tessera_observe::WorkerMetrics,
) -> Result<()> {
    let dir = config.dir.clone();
    let mut follower =
        Follower::open(config.clone()).with_context(|| format!("following {}", dir.display()))?;
    eprintln!(
        "worker {worker_id}: following {} ({}; checkpoint {}, quarantine {})",
        dir.display(),
        match follower.mode() {
            WatchMode::Events => "file events and a scan every interval",
            WatchMode::Poll => "a scan every interval",
        },
        config.checkpoint.display(),
        config.quarantine.display()
    );
    let (mut logs, mut scenes, mut refused_before) = (0u64, 0u64, 0u64);
    while !termination_requested() {
        let (log, summary) = match follower.next(IDLE_STEP)? {
            Next::Idle => continue,
            Next::Log(log, summary) => (log, summary),
        };
        let mut skipped = Vec::new();
        let sent = replay_file(publisher, &log.path, &mut |event| match event {
            ReplayEvent::Sent { waited, .. } => metrics.sent(waited),
            ReplayEvent::Skipped { at, error, .. } => skipped.push(format!("record at byte {at}: {error}")),
            ReplayEvent::Refused { error, .. } => skipped.push(error.to_string()),
        })
        .with_context(|| format!("publishing {}", log.path.display()))?;
        let published = std::time::Instant::now();
        // Validated whole before publishing: only a log changed since then gets here.
        let mut problem =
            (!skipped.is_empty()).then(|| format!("changed while it was published: {}", skipped.join("; ")));
        let (step, mut waited) = (ACK_STEP.min(ack_timeout), Duration::ZERO);
        loop {
            if let Some((unacked, _bytes)) = publisher.unacked() {
                metrics.set_unacked(unacked as u64);
            }
            metrics.set_ack_lag(published.elapsed());
            // In steps, so that SIGTERM is seen within one while no aggregator commits.
            match publisher.wait_acked(step) {
                Ok(_) => break,
                Err(AckError::Incomplete { unacked: 0, refused, first_refused, .. }) => {
                    if refused > refused_before {
                        let names: Vec<String> = first_refused.iter().map(|s| s.to_string()).collect();
                        problem.get_or_insert(format!(
                            "the aggregator refused {} of its scenes (a conflict with committed content, or \
                             the scorer): {}",
                            refused - refused_before,
                            names.join(", ")
                        ));
                        refused_before = refused;
                    }
                    break;
                }
                Err(AckError::Incomplete { unacked, .. }) if termination_requested() => {
                    eprintln!(
                        "worker {worker_id}: stopping with {unacked} scenes of {} unacknowledged: it is not \
                         checkpointed and the next run sends it again",
                        log.name
                    );
                    return Ok(());
                }
                Err(AckError::Incomplete { unacked, .. }) => {
                    waited += step;
                    if waited >= ack_timeout {
                        eprintln!(
                            "worker {worker_id}: {}: {unacked} scenes still unacknowledged after {:?}; \
                             waiting for an aggregator to commit them",
                            log.name,
                            published.elapsed()
                        );
                        waited = Duration::ZERO;
                    }
                }
                Err(e) => return Err(e).context("waiting for acknowledgements"),
            }
        }
        metrics.set_unacked(publisher.unacked().map_or(0, |(n, _)| n as u64));
        metrics.set_ack_lag(Duration::ZERO);
        match problem {
            Some(reason) => follower.quarantine(&log, &reason)?,
            None => {
                follower.acknowledged(&log, summary.records)?;
                logs += 1;
                scenes += sent.sent;
                eprintln!("worker {worker_id}: {}: {} scenes committed; checkpointed", log.name, sent.sent);
            }
        }
    }
    eprintln!(
        "worker {worker_id}: stopped following {}: {logs} logs ({scenes} scenes) committed this run, {} quarantined",
        dir.display(),
        follower.quarantined()
    );
    Ok(())
}

/// The follower's configuration from `worker replay`'s flags.
pub fn config(
    dir: &std::path::Path,
    poll_interval: f64,
    poll_only: bool,
    checkpoint: Option<&std::path::Path>,
    quarantine: Option<&std::path::Path>,
) -> Result<FollowConfig> {
    let mut c = FollowConfig::new(dir);
    c.poll = Duration::try_from_secs_f64(poll_interval).ok().filter(|d| !d.is_zero()).ok_or_else(|| {
        anyhow::anyhow!("--poll-interval {poll_interval} is not a positive number of seconds")
    })?;
    if poll_only {
        c.mode = WatchMode::Poll;
    }
    if let Some(p) = checkpoint {
        c.checkpoint = p.to_path_buf();
    }
    if let Some(q) = quarantine {
        c.quarantine = q.to_path_buf();
    }
    Ok(c)
}
