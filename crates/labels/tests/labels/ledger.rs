//! The ledger: readable by the selector, atomic across crashes, idempotent.

use std::collections::BTreeSet;
use std::process::Command;

use tessera_core::geometry::GridShape;
use tessera_core::{CostModel, Extent};
use tessera_labels::ledger_entries;
use tessera_labels::{GroundTruth, LedgerDir, LedgerError, Recorded, Request, from_answer, oracle_answer};
use tessera_schema::Table;
use tessera_select::Ledger;
use tessera_store::tables::ledger_batch;
use tessera_store::{IN_PROGRESS_PREFIX, ParquetFile, WriteOptions};

use crate::common::{TempDir, random_actors, request, rid, snapshot};

fn truth() -> GroundTruth {
    let e = Extent::default();
    GroundTruth::from_rows((1..=3).flat_map(|s| random_actors(11, s, e, 600)))
}

fn first_request() -> Request {
    request(
        "b1",
        1,
        GridShape::PAPER,
        Extent::default(),
        &[(1, vec![rid(10, 10), rid(10, 11), rid(3, 4)]), (2, vec![rid(0, 0)])],
    )
}

fn ingest(ledger: &LedgerDir, req: &Request, at: i64) -> Result<Recorded, LedgerError> {
    let returned = from_answer(&oracle_answer(req, &truth()).unwrap(), req, &Default::default()).unwrap();
    ledger.ingest(req, &returned, &CostModel::PAPER, at)
}

#[test]
fn the_selectors_ledger_reader_accepts_what_we_write() {
    let d = TempDir::new("reader");
    let (ledger, _) = LedgerDir::open(d.path()).unwrap();
    let Recorded::Appended { cost, .. } = ingest(&ledger, &first_request(), 1).unwrap() else { panic!() };
    let theirs = Ledger::read(d.path()).unwrap();
    let got: BTreeSet<(u64, u16, u16)> =
        theirs.rows().map(|(_, _, r)| (r.scene_id, r.region.row, r.region.col)).collect();
    assert_eq!(got, [(1, 10, 10), (1, 10, 11), (1, 3, 4), (2, 0, 0)].into());
    assert!(theirs.rows().all(|(_, _, r)| r.grid == GridShape::PAPER));
    let state = ledger.read().unwrap();
    assert_eq!(state.entries.len(), 4);
    let spend = state.spend();
    assert!((spend[&1].true_cost - cost.total).abs() < 1e-9);
    assert_eq!(spend[&1].estimated, 4.0);
    assert_eq!(state.labeled_actors().len() as u64, cost.returned_actors);
}

#[test]
fn ingesting_the_same_batch_twice_changes_nothing() {
    let d = TempDir::new("twice");
    let (ledger, _) = LedgerDir::open(d.path()).unwrap();
    assert!(matches!(ingest(&ledger, &first_request(), 1).unwrap(), Recorded::Appended { .. }));
    let before = snapshot(d.path());
    // A later clock: recorded_at is not part of the comparison.
    assert!(matches!(ingest(&ledger, &first_request(), 99).unwrap(), Recorded::AlreadyIngested { .. }));
    assert_eq!(snapshot(d.path()), before, "byte-identical ledger directory");
    // The same batch id with other regions, or other labels, is a conflict.
    let other = request("b1", 1, GridShape::PAPER, Extent::default(), &[(1, vec![rid(10, 10)])]);
    assert!(matches!(ingest(&ledger, &other, 2), Err(LedgerError::Conflict { .. })));
    let req = first_request();
    let mut returned =
        from_answer(&oracle_answer(&req, &truth()).unwrap(), &req, &Default::default()).unwrap();
    assert!(returned.rows.len() > 2, "the fixture returns labels");
    returned.rows.pop();
    assert!(matches!(
        ledger.ingest(&req, &returned, &CostModel::PAPER, 3),
        Err(LedgerError::Conflict { .. })
    ));
    assert_eq!(snapshot(d.path()), before);
}

#[test]
fn a_region_is_never_recorded_twice() {
    let d = TempDir::new("relabel");
    let (ledger, _) = LedgerDir::open(d.path()).unwrap();
    ingest(&ledger, &first_request(), 1).unwrap();
    let again = request("b2", 2, GridShape::PAPER, Extent::default(), &[(2, vec![rid(0, 1), rid(0, 0)])]);
    let err = ingest(&ledger, &again, 2).unwrap_err();
    assert!(matches!(&err, LedgerError::AlreadyLabeled { scene_id: 2, by, .. } if by == "b1"), "{err:?}");
}

