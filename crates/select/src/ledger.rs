//! The ledger: which regions were requested already (the paper's `X_L`), and exclusion.
//!
//! A ledger row names a region by `(scene_id, grid shape, region_row, region_col)`; the
//! region id does not depend on the model version, so rows of every model apply. Applying
//! the ledger to a pool ([`Pool::exclude`]) marks those regions labeled (never selected
//! again), the detections touching them returned (they cost nothing again), and their scenes
//! opened (no `per_scene` overhead again). A scene with every region labeled drops out. Rows
//! of scenes that are not in the pool are ignored; a row on another grid shape than the
//! pool's is an error (its region cannot be mapped onto this grid).
//!
//! A top-up after labels returned (`--continue`) is just another selection with the ledger
//! that now holds the first part of the batch.

use std::path::{Path, PathBuf};

use arrow_array::types::{UInt16Type, UInt64Type};
use tessera_schema::Table;

use crate::error::{LedgerError, ReadError};
use crate::files::{self, Progress, ProgressEvent, column};
use crate::pool::Pool;

/// One ledger row, as far as exclusion needs it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LedgerRow {
    /// Scene.
    pub scene_id: u64,
    /// Grid rows of the row's region.
    pub grid_rows: u16,
    /// Grid columns.
    pub grid_cols: u16,
    /// Region row.
    pub region_row: u16,
    /// Region column.
    pub region_col: u16,
}

/// The ledger's rows, with where each came from.
#[derive(Debug, Clone, Default)]
pub struct Ledger {
    rows: Vec<LedgerRow>,
    origin: Vec<(u32, u64)>,
    files: Vec<PathBuf>,
}

/// What applying the ledger did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Exclusion {
    /// Ledger rows read.
    pub rows: u64,
    /// Rows whose scene is not in the pool (ignored).
    pub foreign_rows: u64,
    /// Regions of the pool newly marked labeled.
    pub regions: u64,
    /// Scenes with every region labeled (dropped out).
    pub scenes_dropped: u64,
    /// Scenes with some region labeled.
    pub scenes_opened: u64,
}

fn ledger_err(e: ReadError) -> LedgerError {
    match e {
        ReadError::Io { action, path, source } => LedgerError::Io { action, path, source },
        ReadError::Parquet { path, source } => LedgerError::Parquet { path, source },
        ReadError::MissingColumn { path, column } => {
            LedgerError::Column { path, column, detail: "missing".into() }
        }
        ReadError::WrongType { path, column, found, expected } => {
            LedgerError::Column { path, column, detail: format!("type {found}, expected {expected}") }
        }
        ReadError::Invalid { path, column, detail, .. } => LedgerError::Column { path, column, detail },
        other => LedgerError::Column { path: PathBuf::new(), column: "?", detail: other.to_string() },
    }
}

impl Ledger {
    /// An empty ledger: nothing labeled.
    pub fn empty() -> Self {
        Self::default()
    }

    /// A ledger from rows (tests, in-memory callers).
    pub fn from_rows(rows: Vec<LedgerRow>) -> Self {
        let origin = (0..rows.len() as u64).map(|i| (0, i)).collect();
        Self { rows, origin, files: vec![PathBuf::from("<memory>")] }
    }

    /// Reads `dir/*.parquet` (hidden names skipped). A missing directory is an empty ledger.
    pub fn read(dir: &Path, progress: Progress<'_>) -> Result<Self, LedgerError> {
        if !dir.exists() {
            return Ok(Self::empty());
        }
        let mut paths = Vec::new();
        let entries = std::fs::read_dir(dir).map_err(|source| LedgerError::Io {
            action: "listing",
            path: dir.to_owned(),
            source,
        })?;
        for entry in entries {
            let entry = entry.map_err(|source| LedgerError::Io {
                action: "listing",
                path: dir.to_owned(),
                source,
            })?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if !files::hidden(&name) && name.ends_with(".parquet") && entry.path().is_file() {
                paths.push(entry.path());
            }
        }
        paths.sort();
        let cols = ["scene_id", "grid_rows", "grid_cols", "region_row", "region_col"];
        let opened = files::open(Table::Ledger, &paths, &cols).map_err(ledger_err)?;
        type Acc = (Vec<LedgerRow>, Vec<(u32, u64)>);
        let chunks = files::scan("ledger", &opened, progress, Acc::default, |acc, o, b| {
            let id = column::<UInt64Type>(b, o, "scene_id")?;
            let gr = column::<UInt16Type>(b, o, "grid_rows")?;
            let gc = column::<UInt16Type>(b, o, "grid_cols")?;
            let rr = column::<UInt16Type>(b, o, "region_row")?;
            let rc = column::<UInt16Type>(b, o, "region_col")?;
            for i in 0..b.num_rows() {
                acc.0.push(LedgerRow {
                    scene_id: id.value(i),
                    grid_rows: gr.value(i),
                    grid_cols: gc.value(i),
                    region_row: rr.value(i),
                    region_col: rc.value(i),
                });
                acc.1.push((o.file as u32, o.first_row + i as u64));
            }
            Ok(())
        })
        .map_err(ledger_err)?;
        let mut ledger = Self { files: paths, ..Self::default() };
        for (rows, origin) in chunks {
            ledger.rows.extend(rows);
            ledger.origin.extend(origin);
        }
        Ok(ledger)
    }

    /// The rows.
    pub fn rows(&self) -> &[LedgerRow] {
        &self.rows
    }
}

impl Pool {
    /// Applies the ledger: see the [module docs](crate::ledger).
    pub fn exclude(&mut self, ledger: &Ledger, progress: Progress<'_>) -> Result<Exclusion, LedgerError> {
        let (h, w) = (self.grid.rows(), self.grid.cols());
        let mut ex = Exclusion { rows: ledger.rows.len() as u64, ..Default::default() };
        for (k, r) in ledger.rows.iter().enumerate() {
            let (f, row) = ledger.origin[k];
            let path = || ledger.files[f as usize].clone();
            if r.region_row >= r.grid_rows || r.region_col >= r.grid_cols {
                return Err(LedgerError::OutsideGrid {
                    path: path(),
                    row,
                    region_row: r.region_row,
                    region_col: r.region_col,
                    grid: format!("{}x{}", r.grid_rows, r.grid_cols),
                });
            }
            if (r.grid_rows, r.grid_cols) != (h, w) {
                return Err(LedgerError::GridMismatch {
                    path: path(),
                    row,
                    scene_id: r.scene_id,
                    found: format!("{}x{}", r.grid_rows, r.grid_cols),
                    pool: self.grid,
                });
            }
            let Some(s) = self.scene_index(r.scene_id) else {
                ex.foreign_rows += 1;
                continue;
            };
            let cell = r.region_row as usize * w as usize + r.region_col as usize;
            if !self.is_labeled(s, cell) {
                self.mark_labeled(s, cell);
                ex.regions += 1;
            }
        }
        for s in 0..self.len() {
            if self.is_opened(s) {
                ex.scenes_opened += 1;
            }
            if !self.is_eligible(s) {
                ex.scenes_dropped += 1;
            }
        }
        progress(ProgressEvent::Ledger { rows: ex.rows, excluded: ex.regions });
        Ok(ex)
    }
}
