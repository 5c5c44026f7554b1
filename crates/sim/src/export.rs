//! `tessera sim`: the simulated pool written to disk — ground-truth labels as Parquet (the
//! `labels` table), each scene's street map (the `map` table), and on request the simulated
//! predictions as prediction logs (`.tpl`).
//!
//! Anchor maps are rendered only when predictions are requested, one scene at a time, so a
//! paper-scale pool (100,000 scenes) of labels takes seconds and constant memory.

use std::ops::Range;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use tessera_message::{LogError, LogWriter, OwnedMessage, SceneEncoder};
use tessera_schema::Table;
use tessera_store::tables::MapBuilder;
use tessera_store::{AtomicFile, LabelRow, LabelsBuilder, ParquetFile, StoreError, WriteOptions};

use crate::message::{SIM_MODEL_VERSION, SimMessageError};
use crate::{SimScene, Simulator};

/// What to export.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// Scene indices to export.
    pub scenes: Range<u64>,
    /// Output directory.
    pub out: PathBuf,
    /// Also write the simulated predictions as prediction logs.
    pub predictions: bool,
    /// Scenes per prediction-log file.
    pub scenes_per_log_file: u64,
    /// Label rows per Parquet file.
    pub rows_per_file: u64,
    /// Model version written into prediction messages.
    pub model_version: String,
}

impl ExportOptions {
    /// Labels only, defaults for everything else.
    pub fn labels(scenes: Range<u64>, out: impl Into<PathBuf>) -> Self {
        Self {
            scenes,
            out: out.into(),
            predictions: false,
            scenes_per_log_file: 1000,
            rows_per_file: 4 << 20,
            model_version: SIM_MODEL_VERSION.to_owned(),
        }
    }
}

/// What was written.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ExportSummary {
    /// Scenes exported.
    pub scenes: u64,
    /// Ground-truth actors written.
    pub actors: u64,
    /// Label files.
    pub label_files: Vec<PathBuf>,
    /// Map files.
    pub map_files: Vec<PathBuf>,
    /// Map elements written.
    pub map_elements: u64,
    /// Prediction-log files.
    pub prediction_files: Vec<PathBuf>,
}

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Writing a file (Parquet, or a log's bytes) failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// Writing a prediction log failed.
    #[error("prediction log {path}: {source}")]
    Log {
        /// The log file.
        path: PathBuf,
        /// The error.
        source: LogError,
    },
    /// A scene could not be encoded.
    #[error("scene {scene}: {source}")]
    Message {
        /// Scene index.
        scene: u64,
        /// The error.
        source: SimMessageError,
    },
}

impl tessera_core::ErrorDomain for ExportError {
    fn domain(&self) -> tessera_core::Domain {
        match self {
            ExportError::Store(e) => e.domain(),
            ExportError::Message { .. } => tessera_core::Domain::User,
            _ => tessera_core::Domain::External,
        }
    }
}

/// The label rows of one scene's ground truth (full-scene labels: no batch, no region).
pub fn label_rows(scene: &SimScene) -> impl Iterator<Item = LabelRow> + '_ {
    scene.actors.iter().map(|a| LabelRow {
        scene_id: scene.scene_id.0,
        log_id: Some(scene.log_id.0),
        batch_id: None,
        region: None,
        track_id: a.track_id,
        class: a.class.id(),
        bbox: a.bbox,
        action: Some(a.action),
        speed: Some(a.speed_mps),
        distance: Some(a.distance_m),
        lidar_points: Some(a.lidar_points),
        future: Some(a.future.clone()),
    })
}

/// Encodes one simulated scene as an owned prediction message carrying its scene key
/// ([`SimScene::scene_key`]).
pub fn encode_scene(
    sim: &Simulator,
    scene: &SimScene,
    worker_id: u32,
    sequence: u64,
    model_version: &str,
) -> Result<OwnedMessage, SimMessageError> {
    let config = sim.config();
    let dims = scene.message_dims(config)?;
    let meta = scene.message_meta(config, worker_id, sequence, model_version);
    let key = scene.scene_key(sim.seed());
    let mut out = OwnedMessage::zeroed(tessera_message::Layout::with_key(&dims, key.len()).payload_len);
    let mut enc = SceneEncoder::with_key(out.payload_mut(), &meta, dims, &key)?;
    scene.write_message(&mut enc)?;
    out.header = enc.finish();
    Ok(out)
}

const CHUNK: u64 = 512;

