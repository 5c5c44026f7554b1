//! Reading and validating the labels returned for a batch.
//!
//! Two forms are accepted, chosen by extension: Parquet (`*.parquet`, the `labels` table,
//! read through [`LabelRow::from_batch`] after a column-by-column check that names the field
//! of any problem) and JSONL (`*.jsonl`, see [`jsonl`](crate::jsonl)). Every row then goes
//! through the same checks against the [`Request`]:
//!
//! * NaN or inf in any float (box, speed, distance, future positions), a non-positive box
//!   size, an unknown class or action code/name → a typed error naming the file, the row
//!   (Parquet, 0-based) or line (JSONL, 1-based) and the field;
//! * `batch_id` must be the request's; `region_row`/`region_col` must be set and name a
//!   region the batch requested for that scene ([`IngestError::RegionNotRequested`]);
//! * the same actor twice through the same region, or one actor returned through two regions
//!   with different class or box, is refused.
//!
//! The accepted rows are put in canonical order (scene, region, track), which is the form
//! the ledger stores and compares on re-ingest.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};

use crate::jsonl::{CodeOrName, JsonLabel, Num, quote_non_finite};
use crate::oracle::Answer;
use crate::request::Request;
use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, UInt8Type};
use arrow_array::{Array, RecordBatch};
use arrow_schema::DataType;
use tessera_core::{Action, ActorClass, BoxError, Domain, ErrorDomain, RegionId, RotatedBox};
use tessera_schema::Table;
use tessera_store::{LabelRow, TableReadError, read_parquet};

/// Where in a file a row is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// Parquet row, 0-based over the whole file.
    Row(u64),
    /// JSONL line, 1-based.
    Line(u64),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Row(r) => write!(f, "row {r}"),
            Location::Line(l) => write!(f, "line {l}"),
        }
    }
}

/// Why returned labels were refused. Every variant names the file and, where a row is at
/// fault, its [`Location`] and field.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// The file could not be read.
    #[error(transparent)]
    File(#[from] TableReadError),
    /// The extension is neither `.parquet` nor `.jsonl`.
    #[error("{path}: unsupported label file (expected *.parquet or *.jsonl)")]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
    },
    /// A JSONL line is not valid JSON, or lacks a required field, or has a wrong type.
    #[error("{path}: {at}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The line.
        at: Location,
        /// The parser's message (names the field).
        message: String,
    },
    /// A Parquet column is missing or has the wrong type.
    #[error("{path}: column {column}: {problem}")]
    Column {
        /// The file.
        path: PathBuf,
        /// The column.
        column: String,
        /// What is wrong.
        problem: String,
    },
    /// A number is NaN or infinite.
    #[error("{path}: {at}: field {field} = {value} is not finite")]
    NotFinite {
        /// The file.
        path: PathBuf,
        /// The row.
        at: Location,
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// A class or action is not in the vocabulary.
    #[error("{path}: {at}: field {field} = {value} is not a known {field}")]
    UnknownCode {
        /// The file.
        path: PathBuf,
        /// The row.
        at: Location,
        /// `class` or `action`.
        field: &'static str,
        /// The value, rendered.
        value: String,
    },
    /// Any other invalid value (non-positive box size, null in a required field, …).
    #[error("{path}: {at}: field {field}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The row.
        at: Location,
        /// The field.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// The label answers another batch.
    #[error(
        "{path}: {at}: field batch_id is {}, expected {expected}",
        .found.as_deref().map_or("missing (null)".to_owned(), |b| format!("\"{b}\""))
    )]
    WrongBatch {
        /// The file.
        path: PathBuf,
        /// The row.
        at: Location,
        /// The request's batch.
        expected: String,
        /// The label's.
        found: Option<String>,
    },
    /// The label came through a region the batch did not request for its scene.
    #[error(
        "{path}: {at}: fields region_row/region_col: scene {scene_id} {region} was not requested by the batch"
    )]
    RegionNotRequested {
        /// The file.
        path: PathBuf,
        /// The row.
        at: Location,
        /// Scene.
        scene_id: u64,
        /// Region.
        region: RegionId,
    },
    /// The same actor is returned twice through the same region.
    #[error(
        "{path}: {at}: field track_id: scene {scene_id} track {track_id} is returned twice through {region}"
    )]
    Duplicate {
        /// The file.
        path: PathBuf,
        /// The second occurrence.
        at: Location,
        /// Scene.
        scene_id: u64,
        /// Track.
        track_id: u64,
        /// Region.
        region: RegionId,
    },
    /// One actor is returned through two regions with different class or box.
    #[error("{path}: {at}: field track_id: scene {scene_id} track {track_id} differs between regions")]
    ConflictingActor {
        /// The file.
        path: PathBuf,
        /// The later occurrence.
        at: Location,
        /// Scene.
        scene_id: u64,
        /// Track.
        track_id: u64,
    },
}

