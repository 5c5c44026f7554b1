//! Fixtures for tests and benchmarks: score tables written exactly as the aggregator writes
//! them (every column of `scenes`, `regions`, `detections`, in hive partitions, through
//! tessera-store), ledger files, and the equivalent in-memory [`Pool`].
//!
//! Not a scorer: the values are whatever the caller generates.

use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{Float32Builder, ListBuilder, UInt32Builder};
use arrow_array::{
    ArrayRef, Float32Array, Float64Array, RecordBatch, StringArray, TimestampMicrosecondArray, UInt16Array,
    UInt32Array, UInt64Array,
};
use arrow_schema::{DataType, Field};
use rayon::prelude::*;
use tessera_core::geometry::GridShape;
use tessera_core::{ClassId, ClassVocabulary, Extent, RegionId};
use tessera_schema::Table;
use tessera_store::tables::{LedgerEntry, ledger_batch};
use tessera_store::{ParquetFile, StoreError, WriteOptions, layout};

use crate::config::Criterion;
use crate::pool::{Pool, PoolBuilder, SceneSpec};

/// Scores of one region.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RegionScores {
    /// Detection entropy.
    pub det: f32,
    /// Prediction entropy.
    pub pred: f32,
    /// Predicted loss.
    pub loss: f32,
}

/// One detection.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionRow {
    /// Class.
    pub class: ClassId,
    /// Cells touched, ascending.
    pub cells: Vec<u32>,
}

/// One scene with its regions (H·W, row-major) and detections.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneRows {
    /// Scene id.
    pub scene_id: u64,
    /// Log id.
    pub log_id: u64,
    /// µs since the epoch.
    pub timestamp: i64,
    /// `[x_min, x_max, y_min, y_max]`.
    pub extent: [f32; 4],
    /// H·W region scores.
    pub regions: Vec<RegionScores>,
    /// Detections.
    pub detections: Vec<DetectionRow>,
    /// Embedding (may be empty).
    pub embedding: Vec<f32>,
}

/// The region score a criterion reads (the same formula as the loader).
pub fn criterion_score(c: Criterion, r: &RegionScores) -> f32 {
    match c {
        Criterion::Prediction => r.pred,
        Criterion::Detection => r.det,
        Criterion::Mix(w) => {
            let w = w as f32;
            w * r.pred + (1.0 - w) * r.det
        }
        Criterion::PredictedLoss => r.loss,
    }
}

fn arc<A: arrow_array::Array + 'static>(a: A) -> ArrayRef {
    Arc::new(a)
}

fn list_f32(values: impl Iterator<Item = Vec<f32>>) -> ArrayRef {
    let mut b = ListBuilder::new(Float32Builder::new())
        .with_field(Arc::new(Field::new_list_field(DataType::Float32, false)));
    for v in values {
        b.values().append_slice(&v);
        b.append(true);
    }
    arc(b.finish())
}

/// The `scenes` rows of `scenes`.
pub fn scenes_batch(model: &str, grid: GridShape, scenes: &[SceneRows]) -> Result<RecordBatch, StoreError> {
    let n = scenes.len();
    let f32col = |i: usize| arc(Float32Array::from_iter_values(scenes.iter().map(|s| s.extent[i])));
    let sum = |f: fn(&SceneRows) -> f64| arc(Float64Array::from_iter_values(scenes.iter().map(f)));
    let columns = vec![
        arc(UInt64Array::from_iter_values(scenes.iter().map(|s| s.scene_id))),
        arc(StringArray::from_iter_values(std::iter::repeat_n(model, n))),
        arc(UInt64Array::from_iter_values(scenes.iter().map(|s| s.log_id))),
        arc(TimestampMicrosecondArray::from_iter_values(scenes.iter().map(|s| s.timestamp))
            .with_timezone("UTC")),
        arc(UInt32Array::from(vec![0u32; n])),
        arc(UInt64Array::from_iter_values(0..n as u64)),
        arc(UInt16Array::from(vec![grid.rows(); n])),
        arc(UInt16Array::from(vec![grid.cols(); n])),
        f32col(0),
        f32col(1),
        f32col(2),
        f32col(3),
        arc(UInt16Array::from(vec![200u16; n])),
        arc(UInt16Array::from(vec![200u16; n])),
        arc(UInt32Array::from_iter_values(scenes.iter().map(|s| s.detections.len() as u32))),
        sum(|s| s.regions.iter().map(|r| r.det as f64).sum()),
        sum(|s| s.regions.iter().map(|r| r.pred as f64).sum()),
        sum(|s| s.regions.iter().map(|r| r.loss as f64).sum()),
        sum(|s| s.detections.len() as f64),
        list_f32(scenes.iter().map(|s| s.embedding.clone())),
        arc(StringArray::from(vec![None::<&str>; n])),
        // A stand-in content hash: distinct per scene, never 0 (0 means "not recorded").
        arc(UInt64Array::from_iter_values(scenes.iter().map(|s| s.scene_id.wrapping_mul(2) | 1))),
    ];
    RecordBatch::try_new(Table::Scenes.schema(), columns)
        .map_err(|source| StoreError::Arrow { table: "scenes", source })
}