/// Exports scenes; `progress` is called with the number of scenes done so far.
pub fn export(
    sim: &Simulator,
    opts: &ExportOptions,
    progress: &mut dyn FnMut(u64),
) -> Result<ExportSummary, ExportError> {
    tessera_store::clean_in_progress(&opts.out)?;
    let mut summary = ExportSummary::default();
    let mut builder = LabelsBuilder::new(crate::SimClass::vocabulary());
    let mut map_builder = MapBuilder::new();
    let mut labels = Rolling::new(Table::Labels, opts.out.join("labels"), opts.rows_per_file);
    let mut map = Rolling::new(Table::Map, opts.out.join("map"), opts.rows_per_file);
    let mut log: Option<OpenLog> = None;
    let mut start = opts.scenes.start;
    while start < opts.scenes.end {
        let end = (start + CHUNK).min(opts.scenes.end);
        let scenes: Vec<SimScene> = (start..end).into_par_iter().map(|i| sim.scene(i)).collect();
        let extent = sim.config().extent;
        for scene in &scenes {
            label_rows(scene).for_each(|r| builder.push(&r));
            summary.actors += scene.actors.len() as u64;
            for e in scene.map.elements(&extent) {
                map_builder.push(scene.scene_id.0, &e);
                summary.map_elements += 1;
            }
        }
        labels.write(&builder.finish()?, start)?;
        map.write(&map_builder.finish()?, start)?;
        if opts.predictions {
            let messages: Result<Vec<OwnedMessage>, ExportError> = scenes
                .par_iter()
                .map(|s| {
                    encode_scene(sim, s, 0, s.scene_id.0, &opts.model_version)
                        .map_err(|source| ExportError::Message { scene: s.scene_id.0, source })
                })
                .collect();
            for (scene, m) in scenes.iter().zip(messages?) {
                let i = scene.scene_id.0;
                if log.is_none() || (i - opts.scenes.start).is_multiple_of(opts.scenes_per_log_file) {
                    if let Some(done) = log.take() {
                        summary.prediction_files.push(finish_log(done)?);
                    }
                    log = Some(open_log(&opts.out.join("predictions"), i)?);
                }
                let (w, temp) = log.as_mut().expect("open");
                w.append(&m.header, m.payload())
                    .map_err(|source| ExportError::Log { path: temp.clone(), source })?;
            }
        }
        summary.scenes += end - start;
        progress(summary.scenes);
        start = end;
    }
    // Last: the labels and map files cover every exported scene, the empty ones too.
    summary.label_files = labels.finish(&opts.scenes)?;
    summary.map_files = map.finish(&opts.scenes)?;
    if let Some(done) = log.take() {
        summary.prediction_files.push(finish_log(done)?);
    }
    Ok(summary)
}

/// One table's files of an export: `part-<n>-<first scene>.parquet`, a new one after every
/// `rows_per_file` rows; the coverage declaration is written after the last.
struct Rolling {
    table: Table,
    dir: PathBuf,
    rows_per_file: u64,
    open: Option<ParquetFile>,
    done: Vec<PathBuf>,
}

impl Rolling {
    fn new(table: Table, dir: PathBuf, rows_per_file: u64) -> Self {
        Self { table, dir, rows_per_file, open: None, done: Vec::new() }
    }

    /// Appends the rows of a chunk whose first scene is `start`.
    fn write(&mut self, batch: &arrow_array::RecordBatch, start: u64) -> Result<(), ExportError> {
        let f = match &mut self.open {
            Some(f) => f,
            None => {
                let name = format!("part-{:05}-{start}.parquet", self.done.len());
                self.open.insert(ParquetFile::create(
                    self.table,
                    self.dir.join(name),
                    WriteOptions::default(),
                )?)
            }
        };
        f.write(batch)?;
        if f.rows() >= self.rows_per_file {
            self.done.push(self.open.take().expect("open").commit()?.path);
        }
        Ok(())
    }

    /// Commits the open file and declares `scenes` covered; the files written.
    fn finish(mut self, scenes: &Range<u64>) -> Result<Vec<PathBuf>, ExportError> {
        if let Some(f) = self.open.take() {
            self.done.push(f.commit()?.path);
        }
        tessera_store::tables::write_coverage(&self.dir, scenes.start, scenes.end)?;
        Ok(self.done)
    }
}

type OpenLog = (LogWriter<AtomicFile>, PathBuf);

fn open_log(dir: &Path, first: u64) -> Result<OpenLog, ExportError> {
    let file = AtomicFile::create(dir.join(format!("scenes-{first:010}.tpl")))?;
    let temp = file.temp_path().to_owned();
    let w = LogWriter::new(file).map_err(|source| ExportError::Log { path: temp.clone(), source })?;
    Ok((w, temp))
}

fn finish_log((w, temp): OpenLog) -> Result<PathBuf, ExportError> {
    let file = w.finish().map_err(|source| ExportError::Log { path: temp, source })?;
    Ok(file.commit()?.path)
}
