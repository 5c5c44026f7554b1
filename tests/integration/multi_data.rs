//! Issue 16, item 3: `tessera select --data A --data B` selects over the datasets of several
//! aggregators (one per host) as one pool. A scene in two datasets is read once when both
//! copies are identical (same content hash) and refused, naming both files, when they differ;
//! the batch records its datasets, and oracle and ingest take the same `--data` list.

use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};

use crate::scene_key::{ok, s};
use crate::util::{repo_root, temp_dir, tessera, wait};

fn service(name: &str) -> String {
    format!("itm{}{name}", std::process::id())
}

/// A small simulated configuration (10 × 10 anchors) so that debug builds stay quick.
fn sim_config(dir: &Path) -> PathBuf {
    let path = dir.join("sim-config.json");
    std::fs::write(&path, r#"{"anchor_rows": 10, "anchor_cols": 10}"#).unwrap();
    path
}

/// One aggregator ("host") committing the simulated scenes `first..first+n` of pool `seed`
/// into `out`.
fn host_dataset(out: &Path, name: &str, seed: u64, first: u64, n: u64, config: &Path) {
    let svc = service(name);
    let agg: Child = tessera()
        .args(["aggregate", "--out", s(out), "--service", &svc, "--roll-scenes", "8", "--idle-exit", "3"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let worker = tessera()
        .args(["worker", "sim", "--service", &svc, "--worker-id", "1", "--config", s(config)])
        .args(["--first", &first.to_string(), "--scenes", &n.to_string(), "--seed", &seed.to_string()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    ok(&wait(worker, "worker"), "worker sim");
    let log = ok(&wait(agg, "aggregator"), "aggregator");
    assert!(log.contains(&format!("{n} scenes committed")), "{log}");
}

fn select(data: &[&Path], out: &Path, id: &str) -> Output {
    select_with(data, out, id, &[])
}

fn select_with(data: &[&Path], out: &Path, id: &str, more: &[&str]) -> Output {
    let mut cmd = tessera();
    cmd.arg("select").args(more);
    for d in data {
        cmd.args(["--data", s(d)]);
    }
    cmd.args(["--budget", "40", "--strategy", "fine", "--no-reserve", "--out", s(out), "--batch-id", id])
        .output()
        .unwrap()
}

fn summary(out: &Path, id: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join(format!("{id}.summary.json"))).unwrap()).unwrap()
}

#[test]
fn issue_16_3_select_combines_the_datasets_of_two_aggregators() {
    let dir = temp_dir("multi-data");
    std::fs::create_dir_all(&dir).unwrap();
    let config = sim_config(&dir);
    // Host A has scenes 0..20, host B 15..35 of the same pool: 15..20 are in both, identical.
    let (a, b) = (dir.join("host-a"), dir.join("host-b"));
    host_dataset(&a, "a", 9, 0, 20, &config);
    host_dataset(&b, "b", 9, 15, 20, &config);
    let out = dir.join("batches");
    ok(&select(&[&a, &b], &out, "both"), "select --data A --data B");
    let sum = summary(&out, "both");
    assert_eq!(sum["pool"]["scenes"], 35, "the overlap is read once: {sum}");
    assert_eq!(sum["datasets"], serde_json::json!([a, b]), "the batch records its datasets");
    assert_eq!(
        sum["inputs"]["data"].as_str().unwrap().matches('+').count(),
        1,
        "one fingerprint per dataset"
    );
    // Each dataset alone: its own scenes.
    ok(&select(&[&a], &out, "a-only"), "select --data A");
    assert_eq!(summary(&out, "a-only")["pool"]["scenes"], 20);
    // The batch is answered and recorded with the same datasets (scenes from both hosts).
    let batch = out.join("both.parquet");
    let truth = dir.join("truth");
    let o = tessera()
        .args(["sim", "--scenes", "35", "--seed", "9", "--config", s(&config), "--out", s(&truth)])
        .output()
        .unwrap();
    ok(&o, "tessera sim (ground truth)");
    let labels = dir.join("answer.parquet");
    let o = tessera()
        .args(["oracle", "--batch", s(&batch), "--truth", s(&truth.join("labels"))])
        .args(["--data", s(&a), "--data", s(&b), "--out", s(&labels)])
        .output()
        .unwrap();
    ok(&o, "oracle --data A --data B");
    let ingest = |data: &[&Path]| {
        let mut cmd = tessera();
        cmd.args(["labels", "ingest", "--batch", s(&batch), "--labels", s(&labels)]);
        cmd.args(["--ledger", s(&dir.join("ledger"))]);
        for d in data {
            cmd.args(["--data", s(d)]);
        }
        cmd.output().unwrap()
    };
    ok(&ingest(&[&a, &b]), "labels ingest --data A --data B");
    // The ledger then excludes what was labeled from the combined pool.
    let ledger = dir.join("ledger");
    ok(&select_with(&[&a, &b], &out, "next", &["--ledger", s(&ledger)]), "select after ingest");
    assert!(summary(&out, "next")["exclusion"]["regions"].as_u64().unwrap() > 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn issue_16_3_two_different_copies_of_a_scene_are_refused_naming_both() {
    let dir = temp_dir("multi-data-conflict");
    std::fs::create_dir_all(&dir).unwrap();
    let config = sim_config(&dir);
    // Scenes 5..10 of two different pools (seeds 9 and 10): same ids, different predictions.
    let (a, c) = (dir.join("host-a"), dir.join("host-c"));
    host_dataset(&a, "ca", 9, 0, 10, &config);
    host_dataset(&c, "cc", 10, 5, 5, &config);
    let out = dir.join("batches");
    let o = select(&[&a, &c], &out, "clash");
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("scene 5 of model sim-pnp-v1 is in two datasets with different content"), "{err}");
    assert!(err.contains(s(&a)) && err.contains(s(&c)), "both files are named: {err}");
    assert!(!out.join("clash.summary.json").exists(), "nothing written");
    // The same directory twice is a mistake, not a merge.
    let o = select(&[&a, &a], &out, "twice");
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("is given twice"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A copy in a version-1 dataset (no content hashes) cannot be compared: refused, saying so.
#[test]
fn issue_16_3_a_duplicate_in_a_version_1_dataset_is_refused_as_unverifiable() {
    let dir = temp_dir("multi-data-v1");
    std::fs::create_dir_all(&dir).unwrap();
    let v1 = repo_root().join("tests/fixtures/schema-v1/dataset");
    let config = repo_root().join("tests/fixtures/schema-v1/sim-config.json");
    // The same six scenes (seed 5), aggregated by this build: with content hashes.
    let now = dir.join("now");
    host_dataset(&now, "v1", 5, 0, 6, &config);
    let o = select(&[&v1, &now], &dir.join("batches"), "mixed");
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("records no content hash for it (a version-1 scenes table"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
