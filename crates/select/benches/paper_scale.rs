//! Paper-scale selection, end to end from Parquet: 100,000 scenes × 400 regions (40M region
//! rows), ≈1.6M detections, 128-d scene embeddings — and the same at other sizes (growth), and
//! against the Polars and DuckDB peers.
//!
//! ```text
//! cargo bench -p tessera-select --bench paper_scale -- [STRATEGY…] [--iters N]
//!     [--scenes N[,N…]] [--budget B | --budget-per-scene b] [--keep-batch DIR] [--peers]
//!     [--peer-runs N]
//! ```
//!
//! * STRATEGY: `fine` (M = 5, the default of `tessera select`), `fine-m0`, `coarse`,
//!   `coreset`, `random-regions`, `random-scenes`, `learnloss`; default `fine coarse
//!   coreset`. A suffix `@stream` or `@memory` forces the streaming or the in-memory selector
//!   (`fine@stream`); without one, `tessera select`'s default (streaming above a million
//!   scenes). Each result also reports the bytes the child read per run (`rchar`).
//! * `--scenes`: pool sizes (default 100000); one dataset per size, generated once into
//!   `$TESSERA_BENCH_DIR` (default `<temp>/tessera-select-paper-scale-v2`) with the suffix
//!   `-<N>` for sizes other than 100,000, reused while its `_complete` marker exists; one
//!   Parquet file per 12,500 scenes and table. (`v2`: written by the current store, which
//!   dictionary-encodes only strings; `v1` datasets had float dictionaries and are ignored.)
//! * Budget: `--budget` (fixed), else `--budget-per-scene` × scenes (default 0.2: 20,000 at
//!   paper scale), so the batch grows with the pool.
//! * `--keep-batch DIR`: keep the batch Parquet of every (strategy, size) as
//!   `DIR/<strategy>-<N>.parquet`.
//! * `--peers`: `fine` / `fine-m0` side by side with `benches/peers/select_polars.py` and
//!   `select_duckdb.py` (2 engine threads) on the same dataset and budget, interleaved:
//!   `--iters` rounds of one Tessera run then `--peer-runs` (default 1) runs of each peer, so
//!   a drifting machine load hits all alike; every peer checks it produced Tessera's batch
//!   (the kept file) before its time counts; medians and ratios are printed. Python:
//!   `$TESSERA_PYTHON`, else the workspace's `.venv/bin/python`, else `python3`.
//!
//! A plain binary rather than criterion: one setup takes seconds, and peak memory must be
//! measured per strategy, so every (strategy, size) runs in a child process of its own (this
//! binary, re-executed) that reports wall times and its `VmHWM`. Every result is printed as
//! a human line and as one JSON line (`{"bench":"paper_scale",…}`).

#![allow(clippy::print_stdout)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use serde_json::Value;
use tessera_core::geometry::GridShape;
use tessera_core::rng::Rng;
use tessera_core::{Budget, ClassId, CostModel};
use tessera_select::testing::{DetectionRow, RegionScores, SceneRows, write_dataset};
use tessera_select::{
    Coarse, CoreSet, Criterion, Execution, ExecutionMode, Fine, ProgressEvent, RandomRegions, SceneRanking,
    SelectConfig, StrategyConfig, load_pool, no_progress, run, select,
};

const PAPER_SCENES: usize = 100_000;
const SIDE: u32 = 20;
const DIM: usize = 128;
const SCENES_PER_FILE: usize = 12_500;
const BUDGET_PER_SCENE: f64 = 0.2;