const CRASH_ENV: &str = "TESSERA_LABELS_CRASH_DIR";

/// Not a test on its own: when spawned by `a_crash_mid_ingest_leaves_the_ledger_consistent`
/// it starts writing batch b2's ledger file and aborts before committing.
#[test]
fn crash_child_aborts_mid_write() {
    let Ok(dir) = std::env::var(CRASH_ENV) else { return };
    let (ledger, _) = LedgerDir::open(&dir).unwrap();
    let req = request("b2", 2, GridShape::PAPER, Extent::default(), &[(3, vec![rid(5, 5)])]);
    let mut f =
        ParquetFile::create(Table::Ledger, ledger.ledger_path("b2"), WriteOptions::default()).unwrap();
    f.write(&ledger_batch(&ledger_entries(&req, None, 5)).unwrap()).unwrap();
    std::process::abort();
}

#[test]
fn a_crash_mid_ingest_leaves_the_ledger_consistent() {
    let d = TempDir::new("crash");
    let (ledger, _) = LedgerDir::open(d.path()).unwrap();
    ingest(&ledger, &first_request(), 1).unwrap();
    let committed = snapshot(d.path());

    // 1. A writer killed mid-file (a child process that aborts before commit).
    let status = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "ledger::crash_child_aborts_mid_write", "--nocapture", "--test-threads=1"])
        .env(CRASH_ENV, d.path())
        .status()
        .unwrap();
    assert!(!status.success(), "the child must have crashed");
    let names: Vec<String> = std::fs::read_dir(d.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().any(|n| n.starts_with(IN_PROGRESS_PREFIX)), "{names:?}");
    assert!(!ledger.ledger_path("b2").exists());
    // Readers see only the committed batch, before and after cleaning.
    assert_eq!(Ledger::read(d.path()).unwrap().len(), 4);
    assert_eq!(ledger.read().unwrap().entries.len(), 4);

    // 2. A crash between the labels file and the ledger file (the commit point).
    let b3 = request("b3", 2, GridShape::PAPER, Extent::default(), &[(3, vec![rid(6, 6)])]);
    let returned = from_answer(&oracle_answer(&b3, &truth()).unwrap(), &b3, &Default::default()).unwrap();
    let mut lb = tessera_store::LabelsBuilder::new(Default::default());
    returned.rows.iter().for_each(|r| lb.push(r));
    let mut f =
        ParquetFile::create(Table::Labels, ledger.labels_path("b3"), WriteOptions::default()).unwrap();
    f.write(&lb.finish().unwrap()).unwrap();
    f.commit().unwrap();
    assert_eq!(
        ledger.read().unwrap().labels.len(),
        snapshot_labels(&committed),
        "orphan labels are not read"
    );

    // Reopening removes both leftovers; the directory is exactly the committed one.
    let (ledger, removed) = LedgerDir::open(d.path()).unwrap();
    assert_eq!(removed, 2);
    assert_eq!(snapshot(d.path()), committed);
    // And the interrupted batches ingest normally afterwards.
    assert!(matches!(
        ledger.ingest(&b3, &returned, &CostModel::PAPER, 7).unwrap(),
        Recorded::Appended { .. }
    ));
    assert_eq!(Ledger::read(d.path()).unwrap().len(), 5);
}

fn snapshot_labels(files: &[(std::path::PathBuf, Vec<u8>)]) -> usize {
    let labels: Vec<_> = files.iter().filter(|(p, _)| p.to_string_lossy().contains("_labels")).collect();
    assert_eq!(labels.len(), 1);
    tessera_store::read_parquet(&labels[0].0).unwrap().iter().map(|b| b.num_rows()).sum()
}

#[test]
fn a_batch_file_reads_back_as_the_batch() {
    let d = TempDir::new("batchfile");
    let b = crate::common::batch(
        "b9",
        4,
        GridShape::PAPER,
        Extent::default(),
        &[(1, vec![rid(1, 2), rid(3, 4)]), (5, vec![rid(0, 0)])],
    );
    let path = d.path().join("b9.parquet");
    let mut f = ParquetFile::create(Table::Batches, &path, WriteOptions::default()).unwrap();
    for rb in b.to_record_batches().unwrap() {
        f.write(&rb).unwrap();
    }
    f.commit().unwrap();
    assert_eq!(tessera_store::tables::read_batch(&path).unwrap(), b);
}
