//! Rows of the `labels` table: ground-truth pools and returned batches.

use std::sync::Arc;

use arrow_array::builder::{
    Float32Builder, ListBuilder, StringBuilder, UInt8Builder, UInt16Builder, UInt32Builder, UInt64Builder,
};
use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field};
use tessera_core::{Action, ClassId, ClassVocabulary, RegionId, RotatedBox};
use tessera_schema::Table;

use crate::StoreError;

/// One actor label (`schemas/tables/labels.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct LabelRow {
    /// Scene.
    pub scene_id: u64,
    /// Drive log, when known.
    pub log_id: Option<u64>,
    /// The batch the label answers; `None` for a ground-truth pool.
    pub batch_id: Option<String>,
    /// The requested region it came through; `None` for full-scene labels.
    pub region: Option<RegionId>,
    /// Actor identity.
    pub track_id: u64,
    /// Class.
    pub class: ClassId,
    /// Box.
    pub bbox: RotatedBox,
    /// High-level action.
    pub action: Option<Action>,
    /// Speed (m/s).
    pub speed: Option<f32>,
    /// Distance to the SDV (m).
    pub distance: Option<f32>,
    /// LiDAR points in the box.
    pub lidar_points: Option<u32>,
    /// Future centre positions over the prediction horizon (m).
    pub future: Option<Vec<[f32; 2]>>,
}

/// Accumulates [`LabelRow`]s into `labels` record batches, writing each class by its name in
/// the builder's vocabulary.
#[derive(Debug)]
pub struct LabelsBuilder {
    classes: ClassVocabulary,
    scene_id: UInt64Builder,
    log_id: UInt64Builder,
    batch_id: StringBuilder,
    region_row: UInt16Builder,
    region_col: UInt16Builder,
    track_id: UInt64Builder,
    class: StringBuilder,
    bbox: [Float32Builder; 5],
    action: UInt8Builder,
    speed: Float32Builder,
    distance: Float32Builder,
    lidar_points: UInt32Builder,
    future_x: ListBuilder<Float32Builder>,
    future_y: ListBuilder<Float32Builder>,
    len: usize,
}

fn list_builder() -> ListBuilder<Float32Builder> {
    ListBuilder::new(Float32Builder::new())
        .with_field(Arc::new(Field::new_list_field(DataType::Float32, false)))
}

impl LabelsBuilder {
    /// An empty builder for rows whose classes are of `classes`.
    pub fn new(classes: ClassVocabulary) -> Self {
        Self {
            classes,
            scene_id: UInt64Builder::new(),
            log_id: UInt64Builder::new(),
            batch_id: StringBuilder::new(),
            region_row: UInt16Builder::new(),
            region_col: UInt16Builder::new(),
            track_id: UInt64Builder::new(),
            class: StringBuilder::new(),
            bbox: std::array::from_fn(|_| Float32Builder::new()),
            action: UInt8Builder::new(),
            speed: Float32Builder::new(),
            distance: Float32Builder::new(),
            lidar_points: UInt32Builder::new(),
            future_x: list_builder(),
            future_y: list_builder(),
            len: 0,
        }
    }

    /// Rows pushed since the last [`finish`](Self::finish).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no row is pending.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends a row.
    pub fn push(&mut self, r: &LabelRow) {
        self.scene_id.append_value(r.scene_id);
        self.log_id.append_option(r.log_id);
        self.batch_id.append_option(r.batch_id.as_deref());
        self.region_row.append_option(r.region.map(|g| g.row));
        self.region_col.append_option(r.region.map(|g| g.col));
        self.track_id.append_value(r.track_id);
        self.class.append_value(self.classes.name(r.class));
        let b = &r.bbox;
        for (builder, v) in self.bbox.iter_mut().zip([b.x(), b.y(), b.length(), b.width(), b.heading()]) {
            builder.append_value(v);
        }
        self.action.append_option(r.action.map(Action::code));
        self.speed.append_option(r.speed);
        self.distance.append_option(r.distance);
        self.lidar_points.append_option(r.lidar_points);
        match &r.future {
            Some(points) => {
                self.future_x.values().append_slice(&points.iter().map(|p| p[0]).collect::<Vec<_>>());
                self.future_y.values().append_slice(&points.iter().map(|p| p[1]).collect::<Vec<_>>());
                self.future_x.append(true);
                self.future_y.append(true);
            }
            None => {
                self.future_x.append_null();
                self.future_y.append_null();
            }
        }
        self.len += 1;
    }

    /// The pending rows as a batch of the `labels` schema; the builder is empty afterwards.
    pub fn finish(&mut self) -> Result<RecordBatch, StoreError> {
        let mut columns: Vec<ArrayRef> = vec![
            Arc::new(self.scene_id.finish()),
            Arc::new(self.log_id.finish()),
            Arc::new(self.batch_id.finish()),
            Arc::new(self.region_row.finish()),
            Arc::new(self.region_col.finish()),
            Arc::new(self.track_id.finish()),
            Arc::new(self.class.finish()),
        ];
        columns.extend(self.bbox.iter_mut().map(|b| Arc::new(b.finish()) as ArrayRef));
        columns.extend([
            Arc::new(self.action.finish()) as ArrayRef,
            Arc::new(self.speed.finish()),
            Arc::new(self.distance.finish()),
            Arc::new(self.lidar_points.finish()),
            Arc::new(self.future_x.finish()),
            Arc::new(self.future_y.finish()),
        ]);
        self.len = 0;
        RecordBatch::try_new(Table::Labels.schema(), columns)
            .map_err(|source| StoreError::Arrow { table: "labels", source })
    }
}

