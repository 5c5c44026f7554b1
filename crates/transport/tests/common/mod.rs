//! Shared test harness: unique services, a watchdog, worker processes, and a collecting
//! subscriber.
//!
//! **How workers are spawned.** A Rust worker is this very test binary, re-executed with
//! `--exact common::worker_entry` and the environment variable `TESSERA_TEST_WORKER` (a
//! JSON plan): [`worker_entry`] is a no-op test unless that variable is set, in which case it
//! publishes and exits. No example binary has to be built first, so `cargo test` alone
//! works. A Python worker is `python -m tessera_worker.synthetic` with `PYTHONPATH=python`,
//! the interpreter from `TESSERA_PYTHON` or `<repo>/.venv/bin/python`.

#![allow(dead_code)]

use std::collections::{BTreeMap, HashSet};
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use tessera_message::DecodeError;
use tessera_transport::synthetic::{self, Preset};
use tessera_transport::{
    ReceivedScene, SceneEvent, ScenePublisher, SceneSubscriber, SequenceEvent, TransportConfig,
};

/// How long any one test may take before the watchdog aborts the test binary.
pub const WATCHDOG: Duration = Duration::from_secs(240);
/// How long a collection waits for its goal before failing the test.
pub const DEADLINE: Duration = Duration::from_secs(180);

/// A config with a service name no other test (or test process) uses.
pub fn unique_config() -> TransportConfig {
    static N: AtomicU32 = AtomicU32::new(0);
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
    let service = format!("tt{}x{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed));
    TransportConfig { tick_ms: 100, publish_timeout_ms: 60_000, ..TransportConfig::for_service(service) }
}

/// Aborts the process if it is not dropped within `limit`: a deadlock fails the run
/// instead of hanging it.
pub struct Watchdog(Option<mpsc::Sender<()>>);

impl Watchdog {
    pub fn new(name: &'static str) -> Self {
        let (tx, rx) = mpsc::channel::<()>();
        std::thread::spawn(move || {
            if let Err(mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(WATCHDOG) {
                eprintln!("WATCHDOG: test {name} still running after {WATCHDOG:?}; aborting");
                std::process::abort();
            }
        });
        Self(Some(tx))
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.0.take();
    }
}

/// A worker process; killed when dropped.
pub struct Worker {
    pub child: Child,
    pub name: String,
}

impl Worker {
    /// Waits for the worker to exit and returns its `SUMMARY` line (panics on failure).
    pub fn finish(mut self) -> String {
        let start = Instant::now();
        let status = loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                break s;
            }
            assert!(start.elapsed() < DEADLINE, "worker {} did not exit", self.name);
            std::thread::sleep(Duration::from_millis(20));
        };
        let out = read_output(&mut self.child);
        assert!(status.success(), "worker {} failed ({status}):\n{out}", self.name);
        out.lines()
            .find_map(|l| l.find("SUMMARY").map(|i| &l[i..]))
            .unwrap_or_else(|| panic!("no SUMMARY from {}:\n{out}", self.name))
            .into()
    }
}

/// Everything an exited child wrote (stdout, then stderr).
fn read_output(child: &mut Child) -> String {
    use std::io::Read;
    let mut s = String::new();
    if let Some(o) = child.stdout.as_mut() {
        o.read_to_string(&mut s).ok();
    }
    if let Some(e) = child.stderr.as_mut() {
        e.read_to_string(&mut s).ok();
    }
    s
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            eprintln!("--- output of {} ---\n{}", self.name, read_output(&mut self.child));
        }
    }
}

/// A summary value, e.g. `summary_value(line, "waited_ms")`.
pub fn summary_value(line: &str, key: &str) -> f64 {
    let prefix = format!("{key}=");
    line.split_whitespace()
        .find_map(|t| t.strip_prefix(&prefix))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{key} in {line:?}"))
}

/// Starts a Rust worker process publishing `count` scenes from index `first`.
pub fn spawn_rust(
    config: &TransportConfig,
    worker: u32,
    seed: u64,
    first: u64,
    count: u64,
    preset: &str,
    pace_ms: u64,
) -> Worker {
    let plan = serde_json::json!({
        "config": config, "worker": worker, "seed": seed, "first": first,
        "count": count, "preset": preset, "pace_ms": pace_ms,
    });
    let child = Command::new(std::env::current_exe().expect("test binary path"))
        .args(["--exact", "common::worker_entry", "--nocapture", "--test-threads=1"])
        .env("TESSERA_TEST_WORKER", plan.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("re-executing the test binary as a worker");
    Worker { child, name: format!("rust worker {worker}") }
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().expect("repo root")
}

/// The Python interpreter with iceoryx2 and numpy; panics with instructions if missing.
pub fn python() -> PathBuf {
    let py = std::env::var_os("TESSERA_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv/bin/python"));
    let ok = Command::new(&py)
        .args([
            "-c",
            "import importlib.metadata as m, iceoryx2, numpy; assert m.version('iceoryx2') == '0.10.0'",
        ])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    assert!(
        ok,
        "Python interpreter {} with iceoryx2==0.10.0 and numpy is required (set TESSERA_PYTHON, or run \
         `python3 -m venv .venv && .venv/bin/pip install iceoryx2==0.10.0 numpy pyarrow duckdb`)",
        py.display()
    );
    py
}

/// `python` with `PYTHONPATH=<repo>/python`.
pub fn python_command() -> Command {
    let mut c = Command::new(python());
    c.env("PYTHONPATH", repo_root().join("python"));
    c
}

