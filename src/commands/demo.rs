//! `tessera demo`: the whole loop on a simulated pool, one command, embedded defaults.
//!
//! Simulated workers and the aggregator run as real processes over iceoryx2; then each
//! strategy selects with the same budget, the simulated oracle answers, true costs top the
//! batch up to the budget, and its ledger records everything. The comparison is printed and
//! written to `<out>/comparison.json`, and the report (`tessera report` of the same outputs)
//! to `<out>/report/index.html`; the simulated ground truth is kept in `<out>/truth/labels/`
//! for the report's bird's-eye views.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use tessera_active::{LoopContext, run_iteration};
use tessera_core::CostModel;
use tessera_labels::{GroundTruth, LedgerDir};
use tessera_report::{ComparisonRow, Sources};
use tessera_select::{
    Coarse, Criterion, Fine, Needs, Pool, RandomRegions, RandomScenes, ReserveConfig, StrategyConfig,
    no_progress,
};
use tessera_sim::{ExportOptions, SimConfig, Simulator, label_rows};

use crate::args::{ReserveArgs, Settings, overshoot_note};

/// Run the whole loop on a simulated pool and compare strategies (simulated data, not real).
///
/// Starts simulated workers and the aggregator as processes over iceoryx2 shared memory,
/// then runs fine, coarse, random-regions and random-scenes with the same budget per
/// iteration through the simulated oracle, prints what each bought, and writes the report
/// (`tessera report`) to OUT/report/index.html.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Scenes in the simulated pool.
    #[arg(long, default_value_t = 2000)]
    scenes: u64,
    /// Simulated worker processes.
    #[arg(long, default_value_t = 2)]
    workers: u32,
    /// Active-learning iterations per strategy.
    #[arg(long, default_value_t = 2)]
    iterations: u32,
    /// Budget per iteration, in actors.
    #[arg(long, default_value_t = 600.0, allow_negative_numbers = true)]
    budget: f64,
    /// Sparsity regularizer M of the fine strategy.
    #[arg(long, default_value_t = 5)]
    min_actors: u32,
    /// Seed of the simulated pool and of the random strategies.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Informativeness of the simulated model (1: uncertainty follows difficulty; 0: none).
    #[arg(long, default_value_t = 1.0)]
    informativeness: f64,
    /// Output directory (created; must be empty or a previous demo's).
    #[arg(long, default_value = "tessera-demo")]
    out: PathBuf,
    /// Strategies compared (comma-separated; fine takes --min-actors, the others their
    /// defaults).
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_STRATEGIES.map(String::from))]
    strategies: Vec<String>,
    #[command(flatten)]
    reserve: ReserveArgs,
}

/// The strategies the demo compares by default.
const DEFAULT_STRATEGIES: [&str; 4] = [Fine::NAME, Coarse::NAME, RandomRegions::NAME, RandomScenes::NAME];

const WATCHDOG: Duration = Duration::from_secs(900);

