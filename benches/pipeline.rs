//! End to end: simulated scenes replayed by two workers through iceoryx2 into the aggregator
//! (scoring on rayon, committed Parquet), beside scoring alone measured in the same run, and
//! Tessera's region scoring per core beside the numpy peer (`benches/peers/numpy_scoring.py`).
//!
//! * The scenes are simulated once as prediction logs (`tessera sim --predictions`), so the
//!   workers only copy bytes (`tessera worker replay`): the end-to-end figure is transport,
//!   scoring and commit, not simulation. The logs are split between two directories (hard
//!   links, one worker each).
//! * End to end: `tessera aggregate --expect N` is started and, once it prints its first
//!   status line (its subscriber is up), the clock starts and both workers are spawned; the
//!   clock stops when the aggregator exits. Three runs, median.
//! * Commit acknowledgements on (the default) and off, interleaved run by run (off first in
//!   even runs, on first in odd ones, so that a drifting load favours neither): scenes per
//!   second until every scene is durable and every worker could exit knowing it — the last
//!   worker's exit with acknowledgements, the aggregator's without (`E2e::durable_secs`).
//! * Scoring alone: the same messages read from the logs into memory, then
//!   `decode` + `Scorer::score_into` on the rayon pool (both cores). Three runs, median.
//! * Per core: `score_into` single-threaded over the same messages, full scenes and anchors
//!   only (no detections), beside numpy's anchor part on one core.
//!
//! `cargo bench --bench pipeline`. Environment: `TESSERA_BENCH_SCENES` (default 4000, a
//! multiple of 2000 so the 1000-scene logs split evenly), `TESSERA_BENCH_RUNS` (end-to-end
//! runs with and without acknowledgements, interleaved, default 3: more on a noisy machine),
//! `TESSERA_PYTHON` (default `<repo>/.venv/bin/python`), `TESSERA_BENCH_TIMEOUT_S` (watchdog per
//! run, default 300).

#![allow(clippy::print_stdout)] // A harness-less bench reports on stdout.

#[path = "support/pipeline_floors.rs"]
mod floors;
mod support;

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rayon::prelude::*;
use serde_json::json;
use support::{REPO, Result, TESSERA, env_or, median, result};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_message::{LogReader, OwnedMessage, decode};
use tessera_score::{SceneScores, Scorer};
use tessera_testkit::TempDir;

/// Runs of each measurement, median taken (`TESSERA_BENCH_RUNS` for the end-to-end pairs).
const RUNS: usize = 3;
/// Maps compared and timed against numpy.
const PEER_MAPS: usize = 500;

fn tpl_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "tpl"))
        .collect();
    files.sort();
    Ok(files)
}

fn read_messages(files: &[PathBuf]) -> Result<Vec<OwnedMessage>> {
    let mut out = Vec::new();
    for path in files {
        for m in LogReader::new(BufReader::with_capacity(1 << 20, File::open(path)?))? {
            out.push(m?);
        }
    }
    Ok(out)
}

/// One end-to-end run: seconds from the workers' start to the aggregator's exit.
fn e2e_run(
    root: &Path,
    halves: &[PathBuf; 2],
    n: usize,
    run: usize,
    timeout: Duration,
    acks: bool,
) -> Result<support::E2e> {
    let service = format!("bench{}r{run}{}", std::process::id(), if acks { "a" } else { "n" });
    let out = root.join(format!("dataset-{run}-{acks}"));
    let workers: Vec<Vec<String>> = halves
        .iter()
        .map(|d| vec!["replay".to_owned(), "--data".to_owned(), d.display().to_string()])
        .collect();
    let m = support::e2e(&out, &service, n as u64, &workers, timeout, acks)?;
    let _ = std::fs::remove_dir_all(&out);
    Ok(m)
}

/// Scenes/s of decode + score on the rayon pool over in-memory messages, and the CPU
/// seconds per scene it took.
fn scoring_parallel(msgs: &[OwnedMessage]) -> (f64, f64) {
    let (t, cpu) = (Instant::now(), support::self_cpu());
    msgs.par_iter().for_each_init(
        || (Scorer::new(GridShape::PAPER, CostModel::PAPER), None::<SceneScores>),
        |(scorer, scores), m| {
            let v = decode(&m.header, m.payload()).expect("decode");
            match scores {
                Some(s) => scorer.score_into(&v, s).expect("score"),
                None => *scores = Some(scorer.score(&v).expect("score")),
            }
            std::hint::black_box(&scores);
        },
    );
    let n = msgs.len() as f64;
    (n / t.elapsed().as_secs_f64(), (support::self_cpu() - cpu) / n)
}

