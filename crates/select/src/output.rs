//! The batch: rows for the labeling tools, written as Parquet (`batches` table), JSONL and a
//! summary.
//!
//! Files, in the output directory: `<batch_id>.parquet` (exactly `Table::Batches.schema()`,
//! committed atomically by tessera-store), `<batch_id>.jsonl` (one object per row with the
//! same field names; `timestamp` as an RFC 3339 UTC string) and `<batch_id>.summary.json`.
//! The JSON files are also written under an in-progress name and renamed into place. Rows
//! are in selection order; `est_cost` is the marginal cost in that order, so the rows of a
//! scene sum to its estimated cost. Nothing is overwritten: an existing file of the batch is
//! an error.

use std::fmt;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{
    ArrayRef, Float32Array, Float64Array, RecordBatch, StringArray, TimestampMicrosecondArray, UInt16Array,
    UInt32Array, UInt64Array,
};
use serde::Serialize;
use tessera_core::geometry::GridShape;
use tessera_core::time::rfc3339_micros;
use tessera_core::{ActorClass, CostModel, Grid, RegionId};
use tessera_schema::Table;
use tessera_store::{IN_PROGRESS_PREFIX, ParquetFile, StoreError, WriteOptions};

use crate::error::OutputError;
use crate::ledger::Exclusion;
use crate::pool::Pool;
use crate::strategies::Selection;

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
    /// Region bounds (m, ego frame).
    pub x_min: f32,
    /// Region bounds.
    pub x_max: f32,
    /// Region bounds.
    pub y_min: f32,
    /// Region bounds.
    pub y_max: f32,
    /// Marginal estimated cost.
    pub est_cost: f64,
    /// The strategy's score of the region.
    pub score: f64,
}

impl BatchRow {
    /// A row for `region` of scene `(scene_id, log_id, timestamp)` with its bounds in metres.
    pub fn new(
        scene: (u64, u64, i64),
        region: RegionId,
        bounds: tessera_core::Rect,
        est_cost: f64,
        score: f64,
    ) -> Self {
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
        }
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

/// The files a batch was written to.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BatchFiles {
    /// `<batch_id>.parquet`.
    pub parquet: PathBuf,
    /// `<batch_id>.jsonl`.
    pub jsonl: PathBuf,
    /// `<batch_id>.summary.json`.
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
}

impl Batch {
    /// The batch of a selection.
    pub fn from_selection(
        pool: &Pool,
        sel: &Selection,
        batch_id: &str,
        iteration: u32,
        strategy: &str,
    ) -> Self {
        let shape = pool.grid();
        let w = shape.cols() as u32;
        let rows = sel
            .picks
            .iter()
            .map(|p| {
                let s = p.scene as usize;
                let region = RegionId { row: (p.cell / w) as u16, col: (p.cell % w) as u16 };
                let b =
                    Grid::new(pool.extent(s), shape).bounds(region).expect("selected cells lie in the grid");
                BatchRow::new(
                    (pool.scenes.id[s], pool.scenes.log[s], pool.scenes.timestamp[s]),
                    region,
                    b,
                    p.est_cost,
                    p.score,
                )
            })
            .collect();
        Self {
            batch_id: batch_id.into(),
            iteration,
            strategy: strategy.into(),
            model_version: pool.model_version().into(),
            grid: shape,
            rows,
        }
    }

