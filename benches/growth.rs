//! Growth of the aggregation: time per scene and the aggregator's peak memory from 10,000 to
//! 1,000,000 scenes (issue 8: flat within 25 %).
//!
//! Two `tessera worker sim` processes simulate disjoint halves of the pool live (anchor maps
//! included; the simulator, not a trained model) and publish them over iceoryx2 into one
//! `tessera aggregate --expect N`, which commits Parquet. Prediction logs of a million
//! standard scenes would be 480 GB, so the workers simulate instead of replaying: the figure
//! is the whole pipeline on the machine's cores, simulation included — what matters here is
//! whether the time per scene stays flat as the dataset (commit log, exactly-once set,
//! files) grows.
//!
//! `cargo bench --bench growth`. Environment: `TESSERA_GROWTH_SIZES` (default
//! `10000,100000,1000000`), `TESSERA_BENCH_TIMEOUT_S` (watchdog per size, default 3600).

#![allow(clippy::print_stdout)] // A harness-less bench reports on stdout.

mod support;

use std::time::Duration;

use serde_json::json;
use support::{Result, env_or, result};
use tessera_testkit::TempDir;

fn main() -> Result<()> {
    let sizes: Vec<u64> = std::env::var("TESSERA_GROWTH_SIZES")
        .unwrap_or_else(|_| "10000,100000,1000000".into())
        .split(',')
        .map(|s| s.trim().parse())
        .collect::<std::result::Result<_, _>>()?;
    let timeout = Duration::from_secs(env_or("TESSERA_BENCH_TIMEOUT_S", 3600));
    let root = TempDir::new("growth");
    let mut rows = Vec::new();
    for &n in &sizes {
        let half = n / 2;
        let workers: Vec<Vec<String>> = [(0, half), (half, n - half)]
            .iter()
            .map(|&(first, count)| {
                ["sim", "--scenes", &count.to_string(), "--first", &first.to_string()]
                    .map(str::to_owned)
                    .to_vec()
            })
            .collect();
        let out = root.0.join(format!("dataset-{n}"));
        let m = support::e2e(&out, &format!("growth{}n{n}", std::process::id()), n, &workers, timeout, true)?;
        let per_scene_us = m.secs * 1e6 / n as f64;
        println!(
            "{n:>9} scenes: {:8.1} s, {per_scene_us:7.1} µs/scene, aggregator peak RSS {:6.0} MiB, dataset {:7.0} MiB",
            m.secs,
            m.peak_rss as f64 / (1 << 20) as f64,
            m.dataset_bytes as f64 / (1 << 20) as f64
        );
        result(json!({"bench": "growth", "scenes": n, "secs": m.secs, "us_per_scene": per_scene_us,
            "peak_rss_bytes": m.peak_rss, "dataset_bytes": m.dataset_bytes}));
        rows.push((n, per_scene_us, m.peak_rss));
        let _ = std::fs::remove_dir_all(&out);
    }
    println!();
    println!("| scenes | µs per scene | vs smallest | aggregator peak RSS |");
    println!("|---:|---:|---:|---:|");
    let base = rows[0].1;
    for &(n, us, rss) in &rows {
        println!("| {n} | {us:.1} | {:.2} | {:.0} MiB |", us / base, rss as f64 / (1 << 20) as f64);
    }
    let worst = rows.iter().map(|r| r.1 / base).fold(0.0f64, f64::max);
    result(json!({"target": "aggregation growth: time per scene, largest / smallest size", "value": worst,
        "goal": "<= 1.25", "ok": worst <= 1.25}));
    Ok(())
}
