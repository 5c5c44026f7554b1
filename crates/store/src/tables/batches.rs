//! The `batches` table (`schemas/tables/batches.json`) and a batch's files.
//!
//! A batch `<id>` in an output directory is three files: `<id>.parquet` (exactly
//! `Table::Batches.schema()`), `<id>.jsonl` (one object per row with the same field names;
//! `timestamp` as an RFC 3339 UTC string) and `<id>.summary.json`. All three are staged
//! under in-progress names, then published in that order; the summary is the batch's commit
//! point ([`BatchFiles::is_complete`]). Rows are in selection order; `est_cost` is the
//! marginal cost in that order, so the rows of a scene sum to its estimated cost. Nothing is
//! overwritten: an existing file of the batch is an error.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::types::{
    Float32Type, Float64Type, TimestampMicrosecondType, UInt16Type, UInt32Type, UInt64Type,
};
use arrow_array::{
    Array, ArrayRef, Float32Array, Float64Array, RecordBatch, StringArray, TimestampMicrosecondArray,
    UInt16Array, UInt32Array, UInt64Array,
};
use serde::Serialize;
use tessera_core::geometry::GridShape;
use tessera_core::time::rfc3339_micros;
use tessera_core::{Rect, RegionId};
use tessera_schema::Table;

use crate::{
    AtomicFile, ParquetFile, StagedFile, StoreError, TableReadError, WriteOptions, publish_all, stage_bytes,
};

/// One region to label.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BatchRow {
    /// Scene.
    pub scene_id: u64,
    /// Drive log.
    pub log_id: u64,
    /// Capture time, µs since the Unix epoch (UTC).
    pub timestamp: i64,
    /// Region row.
    pub region_row: u16,
    /// Region column.
    pub region_col: u16,
    /// Region bounds (m, ego frame): `x_min`, then `x_max`, `y_min`, `y_max`.
    pub x_min: f32,
    /// See `x_min`.
    pub x_max: f32,
    /// See `x_min`.
    pub y_min: f32,
    /// See `x_min`.
    pub y_max: f32,
    /// Marginal estimated cost.
    pub est_cost: f64,
    /// The strategy's score of the region.
    pub score: f64,
    /// The scene key: where the scene's sensor data is (`None`: the scene has none, or the
    /// batch was written before version 2 of the table).
    pub scene_key: Option<String>,
}

impl BatchRow {
    /// A row for `region` of scene `(scene_id, log_id, timestamp)` with its bounds in metres.
    pub fn new(scene: (u64, u64, i64), region: RegionId, bounds: Rect, est_cost: f64, score: f64) -> Self {
        let (scene_id, log_id, timestamp) = scene;
        BatchRow {
            scene_id,
            log_id,
            timestamp,
            region_row: region.row,
            region_col: region.col,
            x_min: bounds.x_min as f32,
            x_max: bounds.x_max as f32,
            y_min: bounds.y_min as f32,
            y_max: bounds.y_max as f32,
            est_cost,
            score,
            scene_key: None,
        }
    }

    /// The row with the scene's key (`""`: none).
    pub fn with_scene_key(mut self, key: &str) -> Self {
        self.scene_key = (!key.is_empty()).then(|| key.to_owned());
        self
    }

    /// The row's region.
    pub fn region(&self) -> RegionId {
        RegionId { row: self.region_row, col: self.region_col }
    }
}

/// A labeling batch.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Batch id.
    pub batch_id: String,
    /// Iteration.
    pub iteration: u32,
    /// Strategy name.
    pub strategy: String,
    /// Model version the scores came from.
    pub model_version: String,
    /// Grid shape of every row.
    pub grid: GridShape,
    /// Rows, in selection order.
    pub rows: Vec<BatchRow>,
}

/// The files of a batch.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BatchFiles {
    /// `<batch_id>.parquet`.
    pub parquet: PathBuf,
    /// `<batch_id>.jsonl`.
    pub jsonl: PathBuf,
    /// `<batch_id>.summary.json` (the commit point).
    pub summary: PathBuf,
}

