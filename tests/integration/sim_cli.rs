//! `tessera sim`: the files it writes hold exactly the simulator's scenes, deterministically,
//! and bad input is refused with an error naming it.

use std::fs::File;
use std::path::Path;
use std::process::Stdio;

use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tessera_message::{LogReader, decode};
use tessera_sim::{SimConfig, Simulator};
use tessera_store::LabelRow;

use crate::util::{run, temp_dir, tessera, wait};

fn labels(dir: &Path) -> Vec<LabelRow> {
    let mut files: Vec<_> = std::fs::read_dir(dir.join("labels"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "parquet"))
        .collect();
    files.sort();
    let mut rows = Vec::new();
    for f in files {
        for batch in
            ParquetRecordBatchReaderBuilder::try_new(File::open(f).unwrap()).unwrap().build().unwrap()
        {
            rows.extend(LabelRow::from_batch(&batch.unwrap(), &Default::default()).unwrap());
        }
    }
    rows
}

#[test]
fn sim_writes_the_simulators_scenes_labels_and_predictions() {
    let out = temp_dir("sim-cli");
    let o = run(&[
        "sim",
        "--scenes",
        "120",
        "--first",
        "1000",
        "--seed",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--predictions",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The independent expectation: the library's own scenes for the same seed and range.
    let sim = Simulator::new(SimConfig::default(), 5).unwrap();
    let expected: Vec<LabelRow> =
        (1000..1120).flat_map(|i| tessera_sim::label_rows(&sim.scene(i)).collect::<Vec<_>>()).collect();
    assert!(!expected.is_empty());
    assert_eq!(labels(&out), expected);
    // Every prediction message decodes and carries the scene's detections.
    let mut seen = Vec::new();
    let mut logs: Vec<_> =
        std::fs::read_dir(out.join("predictions")).unwrap().map(|e| e.unwrap().path()).collect();
    logs.sort();
    for path in logs {
        for msg in LogReader::new(File::open(path).unwrap()).unwrap() {
            let msg = msg.unwrap();
            let v = decode(&msg.header, msg.payload()).unwrap();
            v.check_anchors().unwrap();
            let scene = sim.scene(v.header.scene_id);
            assert_eq!(v.detections.len(), scene.outputs.detections.len());
            assert_eq!(v.anchors, &scene.anchor_map()[..]);
            seen.push(v.header.scene_id);
        }
    }
    assert_eq!(seen, (1000..1120).collect::<Vec<_>>());
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sim.json")).unwrap()).unwrap();
    assert_eq!(manifest["actors"].as_u64().unwrap() as usize, expected.len());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn same_seed_same_labels_other_seed_other_labels() {
    let (a, b, c) = (temp_dir("sim-a"), temp_dir("sim-b"), temp_dir("sim-c"));
    for (dir, seed) in [(&a, "3"), (&b, "3"), (&c, "4")] {
        let o = run(&["sim", "--scenes", "60", "--seed", seed, "--out", dir.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(labels(&a), labels(&b));
    assert_ne!(labels(&a), labels(&c));
    for d in [a, b, c] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn bad_simulator_input_is_named() {
    let out = temp_dir("sim-bad");
    let o = run(&["sim", "--scenes", "0", "--out", out.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--scenes must be at least 1"));
    let o = run(&["sim", "--scenes", "5", "--out", out.to_str().unwrap(), "--informativeness", "NaN"]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("informativeness"), "{err}");
    std::fs::create_dir_all(&out).unwrap();
    let cfg = out.join("cfg.json");
    std::fs::write(&cfg, r#"{"mean_actors_per_scene": 20, "colour": "red"}"#).unwrap();
    let o = run(&["sim", "--scenes", "5", "--out", out.to_str().unwrap(), "--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(err.contains("colour") && err.contains("cfg.json"), "{err}");
    std::fs::remove_dir_all(&out).unwrap();
}

/// Issue 16 (worker leftovers): `tessera worker sim` sends each scene's key
/// (`SimScene::scene_key`), and the scenes table keeps it.
#[test]
fn issue_16_worker_sim_sends_the_scene_keys_the_scenes_table_keeps() {
    let dir = temp_dir("sim-worker-keys");
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("sim.json");
    std::fs::write(&config, r#"{"anchor_rows": 8, "anchor_cols": 8}"#).unwrap();
    let (data, svc) = (dir.join("dataset"), format!("its{}wkeys", std::process::id()));
    let agg = tessera()
        .args(["aggregate", "--out", data.to_str().unwrap(), "--service", &svc])
        .args(["--expect", "30", "--roll-scenes", "64"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let worker = tessera()
        .args(["worker", "sim", "--service", &svc, "--first", "10", "--scenes", "30", "--seed", "5"])
        .args(["--config", config.to_str().unwrap()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    for (child, what) in [(worker, "worker sim"), (agg, "aggregator")] {
        let o = wait(child, what);
        assert!(o.status.success(), "{what}: {}", String::from_utf8_lossy(&o.stderr));
    }
    // Closed form: seed 5, 25 scenes per log (the simulator's default), scene id = index.
    let expected: Vec<(u64, Option<String>)> =
        (10..40).map(|i| (i, Some(format!("sim://seed-5/log-{}/scene-{i}", i / 25)))).collect();
    assert_eq!(crate::scene_key::keys_under(&data.join("scenes")), expected);
    std::fs::remove_dir_all(&dir).unwrap();
}
