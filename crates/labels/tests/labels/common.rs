//! Shared fixtures.

use std::path::{Path, PathBuf};

use tessera_core::geometry::GridShape;
use tessera_core::rng::Rng;
use tessera_core::{ClassId, Extent, Grid, RegionId, RotatedBox};
use tessera_labels::Request;
use tessera_select::{Batch, BatchRow};
use tessera_store::LabelRow;

pub use tessera_testkit::TempDir;

/// A ground-truth actor.
pub fn actor(scene_id: u64, track_id: u64, class: ClassId, b: RotatedBox) -> LabelRow {
    LabelRow {
        scene_id,
        log_id: Some(scene_id / 10),
        batch_id: None,
        region: None,
        track_id,
        class,
        bbox: b,
        action: None,
        speed: Some(1.0),
        distance: None,
        lidar_points: None,
        future: None,
    }
}

/// Random actors of a scene over `extent` (some straddling the extent's edge).
pub fn random_actors(seed: u64, scene_id: u64, extent: Extent, n: usize) -> Vec<LabelRow> {
    let mut r = Rng::new(seed, "actors", scene_id);
    let e = extent.rect();
    let u = |r: &mut Rng| r.below(1 << 20) as f64 / (1 << 20) as f64;
    (0..n)
        .map(|k| {
            let x = e.x_min - 3.0 + u(&mut r) * (extent.width() + 6.0);
            let y = e.y_min - 3.0 + u(&mut r) * (extent.height() + 6.0);
            let b = RotatedBox::new(
                x as f32,
                y as f32,
                (0.5 + u(&mut r) * 8.0) as f32,
                (0.4 + u(&mut r) * 3.0) as f32,
                (u(&mut r) * 7.0 - 3.5) as f32,
            )
            .unwrap();
            actor(scene_id, scene_id * 1000 + k as u64, ClassId::from_index(r.below(3) as usize).unwrap(), b)
        })
        .collect()
}

/// A batch requesting `regions` of each scene (all on `extent`), est_cost 1 per region.
pub fn batch(
    id: &str,
    iteration: u32,
    shape: GridShape,
    extent: Extent,
    scenes: &[(u64, Vec<RegionId>)],
) -> Batch {
    let mut rows = Vec::new();
    for (scene_id, regions) in scenes {
        let grid = Grid::new(extent, shape);
        for &region in regions {
            let b = grid.bounds(region).unwrap();
            rows.push(BatchRow::new((*scene_id, scene_id / 10, 1_700_000_000_000_000), region, b, 1.0, 0.5));
        }
    }
    Batch {
        batch_id: id.into(),
        iteration,
        strategy: "fine".into(),
        model_version: "sim-v1".into(),
        grid: shape,
        rows,
    }
}

/// The request of [`batch`] with every scene on `extent`.
pub fn request(
    id: &str,
    iteration: u32,
    shape: GridShape,
    extent: Extent,
    scenes: &[(u64, Vec<RegionId>)],
) -> Request {
    Request::from_batch(&batch(id, iteration, shape, extent, scenes), |_| Some(extent)).unwrap()
}

pub fn rid(row: u16, col: u16) -> RegionId {
    RegionId { row, col }
}

/// Every file under `dir` (recursively) with its bytes, sorted by path.
pub fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    fn walk(d: &Path, out: &mut Vec<(PathBuf, Vec<u8>)>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    walk(dir, &mut out);
    out.sort();
    out
}