impl BatchFiles {
    /// The paths of batch `batch_id` in `dir`.
    pub fn in_dir(dir: &Path, batch_id: &str) -> Self {
        Self {
            parquet: dir.join(format!("{batch_id}.parquet")),
            jsonl: dir.join(format!("{batch_id}.jsonl")),
            summary: dir.join(format!("{batch_id}.summary.json")),
        }
    }

    /// The files of the batch whose Parquet file is `parquet` (`<dir>/<id>.parquet`).
    pub fn of_parquet(parquet: &Path) -> Option<Self> {
        let name = parquet.file_name()?.to_str()?;
        let id = name.strip_suffix(".parquet")?;
        Some(Self::in_dir(&crate::dir_of(parquet), id))
    }

    /// The three paths, in publishing order.
    pub fn all(&self) -> [&PathBuf; 3] {
        [&self.parquet, &self.jsonl, &self.summary]
    }

    /// Whether the batch was committed: its summary, published last, exists.
    pub fn is_complete(&self) -> bool {
        self.summary.exists()
    }
}

#[derive(Serialize)]
struct JsonRow<'a> {
    batch_id: &'a str,
    iteration: u32,
    strategy: &'a str,
    scene_id: u64,
    log_id: u64,
    timestamp: String,
    model_version: &'a str,
    grid_rows: u16,
    grid_cols: u16,
    region_row: u16,
    region_col: u16,
    x_min: f32,
    x_max: f32,
    y_min: f32,
    y_max: f32,
    est_cost: f64,
    score: f64,
    scene_key: Option<&'a str>,
}

/// Rows per record batch written: a batch's string columns (up to 4 KiB of scene key a row)
/// stay far below Arrow's 2 GiB of offsets per array however many rows a budget buys
/// (millions, when regions are free).
const ROWS_PER_RECORD_BATCH: usize = 1 << 16;

impl Batch {
    /// The rows as record batches of the `batches` table, in order, at most
    /// 65,536 rows each (at least one batch, empty for a batch of no rows).
    pub fn to_record_batches(&self) -> Result<Vec<RecordBatch>, StoreError> {
        if self.rows.is_empty() {
            return Ok(vec![self.record_batch_of(&[])?]);
        }
        self.rows.chunks(ROWS_PER_RECORD_BATCH).map(|rows| self.record_batch_of(rows)).collect()
    }

