//! Issue 16, item 3: the scene key travels from the prediction message through the scenes
//! table into the batches, the label requests and the answered labels; files written before
//! it (message schema 1, scenes and batches tables 1: `tests/fixtures/schema-v1`, written by
//! the previous build) stay readable; the Python package installs with pip and its workers
//! send keys.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};

use arrow_array::cast::AsArray;
use arrow_array::types::UInt64Type;
use arrow_array::{Array, RecordBatch};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tessera_testkit::parquet_files_under;

use crate::util::{python, repo_root, temp_dir, tessera, wait};

fn service(name: &str) -> String {
    format!("itk{}{name}", std::process::id())
}

/// A path as a command-line argument.
pub(crate) fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Asserts that a command succeeded (printing its output otherwise); returns its stderr.
pub(crate) fn ok(o: &Output, what: &str) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{what} failed:\n{err}{}", String::from_utf8_lossy(&o.stdout));
    err
}

fn fixture(rel: &str) -> PathBuf {
    repo_root().join("tests/fixtures/schema-v1").join(rel)
}

/// An aggregator on `svc` writing `out`, stopping 3 s after its last scene.
fn aggregator(out: &Path, svc: &str) -> Child {
    tessera()
        .args(["aggregate", "--out", s(out), "--service", svc, "--roll-scenes", "16", "--idle-exit", "3"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("aggregator starts")
}

/// Replays the prediction logs of `logs` into a fresh dataset `out`.
fn aggregate_logs(logs: &Path, out: &Path, svc: &str) {
    let agg = aggregator(out, svc);
    let replay = tessera()
        .args(["worker", "replay", "--service", svc, "--worker-id", "1", "--data", s(logs)])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    ok(&wait(replay, "replay"), "worker replay");
    ok(&wait(agg, "aggregator"), "aggregator");
}

fn batches_of(path: &Path) -> Vec<RecordBatch> {
    let reader = ParquetRecordBatchReaderBuilder::try_new(File::open(path).unwrap()).unwrap();
    reader.build().unwrap().map(Result::unwrap).collect()
}

/// `(scene_id, scene_key)` of every row of the Parquet file `path`, or of the files under the
/// directory `path` (`None`: null; the column must exist).
pub(crate) fn keys_under(path: &Path) -> Vec<(u64, Option<String>)> {
    let mut out = Vec::new();
    let files = if path.is_dir() { parquet_files_under(path) } else { vec![path.to_owned()] };
    assert!(!files.is_empty(), "no Parquet files at {}", path.display());
    for f in files {
        for b in batches_of(&f) {
            let ids = b.column_by_name("scene_id").unwrap().as_primitive::<UInt64Type>();
            let keys =
                b.column_by_name("scene_key").unwrap_or_else(|| panic!("{}: no scene_key", f.display()));
            let keys = keys.as_string::<i32>();
            for i in 0..b.num_rows() {
                out.push((ids.value(i), keys.is_valid(i).then(|| keys.value(i).to_owned())));
            }
        }
    }
    out.sort();
    out
}

/// What the simulator names its scenes (closed form, `SimScene::scene_key`): seed 5, 25
/// scenes per log.
fn sim_key(id: u64) -> String {
    format!("sim://seed-5/log-{}/scene-{id}", id / 25)
}

#[test]
fn issue_16_3_the_scene_key_reaches_the_batch_and_the_label_requests() {
    let dir = temp_dir("scene-key-path");
    std::fs::create_dir_all(&dir).unwrap();
    let sim = dir.join("sim");
    let o = tessera()
        .args(["sim", "--scenes", "6", "--seed", "5", "--predictions", "--out", s(&sim)])
        .args(["--config", s(&fixture("sim-config.json"))])
        .output()
        .unwrap();
    ok(&o, "tessera sim");
    let data = dir.join("dataset");
    aggregate_logs(&sim.join("predictions"), &data, &service("path"));
    let expected: Vec<(u64, Option<String>)> = (0..6).map(|i| (i, Some(sim_key(i)))).collect();
    assert_eq!(keys_under(&data.join("scenes")), expected, "scenes table");

    let batches = dir.join("batches");
    let o = tessera()
        .args(["select", "--data", s(&data), "--budget", "30", "--strategy", "fine", "--no-reserve"])
        .args(["--out", s(&batches), "--batch-id", "keyed"])
        .output()
        .unwrap();
    ok(&o, "tessera select");
    let batch = batches.join("keyed.parquet");
    let rows = keys_under(&batch);
    assert!(!rows.is_empty());
    for (id, key) in &rows {
        assert_eq!(key.as_deref(), Some(sim_key(*id).as_str()), "batch row of scene {id}");
    }
    // The JSONL form annotators read carries it too.
    for line in std::fs::read_to_string(batches.join("keyed.jsonl")).unwrap().lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["scene_key"].as_str().unwrap(), sim_key(v["scene_id"].as_u64().unwrap()));
    }
    // pyarrow, DuckDB and Polars read every output as the specs say.
    let o = python()
        .arg(repo_root().join("tests/readers/check_tables.py"))
        .args([repo_root().join("schemas"), data.clone(), batch.clone()])
        .output()
        .unwrap();
    ok(&o, "python readers");
    // The label request built from the batch (oracle) and the ledger (ingest) accept it.
    let labels = dir.join("answer.parquet");
    let o = tessera()
        .args(["oracle", "--batch", s(&batch), "--truth", s(&sim.join("labels"))])
        .args(["--data", s(&data), "--out", s(&labels)])
        .output()
        .unwrap();
    ok(&o, "tessera oracle");
    let o = tessera()
        .args(["labels", "ingest", "--batch", s(&batch), "--labels", s(&labels)])
        .args(["--ledger", s(&dir.join("ledger")), "--data", s(&data)])
        .output()
        .unwrap();
    ok(&o, "tessera labels ingest");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn issue_16_3_files_written_before_the_scene_key_stay_readable() {
    let dir = temp_dir("scene-key-v1");
    std::fs::create_dir_all(&dir).unwrap();
    // Version-1 messages (the previous build's prediction log) are accepted: no key.
    let data = dir.join("dataset");
    aggregate_logs(&fixture("predictions"), &data, &service("v1"));
    let none: Vec<(u64, Option<String>)> = (0..6).map(|i| (i, None)).collect();
    assert_eq!(keys_under(&data.join("scenes")), none, "version-1 messages have no key");
    // A version-1 dataset (scenes table without scene_key and content_hash) is selected from.
    let batches = dir.join("batches");
    let o = tessera()
        .args(["select", "--data", s(&fixture("dataset")), "--budget", "30", "--strategy", "fine"])
        .args(["--no-reserve", "--out", s(&batches), "--batch-id", "from-v1"])
        .output()
        .unwrap();
    ok(&o, "select over a version-1 dataset");
    let rows = keys_under(&batches.join("from-v1.parquet"));
    assert!(!rows.is_empty() && rows.iter().all(|(_, k)| k.is_none()), "{rows:?}");
    // A version-1 batch (no scene_key column) is answered and ingested.
    let v1_batch = fixture("batches/v1-batch.parquet");
    let labels = dir.join("answer.parquet");
    let o = tessera()
        .args(["oracle", "--batch", s(&v1_batch), "--truth", s(&fixture("truth"))])
        .args(["--data", s(&fixture("dataset")), "--out", s(&labels)])
        .output()
        .unwrap();
    ok(&o, "oracle over a version-1 batch");
    let o = tessera()
        .args(["labels", "ingest", "--batch", s(&v1_batch), "--labels", s(&labels)])
        .args(["--ledger", s(&dir.join("ledger")), "--data", s(&fixture("dataset"))])
        .output()
        .unwrap();
    ok(&o, "ingest of a version-1 batch");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A Python worker sends keys through `SceneMeta.scene_key`; an invalid key is refused before
/// anything is sent.
#[test]
fn issue_16_3_a_python_worker_sends_scene_keys() {
    let dir = temp_dir("scene-key-python");
    std::fs::create_dir_all(&dir).unwrap();
    let svc = service("py");
    let data = dir.join("dataset");
    let agg = aggregator(&data, &svc);
    let script = r#"
import sys
sys.path.insert(0, sys.argv[2])
import numpy as np
from tessera_worker import SceneDims, SceneKeyError, SceneMeta, ScenePublisher, TransportConfig
pub = ScenePublisher(TransportConfig(service=sys.argv[1]), worker_id=4)
dims = SceneDims(3, 8, 8, 2, 1, 0, 4)
def meta(i, key):
    return SceneMeta(i, 0, 1_700_000_000_000_000 + i, "py-keyed", (-50.0, 50.0, -50.0, 50.0), key)
try:
    pub.loan(meta(99, "bad\0key"), dims)
    sys.exit("a NUL in the key was accepted")
except SceneKeyError as e:
    print("refused:", e)
for i in range(3):
    key = "" if i == 2 else f"gs://bucket/drive \u00e9/{i}.mcap#frame={i}"
    s = pub.loan(meta(i, key), dims)
    s.anchors[:] = 0.5
    s.set_detections([0], [0.9], [[1.0, 2.0, 4.5, 1.9, 0.0]], [0.1], [[0.25, 0.75]])
    s.scene_embedding[:] = 1.0
    s.finish().send()
"#;
    let o = python().args(["-c", script, &svc, s(&repo_root().join("python"))]).output().unwrap();
    ok(&o, "python worker");
    assert!(String::from_utf8_lossy(&o.stdout).contains("refused: scene key contains a NUL byte at byte 3"));
    ok(&wait(agg, "aggregator"), "aggregator");
    let got = keys_under(&data.join("scenes"));
    let key = |i: u64| Some(format!("gs://bucket/drive \u{e9}/{i}.mcap#frame={i}"));
    assert_eq!(got, vec![(0, key(0)), (1, key(1)), (2, None)]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `pip install ./python` in a fresh virtual environment gives both packages, with the
/// package version whose major number is the message schema version.
#[test]
fn issue_16_3_the_python_package_installs_with_pip() {
    let dir = temp_dir("pip-install");
    std::fs::create_dir_all(&dir).unwrap();
    let venv = dir.join("venv");
    ok(&python().args(["-m", "venv", s(&venv)]).output().unwrap(), "python -m venv");
    // From a copy: setuptools builds in the source directory (build/, *.egg-info), and the
    // checkout must stay as it is.
    let source = dir.join("python");
    let cp = std::process::Command::new("cp")
        .args(["-r", s(&repo_root().join("python")), s(&source)])
        .output()
        .unwrap();
    ok(&cp, "copying python/");
    let pip = std::process::Command::new(venv.join("bin/pip"))
        .args(["install", "--quiet", "--disable-pip-version-check", s(&source)])
        .stderr(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    ok(&wait(pip, "pip install"), "pip install ./python");
    let probe = "import importlib.metadata as m, tessera_worker, tessera_manifest; \
                 print(m.version('tessera-worker'), tessera_worker.SCHEMA_VERSION, tessera_worker.__file__, \
                 tessera_manifest.__file__)";
    // Run outside the checkout, so the installed copy is what is imported.
    let o = std::process::Command::new(venv.join("bin/python"))
        .args(["-c", probe])
        .current_dir(&dir)
        .output()
        .unwrap();
    ok(&o, "importing the installed package");
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let words: Vec<&str> = out.split_whitespace().collect();
    let spec: serde_json::Value = serde_json::from_str(tessera_schema::PREDICTION_MESSAGE_SPEC).unwrap();
    let schema = spec["version"].as_u64().unwrap();
    assert_eq!(words[0].split('.').next().unwrap(), schema.to_string(), "{out}");
    assert_eq!(words[1], schema.to_string(), "{out}");
    assert!(words[2].contains("site-packages") && words[3].contains("site-packages"), "{out}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `python/examples/torch_worker.py` publishes keyed scenes from a PyTorch model — when torch
/// is installed (CI does not install it: it is large); otherwise the test says why it did not
/// run.
#[test]
fn issue_16_3_the_torch_example_publishes_keyed_scenes() {
    let probe = python().args(["-c", "import torch"]).output().unwrap();
    if !probe.status.success() {
        eprintln!(
            "skipped: torch is not installed in the test Python (TESSERA_PYTHON), so \
             python/examples/torch_worker.py cannot run; `pip install torch` to run it"
        );
        return;
    }
    let dir = temp_dir("torch-example");
    std::fs::create_dir_all(&dir).unwrap();
    let svc = service("torch");
    let data = dir.join("dataset");
    let agg = aggregator(&data, &svc);
    let o = python()
        .arg(repo_root().join("python/examples/torch_worker.py"))
        .args(["--service", &svc, "--scenes", "4", "--scene-key-prefix", "s3://fleet/bev/"])
        .env("PYTHONPATH", repo_root().join("python"))
        .output()
        .unwrap();
    ok(&o, "torch_worker.py");
    ok(&wait(agg, "aggregator"), "aggregator");
    let expected: Vec<(u64, Option<String>)> =
        (0..4).map(|i| (i, Some(format!("s3://fleet/bev/scene-{i}.npy#frame={i}")))).collect();
    assert_eq!(keys_under(&data.join("scenes")), expected);
    let _ = std::fs::remove_dir_all(&dir);
}
