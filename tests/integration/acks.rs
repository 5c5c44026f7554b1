//! Issue 16.1: commit acknowledgements end to end. Two Rust workers publish overlapping
//! ranges, and a Python worker (`python/examples/pytorch_style_worker.py`, standard-size
//! scenes) its own, while a supervisor kill -9s the aggregator at seeded random points and
//! restarts it; the
//! workers keep what is unacknowledged, resend it to each new aggregator, and exit 0 only
//! once everything is committed. The dataset ends with every scene exactly once, and no
//! range is re-published by hand.
//!
//! `TESSERA_ACK_KILLS` (default 20) and `TESSERA_ACK_SEED` (default 16) set the run;
//! `scripts/soak-acks` runs it with 200 kill points.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use crate::pipeline::scene_counts;
use crate::util::{python, repo_root, temp_dir, tessera, wait_until};

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// SplitMix64: the kill points are reproducible from the printed seed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn between(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next() % (hi - lo)
    }
}

fn aggregator(out: &Path, svc: &str, idle_exit: Option<u64>) -> Child {
    let mut c = tessera();
    c.args(["aggregate", "--out", out.to_str().unwrap(), "--service", svc, "--roll-scenes", "256"]);
    if let Some(s) = idle_exit {
        c.args(["--idle-exit", &s.to_string()]);
    }
    c.stderr(Stdio::piped()).spawn().expect("aggregator starts")
}

fn worker(svc: &str, id: u32, first: u64, scenes: u64, config: &Path, ack_timeout: u64) -> Child {
    tessera()
        .args(["worker", "sim", "--service", svc, "--worker-id", &id.to_string()])
        .args(["--first", &first.to_string(), "--scenes", &scenes.to_string(), "--seed", "9"])
        .args(["--config", config.to_str().unwrap()])
        .args(["--publish-timeout", "1", "--ack-timeout", &ack_timeout.to_string()])
        .stderr(Stdio::piped())
        .spawn()
        .expect("worker starts")
}

