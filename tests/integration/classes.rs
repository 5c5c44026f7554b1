//! Issue 16.3, the class vocabulary end to end: a 4-class model (the simulator's three and a
//! truck) configured in `tessera.toml`; a Python worker publishes 4-class scenes, the
//! aggregator scores them and refuses a 3-class one naming both counts; select, then an
//! annotation team's labels by class name, ingest; every per-class cost is checked against
//! an independent computation from the tables, and datasets of different vocabularies are
//! not combined.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Stdio;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, UInt16Type, UInt32Type, UInt64Type};
use arrow_array::{Array, RecordBatch};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use crate::util::{python, repo_root, temp_dir, tessera, wait};

const NAMES: [&str; 4] = ["vehicle", "pedestrian", "cyclist", "truck"];
const WEIGHTS: [f64; 4] = [1.0, 0.5, 1.0, 2.0];

const CONFIG: &str = r#"
[classes]
names = ["vehicle", "pedestrian", "cyclist", "truck"]

[cost.class_weights]
pedestrian = 0.5
truck = 2.0
"#;

/// A worker whose model has 4 classes (from the config file): first a scene of a
/// misconfigured worker with 3 classes (no vocabulary given to its publisher), then 6
/// 4-class scenes. Its own check refuses a 3-class scene when given the vocabulary.
const PUBLISH: &str = r#"
import dataclasses, sys
sys.path.insert(0, sys.argv[1])
from tessera_worker import synthetic
from tessera_worker.classes import ClassCountError, load_names
from tessera_worker.config import TransportConfig
from tessera_worker.publisher import ScenePublisher
svc, config = sys.argv[2], sys.argv[3]
names = load_names(config, env={})
assert names == ("vehicle", "pedestrian", "cyclist", "truck"), names
cfg = TransportConfig(service=svc)
def dims(i, classes):
    return dataclasses.replace(synthetic.dims("small", i), anchor_classes=classes)
old = ScenePublisher(cfg, 4)
loaned = old.loan(synthetic.meta(9, 4, 0), dims(0, 3))
synthetic.fill(loaned, 9, synthetic.scene_id(4, 0))
loaned.finish().send()
pub = ScenePublisher(cfg, 5, classes=names)
try:
    pub.loan(synthetic.meta(9, 5, 99), dims(99, 3))
    raise SystemExit("a 3-class scene was loaned for a 4-class vocabulary")
except ClassCountError as e:
    print("python refused:", e, flush=True)
for i in range(6):
    loaned = pub.loan(synthetic.meta(9, 5, i), dims(i, 4))
    synthetic.fill(loaned, 9, synthetic.scene_id(5, i))
    loaned.finish().send()
print("sent", flush=True)
"#;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every record batch of the Parquet file `dir`, or of the visible Parquet files under it.
fn batches_of(dir: &Path) -> Vec<RecordBatch> {
    let mut files = Vec::new();
    let mut stack = vec![];
    if dir.is_file() {
        files.push(dir.to_owned());
    } else {
        stack.push(dir.to_owned());
    }
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "parquet") {
                files.push(p);
            }
        }
    }
    assert!(!files.is_empty(), "no Parquet under {}", dir.display());
    files
        .into_iter()
        .flat_map(|f| {
            ParquetRecordBatchReaderBuilder::try_new(File::open(f).unwrap()).unwrap().build().unwrap()
        })
        .map(Result::unwrap)
        .collect()
}

fn weight(name: &str) -> f64 {
    let i = NAMES
        .iter()
        .position(|n| *n == name)
        .unwrap_or_else(|| panic!("class {name:?} outside the vocabulary"));
    WEIGHTS[i]
}

fn tessera_ok(config: &Path, args: &[&str]) -> (String, String) {
    let o = tessera().arg("--config").arg(config).args(args).output().unwrap();
    let (out, err) =
        (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned());
    assert!(o.status.success(), "tessera {args:?} failed:\n{err}");
    (out, err)
}

