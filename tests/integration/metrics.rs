//! Issue 16 item 4: `/metrics`, `/healthz` and `/readyz` on the aggregator and the workers,
//! scraped by a real HTTP client (Python's `urllib`) and parsed by Prometheus's own
//! text-format parser (`prometheus_client.parser.text_string_to_metric_families`); and
//! `--log-format json`.
//!
//! The counters are checked against traffic whose every message has a known fate: a Python
//! publisher (`tessera_worker`) sends valid scenes, a byte-identical copy, a copy with other
//! content, a message the decoder refuses, one the scorer refuses and a jump in its sequence
//! numbers, and the test expects exact counts; bytes written are compared with the sizes of
//! the committed files on disk.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;
use tessera_testkit::parquet_files_under;

use crate::util::{WATCHDOG, exit_status, python, repo_root, temp_dir, tessera};

fn service(name: &str) -> String {
    format!("mx{}{name}", std::process::id())
}

/// Fetches /healthz, /readyz, /nope and /metrics from `base` and parses /metrics.
const SCRAPE: &str = r#"
import json, sys, urllib.error, urllib.request
from prometheus_client.parser import text_string_to_metric_families
base = sys.argv[1]
out = {"status": {}, "samples": [], "types": {}}
for path in ("/healthz", "/readyz", "/nope"):
    try:
        with urllib.request.urlopen(base + path, timeout=30) as r:
            out["status"][path] = [r.status, r.read().decode()]
    except urllib.error.HTTPError as e:
        out["status"][path] = [e.code, e.read().decode()]
with urllib.request.urlopen(base + "/metrics", timeout=30) as r:
    out["content_type"] = r.headers["Content-Type"]
    text = r.read().decode()
for fam in text_string_to_metric_families(text):
    out["types"][fam.name] = fam.type
    for s in fam.samples:
        out["samples"].append([s.name, s.labels, s.value])
print(json.dumps(out))
"#;

/// Worker 3 in two phases (the second after a line on stdin): scenes 0..10; then a
/// byte-identical copy of scene 0, scene 1 with other content, scene 10 with a NaN detection
/// score (the decoder refuses it), scene 11 with an anchor probability of 2 (the scorer
/// refuses it), 4 sequence numbers skipped, and scene 12.
const PUBLISH: &str = r#"
import sys
sys.path.insert(0, sys.argv[1])
import numpy as np
from tessera_worker import synthetic
from tessera_worker.config import TransportConfig
from tessera_worker.publisher import ScenePublisher
svc, worker, seed = sys.argv[2], 3, 5
pub = ScenePublisher(TransportConfig(service=svc), worker)
def send(index, content_seed=seed, tweak=None):
    loaned = pub.loan(synthetic.meta(seed, worker, index), synthetic.dims("small", index))
    synthetic.fill(loaned, content_seed, synthetic.scene_id(worker, index))
    if tweak:
        tweak(loaned)
    loaned.finish().send()
for i in range(10):
    send(i)
print("phase 1 sent", flush=True)
sys.stdin.readline()
send(0)
send(1, content_seed=seed + 1)
def nan_score(l):
    l.detections["score"][0] = np.nan
send(10, tweak=nan_score)
def bad_anchor(l):
    l.anchors[0, 0, 0] = 2.0
send(11, tweak=bad_anchor)
pub.next_sequence += 4
send(12)
"#;

/// One scrape, parsed.
#[derive(Debug)]
struct Scrape {
    status: BTreeMap<String, (u16, String)>,
    content_type: String,
    types: BTreeMap<String, String>,
    samples: Vec<(String, BTreeMap<String, String>, f64)>,
}