/// The class of row `i` of a `labels` batch's `class` column as an id of `classes`: a name
/// (version 2) looked up in `classes`, or a version-1 code, which named
/// [`ClassVocabulary::DEFAULT_NAMES`], looked up by that name.
pub fn class_of(column: &dyn Array, i: usize, classes: &ClassVocabulary) -> Result<ClassId, String> {
    use arrow_array::cast::AsArray;
    let name = match column.data_type() {
        DataType::Utf8 => column.as_string::<i32>().value(i),
        DataType::UInt8 => {
            let code = column.as_primitive::<arrow_array::types::UInt8Type>().value(i) as usize;
            ClassVocabulary::DEFAULT_NAMES
                .get(code)
                .ok_or_else(|| format!("class code {code} is not a version-1 class (0 to 2)"))?
        }
        other => return Err(format!("class column is {other}, not utf8 (or uint8 in version 1)")),
    };
    classes.id(name).ok_or_else(|| format!("class {name:?} is not in the class vocabulary {classes}"))
}

/// Why a `labels` batch could not be read back into rows.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("labels row {row}: {problem}")]
pub struct LabelReadError {
    /// Row index within the batch.
    pub row: usize,
    /// What is wrong.
    pub problem: String,
}

impl LabelRow {
    /// Reads every row of a `labels` batch (as written by [`LabelsBuilder`] or any tool that
    /// follows `schemas/tables/labels.json`, version 1 or 2), validating codes and boxes;
    /// classes become ids of `classes` ([`class_of`]).
    pub fn from_batch(
        batch: &RecordBatch,
        classes: &ClassVocabulary,
    ) -> Result<Vec<LabelRow>, LabelReadError> {
        use arrow_array::cast::AsArray;
        use arrow_array::types::{Float32Type, UInt8Type, UInt16Type, UInt32Type, UInt64Type};
        let col = |name: &str| {
            batch
                .column_by_name(name)
                .ok_or_else(|| LabelReadError { row: 0, problem: format!("missing column {name}") })
        };
        let u64s = |n| col(n).map(|c| c.as_primitive::<UInt64Type>().clone());
        let u16s = |n| col(n).map(|c| c.as_primitive::<UInt16Type>().clone());
        let f32s = |n| col(n).map(|c| c.as_primitive::<Float32Type>().clone());
        let (scene, log, track) = (u64s("scene_id")?, u64s("log_id")?, u64s("track_id")?);
        let batch_id = col("batch_id")?.as_string::<i32>().clone();
        let (rrow, rcol) = (u16s("region_row")?, u16s("region_col")?);
        let class = col("class")?.clone();
        let action = col("action")?.as_primitive::<UInt8Type>().clone();
        let bx = [f32s("x")?, f32s("y")?, f32s("length")?, f32s("width")?, f32s("heading")?];
        let (speed, distance) = (f32s("speed")?, f32s("distance")?);
        let lidar = col("lidar_points")?.as_primitive::<UInt32Type>().clone();
        let (fx, fy) = (col("future_x")?.as_list::<i32>().clone(), col("future_y")?.as_list::<i32>().clone());
        let opt = |a: &dyn Array, i: usize| a.is_valid(i);
        (0..batch.num_rows())
            .map(|i| {
                let fail = |problem: String| LabelReadError { row: i, problem };
                let class = class_of(&class, i, classes).map_err(fail)?;
                let action = if opt(&action, i) {
                    Some(Action::from_code(action.value(i) as u32).map_err(|e| fail(e.to_string()))?)
                } else {
                    None
                };
                let bbox = RotatedBox::new(
                    bx[0].value(i),
                    bx[1].value(i),
                    bx[2].value(i),
                    bx[3].value(i),
                    bx[4].value(i),
                )
                .map_err(|e| fail(e.to_string()))?;
                let region = (opt(&rrow, i) && opt(&rcol, i))
                    .then(|| RegionId { row: rrow.value(i), col: rcol.value(i) });
                let future = if opt(&fx, i) && opt(&fy, i) {
                    let (xs, ys) = (fx.value(i), fy.value(i));
                    let (xs, ys) = (xs.as_primitive::<Float32Type>(), ys.as_primitive::<Float32Type>());
                    if xs.len() != ys.len() {
                        return Err(fail("future_x and future_y differ in length".into()));
                    }
                    Some(xs.values().iter().zip(ys.values().iter()).map(|(&x, &y)| [x, y]).collect())
                } else {
                    None
                };
                Ok(LabelRow {
                    scene_id: scene.value(i),
                    log_id: opt(&log, i).then(|| log.value(i)),
                    batch_id: opt(&batch_id, i).then(|| batch_id.value(i).to_owned()),
                    region,
                    track_id: track.value(i),
                    class,
                    bbox,
                    action,
                    speed: opt(&speed, i).then(|| speed.value(i)),
                    distance: opt(&distance, i).then(|| distance.value(i)),
                    lidar_points: opt(&lidar, i).then(|| lidar.value(i)),
                    future,
                })
            })
            .collect()
    }
}

/// Every label of a `labels` Parquet file, classes as ids of `classes`.
pub fn read_labels(
    path: &std::path::Path,
    classes: &ClassVocabulary,
) -> Result<Vec<LabelRow>, crate::TableReadError> {
    crate::read_rows(path, |c, out| {
        let rows = LabelRow::from_batch(c.batch(), classes).map_err(|e| c.invalid(e.row, e.problem))?;
        out.extend(rows);
        Ok(())
    })
}
