//! Parquet files appear atomically, round-trip their rows, and carry the table schema.

use std::fs::File;

use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tessera_core::{Action, ClassId, RegionId, RotatedBox};
use tessera_schema::{Table, VERSION_KEY};
use tessera_store::*;

fn row(i: u64) -> LabelRow {
    LabelRow {
        scene_id: i / 3,
        log_id: i.is_multiple_of(2).then_some(i / 10),
        batch_id: i.is_multiple_of(5).then(|| format!("b{i}")),
        region: i.is_multiple_of(4).then_some(RegionId { row: i as u16 % 20, col: 3 }),
        track_id: 1000 + i,
        class: ClassId::from_index(i as usize % 3).unwrap(),
        bbox: RotatedBox::new(i as f32, -(i as f32), 4.0, 2.0, 0.5).unwrap(),
        action: (!i.is_multiple_of(3)).then_some(Action::ALL[i as usize % 5]),
        speed: Some(i as f32 * 0.5),
        distance: None,
        lidar_points: Some(i as u32 * 7),
        future: (!i.is_multiple_of(2)).then(|| (0..6).map(|t| [i as f32 + t as f32, t as f32]).collect()),
    }
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("tessera-store-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn labels_round_trip_through_parquet() {
    let dir = temp_dir("roundtrip");
    let rows: Vec<LabelRow> = (0..1000).map(row).collect();
    let mut b = LabelsBuilder::new(Default::default());
    let mut f = ParquetFile::create(
        Table::Labels,
        dir.join("labels/part-0.parquet"),
        WriteOptions { row_group_rows: 300, zstd_level: 1 },
    )
    .unwrap();
    for chunk in rows.chunks(128) {
        chunk.iter().for_each(|r| b.push(r));
        f.write(&b.finish().unwrap()).unwrap();
    }
    // Nothing is visible under the final name before commit.
    assert!(!dir.join("labels/part-0.parquet").exists());
    assert_eq!(f.rows(), 1000);
    let committed = f.commit().unwrap();
    let reader = ParquetRecordBatchReaderBuilder::try_new(File::open(&committed.path).unwrap()).unwrap();
    assert_eq!(reader.metadata().num_row_groups(), 4);
    assert_eq!(reader.schema().metadata()[VERSION_KEY], "2");
    let mut back = Vec::new();
    for batch in reader.build().unwrap() {
        back.extend(LabelRow::from_batch(&batch.unwrap(), &Default::default()).unwrap());
    }
    assert_eq!(back, rows);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_uncommitted_file_never_appears_and_leftovers_are_cleaned() {
    let dir = temp_dir("uncommitted");
    let mut b = LabelsBuilder::new(Default::default());
    b.push(&row(1));
    let mut f = ParquetFile::create(Table::Labels, dir.join("x.parquet"), WriteOptions::default()).unwrap();
    f.write(&b.finish().unwrap()).unwrap();
    drop(f);
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "dropped writer left files");
    // A crashed writer's leftover (simulated) is removed at start.
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    std::fs::write(dir.join("sub").join(format!("{IN_PROGRESS_PREFIX}1-y.parquet")), b"PAR1 torn").unwrap();
    std::fs::write(dir.join("keep.parquet"), b"").unwrap();
    assert_eq!(clean_in_progress(&dir).unwrap(), 1);
    assert!(dir.join("keep.parquet").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn committed_files_are_never_overwritten_and_schemas_are_checked() {
    let dir = temp_dir("exists");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("a.parquet"), b"x").unwrap();
    assert!(matches!(
        ParquetFile::create(Table::Labels, dir.join("a.parquet"), WriteOptions::default()),
        Err(StoreError::Exists(_))
    ));
    let mut b = LabelsBuilder::new(Default::default());
    b.push(&row(2));
    let mut f = ParquetFile::create(Table::Ledger, dir.join("b.parquet"), WriteOptions::default()).unwrap();
    assert!(matches!(f.write(&b.finish().unwrap()), Err(StoreError::SchemaMismatch { table: "ledger", .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn invalid_label_rows_are_named() {
    let mut b = LabelsBuilder::new(Default::default());
    b.push(&row(0));
    let batch = b.finish().unwrap();
    let mut columns = batch.columns().to_vec();
    columns[6] = std::sync::Arc::new(arrow_array::StringArray::from(vec!["truck"]));
    let bad = arrow_array::RecordBatch::try_new(batch.schema(), columns.clone()).unwrap();
    let err = LabelRow::from_batch(&bad, &Default::default()).unwrap_err();
    assert_eq!(err.row, 0);
    assert!(err.problem.contains("\"truck\" is not in the class vocabulary"), "{err}");
    // With "truck" in the vocabulary the row reads, its class the vocabulary's fourth.
    let four = tessera_core::ClassVocabulary::new(&["vehicle", "pedestrian", "cyclist", "truck"]).unwrap();
    let rows = LabelRow::from_batch(&bad, &four).unwrap();
    assert_eq!(four.name(rows[0].class), "truck");
    // A version-1 batch: class codes of the default three, read by name into any vocabulary
    // that has it, and refused beyond the three.
    let mut fields: Vec<arrow_schema::Field> =
        batch.schema().fields().iter().map(|f| f.as_ref().clone()).collect();
    fields[6] = arrow_schema::Field::new("class", arrow_schema::DataType::UInt8, false);
    let v1 = std::sync::Arc::new(arrow_schema::Schema::new(fields));
    for (code, want) in [(2u8, Some("cyclist")), (3, None)] {
        columns[6] = std::sync::Arc::new(arrow_array::UInt8Array::from(vec![code]));
        let old = arrow_array::RecordBatch::try_new(v1.clone(), columns.clone()).unwrap();
        match (LabelRow::from_batch(&old, &four), want) {
            (Ok(rows), Some(name)) => assert_eq!(four.name(rows[0].class), name),
            (Err(e), None) => assert!(e.problem.contains("not a version-1 class"), "{e}"),
            (got, _) => panic!("code {code}: {got:?}"),
        }
    }
}

#[test]
fn staged_files_are_invisible_until_published_and_publish_is_idempotent() {
    let dir = temp_dir("staged");
    let mut b = LabelsBuilder::new(Default::default());
    b.push(&row(3));
    let temp_name = format!("{IN_PROGRESS_PREFIX}c7-labels.parquet.tmp");
    let mut f = ParquetFile::create_staged(
        Table::Labels,
        dir.join("p/part-7.parquet"),
        &temp_name,
        WriteOptions::default(),
    )
    .unwrap();
    f.write(&b.finish().unwrap()).unwrap();
    let staged = f.stage().unwrap();
    assert_eq!(staged.temp, dir.join("p").join(&temp_name));
    assert!(staged.temp.exists() && !staged.dest.exists());
    let again = staged.clone();
    let committed = staged.publish().unwrap();
    assert!(committed.path.exists() && !again.temp.exists());
    // Rolling forward a second time (recovery after a crash mid-publish) is harmless.
    assert_eq!(again.publish().unwrap().path, committed.path);
    std::fs::remove_dir_all(&dir).unwrap();
}
