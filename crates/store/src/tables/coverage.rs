//! Which scenes a ground-truth directory covers.
//!
//! A ground truth is a directory of `labels` files with one row per actor, so a scene without
//! actors has no row: rows alone cannot tell "this scene is empty" from "this scene is not
//! here". A writer that knows the scenes it covers (`tessera sim`) therefore declares them in
//! `_coverage-<first>-<end>.json` files beside the labels (hidden from table readers):
//! `{"scenes": [[first, end]]}`, half-open ranges of scene ids. A directory covers the union of
//! its declarations and of the scenes with a row; a hand-made directory without a declaration
//! covers exactly the scenes with a label.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{StoreError, TableReadError, write_atomic};

/// Half-open ranges `[first, end)` of the scene ids a ground truth covers.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Coverage {
    /// The ranges, as written.
    pub scenes: Vec<[u64; 2]>,
}

impl Coverage {
    /// Whether `scene_id` lies in a range.
    pub fn contains(&self, scene_id: u64) -> bool {
        self.scenes.iter().any(|[a, b]| (*a..*b).contains(&scene_id))
    }

    /// Every scene id of the ranges, ascending (ranges may overlap).
    pub fn ids(&self) -> impl Iterator<Item = u64> + '_ {
        self.scenes.iter().flat_map(|[a, b]| *a..*b)
    }
}

/// The declaration file of scenes `first..end` in `dir`.
pub fn coverage_file(dir: &Path, first: u64, end: u64) -> PathBuf {
    dir.join(format!("_coverage-{first}-{end}.json"))
}

/// Writes the declaration that `dir` covers scenes `first..end` (atomically).
pub fn write_coverage(dir: &Path, first: u64, end: u64) -> Result<PathBuf, StoreError> {
    let mut json = serde_json::to_vec(&Coverage { scenes: vec![[first, end]] }).expect("coverage serialises");
    json.push(b'\n');
    Ok(write_atomic(coverage_file(dir, first, end), &json)?.path)
}

/// Every declaration in `dir`, merged. A missing directory declares nothing.
pub fn read_coverage(dir: &Path) -> Result<Coverage, TableReadError> {
    let io = |action, path: &Path| {
        let path = path.to_owned();
        move |source| TableReadError::Io { action, path, source }
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Coverage::default()),
        Err(e) => return Err(io("listing", dir)(e)),
    };
    let mut paths = Vec::new();
    for entry in entries {
        let entry = entry.map_err(io("listing", dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with("_coverage-") && name.ends_with(".json") {
            paths.push(entry.path());
        }
    }
    paths.sort();
    let mut out = Coverage::default();
    for path in paths {
        let text = std::fs::read_to_string(&path).map_err(io("reading", &path))?;
        let c: Coverage = serde_json::from_str(&text).map_err(|e| TableReadError::Invalid {
            path: path.clone(),
            row: 0,
            problem: format!("not a coverage declaration: {e}"),
        })?;
        if let Some([a, b]) = c.scenes.iter().find(|[a, b]| a > b) {
            return Err(TableReadError::Invalid {
                path,
                row: 0,
                problem: format!("range [{a}, {b}) is reversed"),
            });
        }
        out.scenes.extend(c.scenes);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn declarations_round_trip_and_merge() {
        let dir = std::env::temp_dir().join(format!("tessera-coverage-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_coverage(&dir, 0, 3).unwrap();
        write_coverage(&dir, 10, 12).unwrap();
        let c = read_coverage(&dir).unwrap();
        assert_eq!(c.ids().collect::<Vec<_>>(), [0, 1, 2, 10, 11]);
        assert!(c.contains(11) && !c.contains(12) && !c.contains(5));
        assert!(write_coverage(&dir, 0, 3).is_err(), "never overwritten");
        std::fs::write(dir.join("_coverage-9-1.json"), "{\"scenes\": [[9, 1]]}").unwrap();
        assert!(matches!(read_coverage(&dir), Err(TableReadError::Invalid { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(read_coverage(&dir).unwrap(), Coverage::default());
    }
}