impl Scrape {
    fn of(base: &str) -> Scrape {
        let o = python().args(["-c", SCRAPE, base]).output().expect("python runs");
        assert!(o.status.success(), "scrape failed: {}", String::from_utf8_lossy(&o.stderr));
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        let status = v["status"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, s)| (k.clone(), (s[0].as_u64().unwrap() as u16, s[1].as_str().unwrap().to_owned())))
            .collect();
        let types = v["types"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, t)| (k.clone(), t.as_str().unwrap().into()))
            .collect();
        let samples = v["samples"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                let labels = s[1]
                    .as_object()
                    .unwrap()
                    .iter()
                    .map(|(k, l)| (k.clone(), l.as_str().unwrap().into()))
                    .collect();
                (s[0].as_str().unwrap().to_owned(), labels, s[2].as_f64().unwrap())
            })
            .collect();
        Scrape { status, content_type: v["content_type"].as_str().unwrap().into(), types, samples }
    }

    /// The value of the sample `name` with exactly `labels` (panics if absent).
    fn get(&self, name: &str, labels: &[(&str, &str)]) -> f64 {
        self.find(name, labels).unwrap_or_else(|| panic!("no sample {name}{labels:?} in {:#?}", self.samples))
    }

    fn find(&self, name: &str, labels: &[(&str, &str)]) -> Option<f64> {
        let want: BTreeMap<String, String> =
            labels.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        self.samples.iter().find(|(n, l, _)| n == name && *l == want).map(|s| s.2)
    }

    fn code(&self, path: &str) -> u16 {
        self.status[path].0
    }
}

/// A child whose stderr is read line by line as it comes.
struct Running {
    child: Child,
    lines: mpsc::Receiver<String>,
    log: Vec<String>,
}

impl Running {
    fn spawn(cmd: &mut Command) -> Running {
        let mut child =
            cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        let stderr = BufReader::new(child.stderr.take().unwrap());
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || stderr.lines().map_while(Result::ok).for_each(|l| drop(tx.send(l))));
        Running { child, lines, log: Vec::new() }
    }

    /// Reads stderr until a line contains `needle`; returns that line.
    fn line_with(&mut self, needle: &str) -> String {
        let deadline = Instant::now() + WATCHDOG;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.log.push(line.clone());
                    if line.contains(needle) {
                        return line;
                    }
                }
                Err(_) => {
                    panic!("watchdog: no line with {needle:?}; stderr so far:\n{}", self.log.join("\n"))
                }
            }
        }
    }

    /// The endpoint's base URL, from the `serving ... on http://ADDR` line.
    fn endpoint(&mut self) -> String {
        let line = self.line_with("serving /metrics");
        let url = line.rsplit(' ').next().unwrap();
        assert!(url.starts_with("http://127.0.0.1:"), "{line}");
        url.to_owned()
    }

    /// SIGTERM, then waits (watchdog) and returns the exit status and all of stderr.
    fn terminate(self) -> (std::process::ExitStatus, Vec<String>) {
        let pid = self.child.id().to_string();
        assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
        self.wait()
    }

    fn wait(mut self) -> (std::process::ExitStatus, Vec<String>) {
        let status = exit_status(&mut self.child, "the process");
        let rest: Vec<String> = self.lines.iter().collect(); // the reader ends with the pipe
        self.log.extend(rest);
        (status, self.log)
    }
}

/// Waits for the child's first stdout line, checks it is `what`, and returns its stdin.
fn first_line_then_stdin(p: &mut Running, what: &str) -> ChildStdin {
    let stdout = BufReader::new(p.child.stdout.take().unwrap());
    let line = stdout.lines().next().expect("the publisher printed a line").unwrap();
    assert_eq!(line, what, "stderr: {:?}", p.lines.try_iter().collect::<Vec<_>>());
    p.child.stdin.take().unwrap()
}