/// The `regions` rows of `scenes`.
pub fn regions_batch(model: &str, grid: GridShape, scenes: &[SceneRows]) -> Result<RecordBatch, StoreError> {
    let hw = grid.len();
    let n = scenes.len() * hw;
    let w = grid.cols() as usize;
    let all = || scenes.iter().flat_map(|s| s.regions.iter());
    let mut est = vec![0u32; n];
    for (k, s) in scenes.iter().enumerate() {
        for d in &s.detections {
            for &c in &d.cells {
                est[k * hw + c as usize] += 1;
            }
        }
    }
    let f = |g: fn(&RegionScores) -> f32| arc(Float32Array::from_iter_values(all().map(g)));
    let columns = vec![
        arc(UInt64Array::from_iter_values(scenes.iter().flat_map(|s| std::iter::repeat_n(s.scene_id, hw)))),
        arc(StringArray::from_iter_values(std::iter::repeat_n(model, n))),
        arc(UInt16Array::from_iter_values((0..n).map(|i| ((i % hw) / w) as u16))),
        arc(UInt16Array::from_iter_values((0..n).map(|i| ((i % hw) % w) as u16))),
        f(|r| r.det),
        {
            // The default three classes: all of a region's detection entropy is the first's.
            let mut by_class =
                arrow_array::builder::ListBuilder::new(arrow_array::builder::Float32Builder::new())
                    .with_field(std::sync::Arc::new(arrow_schema::Field::new_list_field(
                        arrow_schema::DataType::Float32,
                        false,
                    )));
            for r in all() {
                by_class.values().append_slice(&[r.det, 0.0, 0.0]);
                by_class.append(true);
            }
            arc(by_class.finish())
        },
        f(|r| r.pred),
        arc(UInt32Array::from(est.clone())),
        arc(Float32Array::from_iter_values(est.iter().map(|&e| e as f32))),
        f(|r| r.loss),
    ];
    RecordBatch::try_new(Table::Regions.schema(), columns)
        .map_err(|source| StoreError::Arrow { table: "regions", source })
}

/// The `detections` rows of `scenes`.
pub fn detections_batch(model: &str, scenes: &[SceneRows]) -> Result<RecordBatch, StoreError> {
    let dets = || scenes.iter().flat_map(|s| s.detections.iter().map(move |d| (s.scene_id, d)));
    let n = dets().count();
    let zeros = || arc(Float32Array::from(vec![0.0f32; n]));
    let mut cells = ListBuilder::new(UInt32Builder::new())
        .with_field(Arc::new(Field::new_list_field(DataType::UInt32, false)));
    for (_, d) in dets() {
        cells.values().append_slice(&d.cells);
        cells.append(true);
    }
    let columns = vec![
        arc(UInt64Array::from_iter_values(dets().map(|(s, _)| s))),
        arc(StringArray::from_iter_values(std::iter::repeat_n(model, n))),
        arc(UInt32Array::from_iter_values(scenes.iter().flat_map(|s| 0..s.detections.len() as u32))),
        arc(StringArray::from_iter_values(
            dets().map(|(_, d)| ClassVocabulary::DEFAULT.name(d.class).to_owned()),
        )),
        arc(Float32Array::from(vec![0.9f32; n])),
        zeros(),
        zeros(),
        arc(Float32Array::from(vec![4.5f32; n])),
        arc(Float32Array::from(vec![2.0f32; n])),
        zeros(),
        zeros(),
        zeros(),
        arc(UInt16Array::from(vec![None::<u16>; n])),
        arc(UInt16Array::from(vec![None::<u16>; n])),
        arc(cells.finish()),
    ];
    RecordBatch::try_new(Table::Detections.schema(), columns)
        .map_err(|source| StoreError::Arrow { table: "detections", source })
}

