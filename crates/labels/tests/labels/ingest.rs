//! Bad returned labels are typed errors naming file, row/line and field.

use std::sync::Arc;

use arrow_array::{ArrayRef, RecordBatch};
use tessera_core::geometry::GridShape;
use tessera_core::{ClassId, Extent, RotatedBox};
use tessera_labels::{EMPTY_REGIONS_KEY, IngestError, IngestOptions, Location, Request, read_returned};
use tessera_schema::Table;
use tessera_store::{LabelRow, LabelsBuilder, ParquetFile, WriteOptions};

use crate::common::{TempDir, actor, request, rid};

/// For the tests of single rows: the request's other region counts as inspected and empty.
const LENIENT: IngestOptions =
    IngestOptions { region_margin_m: 0.5, unlisted_empty: true, ..IngestOptions::DEFAULT };

fn req() -> Request {
    request("b7", 1, GridShape::PAPER, Extent::default(), &[(3, vec![rid(10, 10), rid(10, 11)])])
}

const GOOD: &str = r#"{"scene_id": 3, "batch_id": "b7", "region_row": 10, "region_col": 10, "track_id": 1, "class": "pedestrian", "x": 2.0, "y": 2.0, "length": 0.8, "width": 0.7, "heading": 0.1, "action": "straight", "annotator": "team-b"}"#;

fn jsonl(dir: &TempDir, lines: &[&str]) -> std::path::PathBuf {
    let p = dir.path().join("returned.jsonl");
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
    p
}

