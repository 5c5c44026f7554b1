//! Reading and validating the labels returned for a batch.
//!
//! Two forms are accepted, chosen by extension: Parquet (`*.parquet`, the `labels` table,
//! read through [`LabelRow::from_batch`] after a column-by-column check that names the field
//! of any problem) and JSONL (`*.jsonl`, see `ingest/jsonl.rs`). Every row then goes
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

mod error;
pub(crate) mod jsonl;
mod parquet;

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;

pub use error::IngestError;

use crate::answered::{EMPTY_REGIONS_KEY, IngestOptions, distance_to_region};
use crate::oracle::Answer;
use crate::request::Request;
use tessera_core::{BoxError, ClassId, ClassVocabulary, RegionId, RotatedBox};
use tessera_store::LabelRow;

/// Where in a file a row is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// Parquet row, 0-based over the whole file.
    Row(u64),
    /// JSONL line, 1-based.
    Line(u64),
    /// The Parquet footer metadata key [`EMPTY_REGIONS_KEY`].
    Metadata,
    /// A labeling tool's export: the task (Label Studio), item (Datumaro) or sample
    /// (Segments.ai), 0-based in the file.
    Item(u64),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Row(r) => write!(f, "row {r}"),
            Location::Line(l) => write!(f, "line {l}"),
            Location::Metadata => write!(f, "metadata {EMPTY_REGIONS_KEY}"),
            Location::Item(i) => write!(f, "entry {i}"),
        }
    }
}

/// Rows with where they came from.
/// A region of a scene: (scene id, region).
type SceneRegion = (u64, RegionId);

pub(crate) type Located = Vec<(Location, LabelRow)>;

/// The validated labels of one batch.
#[derive(Debug, Clone, PartialEq)]
pub struct Returned {
    /// Batch id.
    pub batch_id: String,
    /// The class vocabulary the rows' classes are ids of ([`IngestOptions::classes`]).
    pub classes: ClassVocabulary,
    /// Rows in canonical order (scene, region, track).
    pub rows: Vec<LabelRow>,
    /// JSONL fields that are not `labels` columns and were ignored.
    pub ignored_fields: BTreeSet<String>,
    /// Requested regions answered with no actor: declared empty in the file, or (with
    /// [`IngestOptions::unlisted_empty`]) listed nowhere in it.
    pub empty_regions: BTreeSet<(u64, RegionId)>,
}

/// A region declared empty, and where.
pub(crate) struct Declared {
    pub at: Location,
    pub scene_id: u64,
    pub region: RegionId,
    /// The record's batch (JSONL); a Parquet file's declaration is the file's.
    pub batch_id: Option<String>,
}

/// Reads and validates the labels file at `path` (`*.parquet` or `*.jsonl`) for `request`;
/// see [`IngestOptions`](crate::IngestOptions) for what it must account for.
pub fn read_returned(
    path: &Path,
    request: &Request,
    options: &IngestOptions,
) -> Result<Returned, IngestError> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let (rows, declared, ignored_fields) = match ext {
        "parquet" => {
            let (rows, declared) = parquet::read_rows(path, &options.classes)?;
            (rows, declared, BTreeSet::new())
        }
        "jsonl" => jsonl::read_rows(path, &options.classes)?,
        _ => return Err(IngestError::UnsupportedFormat { path: path.to_owned() }),
    };
    let (rows, empty_regions) = validate(path, request, rows, declared, options)?;
    let classes = options.classes;
    Ok(Returned { batch_id: request.batch_id.clone(), classes, rows, ignored_fields, empty_regions })
}

/// The oracle's answer as returned labels (validated like a file, named `<oracle>`), its
/// classes ids of `classes`. The oracle lists every actor of every requested region, so a
/// region it lists none for is empty, and its boxes touch their regions exactly (margin 0).
pub fn from_answer(
    answer: &Answer,
    request: &Request,
    classes: &ClassVocabulary,
) -> Result<Returned, IngestError> {
    let rows = answer.rows.iter().enumerate().map(|(i, r)| (Location::Row(i as u64), r.clone())).collect();
    let options = IngestOptions { region_margin_m: 0.0, unlisted_empty: true, classes: *classes };
    let (rows, empty_regions) = validate(Path::new("<oracle>"), request, rows, Vec::new(), &options)?;
    let (batch_id, classes) = (request.batch_id.clone(), *classes);
    Ok(Returned { batch_id, classes, rows, ignored_fields: BTreeSet::new(), empty_regions })
}