fn scene(i: usize) -> SceneRows {
    let mut r = Rng::new(42, "bench", i as u64);
    let hw = (SIDE * SIDE) as usize;
    let mut regions: Vec<RegionScores> =
        (0..hw).map(|_| RegionScores { det: r.below(500) as f32 / 1000.0, pred: 0.0, loss: 0.0 }).collect();
    let n = r.below(28) + if r.below(10) == 0 { r.below(60) } else { 0 };
    let mut detections = Vec::with_capacity(n as usize);
    for _ in 0..n {
        let class = match r.below(20) {
            0..=15 => ClassId::from_index(0).unwrap(),
            16..=18 => ClassId::from_index(1).unwrap(),
            _ => ClassId::from_index(2).unwrap(),
        };
        let (row, col) = (r.below(SIDE as u64) as u32, r.below(SIDE as u64) as u32);
        let mut cells = vec![row * SIDE + col];
        let right = col + 1 < SIDE && r.below(2) == 0;
        let up = row + 1 < SIDE && r.below(10) < 3;
        if right {
            cells.push(row * SIDE + col + 1);
        }
        if up {
            cells.push((row + 1) * SIDE + col);
        }
        if right && up {
            cells.push((row + 1) * SIDE + col + 1);
        }
        cells.sort_unstable();
        let hp = r.below(1800) as f32 / 1000.0;
        let loss = r.below(1000) as f32 / 100.0;
        for &c in &cells {
            let reg = &mut regions[c as usize];
            reg.pred += hp;
            reg.loss += loss;
            reg.det += r.below(2000) as f32 / 1000.0;
        }
        detections.push(DetectionRow { class, cells });
    }
    SceneRows {
        scene_id: 10_000_000 + i as u64,
        log_id: i as u64 / 200,
        timestamp: 1_767_225_600_000_000 + i as i64 * 500_000,
        extent: [-50.0, 50.0, -50.0, 50.0],
        regions,
        detections,
        embedding: (0..DIM).map(|_| r.below(2000) as f32 / 1000.0 - 1.0).collect(),
    }
}

fn dataset_dir(scenes: usize) -> PathBuf {
    let base = std::env::var_os("TESSERA_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("tessera-select-paper-scale-v2"));
    if scenes == PAPER_SCENES {
        base
    } else {
        let mut name = base.file_name().unwrap_or_default().to_os_string();
        name.push(format!("-{scenes}"));
        base.with_file_name(name)
    }
}

fn ensure_dataset(dir: &Path, scenes: usize) {
    let marker = dir.join("_complete");
    if marker.exists() {
        return;
    }
    let _ = std::fs::remove_dir_all(dir);
    println!("generating {scenes} scenes × {} regions into {} …", SIDE * SIDE, dir.display());
    let t = Instant::now();
    let grid = GridShape::new(SIDE as u64, SIDE as u64).unwrap();
    let files = scenes.div_ceil(SCENES_PER_FILE);
    write_dataset(dir, "bench-v1", "2026-01-01", grid, files, scenes, 1000, scene).unwrap();
    std::fs::write(&marker, b"ok\n").unwrap();
    println!("generated in {:.1} s ({} MiB on disk)", t.elapsed().as_secs_f64(), dir_bytes(dir) >> 20);
}

fn dir_bytes(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => dir_bytes(&e.path()),
            _ => e.metadata().map(|m| m.len()).unwrap_or(0),
        })
        .sum()
}

/// A strategy name with an optional `@stream` / `@memory` suffix: how the job holds the pool.
fn execution(name: &str) -> (&str, Execution) {
    let (base, mode) = match name.split_once('@') {
        Some((b, "stream")) => (b, ExecutionMode::Streaming),
        Some((b, "memory")) => (b, ExecutionMode::InMemory),
        Some((_, other)) => panic!("unknown mode @{other} (stream, memory)"),
        None => (name, ExecutionMode::Auto),
    };
    (base, Execution { mode, ..Execution::default() })
}

/// Bytes this process read through `read(2)` and friends (`rchar` of `/proc/self/io`, page
/// cache hits included).
fn bytes_read() -> u64 {
    let io = std::fs::read_to_string("/proc/self/io").unwrap_or_default();
    io.lines().find_map(|l| l.strip_prefix("rchar:")).and_then(|v| v.trim().parse().ok()).unwrap_or(0)
}

