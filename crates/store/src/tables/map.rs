//! Rows of the `map` table: each scene's street map as areas (closed polygons) and lines
//! (open polylines) in the ego frame, one row per element (`schemas/tables/map.json`).
//!
//! A map directory is read like a ground truth: a scene is *covered* when its map is known —
//! it has an element, or the directory's coverage declarations (`_coverage-*.json`,
//! [`super::coverage`]) name it — so "this scene's map is empty" is never confused with
//! "this scene's map is not here". Readers that draw a map ask for exactly the scenes they
//! draw ([`SceneMaps::require`]).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::ArrayBuilder;
use arrow_array::builder::{BooleanBuilder, Float32Builder, ListBuilder, StringBuilder, UInt64Builder};
use arrow_array::types::{Float32Type, UInt64Type};
use arrow_array::{Array, ArrayRef, BooleanArray, RecordBatch};
use arrow_schema::{DataType, Field};
use tessera_core::{Domain, ErrorDomain};
use tessera_schema::Table;

use super::coverage::read_coverage;
use crate::{StoreError, TableReadError, layout, read_rows};

/// One map element of a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct MapElement {
    /// What it is (`road`, `sidewalk`, `lane_line`, …; see the schema); non-empty.
    pub kind: String,
    /// An area (polygon, ≥ 3 vertices) or a line (polyline, ≥ 2 vertices).
    pub closed: bool,
    /// The vertices, `[x, y]` in metres (ego frame), all finite.
    pub points: Vec<[f32; 2]>,
}

impl MapElement {
    /// Whether the element is well formed: a kind, enough vertices, finite coordinates.
    pub fn check(&self) -> Result<(), String> {
        if self.kind.is_empty() {
            return Err("empty kind".into());
        }
        let least = if self.closed { 3 } else { 2 };
        if self.points.len() < least {
            let what = if self.closed { "an area" } else { "a line" };
            return Err(format!("{what} needs at least {least} vertices, it has {}", self.points.len()));
        }
        if let Some((i, p)) =
            self.points.iter().enumerate().find(|(_, p)| !p[0].is_finite() || !p[1].is_finite())
        {
            return Err(format!("vertex {i} is not finite: ({}, {})", p[0], p[1]));
        }
        Ok(())
    }
}

/// Accumulates map elements into `map` record batches.
#[derive(Debug, Default)]
pub struct MapBuilder {
    scene_id: UInt64Builder,
    kind: StringBuilder,
    closed: BooleanBuilder,
    x: ListBuilder<Float32Builder>,
    y: ListBuilder<Float32Builder>,
}

impl MapBuilder {
    /// An empty builder.
    pub fn new() -> Self {
        let list = || {
            ListBuilder::new(Float32Builder::new())
                .with_field(Field::new_list_field(DataType::Float32, false))
        };
        Self {
            scene_id: UInt64Builder::new(),
            kind: StringBuilder::new(),
            closed: BooleanBuilder::new(),
            x: list(),
            y: list(),
        }
    }

    /// Rows so far.
    pub fn len(&self) -> usize {
        self.scene_id.len()
    }

    /// Whether no row was pushed since the last [`Self::finish`].
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Appends one element of `scene_id`.
    pub fn push(&mut self, scene_id: u64, e: &MapElement) {
        self.scene_id.append_value(scene_id);
        self.kind.append_value(&e.kind);
        self.closed.append_value(e.closed);
        for p in &e.points {
            self.x.values().append_value(p[0]);
            self.y.values().append_value(p[1]);
        }
        self.x.append(true);
        self.y.append(true);
    }

    /// The rows so far as one batch (the builder is empty after).
    pub fn finish(&mut self) -> Result<RecordBatch, StoreError> {
        let columns: Vec<ArrayRef> = vec![
            Arc::new(self.scene_id.finish()),
            Arc::new(self.kind.finish()),
            Arc::new(self.closed.finish()),
            Arc::new(self.x.finish()),
            Arc::new(self.y.finish()),
        ];
        RecordBatch::try_new(Table::Map.schema(), columns)
            .map_err(|source| StoreError::Arrow { table: "map", source })
    }
}

