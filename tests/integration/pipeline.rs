//! The pipeline as real processes: simulated workers publish over iceoryx2, the aggregator
//! commits Parquet. Every wait has a watchdog, so a deadlock fails instead of hanging; no
//! test asserts a maximum runtime.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use arrow_array::cast::AsArray;
use arrow_array::types::UInt64Type;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use tessera_testkit::{files_under, parquet_files_under};

use crate::util::{WATCHDOG, python, repo_root, temp_dir, tessera, wait};

fn service(name: &str) -> String {
    format!("it{}{name}", std::process::id())
}

/// A small simulated configuration (50 × 50 anchors) so debug builds stay quick.
fn sim_config(dir: &Path) -> PathBuf {
    let path = dir.join("sim-config.json");
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(&path, r#"{"anchor_rows": 50, "anchor_cols": 50}"#).unwrap();
    path
}

/// What a pipeline test sets up: its temporary directory, a small simulator config in it, a
/// service name of its own, and where the aggregator commits.
struct Case {
    dir: PathBuf,
    config: PathBuf,
    svc: String,
    out: PathBuf,
}

fn case(name: &str) -> Case {
    let dir = temp_dir(&format!("pipeline-{name}"));
    let config = sim_config(&dir);
    Case { out: dir.join("dataset"), config, svc: service(name), dir }
}

/// An aggregator that stops at `expect` committed scenes, or else `idle` seconds after the
/// last scene.
fn aggregator(out: &Path, service: &str, expect: Option<u64>, idle: u64) -> Child {
    let expect: Vec<String> = expect.map(|n| vec!["--expect".into(), n.to_string()]).unwrap_or_default();
    tessera()
        .args(["aggregate", "--out", out.to_str().unwrap(), "--service", service])
        .args(["--roll-scenes", "16", "--idle-exit", &idle.to_string()])
        .args(expect)
        .stderr(Stdio::piped())
        .spawn()
        .expect("aggregator starts")
}

/// Sends `sig` (a `kill` option such as `-TERM`) to a child process.
fn signal(child: &Child, sig: &str) {
    let pid = child.id().to_string();
    assert!(Command::new("kill").args([sig, &pid]).status().unwrap().success(), "kill {sig} {pid}");
}

fn worker(service: &str, id: u32, first: u64, scenes: u64, config: &Path) -> Child {
    worker_with(service, id, first, scenes, config, &[])
}

fn worker_with(service: &str, id: u32, first: u64, scenes: u64, config: &Path, extra: &[&str]) -> Child {
    tessera()
        .args(["worker", "sim", "--service", service, "--worker-id", &id.to_string()])
        .args(extra)
        .args(["--first", &first.to_string(), "--scenes", &scenes.to_string(), "--seed", "9"])
        .args(["--config", config.to_str().unwrap()])
        .stderr(Stdio::piped())
        .spawn()
        .expect("worker starts")
}

/// Scene id → how many times it appears in the committed `table`. Opens every file (an
/// unreadable one fails the test).
pub(crate) fn scene_counts(root: &Path, table: &str) -> BTreeMap<u64, usize> {
    let mut counts = BTreeMap::new();
    for f in parquet_files_under(&root.join(table)) {
        let reader = ParquetRecordBatchReaderBuilder::try_new(File::open(&f).unwrap())
            .unwrap_or_else(|e| panic!("{} is unreadable: {e}", f.display()));
        for b in reader.build().unwrap() {
            let b = b.unwrap();
            for &id in b.column_by_name("scene_id").unwrap().as_primitive::<UInt64Type>().values() {
                *counts.entry(id).or_insert(0) += 1;
            }
        }
    }
    counts
}

fn assert_exactly_once(root: &Path, scenes: std::ops::Range<u64>) {
    let counts = scene_counts(root, "scenes");
    let expected: BTreeMap<u64, usize> = scenes.clone().map(|i| (i, 1)).collect();
    assert_eq!(counts, expected, "scenes table");
    let regions = scene_counts(root, "regions");
    assert!(scenes.clone().all(|i| regions.get(&i) == Some(&400)), "400 regions per scene exactly once");
}

#[test]
fn issue_5_several_workers_deliver_every_scene_exactly_once() {
    let Case { dir, config, svc, out } = case("many");
    // Stops 5 s after the last scene: an `--expect` would stop it while the overlapping
    // worker is still sending duplicates, and fail that worker's sends (correctly).
    let agg = aggregator(&out, &svc, None, 5);
    // Four workers with disjoint ranges, and a fifth overlapping two of them (duplicates).
    let workers: Vec<Child> = (0..4)
        .map(|w| worker(&svc, w, w as u64 * 30, 30, &config))
        .chain([worker(&svc, 9, 15, 30, &config)])
        .collect();
    for (i, w) in workers.into_iter().enumerate() {
        let o = wait(w, "worker");
        assert!(o.status.success(), "worker {i}: {}", String::from_utf8_lossy(&o.stderr));
    }
    let o = wait(agg, "aggregator");
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{log}");
    assert!(log.contains("120 scenes committed"), "{log}");
    assert!(log.contains("30 duplicates"), "the overlap is dropped, not written: {log}");
    assert_exactly_once(&out, 0..120);
    // The selector spends a budget on it; analysts' tools read everything as it is.
    let batches = dir.join("batches");
    let o = tessera()
        .args(["select", "--data", out.to_str().unwrap(), "--budget", "60", "--strategy", "fine"])
        .args(["--out", batches.to_str().unwrap(), "--batch-id", "it-batch"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("estimated spend 60.00") || text.contains("remaining"), "{text}");
    let o = python()
        .arg(repo_root().join("tests/readers/check_tables.py"))
        .args([repo_root().join("schemas"), out.clone(), batches.join("it-batch.parquet")])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "python readers: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_5_aggregator_killed_mid_stream_recovers_exactly_once() {
    let Case { dir, config, svc, out } = case("kill");
    let mut agg = aggregator(&out, &svc, None, 120);
    // This run's worker does not wait for acknowledgements (a worker that does resends on
    // its own: tests/integration/acks.rs); the recovery by re-publishing is tested here.
    let w = worker_with(&svc, 1, 0, 200, &config, &["--no-acks"]);
    // Let some commits happen, then SIGKILL the aggregator mid-stream.
    let start = Instant::now();
    while scene_counts(&out, "scenes").len() < 32 {
        assert!(start.elapsed() < WATCHDOG, "watchdog: no commits");
        std::thread::sleep(Duration::from_millis(50));
    }
    agg.kill().unwrap();
    agg.wait().unwrap();
    let _ = wait(w, "worker"); // it fails or finishes; either way the stream was cut
    let before = scene_counts(&out, "scenes");
    assert!(before.values().all(|&n| n == 1), "no duplicate even before recovery");
    // Restart and re-publish everything: the dataset ends with every scene exactly once.
    let agg = aggregator(&out, &svc, Some(200), 120);
    let w = worker(&svc, 1, 0, 200, &config);
    let wo = wait(w, "worker");
    assert!(wo.status.success(), "{}", String::from_utf8_lossy(&wo.stderr));
    let o = wait(agg, "aggregator");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_exactly_once(&out, 0..200);
    // No in-progress leftovers are visible to a reader.
    let hidden: Vec<_> =
        files_under(&out).into_iter().filter(|p| p.to_string_lossy().contains(".inprogress-")).collect();
    assert!(hidden.is_empty(), "{hidden:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_5_sigterm_drains_and_commits() {
    let Case { dir, config, svc, out } = case("term");
    let agg = tessera()
        .args(["aggregate", "--out", out.to_str().unwrap(), "--service", &svc, "--roll-secs", "3600"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let w = wait(worker(&svc, 3, 0, 25, &config), "worker");
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    // Nothing has rolled yet (one hour); SIGTERM must commit the 25 pending scenes.
    std::thread::sleep(Duration::from_millis(300));
    signal(&agg, "-TERM");
    let o = wait(agg, "aggregator");
    assert!(o.status.success(), "exit 0 after SIGTERM: {}", String::from_utf8_lossy(&o.stderr));
    assert_exactly_once(&out, 0..25);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A signal that is neither SIGINT nor SIGTERM (here a stop and continue, which makes the
/// WaitSet's `epoll_wait` fail with EINTR, as a debugger attaching does) must not stop the
/// service: a regression found when `strace` attached to a running aggregator ended it.
#[test]
fn issue_5_an_interrupted_wait_is_not_a_shutdown() {
    let Case { dir, config, svc, out } = case("eintr");
    let agg = aggregator(&out, &svc, Some(10), 120);
    std::thread::sleep(Duration::from_millis(500));
    for sig in ["-STOP", "-CONT", "-CHLD"] {
        signal(&agg, sig);
        std::thread::sleep(Duration::from_millis(100));
    }
    let w = wait(worker(&svc, 1, 0, 10, &config), "worker");
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    let o = wait(agg, "aggregator");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("expected scenes committed"), "stopped for the right reason: {err}");
    assert_exactly_once(&out, 0..10);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_4_replayed_prediction_logs_score_like_the_live_worker() {
    let dir = temp_dir("pipeline-replay");
    let config = sim_config(&dir);
    // The same 20 simulated scenes, once as prediction logs, once live.
    let logs = dir.join("pool");
    let o = tessera()
        .args(["sim", "--scenes", "20", "--seed", "9", "--out", logs.to_str().unwrap(), "--predictions"])
        .args(["--config", config.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (replayed, live) = (dir.join("replayed"), dir.join("live"));
    let svc = service("replay");
    let agg = aggregator(&replayed, &svc, Some(20), 120);
    let w = tessera()
        .args(["worker", "replay", "--data", logs.join("predictions").to_str().unwrap(), "--service", &svc])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let wo = wait(w, "replay worker");
    assert!(wo.status.success(), "{}", String::from_utf8_lossy(&wo.stderr));
    assert!(wait(agg, "aggregator").status.success());
    let svc = service("live");
    let agg = aggregator(&live, &svc, Some(20), 120);
    assert!(wait(worker(&svc, 0, 0, 20, &config), "worker").status.success());
    assert!(wait(agg, "aggregator").status.success());
    // Every region row is identical (scores are a function of the message bytes alone).
    for table in ["regions", "detections"] {
        let rows = |root: &Path| {
            let mut all: Vec<String> = Vec::new();
            for f in parquet_files_under(&root.join(table)) {
                for b in
                    ParquetRecordBatchReaderBuilder::try_new(File::open(f).unwrap()).unwrap().build().unwrap()
                {
                    let b = b.unwrap();
                    for i in 0..b.num_rows() {
                        all.push(format!("{:?}", b.slice(i, 1).columns()));
                    }
                }
            }
            all.sort();
            all
        };
        let (a, b) = (rows(&replayed), rows(&live));
        assert!(!a.is_empty());
        assert_eq!(a, b, "{table} rows differ between replay and live");
    }
    assert_exactly_once(&replayed, 0..20);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_4_a_bad_log_is_refused_with_its_name() {
    let dir = temp_dir("pipeline-badlog");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("x.tpl"), b"PAR1 not a log").unwrap();
    let svc = service("badlog");
    let o = tessera()
        .args(["worker", "replay", "--data", dir.to_str().unwrap(), "--service", &svc])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("x.tpl") && err.contains("not a Tessera prediction log"), "{err}");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = tessera()
        .args(["worker", "replay", "--data", empty.to_str().unwrap(), "--service", &svc])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("holds no prediction logs"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The labeling loop through the command line: select, answer with the simulated oracle,
/// ingest (twice: the second changes nothing), and top up with what the true cost left.
#[test]
fn issue_7_select_oracle_ingest_continue() {
    let dir = temp_dir("loop-cli");
    let config = sim_config(&dir);
    let run_ok = |args: &[&str]| {
        let o = tessera().args(args).output().unwrap();
        assert!(o.status.success(), "tessera {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let p = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    run_ok(&[
        "sim",
        "--scenes",
        "40",
        "--seed",
        "9",
        "--config",
        config.to_str().unwrap(),
        "--out",
        &p("pool"),
    ]);
    let svc = service("loop");
    let agg = aggregator(&dir.join("dataset"), &svc, Some(40), 120);
    assert!(wait(worker(&svc, 0, 0, 40, &config), "worker").status.success());
    assert!(wait(agg, "aggregator").status.success());
    let (ds, ledger, batches) = (p("dataset"), p("ledger"), p("batches"));
    let budget = "30";
    run_ok(&[
        "select",
        "--data",
        &ds,
        "--budget",
        budget,
        "--ledger",
        &ledger,
        "--out",
        &batches,
        "--batch-id",
        "b1",
    ]);
    let b1 = format!("{batches}/b1.parquet");
    let returned = p("returned-b1.parquet");
    run_ok(&["oracle", "--batch", &b1, "--truth", &p("pool/labels"), "--data", &ds, "--out", &returned]);
    let (_, err) = run_ok(&[
        "labels", "ingest", "--batch", &b1, "--labels", &returned, "--ledger", &ledger, "--data", &ds,
    ]);
    assert!(err.contains("recorded: true cost"), "{err}");
    let listing = |d: &str| {
        let mut v: Vec<(String, Vec<u8>)> = files_under(Path::new(d))
            .into_iter()
            .map(|f| (f.display().to_string(), std::fs::read(&f).unwrap()))
            .collect();
        v.sort();
        v
    };
    let before = listing(&ledger);
    let (_, err) = run_ok(&[
        "labels", "ingest", "--batch", &b1, "--labels", &returned, "--ledger", &ledger, "--data", &ds,
    ]);
    assert!(err.contains("already ingested"), "{err}");
    assert_eq!(listing(&ledger), before, "a second ingest changes nothing");
    // The true cost, independently: distinct (scene, track) among the returned labels.
    let mut actors = std::collections::BTreeSet::new();
    for b in
        ParquetRecordBatchReaderBuilder::try_new(File::open(&returned).unwrap()).unwrap().build().unwrap()
    {
        for r in tessera_store::LabelRow::from_batch(&b.unwrap(), &Default::default()).unwrap() {
            actors.insert((r.scene_id, r.track_id));
        }
    }
    let true_cost = actors.len() as f64;
    let (out, _) = run_ok(&[
        "select",
        "--continue",
        "--data",
        &ds,
        "--budget",
        budget,
        "--ledger",
        &ledger,
        "--out",
        &batches,
    ]);
    let remaining = 30.0 - true_cost;
    if remaining >= 1.0 {
        assert!(
            out.contains(&format!("budget          {remaining:.2}")),
            "top-up budget {remaining}:\n{out}"
        );
        assert!(!out.contains("ledger excluded 0 regions"), "the first batch's regions are excluded:\n{out}");
    } else {
        assert!(out.contains("overshoot"), "{out}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_7_loop_of_two_iterations_spends_each_budget_and_never_relabels() {
    let dir = temp_dir("loop");
    let config = sim_config(&dir);
    let p = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let o = tessera()
        .args([
            "sim",
            "--scenes",
            "60",
            "--seed",
            "9",
            "--config",
            config.to_str().unwrap(),
            "--out",
            &p("pool"),
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    let svc = service("loopit");
    let agg = aggregator(&dir.join("dataset"), &svc, Some(60), 120);
    assert!(wait(worker(&svc, 0, 0, 60, &config), "worker").status.success());
    assert!(wait(agg, "aggregator").status.success());
    let calls = p("retrain-calls.txt");
    let o = tessera()
        .args(["loop", "--data", &p("dataset"), "--truth", &p("pool/labels"), "--out", &p("loop")])
        .args(["--iterations", "2", "--budget", "40", "--initial", "50", "--anchors", "50x50"])
        .args(["--retrain", &format!("echo >> {calls}")])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (ledger, _) = tessera_labels::LedgerDir::open(dir.join("loop/ledger")).unwrap();
    let state = ledger.read().unwrap();
    // No region twice, across the initial set and both iterations.
    assert_eq!(state.labeled_regions().len(), state.entries.len(), "a region was labeled twice");
    let spend = state.spend();
    assert!(spend[&0].true_cost >= 50.0, "initial set: {:?}", spend[&0]);
    for it in [1, 2] {
        let s = spend[&it];
        assert_eq!(s.pending, 0);
        // The estimate of each batch fits what was left; true costs top up to the budget.
        assert!(s.true_cost <= 40.0 + 10.0 && s.true_cost >= 30.0, "iteration {it}: {s:?}");
    }
    for it in [1, 2] {
        let m = dir.join(format!("loop/manifest/iteration-{it}.parquet"));
        let rows: usize = ParquetRecordBatchReaderBuilder::try_new(File::open(&m).unwrap())
            .unwrap()
            .build()
            .unwrap()
            .map(|b| b.unwrap().num_rows())
            .sum();
        assert!(rows > 0, "manifest {it} is empty");
    }
    let calls = std::fs::read_to_string(&calls).unwrap();
    let lines: Vec<&str> = calls.lines().collect();
    assert_eq!(lines.len(), 2, "{calls}");
    assert!(
        lines[0].ends_with("iteration-1.parquet 1") && lines[1].ends_with("iteration-2.parquet 2"),
        "{calls}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
