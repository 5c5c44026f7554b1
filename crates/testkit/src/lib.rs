//! What the workspace's tests share, so that each helper exists once: temporary directories,
//! recursive file listings, and the dense-sampling reference of which cells a box touches.
//!
//! A dev-dependency only (`publish = false`): nothing here is part of Tessera's interface, and
//! nothing here is used to produce a result — only to check one.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use tessera_core::{Grid, RegionId, RotatedBox};

/// A fresh directory under the system temp dir, unique to this process, call and `name`;
/// removed on drop (also when the test panics).
#[derive(Debug)]
pub struct TempDir(pub PathBuf);

impl TempDir {
    /// Creates `<temp>/tessera-test-<pid>-<n>-<name>`.
    pub fn new(name: &str) -> Self {
        Self::new_in(&std::env::temp_dir(), name)
    }

    /// Creates `<base>/tessera-test-<pid>-<n>-<name>`.
    pub fn new_in(base: &Path, name: &str) -> Self {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let dir = base.join(format!("tessera-test-{}-{n}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("creating a temporary directory");
        Self(dir)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Where scratch files cost no disk work (`fsync` is free): `/dev/shm` where it exists, else
/// the system temp dir — for benchmarks that measure an encoder, not a disk.
pub fn memory_backed_temp_dir() -> PathBuf {
    let shm = PathBuf::from("/dev/shm");
    if shm.is_dir() { shm } else { std::env::temp_dir() }
}

/// Every file under `dir`, recursively (hidden ones included), sorted; none if `dir` is
/// missing.
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).into_iter().flatten() {
            let path = entry.expect("listing a directory").path();
            if path.is_dir() {
                walk(&path, out);
            } else {
                out.push(path);
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, &mut out);
    out.sort();
    out
}

/// Every `*.parquet` file under `dir`, recursively, sorted.
pub fn parquet_files_under(dir: &Path) -> Vec<PathBuf> {
    files_under(dir).into_iter().filter(|p| p.extension().is_some_and(|x| x == "parquet")).collect()
}

/// The cells hit by a lattice of points strictly inside the box, `step` apart in the box's
/// frame: an independent reference for [`tessera_core::geometry::cells_touched`] (it misses only
/// slivers thinner than `step`).
pub fn sampled_cells(b: &RotatedBox, grid: &Grid, step: f64) -> BTreeSet<RegionId> {
    let (l, w) = (b.length() as f64, b.width() as f64);
    let (nl, nw) = ((l / step).ceil() as usize, (w / step).ceil() as usize);
    let (s, c) = (b.heading() as f64).sin_cos();
    let mut cells = BTreeSet::new();
    for i in 0..nl {
        let a = -l / 2.0 + (i as f64 + 0.5) * l / nl as f64;
        for j in 0..nw {
            let bb = -w / 2.0 + (j as f64 + 0.5) * w / nw as f64;
            let (x, y) = (b.x() as f64 + a * c - bb * s, b.y() as f64 + a * s + bb * c);
            if let Some(r) = grid.cell_of(x, y) {
                cells.insert(r);
            }
        }
    }
    cells
}

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_core::Extent;
    use tessera_core::geometry::GridShape;

    #[test]
    fn a_temp_dir_is_fresh_listed_and_removed() {
        let d = TempDir::new("kit");
        std::fs::create_dir_all(d.path().join("a/b")).unwrap();
        for f in ["a/b/x.parquet", "a/y.txt", "z.parquet"] {
            std::fs::write(d.path().join(f), b"").unwrap();
        }
        let rel = |v: Vec<PathBuf>| -> Vec<String> {
            v.iter().map(|p| p.strip_prefix(d.path()).unwrap().display().to_string()).collect()
        };
        assert_eq!(rel(files_under(d.path())), ["a/b/x.parquet", "a/y.txt", "z.parquet"]);
        assert_eq!(rel(parquet_files_under(d.path())), ["a/b/x.parquet", "z.parquet"]);
        let path = d.path().to_owned();
        drop(d);
        assert!(!path.exists());
    }

    #[test]
    fn sampling_finds_the_cells_of_an_axis_aligned_box() {
        let grid = Grid::new(Extent::new(0.0, 10.0, 0.0, 10.0).unwrap(), GridShape::new(2, 2).unwrap());
        // x in [4, 6], y in [1, 2]: the two lower cells.
        let b = RotatedBox::new(5.0, 1.5, 2.0, 1.0, 0.0).unwrap();
        let cells: Vec<RegionId> = sampled_cells(&b, &grid, 0.05).into_iter().collect();
        assert_eq!(cells, [RegionId { row: 0, col: 0 }, RegionId { row: 0, col: 1 }]);
    }
}
