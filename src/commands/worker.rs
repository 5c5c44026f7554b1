//! `tessera worker sim|replay`: built-in workers publishing scenes over shared memory.

use std::fs::File;
use std::io::BufReader;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use tessera_message::{LogError, LogReader};
use tessera_transport::{LoanError, ReadLoanError, ScenePublisher, TransportConfig};

use crate::commands::sim::{SceneRange, SimPool};
use crate::progress::Progress;

/// Publish scenes to the aggregator over shared memory.
#[derive(Debug, Args)]
pub struct WorkerArgs {
    #[command(subcommand)]
    kind: WorkerKind,
    /// Pipeline name (iceoryx2 prefix and service name).
    #[arg(long, global = true, default_value = "tessera")]
    service: String,
    /// This worker's id (unique among the pipeline's workers).
    #[arg(long, global = true, default_value_t = 0)]
    worker_id: u32,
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
    /// Publish the prediction logs (*.tpl) of a directory, in file-name order.
    Replay {
        /// Directory of prediction logs.
        dir: PathBuf,
    },
}

/// Runs `tessera worker`.
pub fn run(args: WorkerArgs) -> Result<()> {
    let transport = TransportConfig::for_service(&args.service);
    transport.validate().context("invalid --service")?;
    let publisher =
        ScenePublisher::open(&transport, args.worker_id).context("opening the prediction service")?;
    match args.kind {
        WorkerKind::Sim { range, pool } => {
            let scenes = range.range()?;
            let sim = pool.simulator()?;
            let model_version = &pool.model_version;
            let mut progress = Progress::new("scenes", range.scenes);
            for (n, i) in scenes.clone().enumerate() {
                let scene = sim.scene(i);
                let dims = scene.message_dims(sim.config())?;
                let meta = scene.message_meta(sim.config(), args.worker_id, 0, model_version);
                let mut loaned = publisher.loan(&meta, dims).with_context(|| format!("scene {i}"))?;
                scene.write_message(&mut loaned.encoder()).with_context(|| format!("scene {i}"))?;
                loaned.finish().send().with_context(|| format!("sending scene {i}"))?;
                progress.update(n as u64 + 1);
            }
            progress.finish();
            eprintln!(
                "worker {}: published simulated scenes {}..{}",
                args.worker_id, scenes.start, scenes.end
            );
        }
        WorkerKind::Model(m) => crate::commands::worker_model::publish(&publisher, args.worker_id, m)?,
        WorkerKind::Replay { dir } => replay(&publisher, &dir)?,
    }
    Ok(())
}

/// Why reading a replayed record's payload stopped: the log's framing, or the read into the
/// loan.
#[derive(Debug)]
enum Step {
    Log(LogError),
    Read(ReadLoanError),
}

impl From<LogError> for Step {
    fn from(e: LogError) -> Self {
        Step::Log(e)
    }
}

impl std::fmt::Display for Step {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Step::Log(e) => e.fmt(f),
            Step::Read(e) => e.fmt(f),
        }
    }
}

/// Reports why the rest of a log is skipped: the record at byte `at` could not be read.
fn skip_rest(path: &std::path::Path, at: u64, e: &dyn std::fmt::Display) {
    eprintln!("worker: {}: record at byte {at}: {e}; continuing with the next file", path.display());
}

fn replay(publisher: &ScenePublisher, dir: &PathBuf) -> Result<()> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "tpl"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("{} holds no prediction logs (*.tpl)", dir.display());
    }
    let (mut sent, mut refused) = (0u64, 0u64);
    // Each record is read straight into its loaned sample (one copy from the page cache, no
    // zeroing: `loan_read`), then validated before it is sent. A small read buffer: the
    // headers come through it, the payloads are read past it.
    for path in &files {
        let file = File::open(path).with_context(|| format!("opening {}", path.display()))?;
        let mut reader = LogReader::new(BufReader::with_capacity(16 << 10, file))
            .with_context(|| path.display().to_string())?;
        loop {
            let header = match reader.read_header() {
                Ok(Some(h)) => h,
                Ok(None) => break,
                Err(e) => {
                    skip_rest(path, reader.offset(), &e);
                    break;
                }
            };
            let scene_id = header.scene_id;
            let loan = match reader
                .read_payload_with(|input| publisher.loan_read(&header, input).map_err(Step::Read))
            {
                Ok(loan) => loan,
                Err(Step::Read(ReadLoanError::Loan(e))) => {
                    return Err(e).with_context(|| format!("loaning for scene {scene_id}"));
                }
                Err(e) => {
                    skip_rest(path, reader.offset(), &e);
                    break;
                }
            };
            let filled = match loan.finish() {
                Ok(f) => f,
                Err(LoanError::Invalid(e)) => {
                    refused += 1;
                    eprintln!("worker: {}: {e}; skipped", path.display());
                    continue;
                }
                Err(e) => return Err(e).with_context(|| format!("scene {scene_id}")),
            };
            filled.send().with_context(|| format!("sending scene {scene_id}"))?;
            sent += 1;
        }
    }
    eprintln!("worker: replayed {sent} scenes from {} logs ({refused} refused)", files.len());
    Ok(())
}