/// Scenes/s of decode + score on this thread; `anchors_only` drops the detections.
fn scoring_one_core(msgs: &[OwnedMessage], anchors_only: bool) -> f64 {
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let first = decode(&msgs[0].header, msgs[0].payload()).expect("decode");
    let mut scores = scorer.score(&first).expect("score");
    let t = Instant::now();
    for m in msgs {
        let mut header = m.header;
        if anchors_only {
            (header.num_detections, header.detections_len, header.detections_offset) = (0, 0, 0);
        }
        let v = decode(&header, m.payload()).expect("decode");
        scorer.score_into(std::hint::black_box(&v), &mut scores).expect("score");
        std::hint::black_box(&scores);
    }
    msgs.len() as f64 / t.elapsed().as_secs_f64()
}

/// Tessera's per-region detection-entropy sums for the peer to check against: per message,
/// u64 scene_id, u32 rows, u32 cols, then f32 [classes + 1][rows · cols] (per class, total).
fn write_reference(msgs: &[OwnedMessage], path: &Path) -> Result<()> {
    let mut out = BufWriter::new(File::create(path)?);
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    for m in msgs {
        let v = decode(&m.header, m.payload())?;
        let s = scorer.score(&v)?;
        out.write_all(&m.header.scene_id.to_le_bytes())?;
        out.write_all(&(u32::from(s.grid.shape().rows())).to_le_bytes())?;
        out.write_all(&(u32::from(s.grid.shape().cols())).to_le_bytes())?;
        for x in s.det_entropy_by_class.iter().chain([&s.det_entropy]).flat_map(|v| v.iter()) {
            out.write_all(&x.to_le_bytes())?;
        }
    }
    out.flush()?;
    Ok(())
}

/// Runs the numpy peer: `(maps/s on one core, max relative error)`.
fn numpy_peer(logs: &Path, reference: &Path, maps: usize) -> Result<(f64, f64)> {
    let python = support::python();
    let out = Command::new(&python)
        .arg(format!("{REPO}/benches/peers/numpy_scoring.py"))
        .arg("--logs")
        .arg(logs)
        .arg("--reference")
        .arg(reference)
        .args(["--maps", &maps.to_string()])
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .output()?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        return Err(
            format!("{python}: {}\n{text}\n{}", out.status, String::from_utf8_lossy(&out.stderr)).into()
        );
    }
    print!("{text}");
    let field = |key: &str| -> Result<f64> {
        text.split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| format!("numpy peer printed no {key}").into())
    };
    Ok((field("maps_per_s=")?, field("max_rel_err=")?))
}

