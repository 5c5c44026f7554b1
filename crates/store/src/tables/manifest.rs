//! The `manifest` table (`schemas/tables/manifest.json`): the partial-supervision manifest
//! a trainer reads (paper eq. 2 and 6). Built from the ledger by `tessera-labels`
//! (`manifest::build`); its row type and writer live here, with the other tables.
//!
//! One Parquet row per scene with a ledger row, written atomically:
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
//! * `scene_key` (version 2): where the scene's sensor data is, from the scenes table.
//!
//! A trainer multiplies its per-anchor detection and background losses by `anchor_mask`,
//! and keeps only the labels of `track_ids`, then **sums** (not averages) over the scene.

use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{ListBuilder, StringBuilder, UInt8Builder, UInt16Builder, UInt64Builder};
use arrow_array::{ArrayRef, Float32Array, RecordBatch, UInt16Array, UInt32Array, UInt64Array};
use arrow_schema::{DataType, Field};
use tessera_core::Grid;
use tessera_schema::Table;

use crate::{ParquetFile, StoreError, WriteOptions};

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
    /// The scene key: where the trainer finds the scene's sensor data (`None`: none known).
    pub scene_key: Option<String>,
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

/// The rows as one record batch of the `manifest` table.
pub fn manifest_batch(rows: &[ManifestRow]) -> Result<RecordBatch, StoreError> {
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
        Arc::new(arrow_array::StringArray::from_iter(rows.iter().map(|r| r.scene_key.as_deref()))),
    ];
    RecordBatch::try_new(Table::Manifest.schema(), columns)
        .map_err(|source| StoreError::Arrow { table: "manifest", source })
}

/// Writes the manifest to `path` atomically (fails if it exists). Returns the bytes written.
pub fn write_manifest(path: &Path, rows: &[ManifestRow]) -> Result<u64, StoreError> {
    let mut f = ParquetFile::create(Table::Manifest, path, WriteOptions::default())?;
    f.write(&manifest_batch(rows)?)?;
    Ok(f.commit()?.bytes)
}