#[test]
fn good_jsonl_is_read_with_names_or_codes_and_unknown_fields_reported() {
    let d = TempDir::new("good");
    let second = GOOD.replace(r#""track_id": 1"#, r#""track_id": 2"#).replace(r#""pedestrian""#, "2");
    let p = jsonl(&d, &[GOOD, "", &second]);
    let r = read_returned(&p, &req(), &LENIENT).unwrap();
    assert_eq!(r.rows.len(), 2);
    assert_eq!(r.rows[0].class, ClassId::from_index(1).unwrap());
    assert_eq!(r.rows[1].class, ClassId::from_index(2).unwrap());
    assert_eq!(r.ignored_fields.iter().collect::<Vec<_>>(), ["annotator"]);
}

#[test]
fn nan_in_jsonl_names_file_line_and_field() {
    let d = TempDir::new("nan");
    let p = jsonl(
        &d,
        &[GOOD, &GOOD.replace(r#""x": 2.0"#, r#""x": NaN"#).replace(r#""track_id": 1"#, r#""track_id": 2"#)],
    );
    let err = read_returned(&p, &req(), &LENIENT).unwrap_err();
    match &err {
        IngestError::NotFinite { path, at: Location::Line(2), field: "x", .. } => assert_eq!(path, &p),
        other => panic!("unexpected {other:?}"),
    }
    let text = err.to_string();
    assert!(text.contains("returned.jsonl") && text.contains("line 2") && text.contains("x"), "{text}");
    let p = jsonl(&d, &[&GOOD.replace(r#""action": "straight""#, r#""speed": "Infinity""#)]);
    assert!(matches!(
        read_returned(&p, &req(), &LENIENT),
        Err(IngestError::NotFinite { field: "speed", .. })
    ));
}

#[test]
fn unknown_class_and_unrequested_region_and_wrong_batch_are_refused() {
    let d = TempDir::new("bad");
    let p = jsonl(&d, &[&GOOD.replace("pedestrian", "unicycle")]);
    assert!(matches!(
        read_returned(&p, &req(), &LENIENT),
        Err(IngestError::UnknownCode { at: Location::Line(1), field: "class", .. })
    ));
    let p = jsonl(&d, &[&GOOD.replace(r#""class": "pedestrian""#, r#""class": 3"#)]);
    assert!(matches!(
        read_returned(&p, &req(), &LENIENT),
        Err(IngestError::UnknownCode { field: "class", .. })
    ));
    let p = jsonl(&d, &[GOOD, &GOOD.replace(r#""region_col": 10"#, r#""region_col": 12"#)]);
    let err = read_returned(&p, &req(), &LENIENT).unwrap_err();
    assert!(
        matches!(err, IngestError::RegionNotRequested { at: Location::Line(2), scene_id: 3, .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("region_row/region_col"));
    let p = jsonl(&d, &[&GOOD.replace(r#""scene_id": 3"#, r#""scene_id": 4"#)]);
    assert!(matches!(
        read_returned(&p, &req(), &LENIENT),
        Err(IngestError::RegionNotRequested { scene_id: 4, .. })
    ));
    let p = jsonl(&d, &[&GOOD.replace(r#""batch_id": "b7""#, r#""batch_id": "b8""#)]);
    assert!(matches!(read_returned(&p, &req(), &LENIENT), Err(IngestError::WrongBatch { .. })));
    let p = jsonl(&d, &[GOOD, GOOD]);
    assert!(matches!(
        read_returned(&p, &req(), &LENIENT),
        Err(IngestError::Duplicate { at: Location::Line(2), .. })
    ));
    let p = jsonl(&d, &[&GOOD.replace(r#""length": 0.8"#, r#""length": -0.8"#)]);
    assert!(matches!(read_returned(&p, &req(), &LENIENT), Err(IngestError::Invalid { field: "length", .. })));
    let p = jsonl(&d, &[&GOOD.replace(r#""track_id": 1, "#, "")]);
    let err = read_returned(&p, &req(), &LENIENT).unwrap_err();
    assert!(
        matches!(&err, IngestError::Json { at: Location::Line(1), message, .. } if message.contains("track_id")),
        "{err:?}"
    );
}

fn returned_row(track: u64) -> LabelRow {
    let mut r =
        actor(3, track, ClassId::from_index(0).unwrap(), RotatedBox::new(2.0, 2.0, 1.0, 1.0, 0.0).unwrap());
    r.batch_id = Some("b7".into());
    r.region = Some(rid(10, 10));
    r
}

fn write_parquet(d: &TempDir, batch: &RecordBatch) -> std::path::PathBuf {
    write_parquet_with(d, batch, None)
}

fn write_parquet_with(d: &TempDir, batch: &RecordBatch, empty: Option<&str>) -> std::path::PathBuf {
    let p = d.path().join("returned.parquet");
    let _ = std::fs::remove_file(&p);
    let metadata = empty.map(|v| [(EMPTY_REGIONS_KEY.to_owned(), v.to_owned())].into()).unwrap_or_default();
    let mut f =
        ParquetFile::create_with_metadata(Table::Labels, &p, WriteOptions::default(), metadata).unwrap();
    f.write(batch).unwrap();
    f.commit().unwrap();
    p
}

#[test]
fn parquet_labels_are_read_and_nan_or_bad_codes_name_the_row_and_field() {
    let d = TempDir::new("pq");
    let mut b = LabelsBuilder::new(Default::default());
    for t in 0..3 {
        b.push(&returned_row(t));
    }
    let good = b.finish().unwrap();
    let p = write_parquet(&d, &good);
    assert_eq!(read_returned(&p, &req(), &LENIENT).unwrap().rows.len(), 3);
    std::fs::remove_file(&p).unwrap();

    let mut nan = returned_row(9);
    nan.speed = Some(f32::NAN);
    for r in [returned_row(0), returned_row(1), nan] {
        b.push(&r);
    }
    let p = write_parquet(&d, &b.finish().unwrap());
    let err = read_returned(&p, &req(), &LENIENT).unwrap_err();
    assert!(matches!(err, IngestError::NotFinite { at: Location::Row(2), field: "speed", .. }), "{err:?}");
    assert!(err.to_string().contains("returned.parquet: row 2: field speed"), "{err}");
    std::fs::remove_file(&p).unwrap();

    let mut columns: Vec<ArrayRef> = good.columns().to_vec();
    columns[6] = Arc::new(arrow_array::StringArray::from(vec!["vehicle", "bus", "cyclist"]));
    let bad = RecordBatch::try_new(Table::Labels.schema(), columns).unwrap();
    let p = write_parquet(&d, &bad);
    let err = read_returned(&p, &req(), &LENIENT).unwrap_err();
    assert!(
        matches!(&err, IngestError::UnknownCode { at: Location::Row(1), field: "class", value, .. } if value == "\"bus\""),
        "{err:?}"
    );
    assert!(err.to_string().contains("row 1: field class = \"bus\""), "{err}");
}

/// Issue 15, item 10: the wrong-batch error prints the batch ids as values, not as Rust's
/// `Some("…")` Debug form.
#[test]
fn issue_15_10_wrong_batch_prints_the_value_not_its_debug() {
    let d = TempDir::new("wrong-batch-text");
    let p = jsonl(&d, &[&GOOD.replace(r#""batch_id": "b7""#, r#""batch_id": "other""#)]);
    let text = read_returned(&p, &req(), &LENIENT).unwrap_err().to_string();
    assert!(text.contains(r#"batch_id is "other", expected b7"#), "{text}");
    assert!(!text.contains("Some("), "{text}");
}

/// Issue 15, item 5: an empty labels file used to be accepted and lock every requested region
/// as labeled at cost 0. "Nothing here" must now be said: per region (a JSONL empty-region
/// record, the Parquet metadata key) or for the whole file (`unlisted_empty`).
#[test]
fn issue_15_5_an_empty_or_partial_answer_is_refused_unless_its_empty_regions_are_declared() {
    let d = TempDir::new("issue-15-5-empty");
    let strict = IngestOptions::default();
    let p = jsonl(&d, &[]);
    let err = read_returned(&p, &req(), &strict).unwrap_err();
    match &err {
        IngestError::Unanswered { open: 2, requested: 2, first, .. } => {
            assert_eq!(first, &[(3, rid(10, 10)), (3, rid(10, 11))])
        }
        other => panic!("unexpected {other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("2 of the batch's 2 requested regions") && text.contains("scene 3 region (10, 10)"),
        "{text}"
    );
    let empty_parquet = write_parquet(&d, &LabelsBuilder::new(Default::default()).finish().unwrap());
    assert!(matches!(
        read_returned(&empty_parquet, &req(), &strict),
        Err(IngestError::Unanswered { open: 2, .. })
    ));
    // Declared for the whole file, both are accepted as answered with no actor.
    for p in [&p, &empty_parquet] {
        let r = read_returned(p, &req(), &LENIENT).unwrap();
        assert!(r.rows.is_empty());
        assert_eq!(r.empty_regions, [(3, rid(10, 10)), (3, rid(10, 11))].into());
    }
    // A partial answer names the region it leaves open.
    let p = jsonl(&d, &[GOOD]);
    let err = read_returned(&p, &req(), &strict).unwrap_err();
    assert!(
        matches!(&err, IngestError::Unanswered { open: 1, first, .. } if first == &[(3, rid(10, 11))]),
        "{err:?}"
    );
    // An explicit empty-region record answers it.
    let record = r#"{"batch_id": "b7", "scene_id": 3, "region_row": 10, "region_col": 11, "empty": true}"#;
    let p = jsonl(&d, &[GOOD, record]);
    let r = read_returned(&p, &req(), &strict).unwrap();
    assert_eq!((r.rows.len(), r.empty_regions.clone()), (1, [(3, rid(10, 11))].into()));
    // Declared empty and labeled is a contradiction; another batch's record, or "empty": false, is refused.
    let p = jsonl(&d, &[GOOD, &record.replace("11", "10")]);
    assert!(matches!(
        read_returned(&p, &req(), &strict),
        Err(IngestError::EmptyButLabeled { at: Location::Line(2), scene_id: 3, .. })
    ));
    let p = jsonl(&d, &[GOOD, &record.replace("b7", "b8")]);
    assert!(matches!(
        read_returned(&p, &req(), &strict),
        Err(IngestError::WrongBatch { at: Location::Line(2), .. })
    ));
    let p = jsonl(&d, &[GOOD, &record.replace("true", "false")]);
    assert!(matches!(read_returned(&p, &req(), &strict), Err(IngestError::Invalid { field: "empty", .. })));
    // Parquet declares its empty regions in its footer metadata.
    let mut b = LabelsBuilder::new(Default::default());
    b.push(&returned_row(0));
    let rows = b.finish().unwrap();
    let p = write_parquet_with(&d, &rows, Some("[[3, 10, 11]]"));
    let r = read_returned(&p, &req(), &strict).unwrap();
    assert_eq!(r.empty_regions, [(3, rid(10, 11))].into());
    let p = write_parquet_with(&d, &rows, Some("[[3, 10, 12]]"));
    assert!(matches!(
        read_returned(&p, &req(), &strict),
        Err(IngestError::RegionNotRequested { at: Location::Metadata, .. })
    ));
    let p = write_parquet_with(&d, &rows, Some("not json"));
    let err = read_returned(&p, &req(), &strict).unwrap_err();
    assert!(matches!(err, IngestError::Invalid { at: Location::Metadata, .. }), "{err:?}");
    assert!(err.to_string().contains("metadata tessera.empty_regions"), "{err}");
}

/// Issue 15, item 5: a label 40 m from the region it was returned through used to be accepted.
/// Region (10, 10) of the paper grid over the default extent is x, y ∈ [0, 5) m.
#[test]
fn issue_15_5_a_label_far_from_its_region_is_refused_naming_the_row_and_distance() {
    let d = TempDir::new("issue-15-5-far");
    let at = |x: f64, y: f64| GOOD.replace(r#""x": 2.0, "y": 2.0"#, &format!(r#""x": {x}, "y": {y}"#));
    // A 0.8 × 0.7 box (heading 0.1) centred 40 m beyond the region's right edge.
    let p = jsonl(&d, &[&at(45.0, 2.0)]);
    let err = read_returned(&p, &req(), &LENIENT).unwrap_err();
    let IngestError::OutsideRegion { at: Location::Line(1), scene_id: 3, track_id: 1, distance_m, .. } = err
    else {
        panic!("unexpected {err:?}")
    };
    // Its nearest corner: 45 − half its x-extent (0.4·cos 0.1 + 0.35·sin 0.1).
    let reach = 0.4 * 0.1f64.cos() + 0.35 * 0.1f64.sin();
    assert!((distance_m - (40.0 - reach)).abs() < 1e-4, "{distance_m}");
    let text = read_returned(&p, &req(), &LENIENT).unwrap_err().to_string();
    assert!(
        text.contains("line 1") && text.contains("track 1") && text.contains("region (10, 10)"),
        "{text}"
    );
    // A box drawn a little loose (0.2 m outside) is within the default margin, not within 0.
    let p = jsonl(&d, &[&at(5.0 + 0.2 + reach, 2.0)]);
    assert_eq!(read_returned(&p, &req(), &LENIENT).unwrap().rows.len(), 1);
    let exact = IngestOptions { region_margin_m: 0.0, ..LENIENT };
    assert!(matches!(read_returned(&p, &req(), &exact), Err(IngestError::OutsideRegion { .. })));
}