/// Rows read from another form (a labeling tool's export, converted by `tessera-handoff`)
/// validated exactly as a labels file is: `empty` lists the regions the source declares
/// empty, each with where it says so. `path` names the source in errors.
pub fn validate_rows(
    path: &Path,
    request: &Request,
    rows: Vec<(Location, LabelRow)>,
    empty: Vec<(Location, u64, RegionId)>,
    options: &IngestOptions,
) -> Result<Returned, IngestError> {
    let declared = empty
        .into_iter()
        .map(|(at, scene_id, region)| Declared { at, scene_id, region, batch_id: None })
        .collect();
    let (rows, empty_regions) = validate(path, request, rows, declared, options)?;
    let (batch_id, classes) = (request.batch_id.clone(), options.classes);
    Ok(Returned { batch_id, classes, rows, ignored_fields: BTreeSet::new(), empty_regions })
}

/// How many unanswered regions an [`IngestError::Unanswered`] names.
const FIRST_UNANSWERED: usize = 5;

fn validate(
    path: &Path,
    request: &Request,
    rows: Vec<(Location, LabelRow)>,
    declared: Vec<Declared>,
    options: &IngestOptions,
) -> Result<(Vec<LabelRow>, BTreeSet<SceneRegion>), IngestError> {
    let p = || path.to_owned();
    let mut seen: BTreeSet<(u64, u64, RegionId)> = BTreeSet::new();
    let mut actors: BTreeMap<(u64, u64), (ClassId, RotatedBox)> = BTreeMap::new();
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
        let Some(scene) = request.scene(r.scene_id).filter(|s| s.position(region).is_some()) else {
            return Err(IngestError::RegionNotRequested { path: p(), at, scene_id: r.scene_id, region });
        };
        let distance_m = distance_to_region(&r.bbox, &scene.grid, region);
        if distance_m > options.region_margin_m {
            return Err(IngestError::OutsideRegion {
                path: p(),
                at,
                scene_id: r.scene_id,
                track_id: r.track_id,
                region,
                distance_m,
                margin_m: options.region_margin_m,
            });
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
    let labeled: BTreeSet<(u64, RegionId)> = seen.iter().map(|&(s, _, region)| (s, region)).collect();
    let mut empty = BTreeSet::new();
    for Declared { at, scene_id, region, batch_id } in declared {
        if batch_id.as_ref().is_some_and(|b| b != &request.batch_id) {
            let expected = request.batch_id.clone();
            return Err(IngestError::WrongBatch { path: p(), at, expected, found: batch_id });
        }
        if request.scene(scene_id).and_then(|s| s.position(region)).is_none() {
            return Err(IngestError::RegionNotRequested { path: p(), at, scene_id, region });
        }
        if labeled.contains(&(scene_id, region)) {
            return Err(IngestError::EmptyButLabeled { path: p(), at, scene_id, region });
        }
        empty.insert((scene_id, region));
    }
    let open: Vec<(u64, RegionId)> = request
        .scenes
        .iter()
        .flat_map(|s| s.regions.iter().map(move |r| (s.scene_id, r.region)))
        .filter(|k| !labeled.contains(k) && !empty.contains(k))
        .collect();
    if options.unlisted_empty {
        empty.extend(open);
    } else if !open.is_empty() {
        return Err(IngestError::Unanswered {
            path: p(),
            open: open.len(),
            requested: request.region_count(),
            first: open.into_iter().take(FIRST_UNANSWERED).collect(),
        });
    }
    Ok((out, empty))
}

pub(crate) fn box_error(path: &Path, at: Location, e: BoxError) -> IngestError {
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
