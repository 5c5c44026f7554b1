//! What a batch asks the annotators for: per scene, its grid and the requested regions.
//!
//! A [`Request`] is built from the selector's [`Batch`] plus every requested scene's extent
//! (the grid of a scene lies over its own extent; the batch rows carry only `f32` region
//! bounds, which are checked against the grid but never used for geometry, so the oracle
//! applies exactly the `f64` rule of [`cells_touched`](tessera_core::geometry::cells_touched)).
//! Scenes are sorted by id and each scene's regions by row-major index, so everything derived
//! from a request (oracle answers, attribution, ledger rows) is deterministic.

use std::collections::BTreeMap;

use tessera_core::geometry::GridShape;
use tessera_core::{Domain, ErrorDomain, Extent, Grid, RegionId};
use tessera_store::tables::Batch;

/// One requested region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RequestedRegion {
    /// The region.
    pub region: RegionId,
    /// Row-major index `row · W + col`.
    pub index: u32,
    /// The selector's marginal estimated cost.
    pub est_cost: f64,
}

/// The requested regions of one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneRequest {
    /// Scene.
    pub scene_id: u64,
    /// Drive log.
    pub log_id: u64,
    /// The scene key from the batch (where the annotator finds the scene's sensor data;
    /// `None`: the scene has none).
    pub scene_key: Option<String>,
    /// The grid over the scene's extent.
    pub grid: Grid,
    /// Requested regions, ascending by index (never empty).
    pub regions: Vec<RequestedRegion>,
}

impl SceneRequest {
    /// The requested region with this id, if any.
    pub fn position(&self, region: RegionId) -> Option<usize> {
        self.regions.binary_search_by_key(&region, |r| r.region).ok()
    }
}

/// A batch's request: identity and the requested regions, scene by scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    /// Batch id.
    pub batch_id: String,
    /// Active-learning iteration.
    pub iteration: u32,
    /// Strategy that chose the regions.
    pub strategy: String,
    /// Model version whose scores chose them.
    pub model_version: String,
    /// Grid shape of every region.
    pub shape: GridShape,
    /// Scenes, ascending by id.
    pub scenes: Vec<SceneRequest>,
}

/// Why a batch could not be turned into a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RequestError {
    /// No extent is known for a requested scene.
    #[error("batch {batch_id}: no extent known for scene {scene_id}")]
    UnknownExtent {
        /// Batch.
        batch_id: String,
        /// Scene.
        scene_id: u64,
    },
    /// A row names a region outside the grid.
    #[error("batch {batch_id}: row {row}: region ({region_row}, {region_col}) is outside the {shape} grid")]
    OutsideGrid {
        /// Batch.
        batch_id: String,
        /// Row of the batch (0-based).
        row: usize,
        /// Region row.
        region_row: u16,
        /// Region column.
        region_col: u16,
        /// Grid.
        shape: GridShape,
    },
    /// Two rows of one scene carry different scene keys.
    #[error(
        "batch {batch_id}: row {row}: scene {scene_id} has scene key {found:?}, an earlier row {first:?}"
    )]
    KeyMismatch {
        /// Batch.
        batch_id: String,
        /// Row.
        row: usize,
        /// Scene.
        scene_id: u64,
        /// The first row's key.
        first: Option<String>,
        /// This row's key.
        found: Option<String>,
    },
    /// A region is requested twice.
    #[error("batch {batch_id}: row {row}: scene {scene_id} {region} is requested twice")]
    Duplicate {
        /// Batch.
        batch_id: String,
        /// Row of the second occurrence.
        row: usize,
        /// Scene.
        scene_id: u64,
        /// Region.
        region: RegionId,
    },
    /// A row's bounds disagree with the grid over the scene's extent (wrong extent given).
    #[error(
        "batch {batch_id}: row {row}: scene {scene_id} {region}: bounds {found:?} differ from the grid's {expected:?}"
    )]
    BoundsMismatch {
        /// Batch.
        batch_id: String,
        /// Row.
        row: usize,
        /// Scene.
        scene_id: u64,
        /// Region.
        region: RegionId,
        /// `[x_min, x_max, y_min, y_max]` in the batch.
        found: [f32; 4],
        /// The same from the grid.
        expected: [f32; 4],
    },
    /// A row's estimated cost is NaN, infinite or negative.
    #[error("batch {batch_id}: row {row}: est_cost {value} is not a finite non-negative cost")]
    BadCost {
        /// Batch.
        batch_id: String,
        /// Row.
        row: usize,
        /// Value.
        value: f64,
    },
}

impl ErrorDomain for RequestError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

/// Tolerance (m) between a batch row's `f32` bounds and the grid's `f64` bounds.
pub const BOUNDS_TOLERANCE_M: f64 = 1e-3;