/// Starts a Python worker process.
pub fn spawn_python(
    config: &TransportConfig,
    worker: u32,
    seed: u64,
    first: u64,
    count: u64,
    preset: &str,
    pace_ms: u64,
) -> Worker {
    let child = python_command()
        .args(["-m", "tessera_worker.synthetic", "--config-json"])
        .arg(serde_json::to_string(config).unwrap())
        .args(["--worker", &worker.to_string(), "--seed", &seed.to_string(), "--first", &first.to_string()])
        .args(["--count", &count.to_string(), "--preset", preset, "--pace-ms", &pace_ms.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting the Python worker");
    Worker { child, name: format!("python worker {worker}") }
}

/// The re-executed worker (see the module docs); a no-op in a normal test run.
#[test]
#[allow(clippy::print_stdout)] // the SUMMARY line is this process's output
fn worker_entry() {
    let Ok(plan) = std::env::var("TESSERA_TEST_WORKER") else { return };
    let plan: serde_json::Value = serde_json::from_str(&plan).expect("worker plan");
    let config: TransportConfig = serde_json::from_value(plan["config"].clone()).expect("config");
    let n = |k: &str| plan[k].as_u64().unwrap_or_else(|| panic!("plan.{k}"));
    let p = synthetic::worker::Plan {
        seed: n("seed"),
        first: n("first"),
        count: n("count"),
        preset: Preset::parse(plan["preset"].as_str().unwrap()).unwrap(),
        pace: Duration::from_millis(n("pace_ms")),
    };
    let publisher = ScenePublisher::open(&config, n("worker") as u32).expect("open publisher");
    let result = synthetic::worker::run(&publisher, &p);
    drop(publisher); // exit() skips destructors: close the node so it is not left "dead"
    match result {
        Ok(s) => {
            let ms = |d: Duration| d.as_secs_f64() * 1e3;
            println!(
                "SUMMARY sent={} waited_ms={:.1} max_wait_ms={:.1}",
                s.sent,
                ms(s.waited),
                ms(s.max_wait)
            );
            std::process::exit(0);
        }
        Err(e) => {
            eprintln!("worker failed: {e}");
            std::process::exit(1);
        }
    }
}

/// What a subscriber received.
#[derive(Debug, Default)]
pub struct Received {
    /// Sequence numbers per worker, in arrival order.
    pub sequences: BTreeMap<u32, Vec<u64>>,
    /// Scene ids seen (a repeat is recorded in `repeated`).
    pub scene_ids: HashSet<u64>,
    pub repeated: Vec<u64>,
    /// Content mismatches (should stay empty).
    pub mismatches: Vec<String>,
    pub sequence_events: Vec<SequenceEvent>,
    pub rejected: Vec<DecodeError>,
    pub ticks: u64,
}

impl Received {
    pub fn count(&self, worker: u32) -> usize {
        self.sequences.get(&worker).map_or(0, Vec::len)
    }

    /// Every worker's sequence is exactly 0..n, and nothing went wrong.
    pub fn assert_clean(&self) {
        assert!(
            self.mismatches.is_empty(),
            "content mismatches: {:#?}",
            &self.mismatches[..self.mismatches.len().min(5)]
        );
        assert!(self.repeated.is_empty(), "scenes received twice: {:?}", self.repeated);
        assert!(self.rejected.is_empty(), "rejected: {:?}", self.rejected);
        let anomalies: Vec<_> = self.sequence_events.iter().filter(|e| e.is_anomaly()).collect();
        assert!(anomalies.is_empty(), "sequence anomalies: {anomalies:?}");
        for (w, seqs) in &self.sequences {
            let want: Vec<u64> = (0..seqs.len() as u64).collect();
            assert_eq!(seqs, &want, "worker {w} sequences");
        }
    }
}

/// Runs the subscriber until `done(received)` and `settled(subscriber)` both hold,
/// checking every scene's content against the synthetic generator. `on_scene` runs for
/// each valid scene (to slow down, to kill a worker ...). Fails after [`DEADLINE`].
pub fn collect(
    sub: &mut SceneSubscriber,
    seed: u64,
    preset: Preset,
    mut done: impl FnMut(&Received) -> bool,
    mut settled: impl FnMut(&SceneSubscriber) -> bool,
    mut on_scene: impl FnMut(&ReceivedScene, &Received),
) -> Received {
    let mut r = Received::default();
    let start = Instant::now();
    loop {
        if done(&r) && settled(sub) {
            return r;
        }
        assert!(
            start.elapsed() < DEADLINE,
            "collection did not finish within {DEADLINE:?}; so far {:?}, {:?}",
            counts(&r),
            sub.stats()
        );
        sub.run(|event| {
            match event {
                SceneEvent::Scene(scene) => {
                    let h = scene.header();
                    if let Err(e) = synthetic::check(&scene.view(), seed, preset) {
                        r.mismatches.push(e);
                    }
                    if !r.scene_ids.insert(h.scene_id) {
                        r.repeated.push(h.scene_id);
                    }
                    r.sequences.entry(h.worker_id).or_default().push(h.sequence);
                    on_scene(&scene, &r);
                }
                SceneEvent::Rejected(e) => r.rejected.push(e),
                SceneEvent::Sequence(e) => r.sequence_events.push(e),
                SceneEvent::CommitRequested => {}
                SceneEvent::Tick => {
                    r.ticks += 1;
                    return ControlFlow::Break(()); // let the outer loop look at the subscriber
                }
            }
            if done(&r) { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        })
        .expect("receive loop");
    }
}

fn counts(r: &Received) -> Vec<(u32, usize)> {
    r.sequences.iter().map(|(w, s)| (*w, s.len())).collect()
}
