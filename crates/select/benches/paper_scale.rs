//! Paper-scale selection, end to end from Parquet: 100,000 scenes × 400 regions (40M region
//! rows), ≈2M detections, 128-d scene embeddings.
//!
//! `cargo bench -p tessera-select --bench paper_scale [-- STRATEGY…] [--iters N]`
//!
//! A plain binary rather than criterion: one setup takes seconds, and peak memory must be
//! measured per strategy, so every strategy runs in a child process of its own (this binary,
//! re-executed) that reports wall times and its `VmHWM`. The dataset is generated once into
//! `$TESSERA_BENCH_DIR` (default: `<temp>/tessera-select-paper-scale-v1`) and reused while
//! its `_complete` marker exists.

#![allow(clippy::print_stdout)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use tessera_core::geometry::GridShape;
use tessera_core::{ActorClass, Budget, CostModel};
use tessera_select::rng::Rng;
use tessera_select::testing::{DetectionRow, RegionScores, SceneRows, write_dataset};
use tessera_select::{
    Criterion, ProgressEvent, SceneRanking, SelectConfig, StrategyConfig, load_pool, no_progress, run, select,
};

const SCENES: usize = 100_000;
const SIDE: u32 = 20;
const DIM: usize = 128;
const FILES: usize = 8;
const BUDGET: f64 = 20_000.0;

fn scene(i: usize) -> SceneRows {
    let mut r = Rng::new(42, "bench", i as u64);
    let hw = (SIDE * SIDE) as usize;
    let mut regions: Vec<RegionScores> =
        (0..hw).map(|_| RegionScores { det: r.below(500) as f32 / 1000.0, pred: 0.0, loss: 0.0 }).collect();
    let n = r.below(28) + if r.below(10) == 0 { r.below(60) } else { 0 };
    let mut detections = Vec::with_capacity(n as usize);
    for _ in 0..n {
        let class = match r.below(20) {
            0..=15 => ActorClass::Vehicle,
            16..=18 => ActorClass::Pedestrian,
            _ => ActorClass::Cyclist,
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

fn dataset_dir() -> PathBuf {
    std::env::var_os("TESSERA_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("tessera-select-paper-scale-v1"))
}

fn ensure_dataset(dir: &Path) {
    let marker = dir.join("_complete");
    if marker.exists() {
        return;
    }
    let _ = std::fs::remove_dir_all(dir);
    println!("generating {SCENES} scenes × {} regions into {} …", SIDE * SIDE, dir.display());
    let t = Instant::now();
    let grid = GridShape::new(SIDE as u64, SIDE as u64).unwrap();
    write_dataset(dir, "bench-v1", "2026-01-01", grid, FILES, SCENES, 1000, scene).unwrap();
    std::fs::write(&marker, b"ok\n").unwrap();
    println!("generated in {:.1} s", t.elapsed().as_secs_f64());
}

fn strategy(name: &str) -> StrategyConfig {
    match name {
        "fine" => StrategyConfig::Fine {
            criterion: Criterion::Prediction,
            m: 5,
            ranking: SceneRanking::Score,
            fill: true,
        },
        "fine-m0" => StrategyConfig::Fine {
            criterion: Criterion::Prediction,
            m: 0,
            ranking: SceneRanking::Score,
            fill: true,
        },
        "coarse" => StrategyConfig::Coarse { criterion: Criterion::Prediction },
        "coreset" => StrategyConfig::Coreset,
        "random-regions" => StrategyConfig::RandomRegions { density: 0.25 },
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

/// Child: runs one strategy `iters` times and prints one result line.
fn child(dir: &Path, name: &str, iters: usize) {
    let out = std::env::temp_dir().join(format!("tessera-select-bench-out-{}", std::process::id()));
    let mut times = Vec::new();
    let mut summary = String::new();
    for it in 0..iters {
        let cfg = SelectConfig {
            data_dir: dir.to_owned(),
            ledger_dir: None,
            out_dir: out.clone(),
            model_version: None,
            budget: Budget::new(BUDGET).unwrap(),
            strategy: strategy(name),
            seed: 1,
            iteration: it as u32,
            batch_id: None,
            cost_model: CostModel::PAPER,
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
        summary = format!(
            "{} regions in {} scenes, spend {:.0}",
            outcome.summary.regions, outcome.summary.scenes_touched, outcome.summary.estimated_spend
        );
    }
    let _ = std::fs::remove_dir_all(&out);
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let runs: Vec<String> = times.iter().map(|t| format!("{t:.3}")).collect();
    println!(
        "RESULT {name:<15} median {median:>7.3} s   peak RSS {:>6} MiB   runs [{}]   {summary}",
        vm_hwm_kib() / 1024,
        runs.join(", ")
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let dir = dataset_dir();
    if let Ok(name) = std::env::var("TESSERA_BENCH_CHILD") {
        let iters = std::env::var("TESSERA_BENCH_ITERS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
        child(&dir, &name, iters);
        return;
    }
    let mut iters = 5usize;
    let mut names = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if a == "--iters" {
            iters = it.next().and_then(|v| v.parse().ok()).unwrap_or(iters);
        } else if !a.starts_with('-') {
            names.push(a.clone());
        }
    }
    if names.is_empty() {
        names = ["fine", "coarse", "coreset"].map(String::from).to_vec();
    }
    ensure_dataset(&dir);
    println!("threads: {}, budget {BUDGET}, {iters} runs per strategy", rayon::current_num_threads());
    let exe = std::env::current_exe().unwrap();
    for name in names {
        let out = Command::new(&exe)
            .env("TESSERA_BENCH_CHILD", &name)
            .env("TESSERA_BENCH_ITERS", iters.to_string())
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        for l in text.lines().filter(|l| l.starts_with("PHASES")) {
            println!("{l}");
        }
        match text.lines().find(|l| l.starts_with("RESULT")) {
            Some(line) => println!("{}", &line[7..]),
            None => println!("{name}: failed: {}", String::from_utf8_lossy(&out.stderr)),
        }
    }
}