/// Writes `n_scenes` scenes made by `scene(i)` into `dir/{scenes,regions,detections}/
/// model=<model>/date=<date>/part-<k>.parquet`, `n_files` files per table (written in
/// parallel), in batches of `batch_scenes` scenes.
#[allow(clippy::too_many_arguments)]
pub fn write_dataset(
    dir: &Path,
    model: &str,
    date: &str,
    grid: GridShape,
    n_files: usize,
    n_scenes: usize,
    batch_scenes: usize,
    scene: impl Fn(usize) -> SceneRows + Sync,
) -> Result<(), StoreError> {
    let n_files = n_files.max(1);
    let per_file = n_scenes.div_ceil(n_files).max(1);
    (0..n_files).into_par_iter().try_for_each(|k| {
        let range = (k * per_file).min(n_scenes)..((k + 1) * per_file).min(n_scenes);
        let partition = layout::Partition { model: layout::escape(model), date: date.to_owned() };
        let part = |table: Table| dir.join(layout::table_dir(table)).join(partition.dir());
        let name = layout::part_file_name(k as u64);
        let mut open = Vec::new();
        for t in [Table::Scenes, Table::Regions, Table::Detections] {
            open.push(ParquetFile::create(t, part(t).join(&name), WriteOptions::default())?);
        }
        let mut start = range.start;
        while start < range.end {
            let end = (start + batch_scenes.max(1)).min(range.end);
            let rows: Vec<SceneRows> = (start..end).map(&scene).collect();
            open[0].write(&scenes_batch(model, grid, &rows)?)?;
            open[1].write(&regions_batch(model, grid, &rows)?)?;
            open[2].write(&detections_batch(model, &rows)?)?;
            start = end;
        }
        for f in open {
            f.commit()?;
        }
        Ok(())
    })
}

/// Writes ledger rows into `dir/<name>.parquet`.
pub fn write_ledger(dir: &Path, name: &str, rows: &[LedgerEntry]) -> Result<(), StoreError> {
    let mut f =
        ParquetFile::create(Table::Ledger, dir.join(format!("{name}.parquet")), WriteOptions::default())?;
    f.write(&ledger_batch(rows)?)?;
    f.commit()?;
    Ok(())
}

/// A ledger row of a hand-made initial set: `region` of `scene_id` on a `grid` labeled, the
/// rest of the row (iteration 0, batch and strategy `"initial"`, no cost) immaterial.
pub fn labeled(scene_id: u64, model: &str, grid: GridShape, region: RegionId) -> LedgerEntry {
    LedgerEntry {
        iteration: 0,
        batch_id: "initial".into(),
        strategy: "initial".into(),
        scene_id,
        model_version: model.into(),
        grid,
        region,
        est_cost: 0.0,
        true_cost: None,
        recorded_at: 0,
    }
}

/// The in-memory pool of the same scenes, as [`Pool::load`] would build it.
pub fn pool(
    model: &str,
    grid: GridShape,
    scenes: &[SceneRows],
    criterion: Option<Criterion>,
    embeddings: bool,
) -> Pool {
    let mut b = PoolBuilder::new(model, grid, criterion);
    for s in scenes {
        let [x0, x1, y0, y1] = s.extent;
        b.scene(SceneSpec {
            id: s.scene_id,
            log: s.log_id,
            timestamp: s.timestamp,
            extent: Extent::new(x0 as f64, x1 as f64, y0 as f64, y1 as f64).expect("valid extent"),
            scores: criterion.map(|c| s.regions.iter().map(|r| criterion_score(c, r)).collect()),
            detections: s.detections.iter().map(|d| (d.class, d.cells.clone())).collect(),
            embedding: embeddings.then(|| s.embedding.clone()),
        });
    }
    b.build()
}