/// Scrapes until `done` holds (watchdog).
fn scrape_until(base: &str, what: &str, done: impl Fn(&Scrape) -> bool) -> Scrape {
    let start = Instant::now();
    loop {
        let s = Scrape::of(base);
        if done(&s) {
            return s;
        }
        assert!(start.elapsed() < WATCHDOG, "watchdog: {what}; last scrape: {s:#?}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn aggregator(out: &Path, svc: &str, extra: &[&str]) -> Running {
    Running::spawn(
        tessera()
            .args(["aggregate", "--out", out.to_str().unwrap(), "--service", svc])
            .args(["--metrics-addr", "127.0.0.1:0", "--roll-scenes", "5", "--roll-secs", "3600"])
            .args(extra),
    )
}

/// Bytes of the committed Parquet files of the three tables.
fn committed_bytes(out: &Path) -> u64 {
    ["scenes", "regions", "detections"]
        .iter()
        .flat_map(|t| parquet_files_under(&out.join(t)))
        .map(|f| std::fs::metadata(f).unwrap().len())
        .sum()
}

#[test]
fn issue_16_aggregator_metrics_move_with_the_traffic_by_exact_amounts() {
    let dir = temp_dir("metrics-traffic");
    let (out, svc) = (dir.join("dataset"), service("traffic"));
    let mut agg = aggregator(&out, &svc, &[]);
    let base = agg.endpoint();
    let s = scrape_until(&base, "the aggregator becomes ready", |s| s.code("/readyz") == 200);
    assert_eq!(s.status["/healthz"], (200, "ok\n".into()));
    assert_eq!(s.status["/readyz"], (200, "ready\n".into()));
    assert_eq!(s.code("/nope"), 404);
    assert_eq!(s.content_type, "text/plain; version=0.0.4; charset=utf-8");
    for (family, kind) in [
        ("tessera_messages_received", "counter"),
        ("tessera_messages_rejected", "counter"),
        ("tessera_commit_duration_seconds", "histogram"),
        ("tessera_scenes_pending", "gauge"),
        ("tessera_last_committed_sequence", "gauge"),
    ] {
        assert_eq!(s.types.get(family).map(String::as_str), Some(kind), "{family}");
    }
    assert_eq!(s.get("tessera_messages_received_total", &[]), 0.0);
    assert_eq!(s.get("tessera_ready", &[]), 1.0);
    assert_eq!(s.get("tessera_commit_duration_seconds_count", &[]), 0.0);

    let mut publisher =
        Running::spawn(python().args(["-c", PUBLISH]).arg(repo_root().join("python")).arg(&svc));
    let mut go = first_line_then_stdin(&mut publisher, "phase 1 sent");
    // Ten scenes, rolled every 5: two commits, in order of arrival.
    let s =
        scrape_until(&base, "10 scenes committed", |s| s.get("tessera_scenes_committed_total", &[]) == 10.0);
    assert_eq!(s.get("tessera_commit_duration_seconds_count", &[]), 2.0);
    assert_eq!(s.get("tessera_scenes_pending", &[]), 0.0);
    assert_eq!(s.get("tessera_bytes_written_total", &[]), committed_bytes(&out) as f64);
    assert!(committed_bytes(&out) > 0);
    assert_eq!(s.get("tessera_last_committed_sequence", &[("worker", "3")]), 9.0);
    assert_eq!(s.get("tessera_oldest_pending_seconds", &[]), 0.0, "nothing pending");

    writeln!(go, "go").unwrap();
    drop(go);
    let (status, log) = publisher.wait();
    assert!(status.success(), "publisher: {}", log.join("\n"));
    let s = scrape_until(&base, "every message of phase 2 is counted", |s| {
        s.get("tessera_scenes_accepted_total", &[]) == 11.0
            && s.get("tessera_scenes_duplicate_total", &[]) == 1.0
            && s.get("tessera_scenes_conflict_total", &[]) == 1.0
            && s.get("tessera_messages_rejected_total", &[("reason", "score")]) == 1.0
    });
    // 11 new valid scenes, a duplicate, a conflict, one refused by each of decoder and scorer.
    assert_eq!(s.get("tessera_messages_received_total", &[]), 15.0);
    for reason in tessera_aggregate::REJECT_REASONS {
        let want = if matches!(reason, "detection" | "score") { 1.0 } else { 0.0 };
        assert_eq!(s.get("tessera_messages_rejected_total", &[("reason", reason)]), want, "{reason}");
    }
    assert_eq!(s.get("tessera_sequence_gaps_total", &[]), 1.0);
    assert_eq!(s.get("tessera_sequence_missing_total", &[]), 4.0);
    // Scene 12 (sequence 18) waits in an open partition: 5 per file.
    assert_eq!(s.get("tessera_scenes_committed_total", &[]), 10.0);
    assert_eq!(s.get("tessera_dataset_scenes", &[]), 10.0);
    assert_eq!(s.get("tessera_scenes_pending", &[]), 1.0);
    assert!(s.get("tessera_oldest_pending_seconds", &[]) > 0.0, "scene 12 waits");
    assert_eq!(s.get("tessera_scenes_scoring", &[]), 0.0);
    assert_eq!(s.get("tessera_writer_backlog", &[]), 0.0);
    assert_eq!(s.get("tessera_last_accepted_sequence", &[("worker", "3")]), 18.0);
    assert_eq!(s.get("tessera_last_committed_sequence", &[("worker", "3")]), 9.0);
    assert_eq!(s.get("tessera_disk_full_waits_total", &[]), 0.0);
    assert_eq!(s.get("tessera_waiting_for_space", &[]), 0.0);
    assert_eq!(s.get("tessera_commit_duration_seconds_count", &[]), 2.0);
    assert_eq!(s.get("tessera_commit_duration_seconds_bucket", &[("le", "+Inf")]), 2.0);
    assert_eq!(s.code("/readyz"), 200);

    let (status, log) = agg.terminate();
    assert!(status.success(), "{}", log.join("\n"));
    let last = log.iter().rev().find(|l| l.starts_with("aggregate: stopped")).unwrap();
    assert!(
        last.contains("11 scenes committed") && last.contains("2 rejected, 1 duplicates, 1 conflicts"),
        "{last}"
    );
}

#[test]
fn issue_16_json_logs_are_one_object_per_line_with_the_status_fields() {
    let dir = temp_dir("metrics-json");
    let out = dir.join("dataset");
    let agg = aggregator(&out, &service("json"), &["--log-format", "json", "--idle-exit", "1.5"]);
    let (status, log) = agg.wait();
    assert!(status.success(), "{}", log.join("\n"));
    let events: Vec<Value> = log
        .iter()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    for e in &events {
        assert!(e["timestamp"].is_string() && e["level"].is_string() && e["target"].is_string(), "{e}");
        assert!(e["fields"]["message"].is_string(), "{e}");
    }
    let by = |m: &str| events.iter().filter(|e| e["fields"]["message"] == m).collect::<Vec<_>>();
    let serving = by("serving /metrics, /healthz and /readyz");
    assert_eq!(serving.len(), 1, "{log:?}");
    assert!(serving[0]["fields"]["addr"].as_str().unwrap().starts_with("127.0.0.1:"));
    let statuses = by("status");
    assert!(!statuses.is_empty(), "{log:?}");
    for s in statuses {
        assert_eq!(s["level"], "INFO");
        assert_eq!(s["target"], "tessera::aggregate");
        for f in ["committed", "pending", "scoring", "rejected", "duplicates", "conflicts", "gaps"] {
            assert_eq!(s["fields"][f], 0, "{f} in {s}");
        }
        assert_eq!(s["fields"]["waiting_for_space"], false);
    }
    let stopped = by("stopped");
    assert_eq!(stopped.len(), 1, "{log:?}");
    assert_eq!(stopped[0]["fields"]["reason"], "idle");
    assert_eq!(stopped[0]["fields"]["committed"], 0);

    // An error is an event too, naming the flag and the address.
    let o = tessera()
        .args([
            "aggregate",
            "--out",
            out.to_str().unwrap(),
            "--metrics-addr",
            "nowhere",
            "--log-format",
            "json",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    let e: Value =
        serde_json::from_str(stderr.trim()).unwrap_or_else(|e| panic!("not one JSON line ({e}): {stderr}"));
    assert_eq!(e["level"], "ERROR");
    let message = e["fields"]["message"].as_str().unwrap();
    assert!(message.contains("--metrics-addr") && message.contains("nowhere: cannot bind"), "{message}");
}

#[test]
fn issue_16_a_taken_metrics_port_fails_at_once_naming_it() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let dir = temp_dir("metrics-taken");
    for args in [
        vec!["aggregate", "--out", dir.join("d").to_str().unwrap(), "--metrics-addr", &addr],
        vec!["worker", "sim", "--scenes", "1", "--service", "mxtaken", "--metrics-addr", &addr],
    ] {
        let o = tessera().args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?}");
        assert!(stderr.contains(&format!("--metrics-addr: {addr}: cannot bind")), "{args:?}: {stderr}");
    }
    assert!(!dir.join("d").exists(), "the dataset is not opened when the port is taken");
}

#[test]
fn issue_16_a_waiting_worker_serves_its_metrics_and_finishes_when_an_aggregator_comes() {
    let dir = temp_dir("metrics-worker");
    let svc = service("worker");
    let config = dir.join("sim.json");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(&config, r#"{"anchor_rows": 50, "anchor_cols": 50}"#).unwrap();
    let mut worker = Running::spawn(
        tessera()
            .args(["worker", "sim", "--service", &svc, "--worker-id", "4", "--metrics-addr", "127.0.0.1:0"])
            .args(["--first", "0", "--scenes", "3", "--seed", "9", "--config", config.to_str().unwrap()]),
    );
    let base = worker.endpoint();
    // No aggregator: the first send waits for a subscriber (up to the publish timeout).
    let s = Scrape::of(&base);
    assert_eq!((s.code("/healthz"), s.code("/readyz"), s.code("/nope")), (200, 200, 404));
    assert_eq!(s.get("tessera_worker_scenes_sent_total", &[("worker", "4")]), 0.0);
    assert_eq!(s.get("tessera_worker_send_seconds_count", &[("worker", "4")]), 0.0);
    assert_eq!(s.get("tessera_worker_ready", &[("worker", "4")]), 1.0);
    assert_eq!(s.types.get("tessera_worker_send_seconds").map(String::as_str), Some("histogram"));
    assert!(
        s.find("tessera_worker_unacked_scenes", &[("worker", "4")]).is_none(),
        "absent until acks feed it"
    );
    let agg = aggregator(&dir.join("dataset"), &svc, &["--expect", "3"]);
    let (status, log) = worker.wait();
    assert!(status.success(), "{}", log.join("\n"));
    let (status, log) = agg.wait();
    assert!(status.success(), "{}", log.join("\n"));
    assert!(
        log.iter().any(|l| l.starts_with("aggregate: stopped (expected scenes committed); 3 scenes")),
        "{log:?}"
    );
}

/// Scenes 0..n of worker 5, valid.
const PUBLISH_N: &str = r#"
import sys
sys.path.insert(0, sys.argv[1])
from tessera_worker import synthetic
from tessera_worker.config import TransportConfig
from tessera_worker.publisher import ScenePublisher
svc, n, worker, seed = sys.argv[2], int(sys.argv[3]), 5, 5
pub = ScenePublisher(TransportConfig(service=svc), worker)
for i in range(n):
    loaned = pub.loan(synthetic.meta(seed, worker, i), synthetic.dims("small", i))
    synthetic.fill(loaned, seed, synthetic.scene_id(worker, i))
    loaned.finish().send()
"#;

/// A full disk makes the aggregator unready (and says why) but not unhealthy: the first
/// regions file of the partition is `/dev/full`, where every write fails with `ENOSPC`, so
/// the first commit waits for space. SIGTERM then gives up waiting: the exit names the
/// scenes not committed.
#[test]
fn issue_16_a_full_disk_is_unready_but_healthy() {
    assert!(Path::new("/dev/full").exists(), "this test needs /dev/full (Linux)");
    let dir = temp_dir("metrics-full");
    let (out, svc) = (dir.join("dataset"), service("full"));
    let mut agg = aggregator(&out, &svc, &[]);
    let base = agg.endpoint();
    scrape_until(&base, "the aggregator becomes ready", |s| s.code("/readyz") == 200);
    // After the dataset opened (which removes in-progress leftovers).
    let partition = out.join("regions/model=synthetic-v1/date=2023-11-14");
    std::fs::create_dir_all(&partition).unwrap();
    std::os::unix::fs::symlink("/dev/full", partition.join(".inprogress-c00000000.parquet.tmp")).unwrap();
    let publisher =
        Running::spawn(python().args(["-c", PUBLISH_N]).arg(repo_root().join("python")).arg(&svc).arg("5"));
    let (status, log) = publisher.wait();
    assert!(status.success(), "publisher: {}", log.join("\n"));
    let s =
        scrape_until(&base, "the writer waits for space", |s| s.get("tessera_waiting_for_space", &[]) == 1.0);
    assert_eq!(
        s.status["/readyz"],
        (503, "not ready: the disk is full: the writer waits for space\n".into())
    );
    assert_eq!(s.status["/healthz"], (200, "ok\n".into()));
    assert_eq!(s.get("tessera_ready", &[]), 0.0);
    assert!(s.get("tessera_disk_full_waits_total", &[]) >= 1.0);
    assert_eq!(s.get("tessera_scenes_accepted_total", &[]), 5.0);
    assert_eq!(s.get("tessera_scenes_committed_total", &[]), 0.0);
    assert_eq!(s.get("tessera_scenes_pending", &[]), 5.0, "the commit under way holds them");
    let (status, log) = agg.terminate();
    assert!(!status.success(), "{}", log.join("\n"));
    assert!(log.iter().any(|l| l.contains("5 accepted scenes were not committed")), "{}", log.join("\n"));
}

/// One-shot `worker replay` feeds its metrics as `worker sim` and `--follow` do: while the
/// aggregator cannot commit (the first regions file of the partition is `/dev/full`), the
/// worker's scrape shows every scene sent and unacknowledged, one send measured per scene, and
/// an acknowledgement lag that grows; SIGTERM then ends its wait non-zero, naming them.
#[test]
fn issue_16_a_one_shot_replay_worker_counts_its_scenes_and_their_acknowledgements() {
    let dir = temp_dir("metrics-replay");
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("sim.json");
    let config_text = r#"{"anchor_rows": 20, "anchor_cols": 20}"#;
    std::fs::write(&config, config_text).unwrap();
    let sim = dir.join("sim");
    let o = tessera()
        .args(["sim", "--scenes", "4", "--seed", "9", "--predictions", "--out", sim.to_str().unwrap()])
        .args(["--config", config.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (out, svc) = (dir.join("dataset"), service("replay"));
    let mut agg = aggregator(&out, &svc, &[]);
    let base = agg.endpoint();
    scrape_until(&base, "the aggregator becomes ready", |s| s.code("/readyz") == 200);
    // The scenes' partition: the simulator's model version and the UTC date of scene 0.
    let first = tessera_sim::Simulator::new(serde_json::from_str(config_text).unwrap(), 9).unwrap().scene(0);
    let partition = out.join(format!(
        "regions/model={}/date={}",
        tessera_sim::SIM_MODEL_VERSION,
        tessera_core::time::utc_date(first.timestamp_us)
    ));
    std::fs::create_dir_all(&partition).unwrap();
    std::os::unix::fs::symlink("/dev/full", partition.join(".inprogress-c00000000.parquet.tmp")).unwrap();
    let mut worker = Running::spawn(
        tessera().args(["worker", "replay", "--data", sim.join("predictions").to_str().unwrap()]).args([
            "--service",
            &svc,
            "--worker-id",
            "6",
            "--metrics-addr",
            "127.0.0.1:0",
        ]),
    );
    let wbase = worker.endpoint();
    let w = [("worker", "6")];
    let s = scrape_until(&wbase, "every scene sent and unacknowledged", |s| {
        s.get("tessera_worker_scenes_sent_total", &w) == 4.0
            && s.find("tessera_worker_unacked_scenes", &w) == Some(4.0)
    });
    assert_eq!(s.get("tessera_worker_send_seconds_count", &w), 4.0, "one measured send per scene");
    let lag = s.get("tessera_worker_ack_lag_seconds", &w);
    let later = scrape_until(&wbase, "the acknowledgement lag grows", |s| {
        s.get("tessera_worker_ack_lag_seconds", &w) >= lag + 1.0
    });
    assert_eq!(later.get("tessera_worker_unacked_scenes", &w), 4.0);
    assert_eq!(later.get("tessera_worker_scenes_sent_total", &w), 4.0, "nothing is sent twice");
    let (status, log) = worker.terminate();
    assert!(!status.success(), "{}", log.join("\n"));
    let text = log.join("\n");
    assert!(text.contains("worker 6: stopped by a signal: 4 scene(s) unacknowledged"), "{text}");
    let (status, log) = agg.terminate();
    assert!(!status.success(), "{}", log.join("\n"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Under `--log-format json` a worker's progress and summary lines are events with fields
/// too (the numbers of the text lines), never plain text.
#[test]
fn issue_16_worker_progress_is_structured_under_json_logs() {
    let dir = temp_dir("metrics-worker-json");
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("sim.json");
    std::fs::write(&config, r#"{"anchor_rows": 8, "anchor_cols": 8}"#).unwrap();
    let svc = service("wjson");
    let agg = aggregator(&dir.join("dataset"), &svc, &["--expect", "20"]);
    let worker = Running::spawn(
        tessera()
            .args(["worker", "sim", "--service", &svc, "--worker-id", "2", "--log-format", "json"])
            .args(["--scenes", "20", "--seed", "4", "--config", config.to_str().unwrap()]),
    );
    let (status, log) = worker.wait();
    assert!(status.success(), "{}", log.join("\n"));
    let events: Vec<Value> = log
        .iter()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    let progress: Vec<&Value> = events.iter().filter(|e| e["fields"]["message"] == "progress").collect();
    // A line at the first scene and at every tenth of the 20: 1, 2, 4, ..., 20.
    let done: Vec<u64> = progress.iter().map(|e| e["fields"]["done"].as_u64().unwrap()).collect();
    assert_eq!(done, [1, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20], "{log:?}");
    for e in &progress {
        assert_eq!((&e["fields"]["what"], &e["fields"]["total"]), (&"scenes".into(), &20.into()), "{e}");
        let d = e["fields"]["done"].as_f64().unwrap();
        assert_eq!(e["fields"]["percent"].as_f64().unwrap(), d * 5.0, "{e}");
        assert!(e["fields"]["per_s"].as_f64().unwrap() >= 0.0, "{e}");
    }
    let published: Vec<&Value> =
        events.iter().filter(|e| e["fields"]["message"] == "published simulated scenes").collect();
    assert_eq!(published.len(), 1, "{log:?}");
    assert_eq!((&published[0]["fields"]["first"], &published[0]["fields"]["end"]), (&0.into(), &20.into()));
    let acked: Vec<&Value> =
        events.iter().filter(|e| e["fields"]["message"] == "every scene acknowledged").collect();
    assert_eq!(acked.len(), 1, "{log:?}");
    assert_eq!(acked[0]["fields"]["committed"], 20);
    let (status, log) = agg.wait();
    assert!(status.success(), "{}", log.join("\n"));
    std::fs::remove_dir_all(&dir).unwrap();
}
