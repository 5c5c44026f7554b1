//! The partial-supervision manifest (paper eq. 2 and 6): per labeled scene, which regions
//! are labeled, at the grid and at the anchor resolution.
//!
//! One Parquet row per scene with a ledger row (spec: `schemas/tables/manifest.json`,
//! table `manifest`), written atomically (hidden in-progress name, fsync, rename):
//!
//! * `region_mask`: `list<uint8>` of `H·W` values, row-major (`row · W + col`, rows along
//!   `y`), 1 = labeled. A byte per region (400 bytes at the paper's 20×20) reads as a plain
//!   integer list in DuckDB, Polars and pyarrow, no bit unpacking.
//! * the **anchor-resolution mask** is stored factorised: `anchor_row_cell` (R values) and
//!   `anchor_col_cell` (C values) give the grid row/column holding each anchor row's and
//!   column's centre ([`Grid::anchor_cells`]), so
//!   `anchor_mask[r, c] = region_mask[anchor_row_cell[r] · W + anchor_col_cell[c]]` — one
//!   numpy gather (`python/tessera_manifest/reader.py`). R + C integers instead of R·C bits,
//!   and the border rule is decided once, here, by the core.
//! * `track_ids`: the distinct actors returned for the scene; the labels themselves are in
//!   the ledger's `_labels/batch-<batch_id>.parquet` files of `batch_ids`.
//!
//! A trainer multiplies its per-anchor detection and background losses by `anchor_mask`,
//! and keeps only the labels of `track_ids`, then **sums** (not averages) over the scene.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::{Arc, OnceLock};

use arrow_array::builder::{ListBuilder, StringBuilder, UInt8Builder, UInt16Builder, UInt64Builder};
use arrow_array::{ArrayRef, Float32Array, RecordBatch, UInt16Array, UInt32Array, UInt64Array};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use tessera_core::geometry::GridShape;
use tessera_core::{Domain, ErrorDomain, Extent, Grid};
use tessera_schema::{TABLE_KEY, TableSpec, VERSION_KEY};

use crate::files::{self, FileError};
use crate::ledger::LedgerState;

/// The manifest table's spec (embedded `schemas/tables/manifest.json`).
pub const SPEC_JSON: &str = include_str!("../../../schemas/tables/manifest.json");

/// One labeled scene.
#[derive(Debug, Clone, PartialEq)]
pub struct ManifestRow {
    /// Scene.
    pub scene_id: u64,
    /// Latest iteration that labeled a region of it.
    pub last_iteration: u32,
    /// The grid over the scene's extent.
    pub grid: Grid,
    /// `H·W` flags, row-major, 1 = labeled.
    pub region_mask: Vec<u8>,
    /// Anchor rows R.
    pub anchor_rows: u16,
    /// Anchor columns C.
    pub anchor_cols: u16,
    /// Grid row of each anchor row.
    pub anchor_row_cell: Vec<u16>,
    /// Grid column of each anchor column.
    pub anchor_col_cell: Vec<u16>,
    /// Distinct actors returned, ascending.
    pub track_ids: Vec<u64>,
    /// Batches that labeled it, ascending.
    pub batch_ids: Vec<String>,
}

impl ManifestRow {
    /// Labeled regions.
    pub fn labeled_regions(&self) -> u32 {
        self.region_mask.iter().map(|&m| m as u32).sum()
    }

    /// The expanded `R × C` anchor mask, row-major.
    pub fn anchor_mask(&self) -> Vec<bool> {
        let w = self.grid.shape().cols() as usize;
        let mut out = Vec::with_capacity(self.anchor_row_cell.len() * self.anchor_col_cell.len());
        for &r in &self.anchor_row_cell {
            out.extend(
                self.anchor_col_cell.iter().map(|&c| self.region_mask[r as usize * w + c as usize] == 1),
            );
        }
        out
    }
}

