//! The manifest: masks against an independent computation, the spec, and the Python reader.

use std::path::PathBuf;
use std::process::Command;

use tessera_core::geometry::GridShape;
use tessera_core::{CostModel, Extent};
use tessera_labels::{GroundTruth, LedgerDir, build_manifest, from_answer, oracle_answer};
use tessera_store::tables::write_manifest;

use crate::common::{TempDir, random_actors, request, rid};

fn ledger_with_two_batches(d: &TempDir) -> LedgerDir {
    let e = Extent::default();
    let truth = GroundTruth::from_rows((1..=2).flat_map(|s| random_actors(2, s, e, 50)));
    let (ledger, _) = LedgerDir::open(d.path().join("ledger")).unwrap();
    let b1 = request(
        "b1",
        1,
        GridShape::PAPER,
        e,
        &[(1, vec![rid(0, 0), rid(10, 10), rid(19, 3)]), (2, vec![rid(5, 5)])],
    );
    let b2 = request("b2", 2, GridShape::PAPER, e, &[(1, vec![rid(10, 11)])]);
    for req in [b1, b2] {
        let returned = from_answer(&oracle_answer(&req, &truth).unwrap(), &req, &Default::default()).unwrap();
        ledger.ingest(&req, &returned, &CostModel::PAPER, 1).unwrap();
    }
    ledger
}

#[test]
fn masks_match_region_bounds_and_anchor_centres() {
    let d = TempDir::new("manifest");
    let ledger = ledger_with_two_batches(&d);
    let state = ledger.read().unwrap();
    let rows = build_manifest(&state, |_| Some(Extent::default()), 200, 200).unwrap();
    assert_eq!(rows.len(), 2);
    let s1 = &rows[0];
    assert_eq!((s1.scene_id, s1.last_iteration, s1.labeled_regions()), (1, 2, 4));
    assert_eq!(s1.batch_ids, ["b1", "b2"]);
    let labeled = [(0usize, 0usize), (10, 10), (19, 3), (10, 11)];
    let mask = s1.anchor_mask();
    for r in 0..200usize {
        for c in 0..200usize {
            // Anchor centre (m) → region by 5 m cells, independently of Grid::anchor_cells.
            let (x, y) = (-50.0 + (c as f64 + 0.5) * 0.5, -50.0 + (r as f64 + 0.5) * 0.5);
            let cell = (((y + 50.0) / 5.0) as usize, ((x + 50.0) / 5.0) as usize);
            assert_eq!(mask[r * 200 + c], labeled.contains(&cell), "anchor ({r}, {c})");
        }
    }
    let tracks: std::collections::BTreeSet<u64> =
        state.labels.iter().filter(|l| l.scene_id == 1).map(|l| l.track_id).collect();
    assert_eq!(s1.track_ids, tracks.into_iter().collect::<Vec<_>>());
    let path = d.path().join("manifest.parquet");
    write_manifest(&path, &rows).unwrap();
    assert!(write_manifest(&path, &rows).is_err(), "never overwritten");
}

fn python() -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    std::env::var_os("TESSERA_PYTHON").map(PathBuf::from).unwrap_or_else(|| root.join(".venv/bin/python"))
}

#[test]
fn the_python_reader_expands_what_rust_wrote() {
    let py = python();
    assert!(
        py.exists(),
        "no Python at {} (set TESSERA_PYTHON or create .venv with python/requirements-test.txt)",
        py.display()
    );
    let d = TempDir::new("python");
    let ledger = ledger_with_two_batches(&d);
    let rows = build_manifest(&ledger.read().unwrap(), |_| Some(Extent::default()), 200, 100).unwrap();
    let path = d.path().join("manifest.parquet");
    write_manifest(&path, &rows).unwrap();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../python");
    let out = Command::new(&py)
        .args(["-m", "unittest", "-v", "tests.test_manifest"])
        .current_dir(&root)
        .env("TESSERA_MANIFEST", &path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "python reader tests failed:\n{text}");
    assert!(text.contains("test_rust_written_manifest") && !text.contains("skipped"), "{text}");
}

/// Issue 15, item 2: on an extent where anchor row (and column) 13's centre lies exactly on
/// the border of region rows 8 and 9 (30 anchors on 20 regions: centre fraction 27/60 = 9/20),
/// the anchor mask puts it in the higher region, like the scorer.
#[test]
fn issue_15_2_manifest_anchor_mask_puts_border_anchors_in_the_higher_region() {
    let d = TempDir::new("manifest-border");
    let e =
        Extent::new(-74.09874725341797, -26.3153133392334, -74.09874725341797, -26.3153133392334).unwrap();
    let truth = GroundTruth::from_rows(random_actors(3, 1, e, 40));
    let (ledger, _) = LedgerDir::open(d.path().join("ledger")).unwrap();
    let req = request("b1", 1, GridShape::PAPER, e, &[(1, vec![rid(9, 9)])]);
    let returned = from_answer(&oracle_answer(&req, &truth).unwrap(), &req, &Default::default()).unwrap();
    ledger.ingest(&req, &returned, &CostModel::PAPER, 1).unwrap();
    let rows = build_manifest(&ledger.read().unwrap(), |_| Some(e), 30, 30).unwrap();
    let mask = rows[0].anchor_mask();
    // Region 9 holds the anchors a with ⌊(2a + 1)·20 / 60⌋ = 9: a = 13 (on the border) and 14.
    for r in 0..30usize {
        for c in 0..30usize {
            let inside = (13..=14).contains(&r) && (13..=14).contains(&c);
            assert_eq!(mask[r * 30 + c], inside, "anchor ({r}, {c})");
        }
    }
}
