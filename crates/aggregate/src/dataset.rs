//! The committed dataset: rolling, hive-partitioned Parquet files of the three score tables,
//! each scene written exactly once per model version, across restarts.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tessera_message::SceneView;
use tessera_schema::Table;
use tessera_score::SceneScores;
use tessera_store::layout::{Partition, part_file_name, part_file_number, table_dir};
use tessera_store::{
    IN_PROGRESS_PREFIX, ParquetFile, StagedFile, StoreError, WriteOptions, clean_in_progress,
};

use crate::commit_log::{CommitLog, CommitLogError, CommitRecord, FileRecord, Forgotten};
use crate::keys::{Content, SceneKeys};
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
    /// The class vocabulary of the scored scenes: recorded in `_tessera/classes.json` when
    /// the dataset is opened (a dataset recorded with another is refused), and the names
    /// the tables store.
    pub classes: tessera_core::ClassVocabulary,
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
            classes: tessera_core::ClassVocabulary::default(),
        }
    }
}

/// The dataset's lock file, relative to its root: held (`flock`) by the one process that
/// writes the dataset, and holding that process's id.
pub const LOCK_FILE: &str = "_tessera/aggregate.lock";

/// Why the dataset could not be opened, committed or repaired.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The commit log failed.
    #[error(transparent)]
    Log(#[from] CommitLogError),
    /// Writing or publishing a file failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The dataset's recorded class vocabulary is another, or cannot be read or recorded.
    #[error(transparent)]
    Classes(#[from] tessera_store::DatasetClassesError),
    /// Another process holds the dataset's lock: two aggregators on one dataset would each
    /// delete the other's in-progress files and lose its accepted scenes.
    #[error(
        "dataset {} is in use by another aggregator ({}): stop it, or aggregate into another --out",
        .root.display(),
        holder(*.pid)
    )]
    Locked {
        /// The dataset root.
        root: PathBuf,
        /// The holder's process id, as its lock file says (`None` if unreadable).
        pid: Option<u32>,
    },
    /// The lock file could not be created, read or locked.
    #[error("locking the dataset with {path}")]
    Lock {
        /// The lock file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A recorded commit's file is neither in place nor in progress: something other than
    /// Tessera deleted it, and the commit's scenes are no longer all readable.
    #[error(
        "commit {commit} of dataset {} names {file}, which is missing (deleted?); \
         `tessera aggregate --out {} --repair` forgets that commit's scenes (removing its other \
         files) so that they can be sent again",
        .root.display(),
        .root.display()
    )]
    MissingFile {
        /// The dataset root.
        root: PathBuf,
        /// The commit that names it.
        commit: u64,
        /// The missing file, relative to the root.
        file: String,
    },
    /// A repair could not remove a file of a commit it forgets (nothing is forgotten then).
    #[error("repair: removing {path}")]
    Remove {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

fn holder(pid: Option<u32>) -> String {
    pid.map_or_else(|| "process id unknown".to_owned(), |p| format!("PID {p}"))
}

impl tessera_core::ErrorDomain for DatasetError {
    fn domain(&self) -> tessera_core::Domain {
        match self {
            DatasetError::Log(e) => e.domain(),
            DatasetError::Store(e) => e.domain(),
            DatasetError::Classes(e) => e.domain(),
            DatasetError::Locked { .. } => tessera_core::Domain::User,
            DatasetError::Lock { .. } | DatasetError::MissingFile { .. } | DatasetError::Remove { .. } => {
                tessera_core::Domain::External
            }
        }
    }
}

/// What [`Dataset::repair`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Repaired {
    /// Commits in the log.
    pub commits: u64,
    /// The commits it forgot (files missing), each with what it forgot.
    pub forgotten: Vec<(u64, Forgotten)>,
}

