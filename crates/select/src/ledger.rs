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

use tessera_store::tables::{LedgerEntry, LedgerFile, read_ledger_dir};

use crate::error::ExcludeError;
use crate::files::{Progress, ProgressEvent};
use crate::pool::Pool;

/// The ledger's rows, by file (read through `tessera_store::tables::ledger`, the table's one
/// reader).
#[derive(Debug, Clone, Default)]
pub struct Ledger {
    files: Vec<LedgerFile>,
}

/// What applying the ledger did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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

impl Ledger {
    /// An empty ledger: nothing labeled.
    pub fn empty() -> Self {
        Self::default()
    }

    /// A ledger from rows (tests, in-memory callers).
    pub fn from_entries(entries: Vec<LedgerEntry>) -> Self {
        Self { files: vec![LedgerFile { path: PathBuf::from("<memory>"), entries }] }
    }

    /// Reads `dir/*.parquet` (hidden names skipped). A missing directory is an empty ledger.
    pub fn read(dir: &Path) -> Result<Self, ExcludeError> {
        Ok(Self { files: read_ledger_dir(dir)? })
    }

    /// Every row, with its file and row index in the file.
    pub fn rows(&self) -> impl Iterator<Item = (&Path, u64, &LedgerEntry)> {
        self.files
            .iter()
            .flat_map(|f| f.entries.iter().enumerate().map(move |(i, e)| (f.path.as_path(), i as u64, e)))
    }

    /// Rows over all files.
    pub fn len(&self) -> usize {
        self.files.iter().map(|f| f.entries.len()).sum()
    }

    /// Whether the ledger has no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Pool {
    /// Applies the ledger: see the module docs of `ledger`.
    pub fn exclude(&mut self, ledger: &Ledger, progress: Progress<'_>) -> Result<Exclusion, ExcludeError> {
        let (h, w) = (self.grid.rows(), self.grid.cols());
        let mut ex = Exclusion { rows: ledger.len() as u64, ..Default::default() };
        for (path, row, e) in ledger.rows() {
            // Regions lie inside their own grid: the store's reader checks it.
            if (e.grid.rows(), e.grid.cols()) != (h, w) {
                return Err(ExcludeError::GridMismatch {
                    path: path.to_owned(),
                    row,
                    scene_id: e.scene_id,
                    found: e.grid,
                    pool: self.grid,
                });
            }
            let Some(s) = self.scene_index(e.scene_id) else {
                ex.foreign_rows += 1;
                continue;
            };
            let cell = e.region.row as usize * w as usize + e.region.col as usize;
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
