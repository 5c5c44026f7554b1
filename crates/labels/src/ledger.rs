//! The ledger: the append-only, atomic record of every labeled region (the paper's `X_L`,
//! eq. 1) and of the labels that came back.
//!
//! # Layout
//!
//! ```text
//! LEDGER_DIR/batch-<batch_id>.parquet           ledger rows of one batch (the commit point)
//! LEDGER_DIR/_labels/batch-<batch_id>.parquet   the batch's returned labels (`labels` table)
//! ```
//!
//! The selector reads `LEDGER_DIR/*.parquet` (hidden names and sub-directories skipped;
//! `tessera_select::Ledger::read`), so it sees exactly the committed batches. Any other
//! visible `*.parquet` file of the `ledger` table in the directory (a hand-made initial set)
//! counts too; its actors are unknown (no labels file).
//!
//! # Atomicity and idempotence
//!
//! [`LedgerDir::ingest`] writes the labels file, then the ledger file, each through
//! [`ParquetFile::commit`] (hidden in-progress name, fsync, rename, directory fsync). The
//! ledger file is the commit point: a batch is ingested iff its ledger file exists. A crash
//! leaves at most a hidden in-progress file and/or a labels file without its ledger file;
//! [`LedgerDir::open`] removes both (`tessera_store::clean_in_progress`, then orphans), and
//! readers never see either. One writer at a time per directory.
//!
//! Files are named by batch id, so ingesting a batch again is a no-op: when its ledger file
//! exists, the stored rows are compared with what this ingest would write — every column
//! but `true_cost` (derived) and `recorded_at` (a clock) — and the stored labels with the
//! returned ones: equal → [`Recorded::AlreadyIngested`], nothing written; different →
//! [`LedgerError::Conflict`]. A region already recorded by another batch is refused
//! ([`LedgerError::AlreadyLabeled`]): the ledger never relabels.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, TimestampMicrosecondType, UInt16Type, UInt32Type, UInt64Type};
use arrow_array::{
    Array, ArrayRef, Float64Array, RecordBatch, StringArray, TimestampMicrosecondArray, UInt16Array,
    UInt32Array, UInt64Array,
};
use tessera_core::geometry::GridShape;
use tessera_core::{CostModel, Domain, ErrorDomain, RegionId};
use tessera_schema::Table;
use tessera_store::{LabelReadError, LabelRow, LabelsBuilder, ParquetFile, StoreError, WriteOptions};

use crate::cost::{PriorLabels, TrueCost, true_cost};
use crate::files::{self, FileError};
use crate::ingest::Returned;
use crate::request::Request;

/// Sub-directory of the returned labels (hidden from the selector and dataset readers).
pub const LABELS_SUBDIR: &str = "_labels";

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
    fn same_request(&self, o: &LedgerEntry) -> bool {
        (self.iteration, &self.batch_id, &self.strategy, self.scene_id, &self.model_version)
            == (o.iteration, &o.batch_id, &o.strategy, o.scene_id, &o.model_version)
            && (self.grid, self.region) == (o.grid, o.region)
            && self.est_cost.to_bits() == o.est_cost.to_bits()
    }
}

/// Spend of one iteration.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IterationSpend {
    /// Regions labeled.
    pub regions: u64,
    /// Estimated cost, summed.
    pub estimated: f64,
    /// True cost, summed over the regions that have one.
    pub true_cost: f64,
    /// Regions without a true cost yet.
    pub pending: u64,
}

/// Everything committed to the ledger.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LedgerState {
    /// Rows, by file name then row order.
    pub entries: Vec<LedgerEntry>,
    /// Returned labels of every committed batch.
    pub labels: Vec<LabelRow>,
}

impl LedgerState {
    /// Labeled regions: `(scene_id, (grid_rows, grid_cols), region)`.
    pub fn labeled_regions(&self) -> BTreeSet<(u64, (u16, u16), RegionId)> {
        self.entries.iter().map(|e| (e.scene_id, (e.grid.rows(), e.grid.cols()), e.region)).collect()
    }

    /// Spend per iteration.
    pub fn spend(&self) -> BTreeMap<u32, IterationSpend> {
        let mut out: BTreeMap<u32, IterationSpend> = BTreeMap::new();
        for e in &self.entries {
            let s = out.entry(e.iteration).or_default();
            s.regions += 1;
            s.estimated += e.est_cost;
            match e.true_cost {
                Some(c) => s.true_cost += c,
                None => s.pending += 1,
            }
        }
        out
    }

