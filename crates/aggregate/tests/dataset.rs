//! The committed dataset: rows equal the scores, partitions are hive-style, every scene is
//! written once across reopenings, and every crash state recovers to complete files.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, UInt32Type, UInt64Type};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tessera_aggregate::{Added, Dataset, DatasetConfig};
use tessera_aggregate::{CommitRecord, Content, DatasetError, FileRecord, LOCK_FILE, log_path};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_message::{OwnedMessage, decode};
use tessera_schema::Table;
use tessera_score::{Scorer, reference};
use tessera_sim::{SimConfig, Simulator, encode_scene};
use tessera_testkit::{files_under, parquet_files_under};

fn messages(n: u64) -> Vec<OwnedMessage> {
    let mut config = SimConfig::default();
    (config.anchor_rows, config.anchor_cols) = (40, 40);
    let sim = Simulator::new(config, 11).unwrap();
    (0..n).map(|i| encode_scene(&sim, &sim.scene(i), 0, i, "sim-v1").unwrap()).collect()
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tessera-agg-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn add_all(ds: &mut Dataset, msgs: &[OwnedMessage]) -> Vec<Added> {
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    msgs.iter()
        .map(|m| {
            let v = decode(&m.header, m.payload()).unwrap();
            let s = scorer.score(&v).unwrap();
            ds.add(&v, &s, Instant::now()).unwrap()
        })
        .collect()
}

fn read(root: &Path, table: Table) -> Vec<arrow_array::RecordBatch> {
    parquet_files_under(&root.join(table.name()))
        .into_iter()
        .flat_map(|f| {
            ParquetRecordBatchReaderBuilder::try_new(File::open(f).unwrap()).unwrap().build().unwrap()
        })
        .map(Result::unwrap)
        .collect()
}

fn scene_ids(root: &Path) -> Vec<u64> {
    let mut ids: Vec<u64> = read(root, Table::Scenes)
        .iter()
        .flat_map(|b| b.column_by_name("scene_id").unwrap().as_primitive::<UInt64Type>().values().to_vec())
        .collect();
    ids.sort();
    ids
}

#[test]
fn committed_rows_equal_the_reference_scores() {
    let root = temp_dir("rows");
    let msgs = messages(12);
    // Batches of 5, 5 and 2 scenes: the builder is refilled after each (with the previous
    // batch's capacity), and every batch's rows must still match.
    let mut cfg = DatasetConfig::new(&root);
    cfg.batch_scenes = 5;
    let (mut ds, rec) = Dataset::open(cfg).unwrap();
    assert_eq!(rec.commits, 0);
    assert!(add_all(&mut ds, &msgs).iter().all(|a| *a == Added::Accepted));
    ds.commit_all().unwrap();
    assert_eq!(scene_ids(&root), (0..12).collect::<Vec<_>>());
    // Files live in hive partitions.
    let f = &parquet_files_under(&root.join("regions"))[0];
    let rel = f.strip_prefix(&root).unwrap().to_string_lossy().into_owned();
    assert!(rel.starts_with("regions/model=sim-v1/date=2020-09-13/part-"), "{rel}");
    // Region rows against the scalar reference scorer.
    let regions = read(&root, Table::Regions);
    let mut by_scene: BTreeMap<u64, Vec<(f32, f32, u32)>> = BTreeMap::new();
    for b in &regions {
        let s = b.column_by_name("scene_id").unwrap().as_primitive::<UInt64Type>();
        let de = b.column_by_name("det_entropy").unwrap().as_primitive::<Float32Type>();
        let pe = b.column_by_name("pred_entropy").unwrap().as_primitive::<Float32Type>();
        let ea = b.column_by_name("est_actors").unwrap().as_primitive::<UInt32Type>();
        for i in 0..b.num_rows() {
            by_scene.entry(s.value(i)).or_default().push((de.value(i), pe.value(i), ea.value(i)));
        }
    }
    for m in &msgs {
        let v = decode(&m.header, m.payload()).unwrap();
        let r = reference::score(&v, GridShape::PAPER, &CostModel::PAPER);
        let rows = &by_scene[&v.header.scene_id];
        assert_eq!(rows.len(), 400);
        for (i, (de, pe, ea)) in rows.iter().enumerate() {
            let det: f64 = (0..3).map(|c| r.det_entropy_by_class[c][i]).sum();
            assert!((*de as f64 - det).abs() < 1e-3 + 1e-4 * det, "det entropy region {i}");
            assert!((*pe as f64 - r.pred_entropy[i]).abs() < 1e-4);
            assert_eq!(*ea, r.est_actors[i]);
        }
    }
    let dets: usize = read(&root, Table::Detections).iter().map(|b| b.num_rows()).sum();
    let expect: usize = msgs.iter().map(|m| m.header.num_detections as usize).sum();
    assert_eq!(dets, expect);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn duplicates_are_dropped_within_a_run_and_across_reopening() {
    let root = temp_dir("dups");
    let msgs = messages(6);
    let (mut ds, _) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    add_all(&mut ds, &msgs[..4]);
    assert_eq!(add_all(&mut ds, &msgs[2..4]), vec![Added::Duplicate; 2]); // pending duplicates
    ds.commit_all().unwrap();
    drop(ds);
    let (mut ds, rec) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    assert_eq!((rec.commits, rec.scenes), (1, 4));
    let added = add_all(&mut ds, &msgs);
    assert_eq!(added, [vec![Added::Duplicate; 4], vec![Added::Accepted; 2]].concat());
    ds.commit_all().unwrap();
    assert_eq!(scene_ids(&root), (0..6).collect::<Vec<_>>());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn files_roll_by_scene_count_and_by_age() {
    let root = temp_dir("roll");
    let mut cfg = DatasetConfig::new(&root);
    cfg.roll_scenes = 5;
    cfg.roll_age = Duration::from_secs(3600);
    let (mut ds, _) = Dataset::open(cfg).unwrap();
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let now = Instant::now();
    let mut sizes = Vec::new();
    for m in messages(12) {
        let v = decode(&m.header, m.payload()).unwrap();
        ds.add(&v, &scorer.score(&v).unwrap(), now).unwrap();
        sizes.extend(ds.commit_due(now).unwrap().iter().map(|c| c.scenes));
    }
    assert_eq!((sizes, ds.pending_scenes()), (vec![5, 5], 2));
    assert!(ds.commit_due(now + Duration::from_secs(60)).unwrap().is_empty(), "not old enough yet");
    let aged: Vec<u64> =
        ds.commit_due(now + Duration::from_secs(3600)).unwrap().iter().map(|c| c.scenes).collect();
    assert_eq!(aged, vec![2], "age rolls the rest");
    assert_eq!(parquet_files_under(&root.join("regions")).len(), 3);
    std::fs::remove_dir_all(&root).unwrap();
}

/// The three crash states of a commit: before the record (temps only), after the record but
/// before the renames, and a torn record.
#[test]
fn every_crash_state_recovers_to_complete_committed_files() {
    let root = temp_dir("crash");
    let msgs = messages(3);
    let (mut ds, _) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    add_all(&mut ds, &msgs[..1]);
    ds.commit_all().unwrap();
    drop(ds);
    // State 1: staged files with no record (the crash came before the commit point).
    let dir = root.join("scenes/model=sim-v1/date=2020-09-13");
    let stray = dir.join(".inprogress-c00000001.parquet.tmp");
    std::fs::write(&stray, b"PAR1 half a file").unwrap();
    // State 3: a torn record after it.
    let mut log = std::fs::read_to_string(log_path(&root)).unwrap();
    log.push_str("{\"commit\":1,\"files\":[");
    std::fs::write(log_path(&root), &log).unwrap();
    let (ds, rec) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    assert!(rec.torn_record);
    assert_eq!((rec.commits, rec.removed_in_progress), (1, 1));
    assert!(!stray.exists());
    drop(ds);
    // State 2: a record whose files were not yet renamed: they are rolled forward.
    let temp = "scenes/model=sim-v1/date=2020-09-13/.inprogress-c00000001.parquet.tmp";
    let dest = "scenes/model=sim-v1/date=2020-09-13/part-00000001.parquet";
    let src = parquet_files_under(&root.join("scenes"))[0].clone();
    std::fs::copy(&src, root.join(temp)).unwrap();
    // A record as written before content hashes (no `content`): still read.
    let record = CommitRecord::new(
        1,
        vec![FileRecord { table: "scenes".into(), temp: temp.into(), dest: dest.into(), rows: 1 }],
        BTreeMap::from([("sim-v1".to_owned(), vec![99])]),
        BTreeMap::new(),
    );
    let mut log = std::fs::read_to_string(log_path(&root)).unwrap();
    log.push_str(&serde_json::to_string(&record).unwrap());
    log.push('\n');
    std::fs::write(log_path(&root), &log).unwrap();
    let (ds, rec) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    assert_eq!((rec.commits, rec.rolled_forward), (2, 1));
    assert_eq!(ds.content(99, "sim-v1"), Some(Content::default()), "remembered without a hash");
    assert!(root.join(dest).exists() && !root.join(temp).exists());
    assert!(ds.contains(99, "sim-v1"));
    // Every visible file opens.
    for table in [Table::Scenes, Table::Regions, Table::Detections] {
        assert!(!read(&root, table).is_empty());
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_damaged_log_is_an_error_not_a_guess() {
    let root = temp_dir("damaged");
    let (mut ds, _) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    add_all(&mut ds, &messages(1));
    ds.commit_all().unwrap();
    drop(ds);
    let log = std::fs::read_to_string(log_path(&root)).unwrap();
    std::fs::write(log_path(&root), format!("garbage\n{log}")).unwrap();
    let err = Dataset::open(DatasetConfig::new(&root)).unwrap_err();
    assert!(err.to_string().contains("damaged at line 1"), "{err}");
    std::fs::remove_dir_all(&root).unwrap();
}

/// Two model versions (two partitions) open at once, batches encoded as they fill, the
/// partition opened second committed first: commits stay numbered 0, 1, … in the log, file
/// names never repeat (also after reopening), and every row is there once.
#[test]
fn interleaved_partitions_stream_batches_and_commit_in_any_order() {
    let root = temp_dir("interleaved");
    let mut cfg = DatasetConfig::new(&root);
    (cfg.roll_scenes, cfg.batch_scenes, cfg.roll_age) = (4, 2, Duration::from_secs(3600));
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let msgs = messages(10);
    let mut add = |ds: &mut Dataset, i: usize, model: &str| add_as(ds, &mut scorer, &msgs[i], model);
    let in_progress = |root: &Path| {
        files_under(root).iter().filter(|p| p.to_string_lossy().contains(".inprogress-")).count()
    };
    let (mut ds, _) = Dataset::open(cfg.clone()).unwrap();
    for i in 0..3 {
        assert_eq!(add(&mut ds, i, "a"), (Added::Accepted, vec![]));
    }
    assert_eq!(in_progress(&root), 3, "a's first batch of 2 is encoded into its open files");
    for i in 0..3 {
        assert_eq!(add(&mut ds, i, "b").0, Added::Accepted, "another model version is another row");
    }
    assert_eq!(in_progress(&root), 6);
    let (added, committed) = add(&mut ds, 3, "b");
    assert_eq!(added, Added::Accepted);
    assert_eq!(committed, vec![0]);
    assert_eq!(in_progress(&root), 3, "b (files no. 1) is commit 0; a is still open");
    let committed = ds.commit_all().unwrap();
    assert_eq!(committed.iter().map(|c| (c.commit, c.scenes)).collect::<Vec<_>>(), vec![(1, 3)]);
    assert_eq!(in_progress(&root), 0);
    drop(ds);
    let (mut ds, rec) = Dataset::open(cfg).unwrap();
    assert_eq!((rec.commits, rec.scenes, rec.rolled_forward), (2, 7, 0));
    assert_eq!(add(&mut ds, 0, "a").0, Added::Duplicate, "committed before the reopening");
    assert_eq!(add(&mut ds, 5, "b").0, Added::Accepted);
    ds.commit_all().unwrap();
    let names: Vec<String> = parquet_files_under(&root.join("scenes"))
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let mut unique = names.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique, ["part-00000000.parquet", "part-00000001.parquet", "part-00000002.parquet"]);
    assert_eq!(names.len(), 3, "no file name repeats: {names:?}");
    assert_eq!(read(&root, Table::Scenes).iter().map(|b| b.num_rows()).sum::<usize>(), 8);
    let mut want: Vec<u64> = [0, 1, 2, 0, 1, 2, 3, 5].iter().map(|&i| msgs[i].header.scene_id).collect();
    want.sort();
    assert_eq!(scene_ids(&root), want);
    std::fs::remove_dir_all(&root).unwrap();
}

/// A crash with a partition open: the file numbers it took are not reused for names the
/// log already holds (commit 0 holds file no. 1 here; the next commit must not write
/// `part-00000001` again).
#[test]
fn file_numbers_after_a_crash_never_collide_with_committed_names() {
    let root = temp_dir("numbers");
    let mut cfg = DatasetConfig::new(&root);
    (cfg.roll_scenes, cfg.batch_scenes, cfg.roll_age) = (2, 1, Duration::from_secs(3600));
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let msgs = messages(4);
    let mut add = |ds: &mut Dataset, i: usize, model: &str| add_as(ds, &mut scorer, &msgs[i], model).1;
    let (mut ds, _) = Dataset::open(cfg.clone()).unwrap();
    add(&mut ds, 0, "a"); // opens files no. 0
    add(&mut ds, 0, "b"); // opens files no. 1
    assert_eq!(add(&mut ds, 1, "b").len(), 1, "b is committed: commit 0 = files no. 1");
    ds.crash(); // "a" never committed, its in-progress files left behind
    let (mut ds, rec) = Dataset::open(cfg).unwrap();
    assert_eq!((rec.commits, rec.removed_in_progress), (1, 3));
    add(&mut ds, 2, "b");
    add(&mut ds, 3, "b");
    let names: Vec<String> = parquet_files_under(&root.join("scenes"))
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["part-00000001.parquet", "part-00000002.parquet"]);
    assert_eq!(scene_ids(&root).len(), 4);
    std::fs::remove_dir_all(&root).unwrap();
}

/// Scores message `m` as model version `model`, adds it, and commits what is due.
fn add_as(ds: &mut Dataset, scorer: &mut Scorer, m: &OwnedMessage, model: &str) -> (Added, Vec<u64>) {
    let mut v = decode(&m.header, m.payload()).unwrap();
    v.model_version = model;
    let s = scorer.score(&v).unwrap();
    let added = ds.add(&v, &s, Instant::now()).unwrap();
    (added, ds.commit_due(Instant::now()).unwrap().iter().map(|c| c.commit).collect())
}

/// Scenes spread over many partitions (one model version each here) never pile up beyond
/// `max_pending_scenes`: the oldest partitions are committed early, and nothing is lost.
#[test]
fn pending_scenes_are_bounded_across_partitions() {
    let root = temp_dir("bounded");
    let mut cfg = DatasetConfig::new(&root);
    (cfg.roll_scenes, cfg.roll_age, cfg.max_pending_scenes, cfg.batch_scenes) =
        (1000, Duration::from_secs(3600), 3, 2);
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let msgs = messages(8);
    let (mut ds, _) = Dataset::open(cfg).unwrap();
    let mut committed = Vec::new();
    for (i, m) in msgs.iter().enumerate() {
        let model = format!("m{}", i % 4);
        committed.extend(add_as(&mut ds, &mut scorer, m, &model).1);
        assert!(ds.pending_scenes() <= 3, "{} pending after scene {i}", ds.pending_scenes());
    }
    assert!(!committed.is_empty(), "the bound forced commits before any partition was due");
    ds.commit_all().unwrap();
    assert_eq!(scene_ids(&root).len(), 8, "every scene committed once");
    std::fs::remove_dir_all(&root).unwrap();
}

/// The first io::Error in an error's chain.
fn io_cause<'a>(e: &'a (dyn std::error::Error + 'static)) -> Option<&'a std::io::Error> {
    let mut cur = Some(e);
    while let Some(err) = cur {
        if let Some(io) = err.downcast_ref::<std::io::Error>() {
            return Some(io);
        }
        cur = err.source();
    }
    None
}

/// A full disk (the regions file is `/dev/full`, where every write fails with `ENOSPC`):
/// the commit waits for space instead of failing; once the process gives up waiting
/// (shutdown), it fails with the full disk as its cause, and nothing partial is visible —
/// no published file, no commit record — so a restart accepts the scenes again.
#[test]
fn issue_5_a_full_disk_is_waited_for_and_nothing_partial_is_committed() {
    if !Path::new("/dev/full").exists() {
        panic!("this test needs /dev/full (Linux)");
    }
    let root = temp_dir("disk-full");
    let msgs = messages(3);
    let (mut ds, _) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    // After `open` (which removes in-progress leftovers): the in-progress name the commit
    // log gives file 0 of the regions table.
    let dir = root.join("regions/model=sim-v1/date=2020-09-13");
    std::fs::create_dir_all(&dir).unwrap();
    let temp = dir.join(".inprogress-c00000000.parquet.tmp");
    std::os::unix::fs::symlink("/dev/full", &temp).unwrap();
    assert!(add_all(&mut ds, &msgs).iter().all(|a| *a == Added::Accepted));
    let committing = std::thread::spawn(move || ds.commit_all().map(|_| ()));
    let deadline = Instant::now() + Duration::from_secs(60);
    while !tessera_store::space::waiting_for_space() {
        assert!(Instant::now() < deadline, "the commit never started waiting for space");
        if committing.is_finished() {
            panic!(
                "the commit ended instead of waiting for space: {:?} {:?}",
                committing.join().unwrap(),
                files_under(&root)
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(100));
    assert!(!committing.is_finished(), "still waiting");
    tessera_store::space::give_up_waiting();
    let err = committing.join().unwrap().expect_err("a disk that stays full fails the commit");
    let io = io_cause(&err).unwrap_or_else(|| panic!("no I/O cause in {err}"));
    assert_eq!(io.kind(), std::io::ErrorKind::StorageFull, "{err}");
    assert!(parquet_files_under(&root).is_empty(), "nothing published");
    let (ds, rec) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    assert_eq!((rec.commits, ds.committed_scenes()), (0, 0), "no commit recorded");
    assert!(files_under(&root.join("regions")).is_empty(), "in-progress files removed");
    std::fs::remove_dir_all(&root).unwrap();
}

/// Issue 15, item 3: a copy of a committed (scene, model version) whose content differs is
/// a conflict naming the worker whose copy was accepted — also after a restart, since the
/// commit log holds the content hash — while an identical copy is a duplicate.
#[test]
fn issue_15_3_a_copy_with_other_content_conflicts_also_after_a_restart() {
    let root = temp_dir("conflict");
    let msgs = messages(2);
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let mut add = |ds: &mut Dataset, m: &OwnedMessage| {
        let v = decode(&m.header, m.payload()).unwrap();
        let s = scorer.score(&v).unwrap();
        ds.add(&v, &s, Instant::now()).unwrap()
    };
    let from = |m: &OwnedMessage, worker: u32| {
        let mut m = m.clone();
        m.header.worker_id = worker;
        m.header.sequence = 40 + worker as u64;
        m
    };
    let mut rogue = from(&msgs[0], 2);
    let first_anchor = rogue.header.anchors_offset as usize;
    rogue.payload_mut()[first_anchor..first_anchor + 4].copy_from_slice(&0.125f32.to_le_bytes());
    let (mut ds, _) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    assert_eq!(add(&mut ds, &from(&msgs[0], 1)), Added::Accepted);
    let first = ds.content(msgs[0].header.scene_id, "sim-v1").unwrap();
    assert_eq!(first.worker, 1);
    assert_eq!(add(&mut ds, &rogue), Added::Conflict { first }, "pending: other content conflicts");
    ds.commit_all().unwrap();
    drop(ds);
    let (mut ds, _) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    assert_eq!(add(&mut ds, &rogue), Added::Conflict { first }, "committed, after a restart");
    assert_eq!(add(&mut ds, &from(&msgs[0], 3)), Added::Duplicate, "the same content from another worker");
    assert_eq!(add(&mut ds, &from(&msgs[1], 2)), Added::Accepted);
    ds.commit_all().unwrap();
    assert_eq!(scene_ids(&root).len(), 2, "the rogue copy was never written");
    std::fs::remove_dir_all(&root).unwrap();
}

/// Issue 15, item 12: a second aggregator on one dataset is refused, naming the holder's
/// PID and the directory (two used to start, and one died at its first commit losing its
/// accepted scenes); the lock goes with the first.
#[test]
fn issue_15_12_a_second_holder_of_a_dataset_is_refused_naming_the_pid() {
    let root = temp_dir("lock");
    let (first, _) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    let lock = std::fs::read_to_string(root.join(LOCK_FILE)).unwrap();
    assert_eq!(lock.trim(), std::process::id().to_string(), "the lock file holds the PID");
    let err = Dataset::open(DatasetConfig::new(&root)).unwrap_err();
    match &err {
        DatasetError::Locked { root: r, pid } => {
            assert_eq!((r, *pid), (&root, Some(std::process::id())));
        }
        other => panic!("{other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains(&format!("PID {}", std::process::id())) && text.contains(&*root.to_string_lossy()),
        "{text}"
    );
    assert!(
        matches!(Dataset::repair(&root), Err(DatasetError::Locked { .. })),
        "a repair waits its turn too"
    );
    drop(first);
    let (_second, _) = Dataset::open(DatasetConfig::new(&root)).unwrap();
    std::fs::remove_dir_all(&root).unwrap();
}

/// Issue 15, item 12: a committed file deleted by hand makes opening fail naming the file
/// and its commit (it used to be "renaming into place … No such file or directory"); the
/// repair forgets that commit — removing its other files — and reports it; the dataset then
/// opens without those scenes, and sending them again commits them, once.
#[test]
fn issue_15_12_a_missing_committed_file_is_named_and_repair_forgets_its_commit() {
    let root = temp_dir("missing");
    let msgs = messages(5);
    let mut cfg = DatasetConfig::new(&root);
    cfg.roll_scenes = 3;
    let (mut ds, _) = Dataset::open(cfg.clone()).unwrap();
    add_all(&mut ds, &msgs[..3]);
    ds.commit_due(Instant::now()).unwrap(); // commit 0: scenes 0..3
    add_all(&mut ds, &msgs[3..]);
    ds.commit_all().unwrap(); // commit 1: scenes 3..5
    drop(ds);
    let files = parquet_files_under(&root.join("detections"));
    let deleted = files.iter().find(|f| f.ends_with("part-00000000.parquet")).unwrap();
    std::fs::remove_file(deleted).unwrap();
    let rel = deleted.strip_prefix(&root).unwrap().to_string_lossy().into_owned();
    let err = Dataset::open(cfg.clone()).unwrap_err();
    match &err {
        DatasetError::MissingFile { commit, file, .. } => {
            assert_eq!((*commit, file.as_str()), (0, rel.as_str()))
        }
        other => panic!("{other:?}"),
    }
    let text = err.to_string();
    assert!(text.contains(&rel) && text.contains("commit 0") && text.contains("--repair"), "{text}");
    let repaired = Dataset::repair(&root).unwrap();
    assert_eq!(repaired.commits, 2);
    assert_eq!(repaired.forgotten.len(), 1);
    let (commit, forgotten) = &repaired.forgotten[0];
    assert_eq!((*commit, forgotten.scenes, forgotten.missing.clone()), (0, 3, vec![rel.clone()]));
    assert_eq!(forgotten.removed.len(), 2, "the scenes and regions files of commit 0: {forgotten:?}");
    assert_eq!(Dataset::repair(&root).unwrap().forgotten, vec![], "a second repair finds nothing");
    let (mut ds, rec) = Dataset::open(cfg).unwrap();
    assert_eq!((rec.commits, rec.scenes), (2, 2));
    assert_eq!(scene_ids(&root), vec![msgs[3].header.scene_id, msgs[4].header.scene_id]);
    assert!(!ds.contains(msgs[0].header.scene_id, "sim-v1"), "commit 0's scenes are forgotten");
    assert_eq!(add_all(&mut ds, &msgs), [vec![Added::Accepted; 3], vec![Added::Duplicate; 2]].concat());
    ds.commit_all().unwrap();
    assert_eq!(scene_ids(&root), msgs.iter().map(|m| m.header.scene_id).collect::<Vec<_>>());
    let dets: usize = read(&root, Table::Detections).iter().map(|b| b.num_rows()).sum();
    assert_eq!(
        dets,
        msgs.iter().map(|m| m.header.num_detections as usize).sum::<usize>(),
        "every detection once"
    );
    std::fs::remove_dir_all(&root).unwrap();
}