    /// The rows as one Arrow record batch of the `batches` table.
    pub fn to_record_batch(&self) -> Result<RecordBatch, StoreError> {
        let n = self.rows.len();
        let col = |f: fn(&BatchRow) -> f32| Arc::new(Float32Array::from_iter_values(self.rows.iter().map(f)));
        let columns: Vec<ArrayRef> = vec![
            Arc::new(StringArray::from_iter_values(std::iter::repeat_n(&self.batch_id, n))),
            Arc::new(UInt32Array::from(vec![self.iteration; n])),
            Arc::new(StringArray::from_iter_values(std::iter::repeat_n(&self.strategy, n))),
            Arc::new(UInt64Array::from_iter_values(self.rows.iter().map(|r| r.scene_id))),
            Arc::new(UInt64Array::from_iter_values(self.rows.iter().map(|r| r.log_id))),
            Arc::new(
                TimestampMicrosecondArray::from_iter_values(self.rows.iter().map(|r| r.timestamp))
                    .with_timezone("UTC"),
            ),
            Arc::new(StringArray::from_iter_values(std::iter::repeat_n(&self.model_version, n))),
            Arc::new(UInt16Array::from(vec![self.grid.rows(); n])),
            Arc::new(UInt16Array::from(vec![self.grid.cols(); n])),
            Arc::new(UInt16Array::from_iter_values(self.rows.iter().map(|r| r.region_row))),
            Arc::new(UInt16Array::from_iter_values(self.rows.iter().map(|r| r.region_col))),
            col(|r| r.x_min),
            col(|r| r.x_max),
            col(|r| r.y_min),
            col(|r| r.y_max),
            Arc::new(Float64Array::from_iter_values(self.rows.iter().map(|r| r.est_cost))),
            Arc::new(Float64Array::from_iter_values(self.rows.iter().map(|r| r.score))),
        ];
        RecordBatch::try_new(Table::Batches.schema(), columns)
            .map_err(|source| StoreError::Arrow { table: "batches", source })
    }

    /// Writes the Parquet, JSONL and summary files into `dir`.
    pub fn write(&self, dir: &Path, summary: &Summary) -> Result<BatchFiles, OutputError> {
        let files = BatchFiles::in_dir(dir, &self.batch_id);
        for p in [&files.parquet, &files.jsonl, &files.summary] {
            if p.exists() {
                return Err(OutputError::Exists(p.clone()));
            }
        }
        let mut pq = ParquetFile::create(Table::Batches, &files.parquet, WriteOptions::default())?;
        pq.write(&self.to_record_batch()?)?;
        pq.commit()?;
        write_atomic(&files.jsonl, |w| {
            for r in &self.rows {
                serde_json::to_writer(&mut *w, &self.json_row(r))?;
                w.write_all(b"\n")?;
            }
            Ok(())
        })?;
        write_atomic(&files.summary, |w| {
            serde_json::to_writer_pretty(&mut *w, summary)?;
            w.write_all(b"\n")
        })?;
        Ok(files)
    }

    fn json_row<'a>(&'a self, r: &'a BatchRow) -> JsonRow<'a> {
        JsonRow {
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
        }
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
}

fn write_atomic(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), OutputError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let temp = dir.join(format!("{IN_PROGRESS_PREFIX}{}-{name}", std::process::id()));
    let io = |action: &'static str, p: &Path| {
        let p = p.to_owned();
        move |source| OutputError::Io { action, path: p, source }
    };
    let file = File::create(&temp).map_err(io("creating", &temp))?;
    let mut w = BufWriter::new(file);
    let result = body(&mut w).and_then(|_| w.flush());
    let file = match result.and_then(|_| w.into_inner().map_err(|e| e.into_error())) {
        Ok(f) => f,
        Err(e) => {
            let _ = fs::remove_file(&temp);
            return Err(OutputError::Io { action: "writing", path: temp, source: e });
        }
    };
    file.sync_all().map_err(io("syncing", &temp))?;
    fs::rename(&temp, path).map_err(io("renaming into place", path))?;
    File::open(dir).and_then(|d| d.sync_all()).map_err(io("syncing directory", dir))?;
    Ok(())
}

/// Estimated actors of a selection, by class (each detection once).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ActorsByClass {
    /// Vehicles.
    pub vehicle: u64,
    /// Pedestrians.
    pub pedestrian: u64,
    /// Cyclists.
    pub cyclist: u64,
    /// All classes.
    pub total: u64,
}

/// Pool size and exclusion, for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct PoolStats {
    /// Scenes of the model version.
    pub scenes: u64,
    /// Scenes with an unlabeled region.
    pub eligible_scenes: u64,
    /// Regions (scenes × H·W).
    pub regions: u64,
    /// Detections.
    pub detections: u64,
}