impl ErrorDomain for IngestError {
    fn domain(&self) -> Domain {
        match self {
            IngestError::File(e) => e.domain(),
            _ => Domain::User,
        }
    }
}

/// The validated labels of one batch.
#[derive(Debug, Clone, PartialEq)]
pub struct Returned {
    /// Batch id.
    pub batch_id: String,
    /// Rows in canonical order (scene, region, track).
    pub rows: Vec<LabelRow>,
    /// JSONL fields that are not `labels` columns and were ignored.
    pub ignored_fields: BTreeSet<String>,
}

/// Reads and validates the labels file at `path` (`*.parquet` or `*.jsonl`) for `request`.
pub fn read_returned(path: &Path, request: &Request) -> Result<Returned, IngestError> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let (rows, ignored_fields) = match ext {
        "parquet" => (read_parquet_rows(path)?, BTreeSet::new()),
        "jsonl" => read_jsonl_rows(path)?,
        _ => return Err(IngestError::UnsupportedFormat { path: path.to_owned() }),
    };
    let rows = validate(path, request, rows)?;
    Ok(Returned { batch_id: request.batch_id.clone(), rows, ignored_fields })
}

/// The oracle's answer as returned labels (validated like a file, named `<oracle>`).
pub fn from_answer(answer: &Answer, request: &Request) -> Result<Returned, IngestError> {
    let rows = answer.rows.iter().enumerate().map(|(i, r)| (Location::Row(i as u64), r.clone())).collect();
    let rows = validate(Path::new("<oracle>"), request, rows)?;
    Ok(Returned { batch_id: request.batch_id.clone(), rows, ignored_fields: BTreeSet::new() })
}

fn validate(
    path: &Path,
    request: &Request,
    rows: Vec<(Location, LabelRow)>,
) -> Result<Vec<LabelRow>, IngestError> {
    let p = || path.to_owned();
    let mut seen: BTreeSet<(u64, u64, RegionId)> = BTreeSet::new();
    let mut actors: BTreeMap<(u64, u64), (ActorClass, RotatedBox)> = BTreeMap::new();
    let mut out = Vec::with_capacity(rows.len());
    for (at, r) in rows {
        if r.batch_id.as_deref() != Some(request.batch_id.as_str()) {
            return Err(IngestError::WrongBatch {
                path: p(),
                at,
                expected: request.batch_id.clone(),
                found: r.batch_id,
            });
        }
        let Some(region) = r.region else {
            let problem = "a returned label must name the requested region it came through".into();
            return Err(IngestError::Invalid { path: p(), at, field: "region_row", problem });
        };
        let requested = request.scene(r.scene_id).is_some_and(|s| s.position(region).is_some());
        if !requested {
            return Err(IngestError::RegionNotRequested { path: p(), at, scene_id: r.scene_id, region });
        }
        if !seen.insert((r.scene_id, r.track_id, region)) {
            let (scene_id, track_id) = (r.scene_id, r.track_id);
            return Err(IngestError::Duplicate { path: p(), at, scene_id, track_id, region });
        }
        let first = *actors.entry((r.scene_id, r.track_id)).or_insert((r.class, r.bbox));
        if first != (r.class, r.bbox) {
            return Err(IngestError::ConflictingActor {
                path: p(),
                at,
                scene_id: r.scene_id,
                track_id: r.track_id,
            });
        }
        out.push(r);
    }
    out.sort_by_key(|r| (r.scene_id, r.region, r.track_id));
    Ok(out)
}

fn box_error(path: &Path, at: Location, e: BoxError) -> IngestError {
    match e {
        BoxError::NotFinite { field, value } => {
            IngestError::NotFinite { path: path.to_owned(), at, field, value: value as f64 }
        }
        BoxError::NotPositive { field, value } => IngestError::Invalid {
            path: path.to_owned(),
            at,
            field,
            problem: format!("{value} must be positive"),
        },
    }
}

/// Rows with where they came from.
type Located = Vec<(Location, LabelRow)>;

fn read_jsonl_rows(path: &Path) -> Result<(Located, BTreeSet<String>), IngestError> {
    let text = fs::read_to_string(path).map_err(|source| TableReadError::Io {
        action: "reading",
        path: path.to_owned(),
        source,
    })?;
    let mut rows = Vec::new();
    let mut ignored = BTreeSet::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let at = Location::Line(i as u64 + 1);
        let j: JsonLabel = serde_json::from_str(&quote_non_finite(line)).map_err(|e| IngestError::Json {
            path: path.to_owned(),
            at,
            message: e.to_string(),
        })?;
        ignored.extend(j.extra.keys().cloned());
        rows.push((at, json_row(path, at, j)?));
    }
    Ok((rows, ignored))
}

