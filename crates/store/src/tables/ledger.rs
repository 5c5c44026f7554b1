//! The `ledger` table (`schemas/tables/ledger.json`) and the ledger directory's layout.
//!
//! ```text
//! LEDGER_DIR/batch-<batch_id>.parquet           ledger rows of one batch (the commit point)
//! LEDGER_DIR/_labels/batch-<batch_id>.parquet   the batch's returned labels (`labels` table)
//! ```
//!
//! Any other visible `*.parquet` file of the `ledger` table directly in the directory (a
//! hand-made initial set) counts too. The ingest that appends to it lives in
//! `tessera-labels` (`LedgerDir`); the selector reads it with [`read_ledger_dir`].

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::types::{Float64Type, TimestampMicrosecondType, UInt16Type, UInt32Type, UInt64Type};
use arrow_array::{
    Array, ArrayRef, Float64Array, RecordBatch, StringArray, TimestampMicrosecondArray, UInt16Array,
    UInt32Array, UInt64Array,
};
use tessera_core::RegionId;
use tessera_core::geometry::GridShape;
use tessera_schema::Table;

use crate::{StoreError, TableReadError, layout, read_rows};

/// Sub-directory of a ledger's returned labels (hidden from the selector and dataset readers).
pub const LABELS_SUBDIR: &str = "_labels";

/// `LEDGER_DIR/batch-<batch_id>.parquet`.
pub fn ledger_file(dir: &Path, batch_id: &str) -> PathBuf {
    dir.join(format!("batch-{batch_id}.parquet"))
}

/// `LEDGER_DIR/_labels/batch-<batch_id>.parquet`.
pub fn labels_file(dir: &Path, batch_id: &str) -> PathBuf {
    dir.join(LABELS_SUBDIR).join(format!("batch-{batch_id}.parquet"))
}

/// One ledger row.
#[derive(Debug, Clone, PartialEq)]
pub struct LedgerEntry {
    /// Iteration.
    pub iteration: u32,
    /// Batch.
    pub batch_id: String,
    /// Strategy.
    pub strategy: String,
    /// Scene.
    pub scene_id: u64,
    /// Model version.
    pub model_version: String,
    /// Grid shape of the region.
    pub grid: GridShape,
    /// Region.
    pub region: RegionId,
    /// Estimated cost.
    pub est_cost: f64,
    /// True cost, once labels returned.
    pub true_cost: Option<f64>,
    /// Commit time, µs since the Unix epoch (UTC).
    pub recorded_at: i64,
}

impl LedgerEntry {
    /// Whether two rows record the same request: every column but `true_cost` (derived) and
    /// `recorded_at` (a clock).
    pub fn same_request(&self, o: &LedgerEntry) -> bool {
        (self.iteration, &self.batch_id, &self.strategy, self.scene_id, &self.model_version)
            == (o.iteration, &o.batch_id, &o.strategy, o.scene_id, &o.model_version)
            && (self.grid, self.region) == (o.grid, o.region)
            && self.est_cost.to_bits() == o.est_cost.to_bits()
    }
}

/// Ledger rows as a record batch of the `ledger` table.
pub fn ledger_batch(entries: &[LedgerEntry]) -> Result<RecordBatch, StoreError> {
    let s = |f: fn(&LedgerEntry) -> &str| {
        Arc::new(StringArray::from_iter_values(entries.iter().map(f))) as ArrayRef
    };
    let u16s = |f: fn(&LedgerEntry) -> u16| {
        Arc::new(UInt16Array::from_iter_values(entries.iter().map(f))) as ArrayRef
    };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from_iter_values(entries.iter().map(|e| e.iteration))),
        s(|e| &e.batch_id),
        s(|e| &e.strategy),
        Arc::new(UInt64Array::from_iter_values(entries.iter().map(|e| e.scene_id))),
        s(|e| &e.model_version),
        u16s(|e| e.grid.rows()),
        u16s(|e| e.grid.cols()),
        u16s(|e| e.region.row),
        u16s(|e| e.region.col),
        Arc::new(Float64Array::from_iter_values(entries.iter().map(|e| e.est_cost))),
        Arc::new(Float64Array::from_iter(entries.iter().map(|e| e.true_cost))),
        Arc::new(
            TimestampMicrosecondArray::from_iter_values(entries.iter().map(|e| e.recorded_at))
                .with_timezone("UTC"),
        ),
    ];
    RecordBatch::try_new(Table::Ledger.schema(), columns)
        .map_err(|source| StoreError::Arrow { table: "ledger", source })
}

/// Reads one ledger file, validating grids and regions.
pub fn read_ledger(path: &Path) -> Result<Vec<LedgerEntry>, TableReadError> {
    read_rows(path, |c, out| {
        let (it, bid, strat) =
            (c.prim::<UInt32Type>("iteration")?, c.string("batch_id")?, c.string("strategy")?);
        let (scene, model) = (c.prim::<UInt64Type>("scene_id")?, c.string("model_version")?);
        let (gr, gc) = (c.prim::<UInt16Type>("grid_rows")?, c.prim::<UInt16Type>("grid_cols")?);
        let (rr, rc) = (c.prim::<UInt16Type>("region_row")?, c.prim::<UInt16Type>("region_col")?);
        let (est, tc) = (c.prim::<Float64Type>("est_cost")?, c.opt_prim::<Float64Type>("true_cost")?);
        let at = c.prim::<TimestampMicrosecondType>("recorded_at")?;
        for i in 0..c.len() {
            let grid = GridShape::new(gr.value(i) as u64, gc.value(i) as u64)
                .map_err(|e| c.invalid(i, e.to_string()))?;
            let region = RegionId { row: rr.value(i), col: rc.value(i) };
            if region.row >= grid.rows() || region.col >= grid.cols() {
                return Err(c.invalid(i, format!("{region} is outside the {grid} grid")));
            }
            out.push(LedgerEntry {
                iteration: it.value(i),
                batch_id: bid.value(i).to_owned(),
                strategy: strat.value(i).to_owned(),
                scene_id: scene.value(i),
                model_version: model.value(i).to_owned(),
                grid,
                region,
                est_cost: est.value(i),
                true_cost: tc.is_valid(i).then(|| tc.value(i)),
                recorded_at: at.value(i),
            });
        }
        Ok(())
    })
}

/// The rows of one file of a ledger directory.
#[derive(Debug, Clone, PartialEq)]
pub struct LedgerFile {
    /// The file.
    pub path: PathBuf,
    /// Its rows, in file order.
    pub entries: Vec<LedgerEntry>,
}

/// Every committed ledger file of `dir` (visible `*.parquet` directly in it), by file name.
/// A missing directory has none.
pub fn read_ledger_dir(dir: &Path) -> Result<Vec<LedgerFile>, TableReadError> {
    layout::parquet_files(dir)?
        .into_iter()
        .map(|path| Ok(LedgerFile { entries: read_ledger(&path)?, path }))
        .collect()
}
