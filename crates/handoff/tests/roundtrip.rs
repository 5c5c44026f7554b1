//! Export → tool answer → import, pure: each format's answers come back as the actors drawn,
//! and what `tessera labels ingest` refuses is refused (no server here; the real tools are in
//! tests/integration/labeltools.rs).

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Value, json};
use tessera_core::geometry::GridShape;
use tessera_core::{Action, ClassVocabulary, Extent, Grid, RegionId, RotatedBox};
use tessera_handoff::{ImportError, cvat, label_studio, segments};
use tessera_labels::{IngestError, IngestOptions, Request, RequestedRegion, SceneRequest};

/// One scene, a 4 × 4 grid of 10 m cells over x 0..40, y 0..40, regions (1, 1) and (1, 2)
/// requested: x 10..30, y 10..20.
fn request() -> Request {
    let shape = GridShape::new(4, 4).unwrap();
    let grid = Grid::new(Extent::new(0.0, 40.0, 0.0, 40.0).unwrap(), shape);
    let regions = [(1, 1, 5), (1, 2, 6)]
        .map(|(row, col, index)| RequestedRegion { region: RegionId { row, col }, index, est_cost: 1.0 })
        .to_vec();
    Request {
        batch_id: "b1".into(),
        iteration: 1,
        strategy: "fine".into(),
        model_version: "m".into(),
        shape,
        scenes: vec![SceneRequest { scene_id: 7, log_id: 0, scene_key: Some("k7".into()), grid, regions }],
    }
}

/// Actors: track 1 straddles both regions (x 20), track 2 inside (1, 1), track 3 far away.
fn actor(track: u64) -> (&'static str, RotatedBox) {
    match track {
        1 => ("vehicle", RotatedBox::new(20.0, 15.0, 4.5, 1.9, 0.4).unwrap()),
        2 => ("pedestrian", RotatedBox::new(12.5, 17.25, 0.8, 0.7, -2.0).unwrap()),
        _ => ("cyclist", RotatedBox::new(35.0, 35.0, 1.8, 0.6, 1.0).unwrap()),
    }
}

fn ls_export(tracks: &[u64]) -> Value {
    let req = request();
    let scene = &req.scenes[0];
    let results: Vec<Value> = tracks
        .iter()
        .flat_map(|&t| {
            let (c, b) = actor(t);
            label_studio::actor_results(scene, t, c, &b, (t == 1).then_some(Action::Left))
        })
        .collect();
    json!([{"id": 1, "data": {"scene_id": 7, "batch_id": "b1"},
            "annotations": [{"id": 9, "result": results, "was_cancelled": false}]}])
}

fn import_ls(v: &Value) -> Result<tessera_labels::Returned, ImportError> {
    label_studio::import(Path::new("x.json"), &v.to_string(), &request(), &IngestOptions::default())
}

#[test]
fn label_studio_answers_come_back_through_every_region_they_touch() {
    let r = import_ls(&ls_export(&[1, 2])).unwrap();
    let got: Vec<(RegionId, u64)> = r.rows.iter().map(|r| (r.region.unwrap(), r.track_id)).collect();
    let (a, b) = (RegionId { row: 1, col: 1 }, RegionId { row: 1, col: 2 });
    assert_eq!(got, vec![(a, 1), (a, 2), (b, 1)]);
    for row in &r.rows {
        let (c, want) = actor(row.track_id);
        assert_eq!(ClassVocabulary::DEFAULT.name(row.class), c);
        assert_eq!(row.action, (row.track_id == 1).then_some(Action::Left), "the action choice comes back");
        let g = row.bbox;
        assert!((g.x() - want.x()).abs() < 1e-4 && (g.y() - want.y()).abs() < 1e-4, "{g:?} vs {want:?}");
        assert!((g.heading() - want.heading()).abs() < 1e-5, "{g:?} vs {want:?}");
    }
    assert!(r.empty_regions.is_empty());
}