/// What a batch spends and covers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Batch id.
    pub batch_id: String,
    /// Iteration.
    pub iteration: u32,
    /// Strategy name.
    pub strategy: String,
    /// Strategy parameters as configured.
    pub parameters: serde_json::Value,
    /// Model version.
    pub model_version: String,
    /// Grid shape.
    pub grid: String,
    /// Seed.
    pub seed: u64,
    /// Cost model of the estimate.
    pub cost_model: CostModel,
    /// Budget.
    pub budget: f64,
    /// Estimated spend (≤ budget).
    pub estimated_spend: f64,
    /// Budget left.
    pub remaining: f64,
    /// Scenes with at least one region in the batch.
    pub scenes_touched: u64,
    /// Of those, scenes no earlier batch had opened.
    pub scenes_new: u64,
    /// Regions in the batch.
    pub regions: u64,
    /// Estimated new actors (detections not returned before), by class.
    pub expected_actors: ActorsByClass,
    /// Sum of the rows' scores.
    pub total_score: f64,
    /// Candidates tried that did not fit.
    pub skipped: u64,
    /// The pool.
    pub pool: PoolStats,
    /// What the ledger excluded.
    pub exclusion: Exclusion,
}

impl Summary {
    /// The summary of a selection.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        pool: &Pool,
        sel: &Selection,
        batch: &Batch,
        parameters: serde_json::Value,
        seed: u64,
        cost_model: CostModel,
        budget: f64,
        exclusion: Exclusion,
    ) -> Self {
        let mut cells: std::collections::BTreeMap<u32, Vec<u32>> = Default::default();
        for p in &sel.picks {
            cells.entry(p.scene).or_default().push(p.cell);
        }
        let mut actors = ActorsByClass::default();
        let dets = pool.detections();
        let mut scenes_new = 0;
        for (&s, cs) in cells.iter_mut() {
            cs.sort_unstable();
            let s = s as usize;
            if !pool.is_opened(s) {
                scenes_new += 1;
            }
            for d in dets.of_scene(s) {
                if !pool.labeled().detection(d)
                    && dets.cells_of(d).iter().any(|c| cs.binary_search(c).is_ok())
                {
                    match dets.class[d] {
                        ActorClass::Vehicle => actors.vehicle += 1,
                        ActorClass::Pedestrian => actors.pedestrian += 1,
                        ActorClass::Cyclist => actors.cyclist += 1,
                    }
                    actors.total += 1;
                }
            }
        }
        let spend = sel.spend();
        Summary {
            batch_id: batch.batch_id.clone(),
            iteration: batch.iteration,
            strategy: batch.strategy.clone(),
            parameters,
            model_version: batch.model_version.clone(),
            grid: batch.grid.to_string(),
            seed,
            cost_model,
            budget,
            estimated_spend: spend,
            remaining: budget - spend,
            scenes_touched: cells.len() as u64,
            scenes_new,
            regions: sel.picks.len() as u64,
            expected_actors: actors,
            total_score: sel.score(),
            skipped: sel.skipped,
            pool: PoolStats {
                scenes: pool.len() as u64,
                eligible_scenes: (0..pool.len()).filter(|&s| pool.is_eligible(s)).count() as u64,
                regions: (pool.len() * pool.hw()) as u64,
                detections: dets.class.len() as u64,
            },
            exclusion,
        }
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "batch {} (iteration {}, strategy {}, model {})",
            self.batch_id, self.iteration, self.strategy, self.model_version
        )?;
        writeln!(f, "  parameters      {}", self.parameters)?;
        writeln!(
            f,
            "  budget          {:.2}   estimated spend {:.2}   remaining {:.2}",
            self.budget, self.estimated_spend, self.remaining
        )?;
        writeln!(
            f,
            "  regions         {} in {} scenes ({} new) on a {} grid",
            self.regions, self.scenes_touched, self.scenes_new, self.grid
        )?;
        let a = &self.expected_actors;
        writeln!(
            f,
            "  expected actors {} (vehicle {}, pedestrian {}, cyclist {})",
            a.total, a.vehicle, a.pedestrian, a.cyclist
        )?;
        writeln!(
            f,
            "  total score     {:.4}   candidates skipped (over budget) {}",
            self.total_score, self.skipped
        )?;
        write!(
            f,
            "  pool            {} scenes ({} eligible), {} regions, {} detections; ledger excluded {} regions, {} scenes dropped out",
            self.pool.scenes,
            self.pool.eligible_scenes,
            self.pool.regions,
            self.pool.detections,
            self.exclusion.regions,
            self.exclusion.scenes_dropped
        )
    }
}
