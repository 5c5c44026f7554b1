//! Issue 17: `tessera worker model --checkpoint FILE` publishes a learned model's outputs
//! over iceoryx2 and the aggregator scores them like any worker's: its committed rows equal
//! the rows of the same scenes scored in process from `tessera_learn::learned_scene`.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::path::Path;
use std::process::Stdio;
use std::time::Instant;

use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tessera_aggregate::{Dataset, DatasetConfig};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_learn::{LEARNED_MODEL_VERSION, TrainConfig, TrainingSet, checkpoint, learned_scene, train};
use tessera_sim::{SimConfig, Simulator, encode_scene};
use tessera_testkit::parquet_files_under;

use crate::util::{temp_dir, tessera, wait};

fn rows(root: &Path, table: &str) -> Vec<String> {
    let mut all = Vec::new();
    for f in parquet_files_under(&root.join(table)) {
        for b in ParquetRecordBatchReaderBuilder::try_new(File::open(f).unwrap()).unwrap().build().unwrap() {
            let b = b.unwrap();
            for i in 0..b.num_rows() {
                all.push(format!("{:?}", b.slice(i, 1).columns()));
            }
        }
    }
    all.sort();
    all
}

#[test]
fn issue_17_the_model_worker_is_scored_like_any_worker() {
    let dir = temp_dir("learned-worker");
    std::fs::create_dir_all(&dir).unwrap();
    let config_path = dir.join("sim-config.json");
    std::fs::write(&config_path, r#"{"anchor_rows": 50, "anchor_cols": 50}"#).unwrap();
    let sim_config = SimConfig { anchor_rows: 50, anchor_cols: 50, ..SimConfig::default() };
    let sim = Simulator::new(sim_config, 9).unwrap();
    // A small model trained on fully labeled scenes 100..140 of the same pool.
    let labels: BTreeMap<u64, BTreeSet<u64>> =
        (100..140).map(|i| (i, sim.scene(i).actors.iter().map(|a| a.track_id).collect())).collect();
    let set = TrainingSet::build(&sim, &labels).unwrap();
    let (model, _) = train(&set, &TrainConfig { epochs: 2, seed: 3, ..TrainConfig::default() }).unwrap();
    let ckpt = dir.join("model.safetensors");
    checkpoint::save(&model, &ckpt).unwrap();

    let (published, in_process) = (dir.join("published"), dir.join("in-process"));
    let svc = format!("it{}learned", std::process::id());
    let agg = tessera()
        .args(["aggregate", "--out", published.to_str().unwrap(), "--service", &svc])
        .args(["--roll-scenes", "16", "--idle-exit", "120", "--expect", "12"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let worker = tessera()
        .args(["worker", "model", "--checkpoint", ckpt.to_str().unwrap(), "--service", &svc])
        .args(["--scenes", "12", "--seed", "9", "--config", config_path.to_str().unwrap()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let w = wait(worker, "model worker");
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    assert!(String::from_utf8_lossy(&w.stderr).contains("detections simulated"));
    assert!(wait(agg, "aggregator").status.success());

    let (mut ds, _) = Dataset::open(DatasetConfig::new(&in_process)).unwrap();
    let mut scorer = tessera_score::Scorer::new(GridShape::PAPER, CostModel::PAPER);
    for i in 0..12 {
        let scene = learned_scene(&model, &sim.scene(i)).unwrap();
        let msg = encode_scene(&sim, &scene, 0, 0, LEARNED_MODEL_VERSION).unwrap();
        let view = tessera_message::decode(&msg.header, msg.payload()).unwrap();
        ds.add(&view, &scorer.score(&view).unwrap(), Instant::now()).unwrap();
    }
    ds.commit_all().unwrap();
    for table in ["regions", "detections"] {
        let (a, b) = (rows(&published, table), rows(&in_process, table));
        assert!(!a.is_empty(), "{table}");
        assert_eq!(a, b, "{table}: the published learned outputs are scored differently");
    }
    // And they are the learned model's, not the simulator's.
    let sim_ds = dir.join("sim-scored");
    let (mut ds, _) = Dataset::open(DatasetConfig::new(&sim_ds)).unwrap();
    for i in 0..12 {
        let msg = encode_scene(&sim, &sim.scene(i), 0, 0, LEARNED_MODEL_VERSION).unwrap();
        let view = tessera_message::decode(&msg.header, msg.payload()).unwrap();
        ds.add(&view, &scorer.score(&view).unwrap(), Instant::now()).unwrap();
    }
    ds.commit_all().unwrap();
    assert_ne!(rows(&published, "regions"), rows(&sim_ds, "regions"));
    std::fs::remove_dir_all(&dir).unwrap();
}