    fn record_batch_of(&self, rows: &[BatchRow]) -> Result<RecordBatch, StoreError> {
        let n = rows.len();
        let col = |f: fn(&BatchRow) -> f32| Arc::new(Float32Array::from_iter_values(rows.iter().map(f)));
        let columns: Vec<ArrayRef> = vec![
            Arc::new(StringArray::from_iter_values(std::iter::repeat_n(&self.batch_id, n))),
            Arc::new(UInt32Array::from(vec![self.iteration; n])),
            Arc::new(StringArray::from_iter_values(std::iter::repeat_n(&self.strategy, n))),
            Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.scene_id))),
            Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.log_id))),
            Arc::new(
                TimestampMicrosecondArray::from_iter_values(rows.iter().map(|r| r.timestamp))
                    .with_timezone("UTC"),
            ),
            Arc::new(StringArray::from_iter_values(std::iter::repeat_n(&self.model_version, n))),
            Arc::new(UInt16Array::from(vec![self.grid.rows(); n])),
            Arc::new(UInt16Array::from(vec![self.grid.cols(); n])),
            Arc::new(UInt16Array::from_iter_values(rows.iter().map(|r| r.region_row))),
            Arc::new(UInt16Array::from_iter_values(rows.iter().map(|r| r.region_col))),
            col(|r| r.x_min),
            col(|r| r.x_max),
            col(|r| r.y_min),
            col(|r| r.y_max),
            Arc::new(Float64Array::from_iter_values(rows.iter().map(|r| r.est_cost))),
            Arc::new(Float64Array::from_iter_values(rows.iter().map(|r| r.score))),
            Arc::new(StringArray::from_iter(rows.iter().map(|r| r.scene_key.as_deref()))),
        ];
        RecordBatch::try_new(Table::Batches.schema(), columns)
            .map_err(|source| StoreError::Arrow { table: "batches", source })
    }

    /// Writes the JSONL form: one object per row.
    pub fn write_jsonl(&self, out: &mut impl Write) -> std::io::Result<()> {
        for r in &self.rows {
            let row = JsonRow {
                batch_id: &self.batch_id,
                iteration: self.iteration,
                strategy: &self.strategy,
                scene_id: r.scene_id,
                log_id: r.log_id,
                timestamp: rfc3339_micros(r.timestamp),
                model_version: &self.model_version,
                grid_rows: self.grid.rows(),
                grid_cols: self.grid.cols(),
                region_row: r.region_row,
                region_col: r.region_col,
                x_min: r.x_min,
                x_max: r.x_max,
                y_min: r.y_min,
                y_max: r.y_max,
                est_cost: r.est_cost,
                score: r.score,
                scene_key: r.scene_key.as_deref(),
            };
            serde_json::to_writer(&mut *out, &row)?;
            out.write_all(b"\n")?;
        }
        Ok(())
    }

    /// Writes the batch's three files into `dir` as one unit (see the [module docs](self)):
    /// the Parquet file, the JSONL file and `summary` (the JSON text of the summary).
    pub fn write(&self, dir: &Path, summary: &[u8]) -> Result<BatchFiles, StoreError> {
        let files = BatchFiles::in_dir(dir, &self.batch_id);
        for p in files.all() {
            crate::remove_stale_in_progress(p)?;
        }
        if !files.is_complete() {
            // Published files without the summary were never committed (a killed writer).
            for p in [&files.parquet, &files.jsonl].into_iter().filter(|p| p.exists()) {
                std::fs::remove_file(p).map_err(|source| StoreError::Io {
                    action: "removing",
                    path: p.clone(),
                    source,
                })?;
                tracing::warn!(path = %p.display(), "removed a file of a batch that was never committed");
            }
        }
        if let Some(p) = files.all().into_iter().find(|p| p.exists()) {
            return Err(StoreError::Exists(p.clone()));
        }
        let mut pq = ParquetFile::create(Table::Batches, &files.parquet, WriteOptions::default())?;
        for b in self.to_record_batches()? {
            pq.write(&b)?;
        }
        let mut staged = vec![pq.stage()?];
        let rest = (|| {
            let mut jsonl = AtomicFile::create(&files.jsonl)?;
            self.write_jsonl(&mut jsonl).map_err(|source| StoreError::Io {
                action: "writing",
                path: jsonl.temp_path().to_owned(),
                source,
            })?;
            Ok::<_, StoreError>([jsonl.stage()?, stage_bytes(&files.summary, summary)?])
        })();
        match rest {
            Ok(more) => staged.extend(more),
            Err(e) => {
                staged.into_iter().for_each(StagedFile::discard);
                return Err(e);
            }
        }
        publish_all(staged)?;
        Ok(files)
    }
}

/// Reads the batch whose Parquet file is `path`, refusing a batch that was never committed
/// (its summary, the commit point, is missing): what oracles and label ingest read.
pub fn read_committed_batch(path: &Path) -> Result<Batch, TableReadError> {
    if let Some(files) = BatchFiles::of_parquet(path)
        && !files.is_complete()
    {
        return Err(TableReadError::Incomplete { path: path.to_owned(), missing: files.summary });
    }
    read_batch(path)
}

/// Reads a `batches` Parquet file of version 1 or 2 (version 1 has no `scene_key`: its rows
/// read as keyless). Every row must agree on the per-batch fields (batch id, iteration,
/// strategy, model version, grid), and the file must have a row.
pub fn read_batch(path: &Path) -> Result<Batch, TableReadError> {
    batch_from(path, crate::read_parquet(path)?)
}