/// Why a manifest could not be built or written.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    /// No extent is known for a labeled scene.
    #[error("no extent known for labeled scene {scene_id}")]
    UnknownExtent {
        /// Scene.
        scene_id: u64,
    },
    /// A scene was labeled on two grid shapes.
    #[error("scene {scene_id} was labeled on grids {first} and {second}")]
    GridMismatch {
        /// Scene.
        scene_id: u64,
        /// One shape.
        first: GridShape,
        /// Another.
        second: GridShape,
    },
    /// The anchor map has no rows or columns.
    #[error("anchor map {rows}x{cols} must have at least one row and column")]
    EmptyAnchors {
        /// Rows.
        rows: u16,
        /// Columns.
        cols: u16,
    },
    /// Arrow refused to build the batch (a bug).
    #[error("building the manifest batch: {0}")]
    Arrow(#[from] arrow_schema::ArrowError),
    /// Writing failed.
    #[error(transparent)]
    File(#[from] FileError),
}

impl ErrorDomain for ManifestError {
    fn domain(&self) -> Domain {
        match self {
            ManifestError::Arrow(_) => Domain::Internal,
            ManifestError::File(e) => e.domain(),
            _ => Domain::User,
        }
    }
}

/// The manifest's parsed spec.
pub fn spec() -> &'static TableSpec {
    static SPEC: OnceLock<TableSpec> = OnceLock::new();
    SPEC.get_or_init(|| TableSpec::parse(SPEC_JSON).expect("embedded manifest spec parses (tested)"))
}

/// The manifest's Arrow schema, with the spec's metadata like every Tessera table.
pub fn schema() -> SchemaRef {
    static SCHEMA: OnceLock<SchemaRef> = OnceLock::new();
    SCHEMA
        .get_or_init(|| {
            use DataType::*;
            let list = |t: DataType| List(Arc::new(Field::new_list_field(t, false)));
            let cols = [
                ("scene_id", UInt64),
                ("last_iteration", UInt32),
                ("grid_rows", UInt16),
                ("grid_cols", UInt16),
                ("extent_x_min", Float32),
                ("extent_x_max", Float32),
                ("extent_y_min", Float32),
                ("extent_y_max", Float32),
                ("region_mask", list(UInt8)),
                ("labeled_regions", UInt32),
                ("anchor_rows", UInt16),
                ("anchor_cols", UInt16),
                ("anchor_row_cell", list(UInt16)),
                ("anchor_col_cell", list(UInt16)),
                ("track_ids", list(UInt64)),
                ("batch_ids", list(Utf8)),
            ];
            let s = spec();
            let fields: Vec<Field> = cols
                .into_iter()
                .map(|(n, t)| {
                    let f = Field::new(n, t, false);
                    match s.field(n) {
                        Some(fs) => f.with_metadata(fs.arrow_metadata()),
                        None => f,
                    }
                })
                .collect();
            let meta =
                [(TABLE_KEY.to_owned(), s.name.clone()), (VERSION_KEY.to_owned(), s.version.to_string())];
            Arc::new(
                Schema::new(fields)
                    .with_metadata(meta.into_iter().collect::<std::collections::BTreeMap<String, String>>()),
            )
        })
        .clone()
}

