//! The committed dataset: rolling, hive-partitioned Parquet files of the three score tables,
//! each scene written exactly once per model version, across restarts.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tessera_message::SceneView;
use tessera_schema::Table;
use tessera_score::SceneScores;
use tessera_store::{
    IN_PROGRESS_PREFIX, ParquetFile, StagedFile, StoreError, WriteOptions, clean_in_progress,
};

use crate::commit_log::{CommitLog, CommitLogError, CommitRecord, FileRecord};
use crate::partition::Partition;
use crate::tables::{ScoreBatches, ScoreTablesBuilder};

/// When files roll, and how they are encoded.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetConfig {
    /// Dataset root (holds `scenes/`, `regions/`, `detections/`, `_tessera/`).
    pub root: PathBuf,
    /// Commit a partition once it holds this many scenes.
    pub roll_scenes: usize,
    /// Commit a partition once its oldest pending scene is this old.
    pub roll_age: Duration,
    /// Parquet encoding.
    pub write: WriteOptions,
}

impl DatasetConfig {
    /// Defaults: 2,048 scenes (≈ 820,000 region rows) or 30 s per file.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self {
            root: root.into(),
            roll_scenes: 2048,
            roll_age: Duration::from_secs(30),
            write: WriteOptions::default(),
        }
    }
}

/// Why the dataset could not be opened or committed.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The commit log failed.
    #[error(transparent)]
    Log(#[from] CommitLogError),
    /// Writing or publishing a file failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

impl tessera_core::ErrorDomain for DatasetError {
    fn domain(&self) -> tessera_core::Domain {
        match self {
            DatasetError::Log(e) => e.domain(),
            DatasetError::Store(e) => e.domain(),
        }
    }
}

/// What opening the dataset found and repaired.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Recovery {
    /// Commits in the log.
    pub commits: u64,
    /// Scenes already committed.
    pub scenes: u64,
    /// Files of recorded commits that a crash left unpublished, now published.
    pub rolled_forward: u64,
    /// In-progress files no commit names, removed.
    pub removed_in_progress: u64,
    /// Whether the log's last record was torn (and truncated).
    pub torn_record: bool,
}

/// What [`Dataset::add`] did with a scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Added {
    /// New: it will be in the next commit of its partition.
    Accepted,
    /// Already committed or pending for this model version: dropped.
    Duplicate,
}

/// A commit that happened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Committed {
    /// Commit number.
    pub commit: u64,
    /// Scenes in it.
    pub scenes: u64,
    /// Bytes written.
    pub bytes: u64,
}

struct Pending {
    batches: Vec<ScoreBatches>,
    keys: Vec<u64>,
    model_version: String,
    since: Instant,
}

/// One scene's rows, built wherever the scene was scored (so its shared-memory sample can be
/// released there), ready for [`Dataset::add_rows`].
#[derive(Debug, Clone)]
pub struct SceneRows {
    /// Scene id.
    pub scene_id: u64,
    /// Model version.
    pub model_version: String,
    /// Capture time (µs, UTC), for the date partition.
    pub timestamp_us: i64,
    /// The rows of the three tables.
    pub batches: ScoreBatches,
}

impl SceneRows {
    /// The rows of one scored scene.
    pub fn build(view: &SceneView<'_>, scores: &SceneScores) -> Result<Self, StoreError> {
        let mut b = ScoreTablesBuilder::new();
        b.push(view, scores);
        Ok(Self {
            scene_id: view.header.scene_id,
            model_version: view.model_version.to_owned(),
            timestamp_us: view.header.timestamp_us,
            batches: b.finish()?,
        })
    }
}

/// The dataset being written.
pub struct Dataset {
    config: DatasetConfig,
    log: CommitLog,
    seen: HashSet<(u64, String)>,
    pending: BTreeMap<Partition, Pending>,
    committed_scenes: u64,
}

impl std::fmt::Debug for Dataset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dataset")
            .field("root", &self.config.root)
            .field("committed", &self.committed_scenes)
            .finish()
    }
}

fn table_dir(table: Table) -> &'static str {
    table.name()
}