/// Every element of a `map` Parquet file, with its scene, validated ([`MapElement::check`]).
pub fn read_map_file(path: &Path) -> Result<Vec<(u64, MapElement)>, TableReadError> {
    read_rows(path, |c, out| {
        let scene = c.prim::<UInt64Type>("scene_id")?;
        let kind = c.string("kind")?;
        let closed =
            c.batch().column_by_name("closed").and_then(|a| a.as_any().downcast_ref::<BooleanArray>());
        let closed = match closed {
            Some(a) if a.null_count() == 0 => a,
            Some(_) => return Err(c.invalid(0, "null in required column closed")),
            None => {
                return Err(TableReadError::Column {
                    path: path.to_owned(),
                    column: "closed",
                    problem: "missing, or not of type bool".into(),
                });
            }
        };
        let (xs, ys) = (c.list("x", true)?, c.list("y", true)?);
        for i in 0..c.len() {
            let (x, y) =
                (c.list_values::<Float32Type>(xs, "x", i)?, c.list_values::<Float32Type>(ys, "y", i)?);
            if x.len() != y.len() {
                return Err(c.invalid(i, format!("x has {} vertices, y {}", x.len(), y.len())));
            }
            if x.null_count() + y.null_count() > 0 {
                return Err(c.invalid(i, "a null vertex coordinate"));
            }
            let e = MapElement {
                kind: kind.value(i).to_owned(),
                closed: closed.value(i),
                points: x.values().iter().zip(y.values().iter()).map(|(&x, &y)| [x, y]).collect(),
            };
            e.check().map_err(|p| c.invalid(i, format!("scene {}: {p}", scene.value(i))))?;
            out.push((scene.value(i), e));
        }
        Ok(())
    })
}

/// Why a map directory could not be read.
#[derive(Debug, thiserror::Error)]
pub enum MapReadError {
    /// A file could not be read, or a row is not a valid element.
    #[error(transparent)]
    File(#[from] TableReadError),
    /// The map directory does not exist.
    #[error("map {0}: no such directory")]
    Missing(PathBuf),
    /// The directory holds no map file and declares no scene.
    #[error("map {0}: no map files (*.parquet) and no coverage declaration (_coverage-*.json)")]
    Empty(PathBuf),
    /// Scenes that must be covered are not.
    #[error("the map {dir} does not cover {count} of the scenes asked for, the first: {first:?}")]
    Uncovered {
        /// The directory.
        dir: PathBuf,
        /// How many are not covered.
        count: usize,
        /// The first of them (at most 5), ascending.
        first: Vec<u64>,
    },
}

impl ErrorDomain for MapReadError {
    fn domain(&self) -> Domain {
        match self {
            MapReadError::File(e) => e.domain(),
            _ => Domain::User,
        }
    }
}

/// The maps of a set of scenes, by scene id (a covered scene without elements maps to an
/// empty list).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneMaps {
    dir: PathBuf,
    scenes: BTreeMap<u64, Vec<MapElement>>,
}

impl SceneMaps {
    /// Reads every visible `*.parquet` file of `dir` (the `map` table, as `tessera sim`
    /// writes to `OUT/map/`) and its coverage declarations, keeping only the scenes in `only`
    /// when given. Elements keep their file order.
    pub fn read_dir(dir: &Path, only: Option<&BTreeSet<u64>>) -> Result<Self, MapReadError> {
        if !dir.is_dir() {
            return Err(MapReadError::Missing(dir.to_owned()));
        }
        let files = layout::parquet_files(dir)?;
        let declared = read_coverage(dir)?;
        if files.is_empty() && declared.scenes.is_empty() {
            return Err(MapReadError::Empty(dir.to_owned()));
        }
        let wanted = |id: &u64| only.is_none_or(|o| o.contains(id));
        let mut scenes: BTreeMap<u64, Vec<MapElement>> = BTreeMap::new();
        match only {
            Some(o) => o.iter().filter(|id| declared.contains(**id)).for_each(|&id| {
                scenes.entry(id).or_default();
            }),
            None => declared.ids().for_each(|id| {
                scenes.entry(id).or_default();
            }),
        }
        for path in files {
            for (scene, e) in read_map_file(&path)? {
                if wanted(&scene) {
                    scenes.entry(scene).or_default().push(e);
                }
            }
        }
        Ok(Self { dir: dir.to_owned(), scenes })
    }

    /// The elements of `scene_id`, if its map is covered.
    pub fn get(&self, scene_id: u64) -> Option<&[MapElement]> {
        self.scenes.get(&scene_id).map(Vec::as_slice)
    }

    /// Scenes covered.
    pub fn len(&self) -> usize {
        self.scenes.len()
    }

    /// Whether no scene is covered.
    pub fn is_empty(&self) -> bool {
        self.scenes.is_empty()
    }