fn strategy(name: &str) -> StrategyConfig {
    match execution(name).0 {
        "fine" => StrategyConfig::Fine(Fine {
            criterion: Criterion::Prediction,
            m: 5,
            ranking: SceneRanking::Score,
            fill: true,
        }),
        "fine-m0" => StrategyConfig::Fine(Fine {
            criterion: Criterion::Prediction,
            m: 0,
            ranking: SceneRanking::Score,
            fill: true,
        }),
        "coarse" => StrategyConfig::Coarse(Coarse { criterion: Criterion::Prediction }),
        "coreset" => StrategyConfig::Coreset(CoreSet),
        "random-regions" => StrategyConfig::RandomRegions(RandomRegions { density: 0.25 }),
        "random-scenes" => StrategyConfig::RandomScenes(tessera_select::RandomScenes),
        "learnloss" => StrategyConfig::Learnloss(tessera_select::LearnLoss::default()),
        other => panic!("unknown strategy {other}"),
    }
}

fn vm_hwm_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

/// What a child process is asked to run.
#[derive(Clone)]
struct Job {
    strategy: String,
    scenes: usize,
    budget: f64,
    iters: usize,
    keep: Option<PathBuf>,
}

/// Child: runs one strategy `iters` times and prints one result line.
fn child(job: &Job) {
    let dir = dataset_dir(job.scenes);
    let name = job.strategy.as_str();
    let out = std::env::temp_dir().join(format!("tessera-select-bench-out-{}", std::process::id()));
    let mut times = Vec::new();
    let mut summary = String::new();
    let mut regions = 0;
    let mut last_batch = None;
    let read_before = bytes_read();
    for it in 0..job.iters {
        let cfg = SelectConfig {
            data_dir: dir.clone(),
            more_data_dirs: Vec::new(),
            ledger_dir: None,
            out_dir: out.clone(),
            model_version: None,
            budget: Budget::new(job.budget).unwrap(),
            strategy: strategy(name),
            seed: 1,
            iteration: it as u32,
            batch_id: None,
            cost_model: CostModel::PAPER,
            // The benchmark times the selection of the whole budget (as in benches/RESULTS.md).
            reserve: tessera_select::ReserveConfig::Off,
            execution: execution(name).1,
        };
        let t = Instant::now();
        if std::env::var_os("TESSERA_BENCH_PHASES").is_some() {
            let starts = std::sync::Mutex::new(Vec::new());
            let progress = |e: ProgressEvent| {
                if let ProgressEvent::Start { table, .. } | ProgressEvent::Selecting { strategy: table } = e {
                    starts.lock().unwrap().push((table, t.elapsed().as_secs_f64()));
                }
            };
            let (pool, _) = load_pool(&cfg, &progress).unwrap();
            let loaded = t.elapsed().as_secs_f64();
            let sel = select(&pool, &cfg, &progress).unwrap();
            let selected = t.elapsed().as_secs_f64();
            println!(
                "PHASES {:?} loaded {loaded:.3} selected {selected:.3} ({} picks)",
                starts.lock().unwrap(),
                sel.picks.len()
            );
        }
        let t = Instant::now();
        let outcome = run(&cfg, &no_progress).unwrap();
        times.push(t.elapsed().as_secs_f64());
        regions = outcome.summary.regions;
        summary = format!(
            "{} regions in {} scenes, spend {:.0}",
            outcome.summary.regions, outcome.summary.scenes_touched, outcome.summary.estimated_spend
        );
        last_batch = Some(outcome.files.parquet);
    }
    let mut kept = String::new();
    if let (Some(keep), Some(batch)) = (&job.keep, &last_batch) {
        std::fs::create_dir_all(keep).unwrap();
        let to = keep.join(format!("{name}-{}.parquet", job.scenes));
        std::fs::copy(batch, &to).unwrap();
        kept = to.display().to_string();
    }
    let _ = std::fs::remove_dir_all(&out);
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let hwm = vm_hwm_kib();
    let read_per_run = (bytes_read() - read_before) / job.iters.max(1) as u64;
    let runs: Vec<String> = times.iter().map(|t| format!("{t:.3}")).collect();
    println!(
        "RESULT {name:<15} {:>9} scenes  median {median:>7.3} s  {:>6.2} µs/scene  peak RSS {:>6} MiB  \
         read {:>6} MiB/run  runs [{}]  {summary}",
        job.scenes,
        median * 1e6 / job.scenes as f64,
        hwm / 1024,
        read_per_run >> 20,
        runs.join(", ")
    );
    let json = serde_json::json!({
        "bench": "paper_scale",
        "strategy": name,
        "scenes": job.scenes,
        "regions_in_pool": job.scenes * (SIDE * SIDE) as usize,
        "budget": job.budget,
        "threads": rayon::current_num_threads(),
        "median_s": median,
        "min_s": sorted[0],
        "max_s": sorted[sorted.len() - 1],
        "runs": times,
        "us_per_scene": median * 1e6 / job.scenes as f64,
        "peak_rss_kib": hwm,
        "bytes_read_per_run": read_per_run,
        "mode": format!("{:?}", execution(name).1.mode),
        "batch_regions": regions,
        "batch": kept,
        "loadavg_1m": loadavg(),
    });
    println!("JSON {json}");
}