/// Runs `tessera demo` with the configuration `settings`: its aggregator and workers get the
/// same file (and inherit the environment), its selections use `[cost]` and the reserve of
/// `[select]`.
pub fn run(args: DemoArgs, settings: &Settings) -> Result<()> {
    prepare_out(&args.out)?;
    let started = Instant::now();
    let config = SimConfig { informativeness: args.informativeness, ..SimConfig::default() };
    let sim = Simulator::new(config, args.seed).context("invalid simulator configuration")?;
    eprintln!(
        "demo: simulating a pool of {} scenes (simulated scenes, labels and model outputs)",
        args.scenes
    );
    // Each simulated scene once: its ground truth for the oracle.
    let mut rows = Vec::new();
    for i in 0..args.scenes {
        rows.extend(label_rows(&sim.scene(i)));
    }
    let mut truth = GroundTruth::from_rows(rows);
    truth.cover(0..args.scenes); // scenes without actors are known, and empty

    let dataset = args.out.join("dataset");
    aggregate(&args, &dataset, settings.file.as_deref())?;
    let pool = Pool::load(
        &dataset,
        None,
        Needs { scores: Some(Criterion::Prediction), embeddings: false },
        &no_progress,
    )
    .context("reading the scored pool")?;

    let cfg = settings.config();
    let reserve = args.reserve.config(&cfg.select)?;
    let mut ledgers = Vec::new();
    for strategy in strategies(&args.strategies, args.min_actors)? {
        let spending = Spending { reserve, cost_model: cfg.cost };
        ledgers.push(run_strategy(&args, strategy, spending, &dataset, &pool, &truth)?);
    }
    let truth_dir = args.out.join("truth");
    let opts = ExportOptions::labels(0..args.scenes, &truth_dir);
    tessera_sim::export(&sim, &opts, &mut |_| {}).context("writing the simulated ground truth")?;
    let sources = Sources {
        data: vec![dataset.clone()],
        ledgers,
        truth: Some(truth_dir.join("labels")),
        map: Some(truth_dir.join("map")),
        experiment: None,
        top_scenes: 1,
        random_scenes: 2,
        seed: args.seed,
    };
    let note = format!(
        "Simulated pool (tessera-sim: simulated scenes, labels and model outputs; not real data): {} scenes, \
         {} iterations x budget {} actors, informativeness {}.",
        args.scenes, args.iterations, args.budget, args.informativeness
    );
    let report_dir = args.out.join("report");
    let (report, _) = tessera_report::generate(&sources, "Tessera demo report", vec![note], &report_dir)
        .context("writing the demo's report")?;
    let results = report.comparison;
    for r in &results {
        eprintln!(
            "demo: {}: {} actors in {} scenes for {:.0} cost units; {} of {} iterations overshot (by {:.0} in all)",
            r.strategy, r.actors, r.scenes, r.cost, r.iterations_over, args.iterations, r.overshoot
        );
    }
    print_comparison(&args, &results);
    let json = args.out.join("comparison.json");
    std::fs::write(&json, serde_json::to_string_pretty(&results)? + "\n")
        .with_context(|| json.display().to_string())?;
    eprintln!("demo: report: {}", report_dir.join("index.html").display());
    eprintln!(
        "demo: done in {:.0} s; outputs in {} (dataset/: score tables, <strategy>/: batches and ledger, truth/: simulated ground truth, report/, comparison.json)",
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}

fn prepare_out(out: &Path) -> Result<()> {
    if out.exists() {
        let marker = out.join("comparison.json");
        let empty = std::fs::read_dir(out)?.next().is_none();
        if !empty && !marker.exists() && !out.join("dataset").exists() {
            bail!("{} exists and is not a previous demo's output; choose another --out", out.display());
        }
        std::fs::remove_dir_all(out).with_context(|| format!("clearing {}", out.display()))?;
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    Ok(())
}

/// Starts the aggregator and the simulated workers as processes and waits for every scene.
fn aggregate(args: &DemoArgs, dataset: &Path, config_file: Option<&Path>) -> Result<()> {
    let exe = std::env::current_exe().context("locating the tessera binary")?;
    let tessera = || {
        let mut c = Command::new(&exe);
        if let Some(f) = config_file {
            c.env(tessera_config::CONFIG_ENV, f);
        }
        c
    };
    let service = format!("demo{}", std::process::id());
    eprintln!("demo: aggregator + {} simulated workers over iceoryx2 (service {service})", args.workers);
    let mut agg = tessera()
        .args(["aggregate", "--out", dataset.to_str().context("--out must be UTF-8")?, "--service", &service])
        .args(["--expect", &args.scenes.to_string(), "--idle-exit", "120", "--roll-scenes", "512"])
        .spawn()
        .context("starting the aggregator")?;
    let workers = args.workers.max(1) as u64;
    let per = args.scenes.div_ceil(workers);
    let mut children = Vec::new();
    for w in 0..workers {
        let first = w * per;
        let n = per.min(args.scenes.saturating_sub(first));
        if n == 0 {
            continue;
        }
        let child = tessera()
            .args(["worker", "sim", "--service", &service, "--worker-id", &w.to_string()])
            .args([
                "--first",
                &first.to_string(),
                "--scenes",
                &n.to_string(),
                "--seed",
                &args.seed.to_string(),
            ])
            .args(["--informativeness", &args.informativeness.to_string()])
            .stderr(Stdio::piped())
            .spawn()
            .context("starting a simulated worker")?;
        children.push(child);
    }
    for child in children {
        let out = wait(child)?;
        if !out.status.success() {
            let _ = agg.kill();
            bail!("a simulated worker failed: {}", String::from_utf8_lossy(&out.stderr));
        }
    }
    let status = wait_status(&mut agg)?;
    if !status.success() {
        bail!("the aggregator failed ({status})");
    }
    Ok(())
}

fn wait(mut child: Child) -> Result<std::process::Output> {
    wait_status(&mut child)?;
    Ok(child.wait_with_output()?)
}

/// Waits for a child under a watchdog, so a stuck process fails the demo instead of hanging.
fn wait_status(child: &mut Child) -> Result<std::process::ExitStatus> {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if start.elapsed() > WATCHDOG {
            let _ = child.kill();
            bail!("a demo process did not finish within {} s", WATCHDOG.as_secs());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The strategies compared, each with the demo's parameters.
fn strategies(names: &[String], m: u32) -> Result<Vec<StrategyConfig>> {
    names
        .iter()
        .map(|name| match name.parse::<StrategyConfig>()? {
            StrategyConfig::Fine(f) => Ok(StrategyConfig::Fine(Fine { m, ..f })),
            other => Ok(other),
        })
        .collect()
}

/// How every strategy's selections spend: the reserve and the cost model.
#[derive(Debug, Clone, Copy)]
struct Spending {
    reserve: ReserveConfig,
    cost_model: CostModel,
}

/// The strategy's iterations (select → oracle → true cost → ledger, topped up to the
/// budget); returns its ledger directory.
fn run_strategy(
    args: &DemoArgs,
    strategy: StrategyConfig,
    spending: Spending,
    dataset: &Path,
    pool: &Pool,
    truth: &GroundTruth,
) -> Result<PathBuf> {
    let name = strategy.name();
    let dir = args.out.join(name);
    let (ledger, _) = LedgerDir::open(dir.join("ledger"))?;
    let ctx = LoopContext {
        dataset,
        pool,
        truth,
        ledger: &ledger,
        batches: dir.join("batches"),
        strategy,
        budget: args.budget,
        seed: args.seed,
        cost_model: spending.cost_model,
        reserve: spending.reserve,
    };
    for iteration in 1..=args.iterations {
        let r = run_iteration(&ctx, iteration)?;
        if let Some(note) = overshoot_note(r.spent, r.budget) {
            eprintln!("demo: {name}: iteration {iteration}: {note}");
        }
    }
    Ok(ledger.path().to_owned())
}

fn print_comparison(args: &DemoArgs, results: &[ComparisonRow]) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(
        out,
        "\nSimulated pool: {} scenes, {} iterations x budget {} actors, informativeness {} (simulated model)\n",
        args.scenes, args.iterations, args.budget, args.informativeness
    );
    let _ = writeln!(
        out,
        "{:<16} {:>8} {:>8} {:>8} {:>9} {:>10} {:>9} {:>13} {:>14} {:>15} {:>17}",
        "strategy",
        "actors",
        "scenes",
        "regions",
        "cost",
        "overshoot",
        "moving %",
        "moving/cost",
        "turning/cost",
        "H_P/cost",
        "region H_P/cost"
    );
    for r in results {
        let _ = writeln!(
            out,
            "{:<16} {:>8} {:>8} {:>8} {:>9.0} {:>10.0} {:>8.1}% {:>13.3} {:>14.3} {:>15.3} {:>17.3}",
            r.strategy,
            r.actors,
            r.scenes,
            r.regions,
            r.cost,
            r.overshoot,
            100.0 * r.moving_share,
            r.moving_per_cost,
            r.turning_per_cost,
            r.entropy_per_cost,
            r.region_entropy_per_cost
        );
    }
    let _ = writeln!(
        out,
        "\nH_P/cost: prediction entropy of the distinct detections touching a labeled region, each once, per unit \
         of cost;\nregion H_P/cost: the labeled regions' scores summed (a detection once per region it touches)."
    );
    let by_name = |name: &str| results.iter().find(|r| r.strategy == name);
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let fine = by_name(Fine::NAME);
    if let (Some(fine), Some(random)) = (fine, by_name(RandomScenes::NAME)) {
        let x = ratio(fine.moving_per_cost, random.moving_per_cost);
        let _ =
            writeln!(out, "\nfine buys {x:.2}x the moving actors per unit of cost that random scenes buy");
    }
    if let (Some(fine), Some(coarse)) = (fine, by_name(Coarse::NAME)) {
        let _ = writeln!(
            out,
            "fine buys {:.2}x the moving actors and {:.2}x the turning actors per unit of cost that coarse buys \
             (the same score, at scene granularity)",
            ratio(fine.moving_per_cost, coarse.moving_per_cost),
            ratio(fine.turning_per_cost, coarse.turning_per_cost)
        );
    }
    let turning: Vec<String> =
        results.iter().map(|r| format!("{} {:.3}", r.strategy, r.turning_per_cost)).collect();
    let _ = writeln!(out, "turning actors (left or right turn) per unit of cost: {}", turning.join(", "));
}