fn main() -> Result<()> {
    // `cargo bench` passes `--bench`; a filter argument is accepted and ignored.
    let n: usize = env_or("TESSERA_BENCH_SCENES", 4000);
    let timeout = Duration::from_secs(env_or("TESSERA_BENCH_TIMEOUT_S", 300));
    let e2e_runs: usize = env_or("TESSERA_BENCH_RUNS", RUNS).max(1);
    let root = TempDir::new("pipeline");
    let root_path = root.0.clone();

    // Simulate once.
    let t = Instant::now();
    let sim_dir = root_path.join("sim");
    let status = Command::new(TESSERA)
        .args(["sim", "--scenes", &n.to_string(), "--predictions", "--out"])
        .arg(&sim_dir)
        .stderr(Stdio::null())
        .status()?;
    if !status.success() {
        return Err(format!("tessera sim: {status}").into());
    }
    let files = tpl_files(&sim_dir.join("predictions"))?;
    let halves = [root_path.join("half-0"), root_path.join("half-1")];
    for (i, f) in files.iter().enumerate() {
        let dir = &halves[i % 2];
        std::fs::create_dir_all(dir)?;
        std::fs::hard_link(f, dir.join(f.file_name().expect("file name")))?;
    }
    let msgs = read_messages(&files)?;
    assert_eq!(msgs.len(), n, "the logs hold every simulated scene");
    let bytes: usize = msgs.iter().map(|m| m.payload().len()).sum();
    println!(
        "setup: {n} simulated scenes ({:.0} KB payload each) in {} logs, {:.1} s; {} rayon threads",
        bytes as f64 / n as f64 / 1e3,
        files.len(),
        t.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );

    // (1) End to end beside scoring alone, interleaved run by run.
    // CPU per scene, in ms: the aggregator's and the workers' in each end-to-end run (their
    // rusage), scoring alone's (this process's).
    let (mut e2e, mut alone) = (Vec::new(), Vec::new());
    let (mut agg_cpu, mut workers_cpu, mut alone_cpu) = (Vec::new(), Vec::new(), Vec::new());
    // Commit acknowledgements on (the default) and off, interleaved run by run: scenes per
    // second until every scene is durable and every worker knows it (see `E2e::durable_secs`).
    let (mut acks_on, mut acks_off) = (Vec::new(), Vec::new());
    for run in 0..e2e_runs {
        // Off first in even runs, on first in odd ones: a load that rises or falls during the
        // bench (other jobs on the cores) then favours neither.
        let (off, m) = if run % 2 == 0 {
            let off = e2e_run(&root_path, &halves, n, run, timeout, false)?;
            (off, e2e_run(&root_path, &halves, n, run, timeout, true)?)
        } else {
            let m = e2e_run(&root_path, &halves, n, run, timeout, true)?;
            (e2e_run(&root_path, &halves, n, run, timeout, false)?, m)
        };
        acks_off.push(n as f64 / off.durable_secs);
        acks_on.push(n as f64 / m.durable_secs);
        println!(
            "run {run}: durable and known {:>7.0} scenes/s with acknowledgements, {:>7.0} without",
            acks_on[run], acks_off[run]
        );
        e2e.push(n as f64 / m.secs);
        agg_cpu.push(m.aggregator_cpu * 1e3 / n as f64);
        workers_cpu.push(m.workers_cpu * 1e3 / n as f64);
        let (rate, cpu) = scoring_parallel(&msgs);
        alone.push(rate);
        alone_cpu.push(cpu * 1e3);
        println!(
            "run {run}: end to end {:>7.0} scenes/s ({:.2} s; CPU per scene: aggregator {:.3} ms, workers {:.3} ms) | scoring alone {:>7.0} scenes/s ({:.3} ms CPU per scene)",
            e2e[run], m.secs, agg_cpu[run], workers_cpu[run], alone[run], alone_cpu[run]
        );
    }
    let (on_m, off_m) = (median(acks_on.clone()), median(acks_off.clone()));
    result(
        json!({"bench": "pipeline", "what": "acks_scenes_per_s", "on_runs": acks_on, "off_runs": acks_off,
        "on": on_m, "off": off_m, "cost": 1.0 - on_m / off_m}),
    );
    result(
        json!({"target": "acknowledgement cost (1 - on/off)", "value": 1.0 - on_m / off_m, "goal": "<= 0.05",
        "ok": 1.0 - on_m / off_m <= 0.05}),
    );
    let (e2e_m, alone_m) = (median(e2e.clone()), median(alone.clone()));
    result(json!({"bench": "pipeline", "what": "end_to_end_scenes_per_s", "runs": e2e, "median": e2e_m}));
    result(
        json!({"bench": "pipeline", "what": "scoring_alone_scenes_per_s", "runs": alone, "median": alone_m,
        "threads": rayon::current_num_threads()}),
    );
    result(json!({"target": "end to end / scoring alone", "value": e2e_m / alone_m, "goal": ">= 0.80",
        "ok": e2e_m / alone_m >= 0.8}));
    // Where the cores go. The workers share the two cores with the aggregator, so even an
    // aggregator that cost exactly what scoring alone costs would reach only
    // score / (score + workers) of scoring alone's rate.
    let (agg_m, workers_m, alone_cpu_m) =
        (median(agg_cpu.clone()), median(workers_cpu.clone()), median(alone_cpu));
    result(json!({"bench": "pipeline", "what": "cpu_ms_per_scene", "aggregator_runs": agg_cpu,
        "workers_runs": workers_cpu, "aggregator": agg_m, "workers": workers_m, "scoring_alone": alone_cpu_m,
        "aggregator_over_scoring": agg_m / alone_cpu_m,
        "bound_on_shared_cores": alone_cpu_m / (alone_cpu_m + workers_m)}));

    // The floors: what every pipeline on these cores spends per scene besides scoring.
    let copy: Vec<f64> = (0..RUNS).map(|_| floors::copy_ms(&msgs)).collect();
    let encode: Vec<floors::Encode> = (0..RUNS).map(|_| floors::encode(&msgs)).collect::<Result<_>>()?;
    let copy_m = median(copy.clone());
    let (rows_runs, encode_runs): (Vec<f64>, Vec<f64>) =
        encode.iter().map(|e| (e.rows_ms, e.encode_ms)).unzip();
    let (rows_m, encode_m) = (median(rows_runs.clone()), median(encode_runs.clone()));
    let floor_bound = alone_cpu_m / (alone_cpu_m + copy_m + encode_m);
    result(json!({"bench": "pipeline", "what": "floors_ms_per_scene", "copy_runs": copy, "copy": copy_m,
        "rows_runs": rows_runs, "rows": rows_m, "encode_runs": encode_runs, "encode": encode_m,
        "encoded_bytes": encode[0].bytes, "scoring_alone": alone_cpu_m, "bound_from_floors": floor_bound}));

    // (2) Per core: Tessera beside numpy.
    let peer = &msgs[..PEER_MAPS.min(n)];
    let full: Vec<f64> = (0..RUNS).map(|_| scoring_one_core(peer, false)).collect();
    let anchors: Vec<f64> = (0..RUNS).map(|_| scoring_one_core(peer, true)).collect();
    let (full_m, anchors_m) = (median(full.clone()), median(anchors.clone()));
    result(json!({"bench": "pipeline", "what": "one_core_full_maps_per_s", "runs": full, "median": full_m}));
    result(
        json!({"bench": "pipeline", "what": "one_core_anchors_maps_per_s", "runs": anchors, "median": anchors_m}),
    );
    let reference = root_path.join("tessera-regions.bin");
    write_reference(peer, &reference)?;
    let numpy = numpy_peer(&sim_dir.join("predictions"), &reference, peer.len());

    println!();
    println!("| measurement ({n} scenes, 3x200x200 anchors, 20x20 grid) | median scenes/s | ratio |");
    println!("|---|---:|---:|");
    println!(
        "| scoring alone: decode + score_into, rayon ({} threads) | {alone_m:.0} | 1.00 |",
        rayon::current_num_threads()
    );
    println!(
        "| end to end: 2 replay workers -> iceoryx2 -> aggregate -> Parquet | {e2e_m:.0} | {:.2} (target >= 0.80) |",
        e2e_m / alone_m
    );
    println!(
        "| until durable and acknowledged: commit acknowledgements on / off | {on_m:.0} / {off_m:.0} | cost {:.1} % (target <= 5 %) |",
        100.0 * (1.0 - on_m / off_m)
    );
    println!();
    println!("| CPU per scene (median of {e2e_runs} runs) | ms | vs scoring alone |");
    println!("|---|---:|---:|");
    println!("| scoring alone (decode + score_into) | {alone_cpu_m:.3} | 1.00 |");
    println!(
        "| aggregator, end to end (receive, score, build rows, encode, commit) | {agg_m:.3} | {:.2} |",
        agg_m / alone_cpu_m
    );
    println!("| both replay workers, end to end | {workers_m:.3} | {:.2} |", workers_m / alone_cpu_m);
    println!(
        "| ceiling of end to end / scoring alone on shared cores, score / (score + workers) | | {:.2} |",
        alone_cpu_m / (alone_cpu_m + workers_m)
    );
    println!(
        "| floor: one copy of each scene's payload into shared-memory-sized slots (one core) | {copy_m:.3} | {:.2} |",
        copy_m / alone_cpu_m
    );
    println!(
        "| floor: each scene's Parquet encoding, the aggregator's writer, zstd 1 (one core) | {encode_m:.3} | {:.2} |",
        encode_m / alone_cpu_m
    );
    println!(
        "| (not in the floor) each scene's rows, the aggregator's builders (one core) | {rows_m:.3} | {:.2} |",
        rows_m / alone_cpu_m
    );
    println!(
        "| ceiling of end to end / scoring alone from the floors, score / (score + copy + encode) | | {floor_bound:.2} |"
    );
    println!();
    println!("| per core ({} maps) | median maps/s | Tessera / numpy |", peer.len());
    println!("|---|---:|---:|");
    println!("| Tessera score_into, full scene (anchors + detections) | {full_m:.0} | |");
    println!("| Tessera score_into, anchors only | {anchors_m:.0} | |");
    match numpy {
        Ok((np_rate, err)) => {
            result(json!({"target": "region scoring / numpy, per core", "value": full_m / np_rate,
                "goal": ">= 3", "ok": full_m / np_rate >= 3.0, "numpy_maps_per_s": np_rate, "max_rel_err": err}));
            println!(
                "| numpy, anchor part only (checked: max rel err {err:.1e}) | {np_rate:.0} | full {:.2}x, anchors {:.2}x (target >= 3x) |",
                full_m / np_rate,
                anchors_m / np_rate
            );
        }
        Err(e) => println!("| numpy peer failed: {e} | | |"),
    }
    drop(root);
    Ok(())
}