#[test]
fn a_submitted_task_declares_its_untouched_regions_empty() {
    let r = import_ls(&ls_export(&[2])).unwrap();
    assert_eq!(r.empty_regions.into_iter().collect::<Vec<_>>(), vec![(7, RegionId { row: 1, col: 2 })]);
}

#[test]
fn label_studio_refusals_are_the_ingest_refusals() {
    let e = import_ls(&ls_export(&[1, 3])).unwrap_err();
    assert!(matches!(e, ImportError::Ingest(IngestError::OutsideRegion { track_id: 3, .. })), "{e}");
    let mut unanswered = ls_export(&[1]);
    unanswered[0]["annotations"][0]["was_cancelled"] = json!(true);
    let e = import_ls(&unanswered).unwrap_err();
    assert!(matches!(e, ImportError::Ingest(IngestError::Unanswered { open: 2, .. })), "{e}");
    let mut twice = ls_export(&[1]);
    let a = twice[0]["annotations"][0].clone();
    twice[0]["annotations"].as_array_mut().unwrap().push(a);
    assert!(matches!(import_ls(&twice).unwrap_err(), ImportError::SeveralAnswers { count: 2, .. }));
    let mut truck = ls_export(&[1]);
    truck[0]["annotations"][0]["result"][0]["value"]["rectanglelabels"] = json!(["truck"]);
    assert!(matches!(import_ls(&truck).unwrap_err(), ImportError::UnknownLabel { .. }));
    let mut walking = ls_export(&[1]);
    walking[0]["annotations"][0]["result"][1]["value"]["choices"] = json!(["walking"]);
    assert!(matches!(import_ls(&walking).unwrap_err(), ImportError::UnknownLabel { .. }));
    let mut other = ls_export(&[1]);
    other[0]["data"]["batch_id"] = json!("b2");
    assert!(matches!(import_ls(&other).unwrap_err(), ImportError::Ingest(IngestError::WrongBatch { .. })));
    let mut elsewhere = ls_export(&[1]);
    elsewhere[0]["data"]["scene_id"] = json!(8);
    assert!(matches!(import_ls(&elsewhere).unwrap_err(), ImportError::SceneNotInBatch { scene_id: 8, .. }));
}

#[test]
fn the_exports_carry_the_request() {
    let req = request();
    let none = BTreeMap::new();
    let ls = label_studio::export(&req, &none, None, &ClassVocabulary::DEFAULT);
    let tasks: Value =
        serde_json::from_slice(&ls.iter().find(|f| f.path == "tasks.json").unwrap().bytes).unwrap();
    assert_eq!(tasks[0]["data"]["scene_key"], "k7");
    assert_eq!(tasks[0]["data"]["regions"].as_array().unwrap().len(), 2);
    let dm: Value =
        serde_json::from_slice(&cvat::export(&req, &none, &ClassVocabulary::DEFAULT)[0].bytes).unwrap();
    let anns = dm["items"][0]["annotations"].as_array().unwrap();
    // Unrequested: rows 0, 2, 3 whole (one run each), row 1 cols 0 and 3: 5 ignore cuboids
    // over 14 cells of 100 m².
    assert_eq!(anns.len(), 5);
    let area: f64 =
        anns.iter().map(|a| a["scale"][0].as_f64().unwrap() * a["scale"][1].as_f64().unwrap()).sum();
    assert_eq!(area, 1400.0);
    let seg: Value =
        serde_json::from_slice(&segments::export(&req, &none, &ClassVocabulary::DEFAULT)[0].bytes).unwrap();
    let bounds: Vec<&Value> =
        seg["samples"].as_array().unwrap().iter().map(|s| &s["attributes"]["bounds"]).collect();
    let want = [
        json!({"min_x": 10.0, "max_x": 20.0, "min_y": 10.0, "max_y": 20.0}),
        json!({"min_x": 20.0, "max_x": 30.0, "min_y": 10.0, "max_y": 20.0}),
    ];
    assert_eq!(bounds, want.iter().collect::<Vec<_>>());
}