#[test]
fn issue_16_3_a_four_class_model_runs_end_to_end_and_costs_by_class_name() {
    let dir = temp_dir("classes-four");
    std::fs::create_dir_all(&dir).unwrap();
    let p = |n: &str| -> PathBuf { dir.join(n) };
    let config = p("tessera.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let (out, svc) = (p("dataset"), format!("classes{}", std::process::id()));

    let mut worker = python(); // first: a missing interpreter fails before anything runs
    // The aggregator, with the config's vocabulary; it stops once the 6 good scenes commit.
    let agg = tessera()
        .arg("--config")
        .arg(&config)
        .args(["aggregate", "--out", s(&out), "--service", &svc, "--roll-scenes", "6", "--roll-secs", "3600"])
        .args(["--expect", "6", "--no-acks"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let worker = worker
        .args(["-c", PUBLISH, s(&repo_root().join("python")), &svc, s(&config)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let w = wait(worker, "the 4-class Python worker");
    let w_out = String::from_utf8_lossy(&w.stdout);
    assert!(w.status.success(), "worker: {}", String::from_utf8_lossy(&w.stderr));
    assert!(w_out.contains("python refused: scene") && w_out.contains("3 anchor classes"), "{w_out}");
    let a = wait(agg, "the aggregator");
    let a_err = String::from_utf8_lossy(&a.stderr);
    assert!(a.status.success(), "aggregator: {a_err}");
    // The 3-class scene is refused with the typed error naming both counts.
    assert!(
        a_err.contains("the message has 3 anchor classes, the configured class vocabulary has 4"),
        "{a_err}"
    );
    // The dataset records its vocabulary.
    let recorded: Vec<String> =
        serde_json::from_str(&std::fs::read_to_string(out.join("_tessera/classes.json")).unwrap()).unwrap();
    assert_eq!(recorded, NAMES);

    // Independently: each region's estimated cost from the detections table's class names.
    // The grid is the default 20 x 20.
    let mut est: BTreeMap<(u64, u32), f64> = BTreeMap::new();
    let mut touching: BTreeMap<(u64, u32), Vec<(u32, f64)>> = BTreeMap::new();
    let mut seen = BTreeMap::<String, usize>::new();
    for b in batches_of(&out.join("detections")) {
        let ids = b.column_by_name("scene_id").unwrap().as_primitive::<UInt64Type>().clone();
        let det = b.column_by_name("det_id").unwrap().as_primitive::<UInt32Type>().clone();
        let class = b.column_by_name("class").unwrap().as_string::<i32>().clone();
        let cells = b.column_by_name("cells").unwrap().as_list::<i32>().clone();
        for i in 0..b.num_rows() {
            *seen.entry(class.value(i).to_owned()).or_default() += 1;
            let w = weight(class.value(i));
            let cs = cells.value(i);
            for &c in cs.as_primitive::<UInt32Type>().values() {
                *est.entry((ids.value(i), c)).or_default() += w;
                touching.entry((ids.value(i), c)).or_default().push((det.value(i), w));
            }
        }
    }
    // The aggregator's per-region estimate is the weights of the touching detections' classes.
    for b in batches_of(&out.join("regions")) {
        let col = |n: &str| b.column_by_name(n).unwrap().clone();
        let ids = col("scene_id").as_primitive::<UInt64Type>().clone();
        let rr = col("region_row").as_primitive::<UInt16Type>().clone();
        let rc = col("region_col").as_primitive::<UInt16Type>().clone();
        let cost = col("est_cost").as_primitive::<Float32Type>().clone();
        for i in 0..b.num_rows() {
            let cell = rr.value(i) as u32 * 20 + rc.value(i) as u32;
            let expected = est.get(&(ids.value(i), cell)).copied().unwrap_or(0.0);
            assert!(
                (cost.value(i) as f64 - expected).abs() < 1e-4,
                "regions row {i}: {} vs {expected}",
                cost.value(i)
            );
        }
    }
    assert_eq!(
        seen.keys().map(String::as_str).collect::<Vec<_>>(),
        ["cyclist", "pedestrian", "truck", "vehicle"]
    );
    // Per-class entropies: one per class in every region.
    for b in batches_of(&out.join("regions")) {
        let by = b.column_by_name("det_entropy_by_class").unwrap().as_list::<i32>();
        assert!((0..by.len()).all(|i| by.value(i).len() == 4));
    }

    let batches = p("batches");
    let (text, _) = tessera_ok(
        &config,
        &["select", "--data", s(&out), "--budget", "25", "--out", s(&batches), "--batch-id", "b4"],
    );
    assert!(text.contains("truck"), "the summary names the classes: {text}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(batches.join("b4.summary.json")).unwrap()).unwrap();
    let by_class = summary["expected_actors"]["by_class"].as_object().unwrap();
    assert_eq!(by_class.keys().collect::<Vec<_>>(), ["cyclist", "pedestrian", "truck", "vehicle"]);
    assert_eq!(summary["cost_model"]["class_weights"]["truck"], 2.0);

    // The batch's estimate: each detection touching a selected region once, by its class.
    let rows = batches_of(&batches.join("b4.parquet"));
    let mut charged = BTreeMap::<(u64, u32), f64>::new();
    let mut batch_est = 0.0;
    let mut labels = String::new();
    let mut want_true = 0.0;
    let mut k = 0usize;
    for b in &rows {
        let col = |n: &str| b.column_by_name(n).unwrap().clone();
        let ids = col("scene_id").as_primitive::<UInt64Type>().clone();
        let (rr, rc) = (
            col("region_row").as_primitive::<UInt16Type>().clone(),
            col("region_col").as_primitive::<UInt16Type>().clone(),
        );
        let cost = col("est_cost").as_primitive::<Float64Type>().clone();
        let grid_cols = col("grid_cols").as_primitive::<UInt16Type>().value(0) as u32;
        let f = |n: &str| col(n).as_primitive::<Float32Type>().clone();
        let (x0, x1, y0, y1) = (f("x_min"), f("x_max"), f("y_min"), f("y_max"));
        for i in 0..b.num_rows() {
            let cell = rr.value(i) as u32 * grid_cols + rc.value(i) as u32;
            for &(d, w) in touching.get(&(ids.value(i), cell)).map(Vec::as_slice).unwrap_or(&[]) {
                charged.insert((ids.value(i), d), w);
            }
            batch_est += cost.value(i);
            // The annotation team returns one actor per region, classes by name in turn.
            let name = NAMES[k % 4];
            want_true += weight(name);
            let (x, y) = ((x0.value(i) + x1.value(i)) / 2.0, (y0.value(i) + y1.value(i)) / 2.0);
            labels.push_str(&format!(
                "{{\"scene_id\": {}, \"batch_id\": \"b4\", \"region_row\": {}, \"region_col\": {}, \"track_id\": {k}, \"class\": \"{name}\", \"x\": {x}, \"y\": {y}, \"length\": 0.5, \"width\": 0.5, \"heading\": 0.0}}\n",
                ids.value(i),
                rr.value(i),
                rc.value(i)
            ));
            k += 1;
        }
    }
    assert!(k >= 4, "the batch has {k} regions: too few to return every class");
    let want_est: f64 = charged.values().sum();
    assert!((batch_est - want_est).abs() < 1e-6, "batch est_cost {batch_est}, independently {want_est}");
    assert!(charged.values().any(|&w| w == 2.0), "the batch charges a truck");

    // An unknown class name is refused, naming the line and the name.
    let bad = p("bad.jsonl");
    std::fs::write(&bad, labels.replacen("\"vehicle\"", "\"bus\"", 1)).unwrap();
    let ledger = p("ledger");
    let b4 = batches.join("b4.parquet");
    let o = tessera()
        .arg("--config")
        .arg(&config)
        .args([
            "labels",
            "ingest",
            "--batch",
            s(&b4),
            "--labels",
            s(&bad),
            "--ledger",
            s(&ledger),
            "--data",
            s(&out),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("line 1") && err.contains("bus"), "{err}");

    let good = p("returned.jsonl");
    std::fs::write(&good, &labels).unwrap();
    let (_, err) = tessera_ok(
        &config,
        &[
            "labels",
            "ingest",
            "--batch",
            s(&b4),
            "--labels",
            s(&good),
            "--ledger",
            s(&ledger),
            "--data",
            s(&out),
        ],
    );
    let got: f64 = err
        .split("true cost ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no true cost in {err}"));
    assert!((got - want_true).abs() < 0.006, "true cost {got}, independently {want_true}");
    // The ledger's labels store the names.
    let stored = batches_of(&ledger.join("_labels"));
    let names: std::collections::BTreeSet<String> = stored
        .iter()
        .flat_map(|b| {
            let c = b.column_by_name("class").unwrap().as_string::<i32>().clone();
            (0..c.len()).map(move |i| c.value(i).to_owned()).collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(names.into_iter().collect::<Vec<_>>(), ["cyclist", "pedestrian", "truck", "vehicle"]);

    // A dataset of the default three is not combined with this one; both are named.
    let old = repo_root().join("tests/fixtures/schema-v1/dataset");
    let o = tessera()
        .arg("--config")
        .arg(&config)
        .args(["select", "--data", s(&out), "--data", s(&old), "--budget", "5", "--out", s(&p("mixed"))])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "mixed vocabularies were combined");
    assert!(err.contains("truck]") && err.contains("has [vehicle, pedestrian, cyclist]"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Copies `from` (a directory) to `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dest = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dest);
        } else {
            std::fs::copy(&p, &dest).unwrap();
        }
    }
}

/// Files of the build before the vocabulary (`tests/fixtures/before-classes`: class codes,
/// three per-class entropy columns, no `classes.json`) read with the default vocabulary:
/// select over them and their ledger, the oracle over their truth, an ingest of their
/// returned labels (the old build's true cost), a re-ingest into their ledger, and an
/// identical rerun of their batch.
#[test]
fn issue_16_3_files_from_before_the_vocabulary_still_read() {
    let fixture = repo_root().join("tests/fixtures/before-classes");
    let dir = temp_dir("classes-before");
    copy_dir(&fixture, &dir);
    let p = |n: &str| dir.join(n);
    let config = p("tessera.toml");
    std::fs::write(&config, "").unwrap();
    let (data, b) = (p("dataset"), p("batches/v2-batch.parquet"));
    let (out, _) = tessera_ok(
        &config,
        &["select", "--data", s(&data), "--ledger", s(&p("ledger")), "--budget", "10"]
            .into_iter()
            .chain(["--out", s(&p("next")), "--batch-id", "after", "--no-reserve"])
            .collect::<Vec<_>>(),
    );
    assert!(out.contains("vehicle"), "{out}");
    let (_, err) = tessera_ok(
        &config,
        &[
            "oracle",
            "--batch",
            s(&b),
            "--truth",
            s(&p("truth")),
            "--data",
            s(&data),
            "--out",
            s(&p("r.parquet")),
        ],
    );
    assert!(err.contains("24 labels"), "the old build's answer had 24 labels: {err}");
    let (_, err) = tessera_ok(
        &config,
        &[
            "labels",
            "ingest",
            "--batch",
            s(&b),
            "--labels",
            s(&p("returned.parquet")),
            "--ledger",
            s(&p("fresh")),
        ]
        .into_iter()
        .chain(["--data", s(&data)])
        .collect::<Vec<_>>(),
    );
    assert!(err.contains("true cost 13.00"), "the old build recorded 13.00: {err}");
    let (_, err) = tessera_ok(
        &config,
        &[
            "labels",
            "ingest",
            "--batch",
            s(&b),
            "--labels",
            s(&p("returned.parquet")),
            "--ledger",
            s(&p("ledger")),
        ]
        .into_iter()
        .chain(["--data", s(&data)])
        .collect::<Vec<_>>(),
    );
    assert!(err.contains("already ingested"), "{err}");
    let o = tessera()
        .arg("--config")
        .arg(&config)
        .args(["select", "--data", s(&data), "--budget", "15", "--strategy", "fine"])
        .args(["--out", s(&p("batches")), "--batch-id", "v2-batch"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "an identical rerun over the old summary: {err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