    /// Actors `(scene_id, track_id)` returned already.
    pub fn labeled_actors(&self) -> std::collections::HashSet<(u64, u64)> {
        self.labels.iter().map(|r| (r.scene_id, r.track_id)).collect()
    }

    /// What the next batch's true cost does not charge again.
    pub fn prior(&self) -> PriorLabels {
        PriorLabels {
            actors: self.labeled_actors(),
            opened: self.entries.iter().map(|e| e.scene_id).collect(),
        }
    }
}

/// What [`LedgerDir::ingest`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Recorded {
    /// The batch was appended.
    Appended {
        /// Its ledger file.
        ledger: PathBuf,
        /// Its labels file.
        labels: PathBuf,
        /// Its true cost.
        cost: TrueCost,
    },
    /// The batch was ingested before with the same content; nothing was written.
    AlreadyIngested {
        /// Its ledger file.
        ledger: PathBuf,
    },
}

/// Why the ledger could not be opened, read or appended to.
#[derive(Debug, thiserror::Error)]
pub enum LedgerError {
    /// A file could not be read or written.
    #[error(transparent)]
    File(#[from] FileError),
    /// A ledger column is missing or has the wrong type.
    #[error("ledger {path}: column {column}: {problem}")]
    Column {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// A ledger row is invalid (grid out of range, region outside its grid, null).
    #[error("ledger {path}: row {row}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Row in the file.
        row: u64,
        /// What is wrong.
        problem: String,
    },
    /// A stored labels file is invalid.
    #[error("labels {path}: {source}")]
    Labels {
        /// The file.
        path: PathBuf,
        /// Row and problem.
        source: LabelReadError,
    },
    /// The batch id cannot name a file.
    #[error("batch id {0:?} must be non-empty and use only [A-Za-z0-9._-], not starting with '.' or '_'")]
    BatchId(String),
    /// The returned labels answer another batch than the request.
    #[error("returned labels are for batch {returned:?}, the request is batch {request:?}")]
    BatchMismatch {
        /// Request's batch.
        request: String,
        /// Labels' batch.
        returned: String,
    },
    /// A requested region was recorded by another batch already.
    #[error("batch {batch_id}: scene {scene_id} {region} was labeled already by batch {by}")]
    AlreadyLabeled {
        /// This batch.
        batch_id: String,
        /// Scene.
        scene_id: u64,
        /// Region.
        region: RegionId,
        /// The earlier batch.
        by: String,
    },
    /// The batch was ingested before with different content.
    #[error("batch {batch_id} was ingested before ({path}) with different content: {detail}")]
    Conflict {
        /// Batch.
        batch_id: String,
        /// The existing ledger file.
        path: PathBuf,
        /// The first difference.
        detail: String,
    },
}

impl ErrorDomain for LedgerError {
    fn domain(&self) -> Domain {
        match self {
            LedgerError::File(e) => e.domain(),
            _ => Domain::User,
        }
    }
}

impl From<StoreError> for LedgerError {
    fn from(e: StoreError) -> Self {
        LedgerError::File(FileError::Store(e))
    }
}

/// µs since the Unix epoch, now (for `recorded_at`).
pub fn now_us() -> i64 {
    let d = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    d.as_micros() as i64
}

/// Whether a batch id can name a file (the selector's rule).
pub fn valid_batch_id(id: &str) -> bool {
    !id.is_empty()
        && !id.starts_with(['.', '_'])
        && id.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
}

/// A ledger directory. See the [module docs](self).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LedgerDir {
    dir: PathBuf,
}

