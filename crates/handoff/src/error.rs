//! Why an export could not be written or read back.

use std::path::PathBuf;

use tessera_labels::{IngestError, Location};

/// Why a tool's export was refused.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The file is not the tool's JSON, or lacks a field, or has a wrong type.
    #[error("{path}: {at}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// Where (task/item/sample; `entry 0` for the file as a whole).
        at: Location,
        /// The parser's message, or what is missing.
        message: String,
    },
    /// A task/item/sample names a scene the batch did not request.
    #[error("{path}: {at}: scene {scene_id} is not in batch {batch_id}")]
    SceneNotInBatch {
        /// The file.
        path: PathBuf,
        /// Where.
        at: Location,
        /// Scene.
        scene_id: u64,
        /// The batch.
        batch_id: String,
    },
    /// A scene is answered twice (two tasks, or a task with two submitted annotations).
    #[error(
        "{path}: {at}: scene {scene_id} has {count} submitted answers; keep one (Label Studio: one annotation per task, or export after review)"
    )]
    SeveralAnswers {
        /// The file.
        path: PathBuf,
        /// Where.
        at: Location,
        /// Scene.
        scene_id: u64,
        /// How many.
        count: usize,
    },
    /// A label name is not a class (and not `ignore`).
    #[error("{path}: {at}: label {label:?} is not a class (expected one of {expected})")]
    UnknownLabel {
        /// The file.
        path: PathBuf,
        /// Where.
        at: Location,
        /// The label.
        label: String,
        /// The class names.
        expected: String,
    },
    /// An annotation the tool allows but Tessera cannot read (another shape type).
    #[error("{path}: {at}: {problem}")]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// Where.
        at: Location,
        /// What it is.
        problem: String,
    },
    /// The converted answers failed the checks of `tessera labels ingest`.
    #[error(transparent)]
    Ingest(#[from] IngestError),
}