fn json_row(path: &Path, at: Location, j: JsonLabel) -> Result<LabelRow, IngestError> {
    let num = |field: &'static str, n: &Num| -> Result<f32, IngestError> {
        let v = n.value().map_err(|s| IngestError::Invalid {
            path: path.to_owned(),
            at,
            field,
            problem: format!("{s:?} is not a number"),
        })?;
        let f = v as f32;
        if !f.is_finite() {
            return Err(IngestError::NotFinite { path: path.to_owned(), at, field, value: v });
        }
        Ok(f)
    };
    let opt = |field, n: &Option<Num>| n.as_ref().map(|n| num(field, n)).transpose();
    let unknown = |field, value: String| IngestError::UnknownCode { path: path.to_owned(), at, field, value };
    let class = match &j.class {
        CodeOrName::Code(c) => ActorClass::from_code(u32::try_from(*c).unwrap_or(u32::MAX)).ok(),
        CodeOrName::Name(n) => ActorClass::ALL.iter().copied().find(|c| c.name() == n),
    }
    .ok_or_else(|| unknown("class", render(&j.class)))?;
    let action = match &j.action {
        None => None,
        Some(a) => Some(
            match a {
                CodeOrName::Code(c) => Action::from_code(u32::try_from(*c).unwrap_or(u32::MAX)).ok(),
                CodeOrName::Name(n) => Action::ALL.iter().copied().find(|c| c.name() == n),
            }
            .ok_or_else(|| unknown("action", render(a)))?,
        ),
    };
    let [x, y, length, width, heading] = [
        num("x", &j.x)?,
        num("y", &j.y)?,
        num("length", &j.length)?,
        num("width", &j.width)?,
        num("heading", &j.heading)?,
    ];
    let bbox = RotatedBox::new(x, y, length, width, heading).map_err(|e| box_error(path, at, e))?;
    let future = match (&j.future_x, &j.future_y) {
        (None, None) => None,
        (Some(xs), Some(ys)) if xs.len() == ys.len() => Some(
            xs.iter()
                .zip(ys)
                .map(|(x, y)| Ok([num("future_x", x)?, num("future_y", y)?]))
                .collect::<Result<Vec<_>, IngestError>>()?,
        ),
        _ => {
            let problem = "future_x and future_y must both be given with equal lengths".into();
            return Err(IngestError::Invalid { path: path.to_owned(), at, field: "future_x", problem });
        }
    };
    Ok(LabelRow {
        scene_id: j.scene_id,
        log_id: j.log_id,
        batch_id: Some(j.batch_id),
        region: Some(RegionId { row: j.region_row, col: j.region_col }),
        track_id: j.track_id,
        class,
        bbox,
        action,
        speed: opt("speed", &j.speed)?,
        distance: opt("distance", &j.distance)?,
        lidar_points: j.lidar_points,
        future,
    })
}

fn render(v: &CodeOrName) -> String {
    match v {
        CodeOrName::Code(c) => c.to_string(),
        CodeOrName::Name(n) => format!("{n:?}"),
    }
}

/// Whether a file's column type matches the table's (list item names and nullability aside).
fn same_type(found: &DataType, expected: &DataType) -> bool {
    match (found, expected) {
        (DataType::List(a), DataType::List(b)) => a.data_type() == b.data_type(),
        _ => found == expected,
    }
}

const REQUIRED: [&str; 8] = ["scene_id", "track_id", "class", "x", "y", "length", "width", "heading"];
const FLOATS: [&str; 7] = ["x", "y", "length", "width", "heading", "speed", "distance"];

fn read_parquet_rows(path: &Path) -> Result<Located, IngestError> {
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
            if !same_type(c.data_type(), field.data_type()) {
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
        prescan(path, &batch, first)?;
        let parsed = LabelRow::from_batch(&batch).map_err(|e| IngestError::Invalid {
            path: path.to_owned(),
            at: Location::Row(first + e.row as u64),
            field: "row",
            problem: e.problem,
        })?;
        rows.extend(parsed.into_iter().enumerate().map(|(i, r)| (Location::Row(first + i as u64), r)));
        first += batch.num_rows() as u64;
    }
    Ok(rows)
}

/// Names the field of every non-finite float, unknown code and non-positive size.
fn prescan(path: &Path, batch: &RecordBatch, first: u64) -> Result<(), IngestError> {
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
    for (field, max) in [("class", ActorClass::COUNT), ("action", Action::COUNT)] {
        let a = batch.column_by_name(field).expect("checked").as_primitive::<UInt8Type>();
        for i in 0..a.len() {
            if a.is_valid(i) && a.value(i) as usize >= max {
                let value = a.value(i).to_string();
                return Err(IngestError::UnknownCode { path: path.to_owned(), at: at(i), field, value });
            }
        }
    }
    Ok(())
}
