//! Reading returned labels from Parquet: the `labels` table, checked column by column, and
//! the regions the file declares empty ([`EMPTY_REGIONS_KEY`]).

use std::path::Path;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, UInt8Type};
use arrow_array::{Array, RecordBatch};
use arrow_schema::DataType;
use tessera_core::{Action, ClassVocabulary};
use tessera_schema::Table;
use tessera_store::{LabelRow, read_key_value, read_parquet};

use super::{Declared, IngestError, Located, Location};
use crate::answered::{EMPTY_REGIONS_KEY, parse_empty_regions};

/// Whether a file's column type matches the table's (list item names and nullability aside).
fn same_type(found: &DataType, expected: &DataType) -> bool {
    match (found, expected) {
        (DataType::List(a), DataType::List(b)) => a.data_type() == b.data_type(),
        _ => found == expected,
    }
}

const REQUIRED: [&str; 8] = ["scene_id", "track_id", "class", "x", "y", "length", "width", "heading"];
const FLOATS: [&str; 7] = ["x", "y", "length", "width", "heading", "speed", "distance"];

/// The rows of the file at `path`, and the regions it declares empty.
pub(super) fn read_rows(
    path: &Path,
    classes: &ClassVocabulary,
) -> Result<(Located, Vec<Declared>), IngestError> {
    let declared = match read_key_value(path, EMPTY_REGIONS_KEY)? {
        None => Vec::new(),
        Some(value) => parse_empty_regions(&value)
            .map_err(|problem| IngestError::Invalid {
                path: path.to_owned(),
                at: Location::Metadata,
                field: "empty regions",
                problem,
            })?
            .into_iter()
            .map(|(scene_id, region)| Declared { at: Location::Metadata, scene_id, region, batch_id: None })
            .collect(),
    };
    let schema = Table::Labels.schema();
    let mut rows = Vec::new();
    let mut first = 0u64;
    for batch in read_parquet(path)? {
        for field in schema.fields() {
            let column = |problem: String| IngestError::Column {
                path: path.to_owned(),
                column: field.name().clone(),
                problem,
            };
            let c = batch.column_by_name(field.name()).ok_or_else(|| column("missing".into()))?;
            // A version-1 file has class codes (uint8); `class_of` reads both.
            let v1_class = field.name() == "class" && *c.data_type() == DataType::UInt8;
            if !same_type(c.data_type(), field.data_type()) && !v1_class {
                return Err(column(format!("type {}, expected {}", c.data_type(), field.data_type())));
            }
        }
        for field in REQUIRED {
            let c = batch.column_by_name(field).expect("checked");
            if let Some(i) = (0..c.len()).find(|&i| c.is_null(i)) {
                let (at, problem) = (Location::Row(first + i as u64), "null in a required field".into());
                return Err(IngestError::Invalid { path: path.to_owned(), at, field, problem });
            }
        }
        prescan(path, &batch, first, classes)?;
        let parsed = LabelRow::from_batch(&batch, classes).map_err(|e| IngestError::Invalid {
            path: path.to_owned(),
            at: Location::Row(first + e.row as u64),
            field: "row",
            problem: e.problem,
        })?;
        rows.extend(parsed.into_iter().enumerate().map(|(i, r)| (Location::Row(first + i as u64), r)));
        first += batch.num_rows() as u64;
    }
    Ok((rows, declared))
}

/// Names the field of every non-finite float, unknown code and non-positive size.
fn prescan(
    path: &Path,
    batch: &RecordBatch,
    first: u64,
    classes: &ClassVocabulary,
) -> Result<(), IngestError> {
    let at = |i: usize| Location::Row(first + i as u64);
    for field in FLOATS {
        let a = batch.column_by_name(field).expect("checked").as_primitive::<Float32Type>();
        for i in 0..a.len() {
            let v = a.value(i);
            if a.is_valid(i) && !v.is_finite() {
                return Err(IngestError::NotFinite {
                    path: path.to_owned(),
                    at: at(i),
                    field,
                    value: v as f64,
                });
            }
            if a.is_valid(i) && matches!(field, "length" | "width") && v <= 0.0 {
                let problem = format!("{v} must be positive");
                return Err(IngestError::Invalid { path: path.to_owned(), at: at(i), field, problem });
            }
        }
    }
    for field in ["future_x", "future_y"] {
        let list = batch.column_by_name(field).expect("checked").as_list::<i32>();
        for i in 0..list.len() {
            if list.is_valid(i) {
                let values = list.value(i);
                let values = values.as_primitive::<Float32Type>();
                if let Some(&v) = values.values().iter().find(|v| !v.is_finite()) {
                    return Err(IngestError::NotFinite {
                        path: path.to_owned(),
                        at: at(i),
                        field,
                        value: v as f64,
                    });
                }
            }
        }
    }
    let class = batch.column_by_name("class").expect("checked");
    for i in 0..class.len() {
        if tessera_store::class_of(class, i, classes).is_err() {
            let value = match class.data_type() {
                DataType::Utf8 => format!("{:?}", class.as_string::<i32>().value(i)),
                _ => class.as_primitive::<UInt8Type>().value(i).to_string(),
            };
            let field = "class";
            return Err(IngestError::UnknownCode { path: path.to_owned(), at: at(i), field, value });
        }
    }
    let a = batch.column_by_name("action").expect("checked").as_primitive::<UInt8Type>();
    for i in 0..a.len() {
        if a.is_valid(i) && a.value(i) as usize >= Action::COUNT {
            let (field, value) = ("action", a.value(i).to_string());
            return Err(IngestError::UnknownCode { path: path.to_owned(), at: at(i), field, value });
        }
    }
    Ok(())
}
