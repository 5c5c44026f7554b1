//! `tessera experiment`: the closed loop with a learned model (issue 17), one command.
//!
//! Reads a JSON configuration (`tessera_experiment::ExperimentConfig`; missing fields take
//! their defaults), runs every method for every seed and the density experiment, and writes
//! `<out>/results.parquet`, `<out>/results.md` (with the command line and the commit that
//! made them) and `<out>/config.json`. Scratch (ledgers, batches, scored pools) goes to
//! `<out>/work/` and is removed at the end unless `--keep-work`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use tessera_experiment::{ExperimentConfig, ResultRow, report};

/// Run the paper's protocol with a model Tessera trains (simulated scenes and labels).
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// The configuration (JSON); without it, the defaults (the full run).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory (created; must not hold a previous run's results).
    #[arg(long, default_value = "tessera-experiment")]
    out: PathBuf,
    /// Keep the scratch directory (ledgers, batches).
    #[arg(long)]
    keep_work: bool,
    /// Save every method's last model of every seed as `<out>/checkpoints/<method>-seed<k>.safetensors`
    /// (what `tessera worker model --checkpoint` publishes).
    #[arg(long)]
    checkpoints: bool,
}

/// Runs `tessera experiment`.
pub fn run(args: ExperimentArgs) -> Result<()> {
    let config: ExperimentConfig = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?
        }
        None => ExperimentConfig::default(),
    };
    config.validate()?;
    if args.out.join("results.parquet").exists() {
        bail!("{} already holds results; choose another --out", args.out.display());
    }
    let work = args.out.join("work");
    if work.exists() {
        std::fs::remove_dir_all(&work).with_context(|| format!("clearing {}", work.display()))?;
    }
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let started = Instant::now();
    eprintln!(
        "experiment: {} pool + {} test scenes (simulated), {} methods x {} seeds x {} iterations, {} densities; learned model in the loop",
        config.pool_scenes,
        config.test_scenes,
        config.methods.len(),
        config.seeds.len(),
        config.iterations,
        config.densities.len()
    );
    let checkpoints = args.checkpoints.then(|| args.out.join("checkpoints"));
    let rows = tessera_experiment::run(&config, &work, checkpoints.as_deref(), &mut |r: &ResultRow| {
        eprintln!(
            "experiment: [{:>5.0} s] {} r={} seed {} it {}: {} labeled actors, meanADE moving {:.3}, minADE moving {:.3} ({:.0} actor-epochs/s)",
            started.elapsed().as_secs_f64(),
            r.method,
            r.density,
            r.seed,
            r.iteration,
            r.labeled_actors,
            r.eval.moving.mean_ade,
            r.eval.moving.min_ade,
            r.actor_epochs_per_second
        );
    })?;
    let seconds = started.elapsed().as_secs_f64();
    let command: Vec<String> = std::env::args().collect();
    let commit = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_else(|| "unknown".into());
    let header = format!(
        "# Learned model in the loop: results\n\n\
         Simulated scenes, detections and labels; the trajectory predictor is trained by Tessera \
         (`tessera-learn`), and its outputs are all that selection reads.\n\n\
         - command: `{}`\n- commit: `{commit}`\n- wall time: {seconds:.0} s on {} cores\n- config: `config.json` beside this file\n",
        command.join(" "),
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
    );
    std::fs::create_dir_all(&args.out)?;
    let parquet = args.out.join("results.parquet");
    report::write_parquet(&rows, &parquet)?;
    let md = args.out.join("results.md");
    std::fs::write(&md, report::markdown(&config, &rows, &header))
        .with_context(|| md.display().to_string())?;
    let cfg = args.out.join("config.json");
    std::fs::write(&cfg, serde_json::to_string_pretty(&config)? + "\n")
        .with_context(|| cfg.display().to_string())?;
    if !args.keep_work {
        std::fs::remove_dir_all(&work).with_context(|| format!("removing {}", work.display()))?;
    }
    eprintln!("experiment: done in {seconds:.0} s; {} and {}", md.display(), parquet.display());
    Ok(())
}