/// The Python example worker (worker id 7): scenes `7 << 40 | i` for `i` in `0..scenes`.
fn python_worker(svc: &str, scenes: u64, ack_timeout: u64) -> Child {
    python()
        .env("PYTHONPATH", repo_root().join("python"))
        .arg(repo_root().join("python/examples/pytorch_style_worker.py"))
        .args(["--service", svc, "--worker-id", "7", "--scenes", &scenes.to_string(), "--quiet"])
        .args(["--publish-timeout", "1", "--ack-timeout", &ack_timeout.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python worker starts")
}

/// What a kill run measured.
struct Soak {
    kills: usize,
    scenes: u64,
    resent: Vec<String>,
}

/// The kill run: `kills` kill -9 points, each 100–1,500 ms after an aggregator started.
fn kill_run(name: &str, kills: usize, seed: u64) -> Soak {
    let dir = temp_dir(&format!("acks-{name}"));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("sim-config.json");
    std::fs::write(&config, r#"{"anchor_rows": 50, "anchor_cols": 50}"#).unwrap();
    let out = dir.join("dataset");
    let svc = format!("ack{}{name}", std::process::id());
    let mut rng = Rng(seed);
    let points: Vec<u64> = (0..kills).map(|_| rng.between(100, 1500)).collect();
    eprintln!("acks kill run: seed {seed}, {kills} kill points (ms after each start): {points:?}");
    let watchdog = Instant::now() + Duration::from_secs(120 + 6 * kills as u64);
    // Overlapping ranges: scenes half..per of worker 1 are sent by worker 2 as well.
    let per = 40 * kills as u64;
    let half = per / 2;
    let ack_timeout = 600 + 6 * kills as u64;
    let py_scenes = 5 * kills as u64;
    let workers = [
        worker(&svc, 1, 0, per, &config, ack_timeout),
        worker(&svc, 2, half, per, &config, ack_timeout),
        python_worker(&svc, py_scenes, ack_timeout),
    ];
    for (k, ms) in points.iter().enumerate() {
        let mut agg = aggregator(&out, &svc, None);
        std::thread::sleep(Duration::from_millis(*ms));
        if let Some(status) = agg.try_wait().unwrap() {
            let o = agg.wait_with_output().unwrap();
            panic!(
                "aggregator {k} exited before its kill ({status}): {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        agg.kill().unwrap(); // SIGKILL
        agg.wait().unwrap();
    }
    // The last aggregator runs until the workers are done and it idled for 5 s.
    let agg = aggregator(&out, &svc, Some(5));
    let mut resent = Vec::new();
    for (i, w) in workers.into_iter().enumerate() {
        let o = wait_until(w, "worker", watchdog);
        let log = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "worker #{i}: {log}");
        let line =
            log.lines().find(|l| l.contains("every scene acknowledged")).unwrap_or_else(|| panic!("{log}"));
        // The Python worker prints its counts as a dict; make its line read like the others.
        resent.push(line.replace("'instances': 1}", " 1 aggregator instance(s)"));
    }
    let o = wait_until(agg, "the last aggregator", watchdog);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Every scene of the union exactly once, in every table; every file opens.
    let expected: BTreeMap<u64, usize> =
        (0..half + per).chain((0..py_scenes).map(|i| 7 << 40 | i)).map(|i| (i, 1)).collect();
    let total = expected.len() as u64;
    let scenes = scene_counts(&out, "scenes");
    let missing: Vec<&u64> = expected.keys().filter(|i| !scenes.contains_key(i)).take(10).collect();
    let twice: Vec<(&u64, &usize)> = scenes.iter().filter(|(_, n)| **n > 1).take(10).collect();
    assert_eq!(scenes.len() as u64, total, "lost (first 10): {missing:?}; duplicated: {twice:?}");
    assert_eq!(scenes, expected, "scenes table: lost {missing:?}, duplicated {twice:?}");
    let regions = scene_counts(&out, "regions");
    assert_eq!(regions.len() as u64, total, "regions table covers every scene");
    assert!(regions.values().all(|&n| n == 400), "400 regions per scene, each once");
    let detections = scene_counts(&out, "detections");
    assert!(detections.keys().all(|k| expected.contains_key(k)), "detections of known scenes only");
    std::fs::remove_dir_all(&dir).unwrap();
    Soak { kills, scenes: total, resent }
}

/// The CI figure: ≥ 20 kill points, 0 scenes lost, 0 duplicated, both workers exit 0.
#[test]
fn issue_16_kill_9_of_the_aggregator_loses_and_duplicates_nothing() {
    let kills = env_u64("TESSERA_ACK_KILLS", 20) as usize;
    let seed = env_u64("TESSERA_ACK_SEED", 16);
    let s = kill_run("kill", kills, seed);
    eprintln!(
        "acks kill run passed: {} kill points, {} scenes, 0 lost, 0 duplicated; {}",
        s.kills,
        s.scenes,
        s.resent.join("; ")
    );
    // The kills hit the workers mid-stream: some worker met more than one aggregator (a fast
    // one may finish within the first instance's life on an idle machine).
    assert!(s.resent.iter().any(|l| !l.contains(" 1 aggregator instance(s)")), "{:?}", s.resent);
}

/// A worker whose scenes no aggregator acknowledges exits non-zero after `--ack-timeout`,
/// naming them; it does not fail on the first send without a subscriber.
#[test]
fn issue_16_a_worker_without_an_aggregator_waits_then_names_its_unacknowledged_scenes() {
    let dir = temp_dir("acks-timeout");
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("sim-config.json");
    std::fs::write(&config, r#"{"anchor_rows": 50, "anchor_cols": 50}"#).unwrap();
    let svc = format!("ack{}none", std::process::id());
    let w = worker(&svc, 3, 100, 5, &config, 2);
    let o = wait_until(w, "worker", Instant::now() + Duration::from_secs(120));
    let log = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "external failure: {log}");
    for part in ["5 scene(s) unacknowledged", "scene 100 (never delivered)", "scene 104"] {
        assert!(log.contains(part), "{part:?} in {log}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
