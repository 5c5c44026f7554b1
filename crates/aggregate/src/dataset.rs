//! The committed dataset: rolling, hive-partitioned Parquet files of the three score tables,
//! each scene written exactly once per model version, across restarts.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tessera_message::SceneView;
use tessera_schema::Table;
use tessera_score::SceneScores;
use tessera_store::layout::{Partition, part_file_name, part_file_number, table_dir};
use tessera_store::{
    IN_PROGRESS_PREFIX, ParquetFile, StagedFile, StoreError, WriteOptions, clean_in_progress,
};

use crate::commit_log::{CommitLog, CommitLogError, CommitRecord, FileRecord};
use crate::keys::SceneKeys;
use crate::scored::ScoredScene;
use crate::tables::ScoreTablesBuilder;

/// When files roll, and how they are encoded.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetConfig {
    /// Dataset root (holds `scenes/`, `regions/`, `detections/`, `_tessera/`).
    pub root: PathBuf,
    /// Commit a partition once it holds this many scenes.
    pub roll_scenes: usize,
    /// Commit a partition once its oldest pending scene is this old.
    pub roll_age: Duration,
    /// Most scenes pending (accepted, not committed) over all partitions; beyond it the
    /// oldest partitions are committed early. Bounds the aggregator's memory when scenes
    /// spread over many partitions (dates) that would otherwise each wait for `roll_age`.
    pub max_pending_scenes: usize,
    /// Scenes gathered into one Arrow batch before it is encoded into the partition's open
    /// files (Parquet encodes a large batch about twice as fast per row as one scene's).
    pub batch_scenes: usize,
    /// Parquet encoding.
    pub write: WriteOptions,
}

impl DatasetConfig {
    /// Defaults: 2,048 scenes (≈ 820,000 region rows) or 30 s per file, at most 8,192 scenes
    /// pending, 64-scene batches.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self {
            root: root.into(),
            roll_scenes: 2048,
            roll_age: Duration::from_secs(30),
            max_pending_scenes: 8192,
            batch_scenes: 64,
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

/// A partition's scenes since its last commit: the files they are being encoded into, and
/// the scenes gathered for the next batch.
struct Pending {
    builder: ScoreTablesBuilder,
    files: Option<OpenFiles>,
    keys: Vec<u64>,
    model_version: String,
    since: Instant,
}

/// The three in-progress files of one commit.
struct OpenFiles {
    files: Vec<(Table, String, String, ParquetFile)>,
}

const TABLES: [Table; 3] = [Table::Scenes, Table::Regions, Table::Detections];

/// The dataset being written.
///
/// Scenes are gathered per partition into [`ScoreTablesBuilder`]s; every
/// [`DatasetConfig::batch_scenes`] scenes the batch is encoded into the partition's
/// in-progress files, so a commit only has the last batch, the footers and the fsyncs left.
pub struct Dataset {
    config: DatasetConfig,
    log: CommitLog,
    seen: SceneKeys,
    pending: BTreeMap<Partition, Pending>,
    committed_scenes: u64,
    next_file: u64,
}

impl std::fmt::Debug for Dataset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dataset")
            .field("root", &self.config.root)
            .field("committed", &self.committed_scenes)
            .finish()
    }
}

impl Dataset {
    /// Opens the dataset at `config.root`: reads the commit log, rolls recorded commits
    /// forward, removes in-progress files no commit names.
    pub fn open(config: DatasetConfig) -> Result<(Dataset, Recovery), DatasetError> {
        let (log, records, torn) = CommitLog::open(&config.root)?;
        let mut recovery =
            Recovery { commits: records.len() as u64, torn_record: torn, ..Recovery::default() };
        let mut seen = SceneKeys::new();
        for r in &records {
            for f in &r.files {
                let staged =
                    StagedFile { temp: config.root.join(&f.temp), dest: config.root.join(&f.dest), bytes: 0 };
                if staged.temp.exists() {
                    recovery.rolled_forward += 1;
                }
                staged.publish()?;
            }
            for (model, ids) in &r.scenes {
                for &id in ids {
                    seen.insert(id, model);
                }
            }
        }
        recovery.scenes = seen.len() as u64;
        for table in [Table::Scenes, Table::Regions, Table::Detections] {
            recovery.removed_in_progress += clean_in_progress(&config.root.join(table_dir(table)))? as u64;
        }
        let committed_scenes = recovery.scenes;
        // Files are numbered when they are opened, commits when they happen (in another
        // order when several partitions are open): new file numbers start above every name
        // in the log.
        let next_file = records
            .iter()
            .flat_map(|r| &r.files)
            .filter_map(|f| part_file_number(f.dest.rsplit('/').next()?))
            .map(|n| n + 1)
            .max()
            .unwrap_or(0)
            .max(log.next_commit());
        let dataset = Dataset { config, log, seen, pending: BTreeMap::new(), committed_scenes, next_file };
        Ok((dataset, recovery))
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
        self.seen.contains(scene_id, model_version)
    }

    /// Every (scene, model version) committed or pending.
    pub fn keys(&self) -> &SceneKeys {
        &self.seen
    }