impl Dataset {
    /// Opens the dataset at `config.root`: reads the commit log, rolls recorded commits
    /// forward, removes in-progress files no commit names.
    pub fn open(config: DatasetConfig) -> Result<(Dataset, Recovery), DatasetError> {
        let (log, records, torn) = CommitLog::open(&config.root)?;
        let mut recovery =
            Recovery { commits: records.len() as u64, torn_record: torn, ..Recovery::default() };
        let mut seen = HashSet::new();
        for r in &records {
            for f in &r.files {
                let staged = StagedFile {
                    temp: config.root.join(&f.temp),
                    dest: config.root.join(&f.dest),
                    rows: f.rows,
                    bytes: 0,
                };
                if staged.temp.exists() {
                    recovery.rolled_forward += 1;
                }
                staged.publish()?;
            }
            for (model, ids) in &r.scenes {
                seen.extend(ids.iter().map(|&id| (id, model.clone())));
            }
        }
        recovery.scenes = seen.len() as u64;
        for table in [Table::Scenes, Table::Regions, Table::Detections] {
            recovery.removed_in_progress += clean_in_progress(&config.root.join(table_dir(table)))? as u64;
        }
        let committed_scenes = recovery.scenes;
        Ok((Dataset { config, log, seen, pending: BTreeMap::new(), committed_scenes }, recovery))
    }

    /// The dataset root.
    pub fn root(&self) -> &Path {
        &self.config.root
    }

    /// Scenes committed (including those found at open).
    pub fn committed_scenes(&self) -> u64 {
        self.committed_scenes
    }

    /// Scenes accepted but not yet committed.
    pub fn pending_scenes(&self) -> u64 {
        self.pending.values().map(|p| p.keys.len() as u64).sum()
    }

    /// Whether (scene, model version) is committed or pending.
    pub fn contains(&self, scene_id: u64, model_version: &str) -> bool {
        self.seen.contains(&(scene_id, model_version.to_owned()))
    }

    /// Adds a scored scene unless it is already committed or pending.
    pub fn add(
        &mut self,
        view: &SceneView<'_>,
        scores: &SceneScores,
        now: Instant,
    ) -> Result<Added, DatasetError> {
        if self.contains(view.header.scene_id, view.model_version) {
            return Ok(Added::Duplicate);
        }
        Ok(self.add_rows(SceneRows::build(view, scores)?, now))
    }

    /// Adds one scene's rows unless the scene is already committed or pending.
    pub fn add_rows(&mut self, rows: SceneRows, now: Instant) -> Added {
        if !self.seen.insert((rows.scene_id, rows.model_version.clone())) {
            return Added::Duplicate;
        }
        let partition = Partition::of(&rows.model_version, rows.timestamp_us);
        let p = self.pending.entry(partition).or_insert_with(|| Pending {
            batches: Vec::new(),
            keys: Vec::new(),
            model_version: rows.model_version.clone(),
            since: now,
        });
        p.batches.push(rows.batches);
        p.keys.push(rows.scene_id);
        Added::Accepted
    }

    /// Commits every partition that is full or old enough.
    pub fn commit_due(&mut self, now: Instant) -> Result<Vec<Committed>, DatasetError> {
        let due: Vec<Partition> = self
            .pending
            .iter()
            .filter(|(_, p)| {
                p.keys.len() >= self.config.roll_scenes || now.duration_since(p.since) >= self.config.roll_age
            })
            .map(|(k, _)| k.clone())
            .collect();
        due.into_iter().map(|k| self.commit_partition(k)).collect()
    }

    /// Commits everything pending (shutdown, `--expect` reached).
    pub fn commit_all(&mut self) -> Result<Vec<Committed>, DatasetError> {
        let all: Vec<Partition> = self.pending.keys().cloned().collect();
        all.into_iter().map(|k| self.commit_partition(k)).collect()
    }

    fn commit_partition(&mut self, partition: Partition) -> Result<Committed, DatasetError> {
        let mut p = self.pending.remove(&partition).expect("partition is pending");
        let commit = self.log.next_commit();
        let mut staged = Vec::new();
        let mut files = Vec::new();
        for table in [Table::Scenes, Table::Regions, Table::Detections] {
            let rel_dir = format!("{}/{}", table_dir(table), partition.dir());
            let dest = format!("{rel_dir}/part-{commit:08}.parquet");
            let temp = format!("{rel_dir}/{IN_PROGRESS_PREFIX}c{commit:08}.parquet.tmp");
            let temp_name = temp.rsplit('/').next().expect("has a file name");
            let mut f = ParquetFile::create_staged(
                table,
                self.config.root.join(&dest),
                temp_name,
                self.config.write,
            )?;
            for b in &p.batches {
                f.write(b.of(table))?;
            }
            let s = f.stage()?;
            files.push(FileRecord { table: table.name().to_owned(), temp, dest, rows: s.rows });
            staged.push(s);
        }
        let scenes = p.keys.len() as u64;
        let record = CommitRecord {
            commit,
            files,
            scenes: BTreeMap::from([(std::mem::take(&mut p.model_version), p.keys)]),
        };
        self.log.append(&record)?;
        let mut bytes = 0;
        for s in staged {
            bytes += s.bytes;
            s.publish()?;
        }
        self.committed_scenes += scenes;
        Ok(Committed { commit, scenes, bytes })
    }
}
