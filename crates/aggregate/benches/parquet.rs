//! Parquet encode and decode of the three score tables (`scenes`, `regions`, `detections`)
//! exactly as the aggregator writes them, beside the floor of reading the same bytes.
//!
//! * The rows: simulated scenes (the default pool, 3 × 200 × 200 anchors, 20 × 20 grid),
//!   scored by [`Scorer`] and accumulated by [`ScoreTablesBuilder`] — the aggregator's own
//!   builders — into one batch per table (1,024 scenes by default: half of the aggregator's
//!   default file roll of 2,048 scenes).
//! * `encode/<table>` (rows/s): [`ParquetFile::create`] + `write` + `stage` — Tessera's writer
//!   with its properties (zstd 1, page statistics, dictionaries on strings only, 256 Ki-row
//!   row groups) up to the durable in-progress file, `fsync` included. The files go to tmpfs
//!   (`/dev/shm`, where `fsync` costs nothing) so that the figure is the encoder, not the disk;
//!   `TESSERA_BENCH_DIR` picks another directory.
//! * `decode/<table>` (bytes/s of the file): the committed file read back into Arrow batches
//!   with the parquet crate's reader, 64 Ki-row batches as Tessera's selector reads them.
//! * `floor_read/<table>` (bytes/s): one plain pass over the same file's bytes — read in
//!   1 MiB chunks from the page cache and folded (xor of every 8-byte word), the cost of
//!   touching the bytes with no Parquet work.
//!
//! `cargo bench -p tessera-aggregate --bench parquet -- --warm-up-time 1 --measurement-time 3`.
//! Environment: `TESSERA_BENCH_PARQUET_SCENES` (default 1024), `TESSERA_BENCH_DIR`.

#![allow(missing_docs)] // criterion_group! generates undocumented items.
#![allow(clippy::print_stdout)] // The setup line reports the data on stdout.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use criterion::{Criterion, Throughput, black_box, criterion_group, criterion_main};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tessera_aggregate::{ScoreBatches, ScoreTablesBuilder, ScoredScene};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_message::decode;
use tessera_schema::Table;
use tessera_score::Scorer;
use tessera_sim::encode_scene;
use tessera_sim::{SimConfig, Simulator};
use tessera_store::{ParquetFile, WriteOptions};
use tessera_testkit::{TempDir, memory_backed_temp_dir};

const TABLES: [Table; 3] = [Table::Scenes, Table::Regions, Table::Detections];
/// Rows per decoded batch (what `tessera-select` asks for).
const DECODE_BATCH_ROWS: usize = 64 * 1024;

fn bench_dir() -> TempDir {
    let base =
        std::env::var_os("TESSERA_BENCH_DIR").map(PathBuf::from).unwrap_or_else(memory_backed_temp_dir);
    TempDir::new_in(&base, "bench-parquet")
}

/// The score tables of `n` simulated scenes, built by the aggregator's builders.
fn score_batches(n: u64) -> ScoreBatches {
    let sim = Simulator::new(SimConfig::default(), 7).expect("default config");
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let mut builder = ScoreTablesBuilder::new(Default::default());
    for i in 0..n {
        let msg = encode_scene(&sim, &sim.scene(i), 0, i, "bench").expect("encode");
        let view = decode(&msg.header, msg.payload()).expect("decode");
        let scores = scorer.score(&view).expect("score");
        builder.push(&ScoredScene::of(&view, &scores));
    }
    builder.finish().expect("finish")
}

/// Tessera's writer up to the durable in-progress file.
fn encode(table: Table, dest: &Path, batch: &RecordBatch) -> tessera_store::StagedFile {
    let mut f = ParquetFile::create(table, dest, WriteOptions::default()).expect("create");
    f.write(batch).expect("write");
    f.stage().expect("stage")
}

fn decode_file(path: &Path) -> usize {
    let file = File::open(path).expect("open");
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .expect("footer")
        .with_batch_size(DECODE_BATCH_ROWS)
        .build()
        .expect("reader");
    reader.map(|b| black_box(b.expect("batch")).num_rows()).sum()
}

fn read_pass(path: &Path, buf: &mut [u8]) -> u64 {
    let mut file = File::open(path).expect("open");
    let mut acc = 0u64;
    loop {
        let n = file.read(buf).expect("read");
        if n == 0 {
            return acc;
        }
        let words = buf[..n].chunks_exact(8);
        let tail = words.remainder().iter().fold(0u64, |a, &b| a.rotate_left(8) ^ b as u64);
        acc ^= words.fold(tail, |a, w| a ^ u64::from_le_bytes(w.try_into().expect("8 bytes")));
    }
}

fn parquet(c: &mut Criterion) {
    let scenes: u64 =
        std::env::var("TESSERA_BENCH_PARQUET_SCENES").ok().and_then(|v| v.parse().ok()).unwrap_or(1024);
    let dir = bench_dir();
    let batches = score_batches(scenes);

    // One committed file per table, for decode and the floor (and the setup report).
    let mut files = Vec::new();
    for table in TABLES {
        let batch = batches.of(table);
        let dest = dir.0.join(format!("committed-{}.parquet", table.name()));
        let committed = encode(table, &dest, batch).publish().expect("publish");
        assert_eq!(decode_file(&committed.path), batch.num_rows(), "{} round trip", table.name());
        println!(
            "setup: {scenes} scenes, {}: {} rows, {} columns, {} bytes in memory, {} bytes of Parquet ({:.1} B/row), in {}",
            table.name(),
            batch.num_rows(),
            batch.num_columns(),
            batch.get_array_memory_size(),
            committed.bytes,
            committed.bytes as f64 / batch.num_rows().max(1) as f64,
            dir.0.display()
        );
        files.push((table, committed));
    }

    let mut g = c.benchmark_group("parquet_encode");
    // The regions encode takes ~75 ms: 30 samples fit a 3 s measurement.
    g.sample_size(30);
    for table in TABLES {
        let batch = batches.of(table);
        let dest = dir.0.join(format!("encode-{}.parquet", table.name()));
        g.throughput(Throughput::Elements(batch.num_rows() as u64));
        g.bench_function(format!("encode/{}", table.name()), |b| b.iter(|| encode(table, &dest, batch)));
    }
    g.finish();

    let mut g = c.benchmark_group("parquet_decode");
    g.sample_size(50);
    let mut buf = vec![0u8; 1 << 20];
    for (table, committed) in &files {
        g.throughput(Throughput::Bytes(committed.bytes));
        g.bench_function(format!("decode/{}", table.name()), |b| b.iter(|| decode_file(&committed.path)));
        g.bench_function(format!("floor_read/{}", table.name()), |b| {
            b.iter(|| read_pass(&committed.path, &mut buf))
        });
    }
    g.finish();
}

criterion_group!(benches, parquet);
criterion_main!(benches);