/// [`read_batch`] of record batches already read (from `path`, which names them in errors).
pub(crate) fn batch_from(path: &Path, batches: Vec<RecordBatch>) -> Result<Batch, TableReadError> {
    let mut header: Option<Batch> = None;
    let rows = crate::rows_of(path, batches, |c, out| {
        let (id, it, strat, model) = (
            c.string("batch_id")?,
            c.prim::<UInt32Type>("iteration")?,
            c.string("strategy")?,
            c.string("model_version")?,
        );
        let (scene, log, ts) = (
            c.prim::<UInt64Type>("scene_id")?,
            c.prim::<UInt64Type>("log_id")?,
            c.prim::<TimestampMicrosecondType>("timestamp")?,
        );
        let (gr, gc) = (c.prim::<UInt16Type>("grid_rows")?, c.prim::<UInt16Type>("grid_cols")?);
        let (rr, rc) = (c.prim::<UInt16Type>("region_row")?, c.prim::<UInt16Type>("region_col")?);
        let bounds = [
            c.prim::<Float32Type>("x_min")?,
            c.prim::<Float32Type>("x_max")?,
            c.prim::<Float32Type>("y_min")?,
            c.prim::<Float32Type>("y_max")?,
        ];
        let (est, score) = (c.prim::<Float64Type>("est_cost")?, c.prim::<Float64Type>("score")?);
        // Version 2; a version-1 batch has no keys.
        let key = c.string_if_present("scene_key")?;
        for i in 0..c.len() {
            let h = match &header {
                Some(h) => h,
                None => {
                    let grid = GridShape::new(gr.value(i) as u64, gc.value(i) as u64)
                        .map_err(|e| c.invalid(i, e.to_string()))?;
                    header.insert(Batch {
                        batch_id: id.value(i).to_owned(),
                        iteration: it.value(i),
                        strategy: strat.value(i).to_owned(),
                        model_version: model.value(i).to_owned(),
                        grid,
                        rows: Vec::new(),
                    })
                }
            };
            let checks = [
                ("batch_id", id.value(i) == h.batch_id),
                ("iteration", it.value(i) == h.iteration),
                ("strategy", strat.value(i) == h.strategy),
                ("model_version", model.value(i) == h.model_version),
                ("grid_rows", gr.value(i) == h.grid.rows()),
                ("grid_cols", gc.value(i) == h.grid.cols()),
            ];
            if let Some((column, _)) = checks.iter().find(|(_, ok)| !ok) {
                return Err(c.invalid(i, format!("{column} differs from the first row's")));
            }
            out.push(BatchRow {
                scene_id: scene.value(i),
                log_id: log.value(i),
                timestamp: ts.value(i),
                region_row: rr.value(i),
                region_col: rc.value(i),
                x_min: bounds[0].value(i),
                x_max: bounds[1].value(i),
                y_min: bounds[2].value(i),
                y_max: bounds[3].value(i),
                est_cost: est.value(i),
                score: score.value(i),
                scene_key: key.filter(|k| k.is_valid(i)).map(|k| k.value(i).to_owned()),
            });
        }
        Ok(())
    })?;
    let mut batch = header.ok_or_else(|| TableReadError::Empty(path.to_owned()))?;
    batch.rows = rows;
    Ok(batch)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(n: usize) -> Batch {
        let bounds = Rect { x_min: 0.0, x_max: 5.0, y_min: -5.0, y_max: 0.0 };
        let rows = (0..n)
            .map(|i| {
                let row = BatchRow::new(
                    (i as u64 / 7, 3, 1_700_000_000_000_000),
                    RegionId { row: 1, col: 2 },
                    bounds,
                    0.5,
                    i as f64,
                );
                if i % 3 == 0 { row.with_scene_key(&format!("s3://logs/scene-{i}")) } else { row }
            })
            .collect();
        Batch {
            batch_id: "big".into(),
            iteration: 1,
            strategy: "random-scenes".into(),
            model_version: "m".into(),
            grid: GridShape::new(20, 20).unwrap(),
            rows,
        }
    }

    #[test]
    fn a_large_batch_is_written_in_record_batches_and_reads_back_whole() {
        let b = batch(150_000);
        let parts = b.to_record_batches().unwrap();
        let sizes: Vec<usize> = parts.iter().map(RecordBatch::num_rows).collect();
        assert_eq!(sizes, vec![65_536, 65_536, 18_928]);
        let dir = tessera_testkit::TempDir::new("store-big-batch");
        let files = b.write(dir.path(), b"{}\n").unwrap();
        assert_eq!(read_committed_batch(&files.parquet).unwrap(), b);
        assert_eq!(
            batch(0).to_record_batches().unwrap().len(),
            1,
            "an empty batch is one empty record batch"
        );
    }
}