/// Takes the dataset's lock (see [`LOCK_FILE`]) and writes this process's id into it. The
/// OS releases it when the file is closed, also when the process is killed.
fn lock(root: &Path) -> Result<File, DatasetError> {
    let path = root.join(LOCK_FILE);
    let io = |source| DatasetError::Lock { path: path.clone(), source };
    std::fs::create_dir_all(path.parent().expect("the lock file has a parent")).map_err(io)?;
    let mut file =
        OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let mut text = String::new();
            let pid = file.read_to_string(&mut text).ok().and_then(|_| text.trim().parse().ok());
            return Err(DatasetError::Locked { root: root.to_owned(), pid });
        }
        Err(TryLockError::Error(e)) => return Err(io(e)),
    }
    file.set_len(0).map_err(io)?;
    file.write_all(format!("{}\n", std::process::id()).as_bytes()).map_err(io)?;
    Ok(file)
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
    /// Already committed or pending for this model version, with the same content (or a
    /// commit that recorded none): dropped.
    Duplicate,
    /// Already committed or pending for this model version with other content: refused (the
    /// first copy is kept).
    Conflict {
        /// The copy already accepted.
        first: Content,
    },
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
    /// How long the commit took: encoding the last batch, staging and syncing the files,
    /// appending the record, publishing the files.
    pub duration: Duration,
    /// Per worker with scenes in it, the highest sequence number of its scenes in it.
    pub workers: Vec<(u32, u64)>,
    /// The model version of its scenes (one partition: one version).
    pub model_version: String,
    /// Its scenes, for acknowledgements.
    pub scene_ids: Vec<u64>,
}