    /// Refuses unless every scene of `scene_ids` is covered, naming the first missing.
    pub fn require(&self, scene_ids: impl IntoIterator<Item = u64>) -> Result<(), MapReadError> {
        let missing: BTreeSet<u64> =
            scene_ids.into_iter().filter(|id| !self.scenes.contains_key(id)).collect();
        if missing.is_empty() {
            return Ok(());
        }
        Err(MapReadError::Uncovered {
            dir: self.dir.clone(),
            count: missing.len(),
            first: missing.into_iter().take(5).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ParquetFile, WriteOptions};

    fn area(kind: &str, pts: &[[f32; 2]]) -> MapElement {
        MapElement { kind: kind.into(), closed: true, points: pts.to_vec() }
    }

    fn write(dir: &Path, name: &str, rows: &[(u64, MapElement)]) {
        let mut b = MapBuilder::new();
        rows.iter().for_each(|(s, e)| b.push(*s, e));
        let mut f = ParquetFile::create(Table::Map, dir.join(name), WriteOptions::default()).unwrap();
        f.write(&b.finish().unwrap()).unwrap();
        f.commit().unwrap();
    }

    #[test]
    fn elements_round_trip_through_parquet_in_file_order() {
        let dir = tessera_testkit::TempDir::new("store-map");
        let road = area("road", &[[-1.0, -2.0], [3.5, -2.0], [3.5, 2.0], [-1.0, 2.0]]);
        let line =
            MapElement { kind: "lane_line".into(), closed: false, points: vec![[0.0, 0.0], [9.0, 0.25]] };
        write(dir.path(), "part-0.parquet", &[(7, road.clone()), (7, line.clone()), (9, road.clone())]);
        let maps = SceneMaps::read_dir(dir.path(), None).unwrap();
        assert_eq!(maps.get(7), Some(&[road.clone(), line][..]));
        assert_eq!(maps.get(9), Some(&[road][..]));
        assert_eq!(maps.get(8), None);
        assert!(maps.require([7, 9]).is_ok());
        let err = maps.require([7, 8, 10]).unwrap_err().to_string();
        assert!(err.contains("does not cover 2 of the scenes") && err.contains("[8, 10]"), "{err}");
    }

    #[test]
    fn a_declared_scene_without_elements_is_covered_and_empty() {
        let dir = tessera_testkit::TempDir::new("store-map");
        crate::tables::write_coverage(dir.path(), 0, 3).unwrap();
        write(dir.path(), "part-0.parquet", &[(1, area("junction", &[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]))]);
        let only: BTreeSet<u64> = [0, 1, 5].into();
        let maps = SceneMaps::read_dir(dir.path(), Some(&only)).unwrap();
        assert_eq!(maps.get(0), Some(&[][..]));
        assert_eq!(maps.get(1).map(<[_]>::len), Some(1));
        assert_eq!(maps.get(2), None, "not asked for");
        assert!(maps.require([5]).is_err());
    }

    #[test]
    fn bad_elements_are_refused_naming_file_row_and_problem() {
        let cases = [
            (area("road", &[[0.0, 0.0], [1.0, 0.0]]), "an area needs at least 3 vertices, it has 2"),
            (
                MapElement { kind: "lane_line".into(), closed: false, points: vec![[0.0, 0.0]] },
                "a line needs at least 2",
            ),
            (area("road", &[[0.0, 0.0], [f32::NAN, 0.0], [1.0, 1.0]]), "vertex 1 is not finite"),
            (area("road", &[[0.0, 0.0], [f32::INFINITY, 0.0], [1.0, 1.0]]), "vertex 1 is not finite"),
            (area("", &[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), "empty kind"),
        ];
        for (bad, expected) in cases {
            let dir = tessera_testkit::TempDir::new("store-map");
            let good = area("road", &[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]);
            write(dir.path(), "part-0.parquet", &[(3, good), (4, bad)]);
            let err = SceneMaps::read_dir(dir.path(), None).unwrap_err().to_string();
            assert!(
                err.contains("part-0.parquet") && err.contains("row 1") && err.contains(expected),
                "{err}"
            );
            assert!(err.contains("scene 4"), "{err}");
        }
    }

    #[test]
    fn a_missing_or_empty_directory_is_an_error() {
        let dir = tessera_testkit::TempDir::new("store-map");
        let missing = dir.path().join("nope");
        assert!(matches!(SceneMaps::read_dir(&missing, None), Err(MapReadError::Missing(_))));
        assert!(matches!(SceneMaps::read_dir(dir.path(), None), Err(MapReadError::Empty(_))));
    }
}