impl Request {
    /// The request of `batch`, with each scene's extent from `extent_of`.
    pub fn from_batch(
        batch: &Batch,
        extent_of: impl Fn(u64) -> Option<Extent>,
    ) -> Result<Self, RequestError> {
        let id = || batch.batch_id.clone();
        let mut scenes: BTreeMap<u64, SceneRequest> = BTreeMap::new();
        for (row, r) in batch.rows.iter().enumerate() {
            let region = RegionId { row: r.region_row, col: r.region_col };
            if !r.est_cost.is_finite() || r.est_cost < 0.0 {
                return Err(RequestError::BadCost { batch_id: id(), row, value: r.est_cost });
            }
            let scene = match scenes.get_mut(&r.scene_id) {
                Some(s) => s,
                None => {
                    let extent = extent_of(r.scene_id).ok_or_else(|| RequestError::UnknownExtent {
                        batch_id: id(),
                        scene_id: r.scene_id,
                    })?;
                    let grid = Grid::new(extent, batch.grid);
                    let s = SceneRequest {
                        scene_id: r.scene_id,
                        log_id: r.log_id,
                        scene_key: r.scene_key.clone(),
                        grid,
                        regions: Vec::new(),
                    };
                    scenes.entry(r.scene_id).or_insert(s)
                }
            };
            if scene.scene_key != r.scene_key {
                return Err(RequestError::KeyMismatch {
                    batch_id: id(),
                    row,
                    scene_id: r.scene_id,
                    first: scene.scene_key.clone(),
                    found: r.scene_key.clone(),
                });
            }
            let outside = || RequestError::OutsideGrid {
                batch_id: id(),
                row,
                region_row: r.region_row,
                region_col: r.region_col,
                shape: batch.grid,
            };
            let index = scene.grid.index(region).map_err(|_| outside())?;
            let b = scene.grid.bounds(region).map_err(|_| outside())?;
            let expected = [b.x_min as f32, b.x_max as f32, b.y_min as f32, b.y_max as f32];
            let found = [r.x_min, r.x_max, r.y_min, r.y_max];
            if expected.iter().zip(&found).any(|(e, f)| ((e - f) as f64).abs() > BOUNDS_TOLERANCE_M) {
                let scene_id = r.scene_id;
                return Err(RequestError::BoundsMismatch {
                    batch_id: id(),
                    row,
                    scene_id,
                    region,
                    found,
                    expected,
                });
            }
            if scene.regions.iter().any(|q| q.region == region) {
                return Err(RequestError::Duplicate { batch_id: id(), row, scene_id: r.scene_id, region });
            }
            scene.regions.push(RequestedRegion { region, index, est_cost: r.est_cost });
        }
        let mut scenes: Vec<SceneRequest> = scenes.into_values().collect();
        for s in &mut scenes {
            s.regions.sort_by_key(|r| r.index);
        }
        Ok(Self {
            batch_id: batch.batch_id.clone(),
            iteration: batch.iteration,
            strategy: batch.strategy.clone(),
            model_version: batch.model_version.clone(),
            shape: batch.grid,
            scenes,
        })
    }

    /// The scene with this id, if requested.
    pub fn scene(&self, scene_id: u64) -> Option<&SceneRequest> {
        self.scenes.binary_search_by_key(&scene_id, |s| s.scene_id).ok().map(|i| &self.scenes[i])
    }

    /// Requested regions over all scenes.
    pub fn region_count(&self) -> usize {
        self.scenes.iter().map(|s| s.regions.len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use tessera_core::Rect;
    use tessera_store::tables::BatchRow;

    use super::*;

    fn batch(keys: [Option<&str>; 3]) -> Batch {
        let grid = Grid::new(Extent::default(), GridShape::new(2, 2).unwrap());
        let rows = [(1, 0, 0), (1, 1, 1), (2, 0, 1)]
            .into_iter()
            .zip(keys)
            .map(|((scene, row, col), key)| {
                let region = RegionId { row, col };
                let b: Rect = grid.bounds(region).unwrap();
                BatchRow::new((scene, 9, 0), region, b, 1.0, 0.5).with_scene_key(key.unwrap_or(""))
            })
            .collect();
        Batch {
            batch_id: "b".into(),
            iteration: 1,
            strategy: "fine".into(),
            model_version: "m".into(),
            grid: grid.shape(),
            rows,
        }
    }

    #[test]
    fn each_scene_request_carries_its_key() {
        let r = Request::from_batch(&batch([Some("s3://a#1"), Some("s3://a#1"), None]), |_| {
            Some(Extent::default())
        })
        .unwrap();
        assert_eq!(r.scene(1).unwrap().scene_key.as_deref(), Some("s3://a#1"));
        assert_eq!(r.scene(2).unwrap().scene_key, None);
    }

    #[test]
    fn two_keys_for_one_scene_are_refused() {
        let e = Request::from_batch(&batch([Some("s3://a#1"), Some("s3://a#2"), None]), |_| {
            Some(Extent::default())
        })
        .unwrap_err();
        assert!(matches!(e, RequestError::KeyMismatch { row: 1, scene_id: 1, .. }), "{e}");
    }
}
