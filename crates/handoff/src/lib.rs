//! Handing a batch to labeling tools and reading their exports back.
//!
//! # Design
//!
//! A batch asks for *regions* of scenes; no labeling tool has a region-of-interest primitive,
//! so each format carries the request its own way, and every export is read back into the
//! same [`LabelRow`](tessera_store::LabelRow)s a labels file gives, then validated by
//! [`tessera_labels::validate_rows`] — the checks of `tessera labels ingest` (a requested
//! region, a box near it, every region answered, …), not a second set of rules.
//!
//! * **Label Studio** ([`label_studio`]): one task per scene, a BEV image ([`svg`]) with the
//!   requested regions outlined, the regions listed in the task data, the detections that
//!   touch them as rotated-rectangle predictions in percent of the image ([`frame`]). A task
//!   with a submitted annotation answers all its regions.
//! * **CVAT** ([`cvat`]): a Datumaro point-cloud dataset, one item per scene, actors as
//!   `cuboid_3d`, the area outside the requested regions covered by `ignore` cuboids.
//! * **Segments.ai** ([`segments`]): one point-cloud sample per requested region, its
//!   `bounds` the region, actors as cuboids.
//!
//! The scene key travels into every task, item and sample. Which region a returned actor
//! came through is geometry, not a field the tool keeps: every requested region of its scene
//! the box touches ([`cells_touched`](tessera_core::geometry::cells_touched), the oracle's
//! rule), or, touching none, the nearest one — where the margin check then refuses it if it
//! is too far ([`attribute`]). Track ids travel as the tool's object id (`track-<id>`); an
//! object the annotator drew gets a synthetic id with the top bit set ([`synthetic_track`]).
//!
//! Everything here is pure (text in, text out); the files are the caller's.

pub mod attribute;
pub mod cvat;
mod error;
pub mod files;
pub mod frame;
pub mod label_studio;
pub mod segments;
pub mod svg;

pub use attribute::{Actor, SceneAnswer, assemble, synthetic_track, track_of};
pub use error::ImportError;

use tessera_core::{ClassId, ClassVocabulary, RotatedBox};

/// A model detection to pre-annotate with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Detection id within its scene.
    pub det_id: u32,
    /// Class (an id of the dataset's vocabulary).
    pub class: ClassId,
    /// Confidence in `[0, 1]`.
    pub score: f32,
    /// Box.
    pub bbox: RotatedBox,
}

/// One file of an export, relative to the output directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutFile {
    /// Path below the output directory (`/`-separated).
    pub path: String,
    /// Contents.
    pub bytes: Vec<u8>,
}

/// The tools Tessera hands batches to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tool {
    /// Label Studio (JSON tasks and export).
    LabelStudio,
    /// CVAT through Datumaro's JSON layout.
    Cvat,
    /// Segments.ai point-cloud samples.
    Segments,
}

impl Tool {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Tool::LabelStudio => "label-studio",
            Tool::Cvat => "cvat",
            Tool::Segments => "segments",
        }
    }
}

/// The class of `classes` named `name` (the tools carry class names), or the error naming
/// the label and the classes.
fn class_of(
    path: &std::path::Path,
    at: tessera_labels::Location,
    name: &str,
    classes: &ClassVocabulary,
) -> Result<ClassId, ImportError> {
    classes.id(name).ok_or_else(|| ImportError::UnknownLabel {
        path: path.to_owned(),
        at,
        label: name.to_owned(),
        expected: classes.names().collect::<Vec<_>>().join(", "),
    })
}

/// The action named `name` (`None` for an absent or empty attribute), or the error naming it.
fn action_of(
    path: &std::path::Path,
    at: tessera_labels::Location,
    name: Option<&str>,
) -> Result<Option<tessera_core::Action>, ImportError> {
    use tessera_core::Action;
    match name {
        None | Some("") => Ok(None),
        Some(n) => Action::ALL.iter().copied().find(|a| a.name() == n).map(Some).ok_or_else(|| {
            ImportError::UnknownLabel {
                path: path.to_owned(),
                at,
                label: n.to_owned(),
                expected: Action::ALL.iter().map(|a| a.name()).collect::<Vec<_>>().join(", "),
            }
        }),
    }
}

/// A cuboid annotation `a` (CVAT/Datumaro, Segments.ai) as an actor of `scene_id`: its box
/// (`bbox`, as built from the annotation's numbers), its track (the `track` attribute, else
/// `<container>/<annotation id>`) and its `action` attribute.
fn cuboid_actor(
    path: &std::path::Path,
    at: tessera_labels::Location,
    scene_id: u64,
    a: &serde_json::Value,
    container: &str,
    class: ClassId,
    bbox: Result<RotatedBox, tessera_core::BoxError>,
) -> Result<Actor, ImportError> {
    let bbox = bbox.map_err(|e| ImportError::Unsupported {
        path: path.to_owned(),
        at,
        problem: format!("annotation {}: {e}", a["id"]),
    })?;
    let id = match a["attributes"]["track"].as_str() {
        Some(t) => t.to_owned(),
        None => format!("{container}/{}", a["id"]),
    };
    let action = action_of(path, at, a["attributes"]["action"].as_str())?;
    Ok(Actor { track_id: track_of(scene_id, &id), class, bbox, action })
}

/// A JSON document as an export file's bytes (pretty, newline-terminated).
fn pretty(doc: &serde_json::Value) -> Vec<u8> {
    let mut bytes = serde_json::to_vec_pretty(doc).expect("JSON values serialize");
    bytes.push(b'\n');
    bytes
}