    /// Adds a scored scene (from its view and scores) unless it is already committed or
    /// pending.
    pub fn add(
        &mut self,
        view: &SceneView<'_>,
        scores: &SceneScores,
        now: Instant,
    ) -> Result<Added, DatasetError> {
        if self.contains(view.header.scene_id, view.model_version) {
            return Ok(Added::Duplicate);
        }
        self.add_scored(&ScoredScene::of(view, scores), now)
    }

    /// Adds a scored scene unless it is already committed or pending. May encode a batch
    /// into the partition's in-progress files (the only I/O it does; commits are
    /// [`Dataset::commit_due`]'s).
    pub fn add_scored(&mut self, scene: &ScoredScene, now: Instant) -> Result<Added, DatasetError> {
        if !self.seen.insert(scene.scene_id(), &scene.model_version) {
            return Ok(Added::Duplicate);
        }
        let partition = Partition::of(&scene.model_version, scene.header.timestamp_us);
        let p = self.pending.entry(partition.clone()).or_insert_with(|| Pending {
            builder: ScoreTablesBuilder::new(),
            files: None,
            keys: Vec::new(),
            model_version: scene.model_version.clone(),
            since: now,
        });
        p.builder.push(scene);
        p.keys.push(scene.scene_id());
        if p.builder.scenes() >= self.config.batch_scenes.max(1) {
            self.flush(&partition)?;
        }
        Ok(Added::Accepted)
    }

    /// Encodes the partition's gathered scenes into its in-progress files (opening them).
    fn flush(&mut self, partition: &Partition) -> Result<(), DatasetError> {
        let p = self.pending.get_mut(partition).expect("partition is pending");
        if p.builder.scenes() == 0 {
            return Ok(());
        }
        let batches = p.builder.finish()?;
        if p.files.is_none() {
            let number = self.next_file;
            self.next_file += 1;
            let mut files = Vec::with_capacity(TABLES.len());
            for table in TABLES {
                let rel_dir = format!("{}/{}", table_dir(table), partition.dir());
                let dest = format!("{rel_dir}/{}", part_file_name(number));
                let temp = format!("{rel_dir}/{IN_PROGRESS_PREFIX}c{number:08}.parquet.tmp");
                let temp_name = temp.rsplit('/').next().expect("has a file name");
                let f = ParquetFile::create_staged(
                    table,
                    self.config.root.join(&dest),
                    temp_name,
                    self.config.write,
                )?;
                files.push((table, temp, dest, f));
            }
            p.files = Some(OpenFiles { files });
        }
        let open = p.files.as_mut().expect("opened above");
        for (table, _, _, f) in &mut open.files {
            f.write(batches.of(*table))?;
        }
        Ok(())
    }

    /// When the oldest pending partition becomes due by age, if any is pending.
    pub fn next_due(&self) -> Option<Instant> {
        self.pending.values().map(|p| p.since + self.config.roll_age).min()
    }

    /// Commits every partition that is full or old enough, then, while more than
    /// [`DatasetConfig::max_pending_scenes`] are pending, the oldest partitions.
    pub fn commit_due(&mut self, now: Instant) -> Result<Vec<Committed>, DatasetError> {
        let due: Vec<Partition> = self
            .pending
            .iter()
            .filter(|(_, p)| {
                p.keys.len() >= self.config.roll_scenes || now.duration_since(p.since) >= self.config.roll_age
            })
            .map(|(k, _)| k.clone())
            .collect();
        let mut done: Vec<Committed> =
            due.into_iter().map(|k| self.commit_partition(k)).collect::<Result<_, _>>()?;
        while self.pending_scenes() > self.config.max_pending_scenes as u64 {
            let oldest = self.pending.iter().min_by_key(|(_, p)| p.since).map(|(k, _)| k.clone());
            let Some(k) = oldest else { break };
            done.push(self.commit_partition(k)?);
        }
        Ok(done)
    }

    /// Commits everything pending (shutdown, `--expect` reached).
    pub fn commit_all(&mut self) -> Result<Vec<Committed>, DatasetError> {
        let all: Vec<Partition> = self.pending.keys().cloned().collect();
        all.into_iter().map(|k| self.commit_partition(k)).collect()
    }

    /// Encodes what is gathered, stages the three files, appends the commit record (the
    /// commit point), then publishes the files.
    fn commit_partition(&mut self, partition: Partition) -> Result<Committed, DatasetError> {
        self.flush(&partition)?;
        let mut p = self.pending.remove(&partition).expect("partition is pending");
        let open = p.files.take().expect("a flushed partition has files");
        let mut staged = Vec::with_capacity(open.files.len());
        let mut files = Vec::with_capacity(open.files.len());
        for (table, temp, dest, f) in open.files {
            let rows = f.rows();
            let s = f.stage()?;
            files.push(FileRecord { table: table.name().to_owned(), temp, dest, rows });
            staged.push(s);
        }
        let scenes = p.keys.len() as u64;
        let commit = self.log.next_commit();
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