impl LedgerDir {
    /// Opens (creating) `dir` and cleans what a crashed ingest left: in-progress files and
    /// labels files without a ledger file. Returns the directory and how many files were
    /// removed.
    pub fn open(dir: impl Into<PathBuf>) -> Result<(Self, usize), LedgerError> {
        let dir = dir.into();
        let labels = dir.join(LABELS_SUBDIR);
        fs::create_dir_all(&labels).map_err(files::io("creating directory", &labels))?;
        let mut removed = tessera_store::clean_in_progress(&dir)?;
        for path in files::parquet_files(&labels)? {
            let name = path.file_name().expect("listed files have names");
            if !dir.join(name).exists() {
                fs::remove_file(&path).map_err(files::io("removing", &path))?;
                tracing::warn!(path = %path.display(), "removed labels of a batch whose ingest did not commit");
                removed += 1;
            }
        }
        Ok((Self { dir }, removed))
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// `LEDGER_DIR/batch-<batch_id>.parquet`.
    pub fn ledger_path(&self, batch_id: &str) -> PathBuf {
        self.dir.join(format!("batch-{batch_id}.parquet"))
    }

    /// `LEDGER_DIR/_labels/batch-<batch_id>.parquet`.
    pub fn labels_path(&self, batch_id: &str) -> PathBuf {
        self.dir.join(LABELS_SUBDIR).join(format!("batch-{batch_id}.parquet"))
    }

    /// Every committed ledger row and returned label.
    pub fn read(&self) -> Result<LedgerState, LedgerError> {
        let mut state = LedgerState::default();
        for path in files::parquet_files(&self.dir)? {
            state.entries.extend(read_entries(&path)?);
            let labels = self.dir.join(LABELS_SUBDIR).join(path.file_name().expect("named"));
            if labels.exists() {
                state.labels.extend(read_labels(&labels)?);
            }
        }
        Ok(state)
    }

    /// Records a batch whose labels returned: its true cost (charging nothing for what
    /// [`LedgerState::prior`] holds), its labels file and its ledger file. Idempotent; see
    /// the [module docs](self). `recorded_at` is µs since the Unix epoch ([`now_us`]).
    pub fn ingest(
        &self,
        request: &Request,
        returned: &Returned,
        cost_model: &CostModel,
        recorded_at: i64,
    ) -> Result<Recorded, LedgerError> {
        let batch_id = &request.batch_id;
        if !valid_batch_id(batch_id) {
            return Err(LedgerError::BatchId(batch_id.clone()));
        }
        if &returned.batch_id != batch_id {
            let returned = returned.batch_id.clone();
            return Err(LedgerError::BatchMismatch { request: batch_id.clone(), returned });
        }
        let (ledger, labels) = (self.ledger_path(batch_id), self.labels_path(batch_id));
        if ledger.exists() {
            self.verify(request, returned, &ledger, &labels)?;
            return Ok(Recorded::AlreadyIngested { ledger });
        }
        let state = self.read()?;
        let mut by: BTreeMap<(u64, (u16, u16), RegionId), &str> = BTreeMap::new();
        for e in &state.entries {
            by.insert((e.scene_id, (e.grid.rows(), e.grid.cols()), e.region), &e.batch_id);
        }
        let shape = (request.shape.rows(), request.shape.cols());
        for s in &request.scenes {
            for q in &s.regions {
                if let Some(b) = by.get(&(s.scene_id, shape, q.region)) {
                    return Err(LedgerError::AlreadyLabeled {
                        batch_id: batch_id.clone(),
                        scene_id: s.scene_id,
                        region: q.region,
                        by: (*b).to_owned(),
                    });
                }
            }
        }
        let cost = true_cost(request, returned, cost_model, &state.prior());
        if labels.exists() {
            // A labels file without its ledger file is what a crash left: not committed.
            fs::remove_file(&labels).map_err(files::io("removing", &labels))?;
        }
        let mut b = LabelsBuilder::new();
        returned.rows.iter().for_each(|r| b.push(r));
        let mut f = ParquetFile::create(Table::Labels, &labels, WriteOptions::default())?;
        f.write(&b.finish()?)?;
        f.commit()?;
        let entries = entries_of(request, Some(&cost), recorded_at);
        let mut f = ParquetFile::create(Table::Ledger, &ledger, WriteOptions::default())?;
        f.write(&entries_batch(&entries)?)?;
        f.commit()?;
        tracing::info!(batch = %batch_id, regions = entries.len(), true_cost = cost.total, "batch recorded in the ledger");
        Ok(Recorded::Appended { ledger, labels, cost })
    }

    fn verify(
        &self,
        request: &Request,
        returned: &Returned,
        ledger: &Path,
        labels: &Path,
    ) -> Result<(), LedgerError> {
        let conflict = |detail: String| LedgerError::Conflict {
            batch_id: request.batch_id.clone(),
            path: ledger.to_owned(),
            detail,
        };
        let stored = read_entries(ledger)?;
        let expected = entries_of(request, None, 0);
        if stored.len() != expected.len() {
            return Err(conflict(format!(
                "{} regions stored, {} requested now",
                stored.len(),
                expected.len()
            )));
        }
        if let Some((i, (s, e))) =
            stored.iter().zip(&expected).enumerate().find(|(_, (s, e))| !s.same_request(e))
        {
            return Err(conflict(format!("row {i}: stored {s:?}, now {e:?}")));
        }
        let stored_labels = if labels.exists() { read_labels(labels)? } else { Vec::new() };
        if stored_labels != returned.rows {
            let n = stored_labels.iter().zip(&returned.rows).take_while(|(a, b)| a == b).count();
            return Err(conflict(format!(
                "returned labels differ from label {n} on ({} stored, {} now)",
                stored_labels.len(),
                returned.rows.len()
            )));
        }
        Ok(())
    }
}

/// The ledger rows of a request, in request order.
pub fn entries_of(request: &Request, cost: Option<&TrueCost>, recorded_at: i64) -> Vec<LedgerEntry> {
    let mut out = Vec::with_capacity(request.region_count());
    for s in &request.scenes {
        for q in &s.regions {
            out.push(LedgerEntry {
                iteration: request.iteration,
                batch_id: request.batch_id.clone(),
                strategy: request.strategy.clone(),
                scene_id: s.scene_id,
                model_version: request.model_version.clone(),
                grid: request.shape,
                region: q.region,
                est_cost: q.est_cost,
                true_cost: None,
                recorded_at,
            });
        }
    }
    if let Some(c) = cost {
        for (e, r) in out.iter_mut().zip(&c.regions) {
            debug_assert_eq!((e.scene_id, e.region), (r.scene_id, r.region));
            e.true_cost = Some(r.true_cost);
        }
    }
    out
}

/// Ledger rows as a record batch of the `ledger` table.
pub fn entries_batch(entries: &[LedgerEntry]) -> Result<RecordBatch, StoreError> {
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

fn read_labels(path: &Path) -> Result<Vec<LabelRow>, LedgerError> {
    let mut out = Vec::new();
    for b in files::read_parquet(path)? {
        out.extend(
            LabelRow::from_batch(&b)
                .map_err(|source| LedgerError::Labels { path: path.to_owned(), source })?,
        );
    }
    Ok(out)
}

/// Reads one ledger file.
pub fn read_entries(path: &Path) -> Result<Vec<LedgerEntry>, LedgerError> {
    let mut out = Vec::new();
    let mut first = 0u64;
    for b in files::read_parquet(path)? {
        let col = |column: &'static str| {
            let c = b.column_by_name(column).ok_or_else(|| LedgerError::Column {
                path: path.to_owned(),
                column,
                problem: "missing".into(),
            })?;
            let required = Table::Ledger.schema().field_with_name(column).is_ok_and(|f| !f.is_nullable());
            if required && c.null_count() > 0 {
                let row = first + (0..c.len()).find(|&i| c.is_null(i)).unwrap_or(0) as u64;
                let problem = format!("null in required column {column}");
                return Err(LedgerError::Invalid { path: path.to_owned(), row, problem });
            }
            Ok(c.clone())
        };
        let wrong = |column: &'static str| LedgerError::Column {
            path: path.to_owned(),
            column,
            problem: "wrong type".into(),
        };
        macro_rules! prim {
            ($name:literal, $t:ty) => {
                col($name)?.as_primitive_opt::<$t>().ok_or_else(|| wrong($name))?.clone()
            };
        }
        macro_rules! string {
            ($name:literal) => {
                col($name)?.as_string_opt::<i32>().ok_or_else(|| wrong($name))?.clone()
            };
        }
        let (it, bid, strat, scene, model) = (
            prim!("iteration", UInt32Type),
            string!("batch_id"),
            string!("strategy"),
            prim!("scene_id", UInt64Type),
            string!("model_version"),
        );
        let (gr, gc, rr, rc) = (
            prim!("grid_rows", UInt16Type),
            prim!("grid_cols", UInt16Type),
            prim!("region_row", UInt16Type),
            prim!("region_col", UInt16Type),
        );
        let (est, tc, at) = (
            prim!("est_cost", Float64Type),
            prim!("true_cost", Float64Type),
            prim!("recorded_at", TimestampMicrosecondType),
        );
        for i in 0..b.num_rows() {
            let row = first + i as u64;
            let invalid = |problem: String| LedgerError::Invalid { path: path.to_owned(), row, problem };
            let grid =
                GridShape::new(gr.value(i) as u64, gc.value(i) as u64).map_err(|e| invalid(e.to_string()))?;
            let region = RegionId { row: rr.value(i), col: rc.value(i) };
            if region.row >= grid.rows() || region.col >= grid.cols() {
                return Err(invalid(format!("{region} is outside the {grid} grid")));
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
        first += b.num_rows() as u64;
    }
    Ok(out)
}