/// A partition's scenes since its last commit: the files they are being encoded into, and
/// the scenes gathered for the next batch.
struct Pending {
    builder: ScoreTablesBuilder,
    files: Option<OpenFiles>,
    keys: Vec<u64>,
    content: Vec<[u64; 2]>,
    /// Per worker, the highest sequence number of its scenes here.
    workers: BTreeMap<u32, u64>,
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
    seen: SceneKeys<Content>,
    pending: BTreeMap<Partition, Pending>,
    committed_scenes: u64,
    next_file: u64,
    /// Held for the dataset's lifetime (see [`LOCK_FILE`]).
    _lock: File,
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
    /// Opens the dataset at `config.root`: takes its lock (refused while another process
    /// holds it), reads the commit log, rolls recorded commits forward, removes in-progress
    /// files no commit names. A recorded file that is gone is [`DatasetError::MissingFile`]
    /// (see [`Dataset::repair`]).
    pub fn open(config: DatasetConfig) -> Result<(Dataset, Recovery), DatasetError> {
        let lock = lock(&config.root)?;
        tessera_store::record_dataset_classes(&config.root, &config.classes)?;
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
                } else if !staged.dest.exists() {
                    let file = f.dest.clone();
                    return Err(DatasetError::MissingFile {
                        root: config.root.clone(),
                        commit: r.commit,
                        file,
                    });
                }
                staged.publish()?;
            }
            for (model, ids) in &r.scenes {
                let content = r.content.get(model);
                for (i, &id) in ids.iter().enumerate() {
                    let c = content
                        .map_or(Content::default(), |c| Content { hash: c[i][0], worker: c[i][1] as u32 });
                    seen.insert_with(id, model, c);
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
        let dataset =
            Dataset { config, log, seen, pending: BTreeMap::new(), committed_scenes, next_file, _lock: lock };
        Ok((dataset, recovery))
    }

    /// `tessera aggregate --repair`: forgets every commit of the dataset at `root` one of
    /// whose files is missing (neither in place nor in progress), so that the dataset opens
    /// again and its scenes, no longer remembered, can be sent again. The commit's other
    /// files are removed first (their rows would otherwise be there twice once the scenes
    /// come again), then the log is rewritten atomically with the commit's record emptied
    /// and marked [`Forgotten`]; a crash in between leaves a dataset the next repair
    /// finishes. Takes the dataset's lock; a damaged log is still an error.
    pub fn repair(root: &Path) -> Result<Repaired, DatasetError> {
        let _lock = lock(root)?;
        let (log, mut records, _) = CommitLog::open(root)?;
        drop(log);
        let mut forgotten = Vec::new();
        for r in &mut records {
            let gone = |rel: &String| !root.join(rel).exists();
            let missing: Vec<String> =
                r.files.iter().filter(|f| gone(&f.temp) && gone(&f.dest)).map(|f| f.dest.clone()).collect();
            if missing.is_empty() {
                continue;
            }
            let mut removed = Vec::new();
            for rel in r.files.iter().flat_map(|f| [&f.temp, &f.dest]).filter(|rel| !gone(rel)) {
                let path = root.join(rel);
                std::fs::remove_file(&path)
                    .map_err(|source| DatasetError::Remove { path: path.clone(), source })?;
                tessera_store::sync_dir(&tessera_store::dir_of(&path))?;
                removed.push(rel.clone());
            }
            let f = Forgotten { missing, removed, scenes: r.scene_count() };
            forgotten.push((r.commit, f.clone()));
            *r = CommitRecord {
                forgotten: Some(f),
                ..CommitRecord::new(r.commit, vec![], BTreeMap::new(), BTreeMap::new())
            };
        }
        if !forgotten.is_empty() {
            CommitLog::rewrite(root, &records)?;
        }
        Ok(Repaired { commits: records.len() as u64, forgotten })
    }

    /// Ends the dataset as a crash would (for tests of recovery): its open in-progress files
    /// are left behind unfinished and its memory is lost, and the lock is released, as the
    /// OS releases it from a killed process.
    pub fn crash(self) {
        let Dataset { pending, _lock, .. } = self;
        std::mem::forget(pending);
        drop(_lock);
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

    /// When the oldest partition with uncommitted scenes got its first one (`None`: nothing
    /// pending): how long accepted scenes have waited for their commit, at most.
    pub fn oldest_pending(&self) -> Option<Instant> {
        self.pending.values().map(|p| p.since).min()
    }

    /// Whether (scene, model version) is committed or pending.
    pub fn contains(&self, scene_id: u64, model_version: &str) -> bool {
        self.seen.contains(scene_id, model_version)
    }

    /// Every (scene, model version) committed or pending (a copy, without contents).
    pub fn keys(&self) -> SceneKeys {
        self.seen.keys()
    }

    /// What the dataset remembers of a committed or pending (scene, model version).
    pub fn content(&self, scene_id: u64, model_version: &str) -> Option<Content> {
        self.seen.get(scene_id, model_version).copied()
    }

    /// Adds a scored scene (from its view and scores) unless it is already committed or
    /// pending.
    pub fn add(
        &mut self,
        view: &SceneView<'_>,
        scores: &SceneScores,
        now: Instant,
    ) -> Result<Added, DatasetError> {
        self.add_scored(&ScoredScene::of(view, scores), now)
    }

    /// Adds a scored scene unless it is already committed or pending: then it is a
    /// [`Added::Duplicate`] if its content is the same, a [`Added::Conflict`] if not. May
    /// encode a batch into the partition's in-progress files (the only I/O it does; commits
    /// are [`Dataset::commit_due`]'s).
    pub fn add_scored(&mut self, scene: &ScoredScene, now: Instant) -> Result<Added, DatasetError> {
        let (id, model) = (scene.scene_id(), scene.model_version.as_str());
        if let Some(first) = self.content(id, model) {
            return Ok(compare(first, scene.content_hash));
        }
        let content = Content { hash: scene.content_hash, worker: scene.header.worker_id };
        self.seen.insert_with(id, model, content);
        let partition = Partition::of(&scene.model_version, scene.header.timestamp_us);
        let p = self.pending.entry(partition.clone()).or_insert_with(|| Pending {
            builder: ScoreTablesBuilder::new(self.config.classes),
            files: None,
            keys: Vec::new(),
            content: Vec::new(),
            workers: BTreeMap::new(),
            model_version: scene.model_version.clone(),
            since: now,
        });
        p.builder.push(scene);
        p.keys.push(scene.scene_id());
        p.content.push([content.hash, content.worker as u64]);
        let last = p.workers.entry(scene.header.worker_id).or_insert(scene.header.sequence);
        *last = (*last).max(scene.header.sequence);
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
        let start = Instant::now();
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
        let workers = std::mem::take(&mut p.workers).into_iter().collect();
        let commit = self.log.next_commit();
        let model_version = std::mem::take(&mut p.model_version);
        let model = model_version.clone();
        let scene_ids = p.keys.clone();
        let record = CommitRecord::new(
            commit,
            files,
            BTreeMap::from([(model.clone(), p.keys)]),
            BTreeMap::from([(model, p.content)]),
        );
        self.log.append(&record)?;
        let mut bytes = 0;
        for s in staged {
            bytes += s.bytes;
            s.publish()?;
        }
        self.committed_scenes += scenes;
        Ok(Committed { commit, scenes, bytes, duration: start.elapsed(), workers, model_version, scene_ids })
    }
}

/// A copy of a scene the dataset already holds as `first`, with content `hash`: the same
/// scene again, or a conflict (an unknown first hash — a commit from before hashes — cannot
/// conflict).
pub(crate) fn compare(first: Content, hash: u64) -> Added {
    if first.is_known() && first.hash != hash { Added::Conflict { first } } else { Added::Duplicate }
}
