//! From a tool's objects to returned labels: region attribution, track ids, empty regions.

use std::collections::BTreeMap;
use std::path::Path;

use tessera_core::{Action, ClassId, RegionId, RotatedBox};
use tessera_labels::{IngestOptions, Location, Request, Returned, SceneRequest, validate_rows};
use tessera_store::LabelRow;

use crate::ImportError;

/// The bit set in every synthetic track id.
pub const SYNTHETIC_TRACK_BIT: u64 = 1 << 63;

/// What a tool returned for one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneAnswer {
    /// Where in the export.
    pub at: Location,
    /// Scene.
    pub scene_id: u64,
    /// The batch the task/item/sample says it answers.
    pub batch_id: String,
    /// The one requested region this answer covers (a Segments.ai sample), or `None`: all
    /// of the scene's, each actor through the regions it touches ([`regions_of`]).
    pub region: Option<RegionId>,
    /// Whether the annotators submitted it: then every region it covers that no actor came
    /// through is declared empty. An unsubmitted answer declares nothing.
    pub submitted: bool,
    /// The actors drawn.
    pub actors: Vec<Actor>,
}

/// One object a tool returned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actor {
    /// Track ([`track_of`] the tool's object id).
    pub track_id: u64,
    /// Class (an id of the ingest's vocabulary, [`IngestOptions::classes`](tessera_labels::IngestOptions::classes)).
    pub class: ClassId,
    /// Box.
    pub bbox: RotatedBox,
    /// The high-level action, when the annotator gave one.
    pub action: Option<Action>,
}

/// A synthetic track id for a tool object id with no Tessera track: FNV-1a of the scene and
/// the id, with [`SYNTHETIC_TRACK_BIT`] set (Tessera's tracks never have it).
pub fn synthetic_track(scene_id: u64, object_id: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in scene_id.to_le_bytes().iter().chain(object_id.as_bytes()) {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h | SYNTHETIC_TRACK_BIT
}

/// The track of a tool object id: `track-<id>` (what Tessera exports, with `id` below
/// [`SYNTHETIC_TRACK_BIT`]) gives `id`, anything else a [`synthetic_track`].
pub fn track_of(scene_id: u64, object_id: &str) -> u64 {
    object_id
        .strip_prefix("track-")
        .and_then(|n| n.parse::<u64>().ok())
        .filter(|&n| n & SYNTHETIC_TRACK_BIT == 0)
        .unwrap_or_else(|| synthetic_track(scene_id, object_id))
}

/// The tool object id Tessera gives an actor of track `track_id`.
pub fn object_id(track_id: u64) -> String {
    format!("track-{track_id}")
}

/// The requested regions of `scene` an actor came through: those its box touches, else the
/// nearest (by the distance from the box centre to the region's rectangle), which the
/// margin check then judges.
pub fn regions_of(scene: &SceneRequest, bbox: &RotatedBox) -> Vec<RegionId> {
    let mut touched = Vec::new();
    scene.grid.cells_touched(bbox, &mut touched);
    let hit: Vec<RegionId> = touched.into_iter().filter(|r| scene.position(*r).is_some()).collect();
    if !hit.is_empty() {
        return hit;
    }
    let (x, y) = (bbox.x() as f64, bbox.y() as f64);
    let distance = |r: RegionId| {
        let b = scene.grid.bounds(r).expect("a requested region lies on its grid");
        let dx = (b.x_min - x).max(x - b.x_max).max(0.0);
        let dy = (b.y_min - y).max(y - b.y_max).max(0.0);
        dx.hypot(dy)
    };
    let nearest = scene.regions.iter().map(|q| q.region).min_by(|a, b| distance(*a).total_cmp(&distance(*b)));
    nearest.into_iter().collect()
}

/// The returned labels of `answers`, validated as `tessera labels ingest` validates a file.
pub fn assemble(
    path: &Path,
    request: &Request,
    answers: Vec<SceneAnswer>,
    options: &IngestOptions,
) -> Result<Returned, ImportError> {
    let mut by_scene: BTreeMap<(u64, Option<RegionId>), usize> = BTreeMap::new();
    let (mut rows, mut empty) = (Vec::new(), Vec::new());
    for a in answers {
        let scene = request.scene(a.scene_id).ok_or_else(|| ImportError::SceneNotInBatch {
            path: path.to_owned(),
            at: a.at,
            scene_id: a.scene_id,
            batch_id: request.batch_id.clone(),
        })?;
        let count = by_scene.entry((a.scene_id, a.region)).or_default();
        *count += usize::from(a.submitted);
        if *count > 1 {
            let (at, scene_id, count) = (a.at, a.scene_id, *count);
            return Err(ImportError::SeveralAnswers { path: path.to_owned(), at, scene_id, count });
        }
        let mut through = vec![false; scene.regions.len()];
        for &Actor { track_id, class, bbox, action } in &a.actors {
            let regions = match a.region {
                Some(r) => vec![r],
                None => regions_of(scene, &bbox),
            };
            for region in regions {
                let Some(p) = scene.position(region) else {
                    return Err(tessera_labels::IngestError::RegionNotRequested {
                        path: path.to_owned(),
                        at: a.at,
                        scene_id: a.scene_id,
                        region,
                    }
                    .into());
                };
                through[p] = true;
                rows.push((
                    a.at,
                    LabelRow {
                        scene_id: a.scene_id,
                        log_id: Some(scene.log_id),
                        batch_id: Some(a.batch_id.clone()),
                        region: Some(region),
                        track_id,
                        class,
                        bbox,
                        action,
                        speed: None,
                        distance: None,
                        lidar_points: None,
                        future: None,
                    },
                ));
            }
        }
        if a.submitted {
            let open = scene
                .regions
                .iter()
                .zip(&through)
                .filter(|(q, t)| !**t && a.region.is_none_or(|r| r == q.region));
            empty.extend(open.map(|(q, _)| (a.at, a.scene_id, q.region)));
        }
    }
    Ok(validate_rows(path, request, rows, empty, options)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tessera_ids_come_back_and_others_are_synthetic() {
        assert_eq!(track_of(3, &object_id(42)), 42);
        let s = track_of(3, "Xk29_aQ");
        assert_eq!(s & SYNTHETIC_TRACK_BIT, SYNTHETIC_TRACK_BIT);
        assert_eq!(s, track_of(3, "Xk29_aQ"), "stable");
        assert_ne!(s, track_of(4, "Xk29_aQ"), "scene-scoped");
        assert_eq!(track_of(3, "track-x") & SYNTHETIC_TRACK_BIT, SYNTHETIC_TRACK_BIT);
    }
}