/// The manifest of everything in the ledger: one row per scene, ascending by id. Extents
/// come from `extent_of`; the anchor map is `anchor_rows × anchor_cols` over the extent.
pub fn build(
    state: &LedgerState,
    extent_of: impl Fn(u64) -> Option<Extent>,
    anchor_rows: u16,
    anchor_cols: u16,
) -> Result<Vec<ManifestRow>, ManifestError> {
    if anchor_rows == 0 || anchor_cols == 0 {
        return Err(ManifestError::EmptyAnchors { rows: anchor_rows, cols: anchor_cols });
    }
    let mut scenes: BTreeMap<u64, ManifestRow> = BTreeMap::new();
    let mut batches: BTreeMap<u64, BTreeSet<String>> = BTreeMap::new();
    for e in &state.entries {
        let row = match scenes.get_mut(&e.scene_id) {
            Some(r) => r,
            None => {
                let extent =
                    extent_of(e.scene_id).ok_or(ManifestError::UnknownExtent { scene_id: e.scene_id })?;
                let grid = Grid::new(extent, e.grid);
                let (rc, cc) = grid.anchor_cells(anchor_rows as u32, anchor_cols as u32);
                scenes.entry(e.scene_id).or_insert(ManifestRow {
                    scene_id: e.scene_id,
                    last_iteration: e.iteration,
                    grid,
                    region_mask: vec![0; grid.len()],
                    anchor_rows,
                    anchor_cols,
                    anchor_row_cell: rc,
                    anchor_col_cell: cc,
                    track_ids: Vec::new(),
                    batch_ids: Vec::new(),
                })
            }
        };
        if row.grid.shape() != e.grid {
            let (first, second) = (row.grid.shape(), e.grid);
            return Err(ManifestError::GridMismatch { scene_id: e.scene_id, first, second });
        }
        let i = row.grid.index(e.region).expect("ledger regions are checked against their grid");
        row.region_mask[i as usize] = 1;
        row.last_iteration = row.last_iteration.max(e.iteration);
        batches.entry(e.scene_id).or_default().insert(e.batch_id.clone());
    }
    let mut tracks: BTreeMap<u64, BTreeSet<u64>> = BTreeMap::new();
    for l in &state.labels {
        tracks.entry(l.scene_id).or_default().insert(l.track_id);
    }
    for (id, row) in scenes.iter_mut() {
        row.track_ids = tracks.remove(id).unwrap_or_default().into_iter().collect();
        row.batch_ids = batches.remove(id).unwrap_or_default().into_iter().collect();
    }
    Ok(scenes.into_values().collect())
}

/// The rows as one record batch of [`schema`].
pub fn to_record_batch(rows: &[ManifestRow]) -> Result<RecordBatch, ManifestError> {
    let item = |t: DataType| Arc::new(Field::new_list_field(t, false));
    let mut mask = ListBuilder::new(UInt8Builder::new()).with_field(item(DataType::UInt8));
    let mut arow = ListBuilder::new(UInt16Builder::new()).with_field(item(DataType::UInt16));
    let mut acol = ListBuilder::new(UInt16Builder::new()).with_field(item(DataType::UInt16));
    let mut tracks = ListBuilder::new(UInt64Builder::new()).with_field(item(DataType::UInt64));
    let mut batches = ListBuilder::new(StringBuilder::new()).with_field(item(DataType::Utf8));
    for r in rows {
        mask.values().append_slice(&r.region_mask);
        mask.append(true);
        arow.values().append_slice(&r.anchor_row_cell);
        arow.append(true);
        acol.values().append_slice(&r.anchor_col_cell);
        acol.append(true);
        tracks.values().append_slice(&r.track_ids);
        tracks.append(true);
        r.batch_ids.iter().for_each(|b| batches.values().append_value(b));
        batches.append(true);
    }
    let extent = |f: fn(&ManifestRow) -> f64| -> ArrayRef {
        Arc::new(Float32Array::from_iter_values(rows.iter().map(|r| f(r) as f32)))
    };
    let u16s = |f: fn(&ManifestRow) -> u16| -> ArrayRef {
        Arc::new(UInt16Array::from_iter_values(rows.iter().map(f)))
    };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.scene_id))),
        Arc::new(UInt32Array::from_iter_values(rows.iter().map(|r| r.last_iteration))),
        u16s(|r| r.grid.shape().rows()),
        u16s(|r| r.grid.shape().cols()),
        extent(|r| r.grid.extent().rect().x_min),
        extent(|r| r.grid.extent().rect().x_max),
        extent(|r| r.grid.extent().rect().y_min),
        extent(|r| r.grid.extent().rect().y_max),
        Arc::new(mask.finish()),
        Arc::new(UInt32Array::from_iter_values(rows.iter().map(ManifestRow::labeled_regions))),
        u16s(|r| r.anchor_rows),
        u16s(|r| r.anchor_cols),
        Arc::new(arow.finish()),
        Arc::new(acol.finish()),
        Arc::new(tracks.finish()),
        Arc::new(batches.finish()),
    ];
    Ok(RecordBatch::try_new(schema(), columns)?)
}

/// Writes the manifest to `path` atomically (fails if it exists). Returns the bytes written.
pub fn write(path: &Path, rows: &[ManifestRow]) -> Result<u64, ManifestError> {
    Ok(files::commit_parquet(path, schema(), &to_record_batch(rows)?)?)
}
