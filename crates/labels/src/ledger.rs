//! The ledger: the append-only, atomic record of every labeled region (the paper's `X_L`,
//! eq. 1) and of the labels that came back.
//!
//! # Layout
//!
//! The directory's layout, its row type and its files are `tessera_store::tables::ledger`'s:
//! `LEDGER_DIR/batch-<batch_id>.parquet` (ledger rows of one batch, the commit point) and
//! `LEDGER_DIR/_labels/batch-<batch_id>.parquet` (the batch's returned labels). The selector
//! reads the same files through the store, so it sees exactly the committed batches. A
//! hand-made `ledger` file in the directory counts too; its actors are unknown (no labels).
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

use tessera_core::{BatchId, BatchIdError, ClassVocabulary, CostModel, Domain, ErrorDomain, RegionId};
use tessera_schema::Table;
use tessera_store::tables::{
    LABELS_SUBDIR, LedgerEntry, labels_file, ledger_batch, ledger_file, read_labels, read_ledger,
    read_ledger_dir,
};
use tessera_store::{LabelRow, LabelsBuilder, ParquetFile, StoreError, TableReadError, WriteOptions, layout};

use crate::cost::{PriorLabels, TrueCost, true_cost};
use crate::ingest::Returned;
use crate::request::Request;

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
    /// A ledger or labels file could not be read (missing column, wrong type, invalid row…).
    #[error("reading the ledger: {0}")]
    Read(#[from] TableReadError),
    /// The returned labels' class vocabulary is not the ledger's.
    #[error(transparent)]
    Classes(#[from] tessera_core::VocabularyMismatch),
    /// A ledger or labels file could not be written.
    #[error("writing the ledger: {0}")]
    Write(#[from] StoreError),
    /// The directory could not be created or cleaned.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done.
        action: &'static str,
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The batch id cannot name a file.
    #[error(transparent)]
    BatchId(#[from] BatchIdError),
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
            LedgerError::Read(e) => e.domain(),
            LedgerError::Write(e) => e.domain(),
            LedgerError::Io { .. } => Domain::External,
            _ => Domain::User,
        }
    }
}

/// µs since the Unix epoch, now (for `recorded_at`).
pub fn now_us() -> i64 {
    let d = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    d.as_micros() as i64
}

/// A ledger directory. See the module docs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LedgerDir {
    dir: PathBuf,
    classes: ClassVocabulary,
}

impl LedgerDir {
    /// Opens (creating) `dir` and cleans what a crashed ingest left: in-progress files and
    /// labels files without a ledger file. Returns the directory and how many files were
    /// removed.
    pub fn open(dir: impl Into<PathBuf>) -> Result<(Self, usize), LedgerError> {
        let dir = dir.into();
        let labels = dir.join(LABELS_SUBDIR);
        let io = |action, path: &Path| {
            let path = path.to_owned();
            move |source| LedgerError::Io { action, path, source }
        };
        fs::create_dir_all(&labels).map_err(io("creating directory", &labels))?;
        let mut removed = tessera_store::clean_in_progress(&dir)?;
        for path in layout::parquet_files(&labels)? {
            let name = path.file_name().expect("listed files have names");
            if !dir.join(name).exists() {
                fs::remove_file(&path).map_err(io("removing", &path))?;
                tracing::warn!(path = %path.display(), "removed labels of a batch whose ingest did not commit");
                removed += 1;
            }
        }
        Ok((Self { dir, classes: ClassVocabulary::default() }, removed))
    }

    /// This directory with its labels' classes ids of `classes` (default: the default
    /// three): the stored labels name their classes, read back as ids of `classes`, and a
    /// batch returned under another vocabulary is refused.
    pub fn with_classes(mut self, classes: ClassVocabulary) -> Self {
        self.classes = classes;
        self
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// `LEDGER_DIR/batch-<batch_id>.parquet`.
    pub fn ledger_path(&self, batch_id: &str) -> PathBuf {
        ledger_file(&self.dir, batch_id)
    }

    /// `LEDGER_DIR/_labels/batch-<batch_id>.parquet`.
    pub fn labels_path(&self, batch_id: &str) -> PathBuf {
        labels_file(&self.dir, batch_id)
    }

    /// Every committed ledger row and returned label.
    pub fn read(&self) -> Result<LedgerState, LedgerError> {
        let mut state = LedgerState::default();
        for file in read_ledger_dir(&self.dir)? {
            let labels = self.dir.join(LABELS_SUBDIR).join(file.path.file_name().expect("named"));
            state.entries.extend(file.entries);
            if labels.exists() {
                state.labels.extend(read_labels(&labels, &self.classes)?);
            }
        }
        Ok(state)
    }

    /// Records a batch whose labels returned: its true cost (charging nothing for what
    /// [`LedgerState::prior`] holds), its labels file and its ledger file. Idempotent; see
    /// the module docs. `recorded_at` is µs since the Unix epoch ([`now_us`]).
    pub fn ingest(
        &self,
        request: &Request,
        returned: &Returned,
        cost_model: &CostModel,
        recorded_at: i64,
    ) -> Result<Recorded, LedgerError> {
        let batch_id = &request.batch_id;
        BatchId::new(batch_id.as_str())?;
        if &returned.batch_id != batch_id {
            let returned = returned.batch_id.clone();
            return Err(LedgerError::BatchMismatch { request: batch_id.clone(), returned });
        }
        returned.classes.agree(
            "the returned labels",
            &self.classes,
            &format!("ledger {}", self.dir.display()),
        )?;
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
            fs::remove_file(&labels).map_err(|source| LedgerError::Io {
                action: "removing",
                path: labels.clone(),
                source,
            })?;
        }
        let mut b = LabelsBuilder::new(self.classes);
        returned.rows.iter().for_each(|r| b.push(r));
        let mut f = ParquetFile::create(Table::Labels, &labels, WriteOptions::default())?;
        f.write(&b.finish()?)?;
        f.commit()?;
        let entries = ledger_entries(request, Some(&cost), recorded_at);
        let mut f = ParquetFile::create(Table::Ledger, &ledger, WriteOptions::default())?;
        f.write(&ledger_batch(&entries)?)?;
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
        let stored = read_ledger(ledger)?;
        let expected = ledger_entries(request, None, 0);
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
        let stored_labels = if labels.exists() { read_labels(labels, &self.classes)? } else { Vec::new() };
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
pub fn ledger_entries(request: &Request, cost: Option<&TrueCost>, recorded_at: i64) -> Vec<LedgerEntry> {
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
