//! Why returned labels were refused.

use std::path::PathBuf;

use tessera_core::{Domain, ErrorDomain, RegionId};
use tessera_store::TableReadError;

use super::Location;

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
    /// A returned box lies farther than the margin from the region it was returned through.
    #[error(
        "{path}: {at}: fields x/y/length/width/heading: scene {scene_id} track {track_id} lies {distance_m:.2} m outside {region}, the region it was returned through (margin {margin_m} m)"
    )]
    OutsideRegion {
        /// The file.
        path: PathBuf,
        /// The row.
        at: Location,
        /// Scene.
        scene_id: u64,
        /// Track.
        track_id: u64,
        /// The region it was returned through.
        region: RegionId,
        /// The distance between the box and the region (m).
        distance_m: f64,
        /// The allowed margin (m).
        margin_m: f64,
    },
    /// Requested regions have no label and were not declared empty.
    #[error(
        "{path}: {open} of the batch's {requested} requested regions have no label and are not declared empty (first: {}); declare an empty region with a JSONL record {{\"empty\": true, …}}, the Parquet metadata key tessera.empty_regions, or --unlisted-empty",
        first.iter().map(|(s, r)| format!("scene {s} {r}")).collect::<Vec<_>>().join(", ")
    )]
    Unanswered {
        /// The file.
        path: PathBuf,
        /// Regions neither labeled nor declared empty.
        open: usize,
        /// Regions the batch requested.
        requested: usize,
        /// The first few of them (scene, region).
        first: Vec<(u64, RegionId)>,
    },
    /// A region declared empty also has labels.
    #[error("{path}: {at}: scene {scene_id} {region} is declared empty but has labels")]
    EmptyButLabeled {
        /// The file.
        path: PathBuf,
        /// Where it was declared empty (or the first label, for a Parquet declaration).
        at: Location,
        /// Scene.
        scene_id: u64,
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
