//! The floors of end to end: work every pipeline on these cores must do for each scene
//! besides scoring it, each measured alone on one core over the same messages.
//!
//! * `copy`: one copy of the scene's payload into a buffer set the size of a publisher's
//!   shared-memory slots (a worker must write every byte of the scene into its loan; the
//!   source is the messages in memory, which, like the page cache, are larger than any cache).
//! * `encode`: the scene's rows in the three tables and their Parquet encoding, with the
//!   aggregator's own builders (`ScoreTablesBuilder`, 64-scene batches) and writer
//!   (`ParquetFile`, default `WriteOptions`, one file per table per 1,024 scenes, staged with
//!   its `fsync` in `/dev/shm` so that the figure is the encoder, not the disk). The scenes
//!   are scored before the clock starts.
//!
//! Any pipeline that scores on the same two cores spends at least score + copy + encode of
//! CPU per scene, so its rate is at most score / (score + copy + encode) of scoring alone's
//! (the rows are reported apart and left out of that bound, which is generous: a writer
//! could in principle encode straight from the scores).

use std::path::Path;
use std::time::Instant;

use tessera_aggregate::{ScoreTablesBuilder, ScoredScene};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_message::{OwnedMessage, decode};
use tessera_schema::Table;
use tessera_score::{SceneScores, Scorer};
use tessera_store::{ParquetFile, WriteOptions};

use tessera_testkit::{TempDir, memory_backed_temp_dir};

use crate::support::Result;

/// Shared-memory slots of one publisher in the pipeline's configuration (buffer 8, two in
/// flight, two spare): the destinations the copy cycles through.
const SLOTS: usize = 12;
/// Scenes per encoded batch (the aggregator's default `batch_scenes`).
const BATCH: usize = 64;
/// Scenes per file (the pipeline run's `--roll-scenes`).
const FILE_SCENES: usize = 1024;
const TABLES: [Table; 3] = [Table::Scenes, Table::Regions, Table::Detections];

/// Milliseconds per scene of copying every payload once into rotating slots.
pub fn copy_ms(msgs: &[OwnedMessage]) -> f64 {
    let len = msgs.iter().map(|m| m.payload().len()).max().unwrap_or(0);
    let mut slots = vec![vec![0u8; len]; SLOTS];
    let t = Instant::now();
    for (i, m) in msgs.iter().enumerate() {
        let src = m.payload();
        let dst = &mut slots[i % SLOTS][..src.len()];
        dst.copy_from_slice(std::hint::black_box(src));
        std::hint::black_box(&dst);
    }
    t.elapsed().as_secs_f64() * 1e3 / msgs.len() as f64
}

/// Per scene, in milliseconds: building the rows, and encoding them (write and stage).
#[derive(Debug, Clone, Copy)]
pub struct Encode {
    /// `ScoredScene::of`, `ScoreTablesBuilder::push` and `finish`.
    pub rows_ms: f64,
    /// `ParquetFile::write` of the three batches and `stage` of each full file.
    pub encode_ms: f64,
    /// Bytes of Parquet written.
    pub bytes: u64,
}

/// The rows and the encoding of every scene, timed apart.
pub fn encode(msgs: &[OwnedMessage]) -> Result<Encode> {
    let dir = TempDir::new_in(&memory_backed_temp_dir(), "pipeline-floors");
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let mut scores: Vec<SceneScores> = (0..BATCH).map(|_| SceneScores::empty()).collect();
    let (mut rows, mut encode, mut bytes) = (0.0, 0.0, 0u64);
    let mut files: Option<Vec<ParquetFile>> = None;
    for (b, chunk) in msgs.chunks(BATCH).enumerate() {
        let views: Vec<_> =
            chunk.iter().map(|m| decode(&m.header, m.payload())).collect::<std::result::Result<_, _>>()?;
        for (v, s) in views.iter().zip(&mut scores) {
            scorer.score_into(v, s)?;
        }
        let t = Instant::now();
        let mut builder = ScoreTablesBuilder::new(Default::default());
        for (v, s) in views.iter().zip(&scores) {
            builder.push(&ScoredScene::of(v, s));
        }
        let batches = builder.finish()?;
        rows += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let open = match &mut files {
            Some(f) => f,
            None => files.insert(create(&dir.0, b)?),
        };
        for (f, table) in open.iter_mut().zip(TABLES) {
            f.write(batches.of(table))?;
        }
        if ((b + 1) * BATCH).is_multiple_of(FILE_SCENES) || (b + 1) * BATCH >= msgs.len() {
            for f in files.take().expect("open") {
                bytes += f.stage()?.bytes;
            }
        }
        encode += t.elapsed().as_secs_f64();
    }
    let per_scene = 1e3 / msgs.len() as f64;
    Ok(Encode { rows_ms: rows * per_scene, encode_ms: encode * per_scene, bytes })
}

fn create(dir: &Path, batch: usize) -> Result<Vec<ParquetFile>> {
    let mut files = Vec::new();
    for table in TABLES {
        let dest = dir.join(format!("{}-{batch:06}.parquet", table.name()));
        files.push(ParquetFile::create(table, dest, WriteOptions::default())?);
    }
    Ok(files)
}