/// The machine's 1-minute load average (other processes share the cores).
fn loadavg() -> f64 {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    text.split_whitespace().next().and_then(|v| v.parse().ok()).unwrap_or(f64::NAN)
}

fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("TESSERA_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = workspace().join(".venv/bin/python");
    if venv.exists() { venv } else { PathBuf::from("python3") }
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs one peer script; its final JSON line, or why not.
fn peer(script: &str, dir: &Path, batch: &str, budget: f64, m: u32, runs: usize) -> Result<Value, String> {
    let path = workspace().join("benches/peers").join(script);
    let out = Command::new(python())
        .arg(&path)
        .args(["--data", &dir.display().to_string(), "--batch", batch])
        .args(["--budget", &budget.to_string(), "--min-actors", &m.to_string()])
        .args(["--runs", &runs.to_string(), "--threads", "2"])
        .output()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let text = String::from_utf8_lossy(&out.stdout);
    for l in text.lines().filter(|l| !l.starts_with('{')) {
        println!("  {l}");
    }
    if !out.status.success() {
        return Err(format!(
            "{script} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let last = text.lines().rev().find(|l| l.starts_with('{')).ok_or(format!("{script}: no JSON line"))?;
    println!("JSON {last}");
    serde_json::from_str(last).map_err(|e| format!("{script}: {e}"))
}

/// Runs one (strategy, size) in a child process; prints its lines and returns its JSON.
fn spawn(exe: &Path, job: &Job) -> Option<Value> {
    let mut cmd = Command::new(exe);
    cmd.env("TESSERA_BENCH_CHILD", &job.strategy)
        .env("TESSERA_BENCH_SCENES", job.scenes.to_string())
        .env("TESSERA_BENCH_BUDGET", job.budget.to_string())
        .env("TESSERA_BENCH_ITERS", job.iters.to_string());
    if let Some(k) = &job.keep {
        cmd.env("TESSERA_BENCH_KEEP", k);
    }
    let out = cmd.output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    for l in text.lines().filter(|l| l.starts_with("PHASES")) {
        println!("{l}");
    }
    let json = text.lines().find_map(|l| l.strip_prefix("JSON "));
    match (text.lines().find(|l| l.starts_with("RESULT")), json) {
        (Some(line), Some(json)) => {
            println!("{}", &line[7..]);
            println!("JSON {json}");
            serde_json::from_str(json).ok()
        }
        _ => {
            println!("{}: failed: {}", job.strategy, String::from_utf8_lossy(&out.stderr));
            None
        }
    }
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() { f64::NAN } else { s[s.len() / 2] }
}

/// Tessera and the peers side by side: `job.iters` rounds, each one Tessera run (its own child
/// process) then `peer_runs` runs of every peer, so that a drifting machine load hits all
/// alike. Every peer checks its batch against the one Tessera kept before its time counts.
/// Reported per peer: the median of its runs over the median of Tessera's (`ratio`), the
/// median of the per-round ratios (`ratio_rounds`) and the ratio of the fastest runs
/// (`ratio_min`, the least disturbed by other processes).
fn side_by_side(exe: &Path, job: &Job, dir: &Path, m: u32, peer_runs: usize) -> Option<Value> {
    const PEERS: [&str; 2] = ["select_polars.py", "select_duckdb.py"];
    let one = Job { iters: 1, ..job.clone() };
    let mut ours = Vec::new();
    let mut loads = Vec::new();
    let mut last = None;
    let mut theirs: Vec<Vec<f64>> = vec![Vec::new(); PEERS.len()];
    let mut per_round: Vec<Vec<f64>> = vec![Vec::new(); PEERS.len()];
    let mut info: Vec<Value> = vec![Value::Null; PEERS.len()];
    for round in 0..job.iters {
        println!("round {} of {}", round + 1, job.iters);
        let v = spawn(exe, &one)?;
        let t = v["median_s"].as_f64().unwrap_or(f64::NAN);
        ours.push(t);
        loads.push(v["loadavg_1m"].as_f64().unwrap_or(f64::NAN));
        let batch = v["batch"].as_str().unwrap_or_default().to_owned();
        last = Some(v);
        for (k, script) in PEERS.iter().enumerate() {
            match peer(script, dir, &batch, job.budget, m, peer_runs) {
                Ok(p) if p["identical"] == Value::Bool(true) => {
                    let runs: Vec<f64> =
                        p["runs"].as_array().into_iter().flatten().filter_map(Value::as_f64).collect();
                    per_round[k].push(median(&runs) / t);
                    theirs[k].extend(runs);
                    info[k] = p;
                }
                Ok(p) => println!("PEER {script}: not identical: {p}"),
                Err(e) => println!("PEER {script}: {e}"),
            }
        }
    }
    let mut v = last?;
    let t = median(&ours);
    let t_min = ours.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "side by side, {} scenes, {} rounds (load average at Tessera's runs: {loads:.2?}):",
        job.scenes, job.iters
    );
    println!(
        "  {:<8} median {t:>7.3} s  min {t_min:>7.3} s  runs {ours:.3?}  peak RSS {} MiB",
        "tessera",
        v["peak_rss_kib"].as_u64().unwrap_or(0) / 1024
    );
    let mut peers_json = serde_json::Map::new();
    for (k, runs) in theirs.iter().enumerate() {
        let name = info[k]["peer"].as_str().unwrap_or(PEERS[k]).to_owned();
        let p = median(runs);
        let p_min = runs.iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "  {name:<8} median {p:>7.3} s  min {p_min:>7.3} s  runs {runs:.3?}  peak RSS {} MiB  identical {}  \
             ratio {:.2}× (per round: median {:.2}×, {:.2?}; fastest runs: {:.2}×)",
            info[k]["peak_rss_kib"].as_u64().unwrap_or(0) / 1024,
            info[k]["identical"],
            p / t,
            median(&per_round[k]),
            per_round[k],
            p_min / t_min
        );
        peers_json.insert(
            name,
            serde_json::json!({
                "median_s": p,
                "min_s": p_min,
                "runs": runs,
                "ratio": p / t,
                "ratio_rounds": median(&per_round[k]),
                "ratio_min": p_min / t_min,
                "identical": info[k]["identical"],
                "peak_rss_kib": info[k]["peak_rss_kib"],
                "version": info[k]["version"],
            }),
        );
    }
    v["median_s"] = t.into();
    v["runs"] = ours.clone().into();
    v["min_s"] = t_min.into();
    v["max_s"] = ours.iter().copied().fold(f64::NEG_INFINITY, f64::max).into();
    v["us_per_scene"] = (t * 1e6 / job.scenes as f64).into();
    v["loadavg_1m"] = loads.into();
    v["peers"] = Value::Object(peers_json);
    println!("JSON {v}");
    Some(v)
}

fn flag<T: std::str::FromStr>(it: &mut std::slice::Iter<'_, String>, name: &str) -> T {
    it.next().and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("{name} needs a value"))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    if let Ok(strategy) = std::env::var("TESSERA_BENCH_CHILD") {
        let var = |k: &str| std::env::var(k).unwrap_or_else(|_| panic!("{k} not set"));
        child(&Job {
            strategy,
            scenes: var("TESSERA_BENCH_SCENES").parse().unwrap(),
            budget: var("TESSERA_BENCH_BUDGET").parse().unwrap(),
            iters: var("TESSERA_BENCH_ITERS").parse().unwrap(),
            keep: std::env::var_os("TESSERA_BENCH_KEEP").map(PathBuf::from),
        });
        return;
    }
    let mut iters = 5usize;
    let mut names = Vec::new();
    let mut sizes = vec![PAPER_SCENES];
    let mut budget: Option<f64> = None;
    let mut per_scene = BUDGET_PER_SCENE;
    let mut keep: Option<PathBuf> = None;
    let mut peers = false;
    let mut peer_runs = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--iters" => iters = flag(&mut it, a),
            "--scenes" => {
                let v: String = flag(&mut it, a);
                sizes = v
                    .split(',')
                    .map(|n| n.trim().replace('_', "").parse().expect("--scenes N[,N…]"))
                    .collect();
            }
            "--budget" => budget = Some(flag(&mut it, a)),
            "--budget-per-scene" => per_scene = flag(&mut it, a),
            "--keep-batch" => keep = Some(PathBuf::from(flag::<String>(&mut it, a))),
            "--peers" => peers = true,
            "--peer-runs" => peer_runs = Some(flag(&mut it, a)),
            _ if !a.starts_with('-') => names.push(a.clone()),
            _ => {} // cargo bench passes through flags of its own
        }
    }
    if names.is_empty() {
        names = ["fine", "coarse", "coreset"].map(String::from).to_vec();
    }
    let scratch = (peers && keep.is_none())
        .then(|| std::env::temp_dir().join(format!("tessera-select-bench-batches-{}", std::process::id())));
    if scratch.is_some() {
        keep.clone_from(&scratch);
    }
    let exe = std::env::current_exe().unwrap();
    let mut table = Vec::new();
    for &scenes in &sizes {
        let dir = dataset_dir(scenes);
        ensure_dataset(&dir, scenes);
        let budget = budget.unwrap_or(per_scene * scenes as f64);
        println!(
            "{scenes} scenes: threads {}, budget {budget}, {iters} runs per strategy, data {}, load average {}",
            rayon::current_num_threads(),
            dir.display(),
            loadavg()
        );
        for name in &names {
            let job = Job { strategy: name.clone(), scenes, budget, iters, keep: keep.clone() };
            let m = match execution(name).0 {
                "fine" => Some(5),
                "fine-m0" => Some(0),
                _ => None,
            };
            match (peers, m) {
                (true, Some(m)) => {
                    if let Some(v) = side_by_side(&exe, &job, &dir, m, peer_runs.unwrap_or(1)) {
                        table.push(v);
                    }
                }
                _ => table.extend(spawn(&exe, &job)),
            }
        }
    }
    if let Some(dir) = scratch {
        let _ = std::fs::remove_dir_all(dir);
    }
    if sizes.len() > 1 {
        println!("\ngrowth (median wall time per scene, peak RSS per region of the pool):");
        println!(
            "{:<15} {:>9} {:>10} {:>11} {:>10} {:>11}",
            "strategy", "scenes", "median s", "µs/scene", "peak MiB", "B/region"
        );
        for v in &table {
            let rss = v["peak_rss_kib"].as_f64().unwrap_or(0.0) * 1024.0;
            println!(
                "{:<15} {:>9} {:>10.3} {:>11.2} {:>10.0} {:>11.2}",
                v["strategy"].as_str().unwrap_or("?"),
                v["scenes"],
                v["median_s"].as_f64().unwrap_or(f64::NAN),
                v["us_per_scene"].as_f64().unwrap_or(f64::NAN),
                rss / (1 << 20) as f64,
                rss / v["regions_in_pool"].as_f64().unwrap_or(1.0)
            );
        }
    }
}
