//! `tessera loop`: the paper's Algorithm 1 on a scored pool with a full ground truth.

use std::path::PathBuf;
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::Args;
use tessera_active::{LoopContext, label_initial_set, run_iteration};
use tessera_config::Config;
use tessera_labels::{GroundTruth, LedgerDir, build_manifest};
use tessera_select::{Needs, Pool, no_progress};

use crate::args::{ReserveArgs, StrategyArgs, load_cost_model, overshoot_note};

/// Run N active-learning iterations: select, label through the simulated oracle, top up with
/// true costs, record, write the partial-supervision manifest, retrain.
///
/// The pool is treated as unlabeled and its full ground truth as the oracle (the paper's
/// protocol). Outputs: OUT/ledger, OUT/batches, OUT/manifest/iteration-<i>.parquet.
#[derive(Debug, Args)]
pub struct LoopArgs {
    /// Scored dataset (`tessera aggregate`).
    #[arg(long)]
    data: PathBuf,
    /// Ground-truth labels of the pool (e.g. `tessera sim`'s OUT/labels).
    #[arg(long)]
    truth: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Iterations (paper: 5).
    #[arg(long, default_value_t = 5)]
    iterations: u32,
    /// Budget per iteration (paper: 20,000 actors).
    #[arg(long, default_value_t = 20_000.0, allow_negative_numbers = true)]
    budget: f64,
    /// Actors in the initial labeled set X_L^(0), labeled as iteration 0 (paper: 40,000);
    /// whole scenes for scene-level strategies, partial scenes for region-level ones.
    #[arg(long, default_value_t = 40_000)]
    initial: u64,
    /// Command run after each iteration with the manifest path and the iteration appended
    /// (also in TESSERA_MANIFEST and TESSERA_ITERATION); it may retrain and publish new
    /// predictions. Without one, the next iteration rescores with the predictions it has.
    #[arg(long)]
    retrain: Option<String>,
    /// Anchor grid of the manifest's anchor-resolution masks.
    #[arg(long, default_value = "200x200")]
    anchors: tessera_core::geometry::GridShape,
    /// Cost model (JSON; replaces `[cost]` of the configuration, whose default is 1 per actor).
    #[arg(long)]
    cost_model: Option<PathBuf>,
    #[command(flatten)]
    strategy: StrategyArgs,
    #[command(flatten)]
    reserve: ReserveArgs,
}

/// Runs `tessera loop` with the configuration `cfg` (`[select]`, `[cost]`).
pub fn run(args: LoopArgs, cfg: &Config) -> Result<()> {
    let cost_model = load_cost_model(args.cost_model.as_ref(), cfg)?;
    let strategy = args.strategy.config(&cfg.select)?;
    let seed = args.strategy.seed(&cfg.select);
    let reserve = args.reserve.config(&cfg.select)?;
    let mut over = 0u32;
    let needs = Needs { scores: None, embeddings: false };
    let classes = cfg.classes()?;
    let (ledger, _) = LedgerDir::open(args.out.join("ledger"))?;
    let ledger = ledger.with_classes(classes);
    let truth = GroundTruth::read_dir(&args.truth, None, &classes)?;
    for iteration in 0..=args.iterations {
        // Read the pool afresh every iteration: a retraining command may have rescored it.
        let pool = Pool::load(&args.data, args.strategy.model_version.as_deref(), needs, &no_progress)
            .with_context(|| format!("reading {}", args.data.display()))?;
        truth
            .require(pool.scenes().id.iter().copied())
            .with_context(|| format!("ground truth {}", args.truth.display()))?;
        let ctx = LoopContext {
            dataset: &args.data,
            pool: &pool,
            truth: &truth,
            ledger: &ledger,
            batches: args.out.join("batches"),
            strategy: strategy.clone(),
            budget: args.budget,
            seed,
            cost_model,
            reserve,
        };
        if iteration == 0 {
            let cost = label_initial_set(&ctx, args.initial)?;
            eprintln!("loop: initial labeled set: true cost {cost:.0}");
            continue;
        }
        let r = run_iteration(&ctx, iteration)?;
        eprintln!(
            "loop: iteration {iteration}: {} batches, estimated {:.0}, true cost {:.0} of {:.0}, overshoot {:.0}",
            r.batches,
            r.estimated,
            r.spent,
            args.budget,
            r.overshoot()
        );
        if let Some(note) = overshoot_note(r.spent, args.budget) {
            over += 1;
            eprintln!("loop: iteration {iteration}: {note}");
        }
        let state = ledger.read()?;
        let extent = |scene: u64| pool.scene_index(scene).map(|s| pool.extent(s));
        let mut rows = build_manifest(&state, extent, args.anchors.rows(), args.anchors.cols())?;
        tessera_labels::set_scene_keys(&mut rows, |id| pool.scene_index(id).map(|s| pool.scene_key(s)));
        let path = args.out.join("manifest").join(format!("iteration-{iteration}.parquet"));
        std::fs::create_dir_all(path.parent().expect("has a parent"))?;
        tessera_store::tables::write_manifest(&path, &rows)?;
        eprintln!("loop: manifest {} ({} scenes)", path.display(), rows.len());
        if let Some(cmd) = &args.retrain {
            let status = Command::new("sh")
                .args(["-c", &format!("{cmd} \"$@\""), "tessera-retrain"])
                .arg(&path)
                .arg(iteration.to_string())
                .env("TESSERA_MANIFEST", &path)
                .env("TESSERA_ITERATION", iteration.to_string())
                .status()
                .with_context(|| format!("running the retraining command {cmd:?}"))?;
            if !status.success() {
                bail!("the retraining command {cmd:?} failed at iteration {iteration} ({status})");
            }
        }
    }
    eprintln!(
        "loop: {over} of {} iterations overshot the budget {:.0} (true cost above it)",
        args.iterations, args.budget
    );
    Ok(())
}
