//! Arrow builders for the three score tables: one scored scene in, its rows out.

use std::sync::Arc;

use arrow_array::builder::{
    Float32Builder, Float64Builder, ListBuilder, StringBuilder, TimestampMicrosecondBuilder, UInt16Builder,
    UInt32Builder, UInt64Builder,
};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field};
use tessera_schema::Table;
use tessera_store::StoreError;

use crate::scored::ScoredScene;

/// The rows of the three tables for a set of scenes.
#[derive(Debug, Clone)]
pub struct ScoreBatches {
    /// `scenes` rows.
    pub scenes: RecordBatch,
    /// `regions` rows.
    pub regions: RecordBatch,
    /// `detections` rows.
    pub detections: RecordBatch,
}

impl ScoreBatches {
    /// The batch of one of the three score tables (`scenes`, `regions`, `detections`).
    pub fn of(&self, table: Table) -> &RecordBatch {
        match table {
            Table::Scenes => &self.scenes,
            Table::Regions => &self.regions,
            Table::Detections => &self.detections,
            other => panic!("{} is not a score table", other.name()),
        }
    }
}

/// Accumulates scored scenes as rows of `scenes`, `regions` and `detections`.
#[derive(Debug)]
pub struct ScoreTablesBuilder {
    // scenes
    s_scene: UInt64Builder,
    s_model: StringBuilder,
    s_log: UInt64Builder,
    s_time: TimestampMicrosecondBuilder,
    s_worker: UInt32Builder,
    s_seq: UInt64Builder,
    s_grid: [UInt16Builder; 2],
    s_extent: [Float32Builder; 4],
    s_anchor: [UInt16Builder; 2],
    s_ndet: UInt32Builder,
    s_totals: [Float64Builder; 4],
    s_embedding: ListBuilder<Float32Builder>,
    s_key: StringBuilder,
    s_hash: UInt64Builder,
    // regions
    r_scene: UInt64Builder,
    r_model: StringBuilder,
    r_cell: [UInt16Builder; 2],
    r_det: Float32Builder,
    r_by_class: ListBuilder<Float32Builder>,
    r_pred: Float32Builder,
    r_actors: UInt32Builder,
    r_cost: Float32Builder,
    r_loss: Float32Builder,
    // detections
    d_scene: UInt64Builder,
    d_model: StringBuilder,
    d_id: UInt32Builder,
    d_class: StringBuilder,
    d_f32: [Float32Builder; 8],
    d_centre: [UInt16Builder; 2],
    d_cells: ListBuilder<UInt32Builder>,
    scenes: usize,
    /// Names of the classes (the detections' `class` column).
    classes: tessera_core::ClassVocabulary,
    /// The capacity to allocate at the next batch's first push (the last batch's size); not
    /// allocated at `finish`, so a builder dropped after its last batch costs nothing.
    reserve: Option<Capacity>,
}

/// Rows (and list values, and string bytes) to allocate for, per table: what the last batch
/// held, so that a builder refilled batch after batch allocates each column once instead of
/// growing it by doubling (every doubling a copy, and fresh pages to fault in).
#[derive(Debug, Clone, Copy, Default)]
struct Capacity {
    scenes: usize,
    embedding_values: usize,
    regions: usize,
    detections: usize,
    cell_values: usize,
    model_bytes: usize,
    key_bytes: usize,
}

fn list_of<T: arrow_array::builder::ArrayBuilder>(values: T, item: DataType, rows: usize) -> ListBuilder<T> {
    ListBuilder::with_capacity(values, rows).with_field(Arc::new(Field::new_list_field(item, false)))
}

fn u16s<const N: usize>(n: usize) -> [UInt16Builder; N] {
    std::array::from_fn(|_| UInt16Builder::with_capacity(n))
}

fn f32s<const N: usize>(n: usize) -> [Float32Builder; N] {
    std::array::from_fn(|_| Float32Builder::with_capacity(n))
}

impl ScoreTablesBuilder {
    /// An empty builder for scenes of the class vocabulary `classes`.
    pub fn new(classes: tessera_core::ClassVocabulary) -> Self {
        Self::with_capacity(Capacity::default(), classes)
    }

    fn with_capacity(c: Capacity, classes: tessera_core::ClassVocabulary) -> Self {
        let k = classes.len();
        let strings = |rows: usize| StringBuilder::with_capacity(rows, c.model_bytes * rows);
        let (s, r, d) = (c.scenes, c.regions, c.detections);
        Self {
            s_scene: UInt64Builder::with_capacity(s),
            s_model: strings(s),
            s_log: UInt64Builder::with_capacity(s),
            s_time: TimestampMicrosecondBuilder::with_capacity(s).with_timezone("UTC"),
            s_worker: UInt32Builder::with_capacity(s),
            s_seq: UInt64Builder::with_capacity(s),
            s_grid: u16s(s),
            s_extent: f32s(s),
            s_anchor: u16s(s),
            s_ndet: UInt32Builder::with_capacity(s),
            s_totals: std::array::from_fn(|_| Float64Builder::with_capacity(s)),
            s_embedding: list_of(Float32Builder::with_capacity(c.embedding_values), DataType::Float32, s),
            s_key: StringBuilder::with_capacity(s, c.key_bytes),
            s_hash: UInt64Builder::with_capacity(s),
            r_scene: UInt64Builder::with_capacity(r),
            r_model: strings(r),
            r_cell: u16s(r),
            r_det: Float32Builder::with_capacity(r),
            r_by_class: list_of(Float32Builder::with_capacity(r * k), DataType::Float32, r),
            r_pred: Float32Builder::with_capacity(r),
            r_actors: UInt32Builder::with_capacity(r),
            r_cost: Float32Builder::with_capacity(r),
            r_loss: Float32Builder::with_capacity(r),
            d_scene: UInt64Builder::with_capacity(d),
            d_model: strings(d),
            d_id: UInt32Builder::with_capacity(d),
            d_class: StringBuilder::with_capacity(d, d * 8),
            d_f32: f32s(d),
            d_centre: u16s(d),
            d_cells: list_of(UInt32Builder::with_capacity(c.cell_values), DataType::UInt32, d),
            scenes: 0,
            classes,
            reserve: None,
        }
    }

    /// What the rows gathered so far need (the next batch's capacity).
    fn capacity(&self) -> Capacity {
        use arrow_array::builder::ArrayBuilder;
        let rows = self.s_scene.len().max(1);
        Capacity {
            scenes: self.s_scene.len(),
            embedding_values: self.s_embedding.values_ref().len(),
            regions: self.r_scene.len(),
            detections: self.d_scene.len(),
            cell_values: self.d_cells.values_ref().len(),
            model_bytes: self.s_model.values_slice().len().div_ceil(rows),
            key_bytes: self.s_key.values_slice().len(),
        }
    }

    /// Scenes appended since the last finish.
    pub fn scenes(&self) -> usize {
        self.scenes
    }

    /// Appends one scored scene: a scenes row, a row per region, a row per detection.
    pub fn push(&mut self, scene: &ScoredScene) {
        if let Some(c) = self.reserve.take() {
            *self = Self::with_capacity(c, self.classes);
        }
        let h = &scene.header;
        let scores = &scene.scores;
        let id = h.scene_id;
        let model = scene.model_version.as_str();
        let shape = scores.grid.shape();
        self.s_scene.append_value(id);
        self.s_model.append_value(model);
        self.s_log.append_value(h.log_id);
        self.s_time.append_value(h.timestamp_us);
        self.s_worker.append_value(h.worker_id);
        self.s_seq.append_value(h.sequence);
        self.s_grid[0].append_value(shape.rows());
        self.s_grid[1].append_value(shape.cols());
        for (b, v) in
            self.s_extent.iter_mut().zip([h.extent_x_min, h.extent_x_max, h.extent_y_min, h.extent_y_max])
        {
            b.append_value(v);
        }
        self.s_anchor[0].append_value(h.anchor_rows);
        self.s_anchor[1].append_value(h.anchor_cols);
        self.s_ndet.append_value(h.num_detections);
        let t = &scores.totals;
        for (b, v) in
            self.s_totals.iter_mut().zip([t.det_entropy, t.pred_entropy, t.predicted_loss, t.est_cost])
        {
            b.append_value(v);
        }
        self.s_embedding.values().append_slice(&scene.embedding);
        self.s_embedding.append(true);
        // No key is null, not "": `WHERE scene_key IS NULL` finds the scenes without one.
        self.s_key.append_option((!scene.scene_key.is_empty()).then_some(scene.scene_key.as_str()));
        self.s_hash.append_value(scene.content_hash);

        // Regions: column by column (`append_slice` / `append_value_n`), not row by row.
        let n = scores.grid.len();
        self.r_scene.append_value_n(id, n);
        self.r_model.extend(std::iter::repeat_n(Some(model), n));
        for region in scores.grid.regions() {
            self.r_cell[0].append_value(region.row);
            self.r_cell[1].append_value(region.col);
        }
        self.r_det.append_slice(&scores.det_entropy);
        // Region-major, class-minor: the list of region i is its entropy of every class.
        let by = &scores.det_entropy_by_class;
        for i in 0..n {
            for class in by {
                self.r_by_class.values().append_value(class[i]);
            }
            self.r_by_class.append(true);
        }
        self.r_pred.append_slice(&scores.pred_entropy);
        self.r_actors.append_slice(&scores.est_actors);
        self.r_cost.append_slice(&scores.est_cost);
        self.r_loss.append_slice(&scores.predicted_loss);

        for (i, d) in scene.detections.iter().enumerate() {
            let s = &scores.detections[i];
            self.d_scene.append_value(id);
            self.d_model.append_value(model);
            self.d_id.append_value(d.det_id);
            self.d_class.append_value(self.classes.name(d.class));
            let [x, y, length, width, heading] = d.bbox;
            let values = [d.score, x, y, length, width, heading, s.pred_entropy, d.predicted_loss];
            for (builder, v) in self.d_f32.iter_mut().zip(values) {
                builder.append_value(v);
            }
            self.d_centre[0].append_option(s.centre.map(|c| c.row));
            self.d_centre[1].append_option(s.centre.map(|c| c.col));
            self.d_cells.values().append_slice(scores.detection_cells(i));
            self.d_cells.append(true);
        }
        self.scenes += 1;
    }

    /// The rows pushed so far as three batches; the builder is empty again afterwards, and
    /// allocates room for a batch of the same size at its next push.
    pub fn finish(&mut self) -> Result<ScoreBatches, StoreError> {
        fn arr(b: &mut impl arrow_array::builder::ArrayBuilder) -> ArrayRef {
            b.finish()
        }
        let next = self.capacity();
        let mut scenes: Vec<ArrayRef> = vec![
            arr(&mut self.s_scene),
            arr(&mut self.s_model),
            arr(&mut self.s_log),
            arr(&mut self.s_time),
            arr(&mut self.s_worker),
            arr(&mut self.s_seq),
        ];
        scenes.extend(self.s_grid.iter_mut().map(arr));
        scenes.extend(self.s_extent.iter_mut().map(arr));
        scenes.extend(self.s_anchor.iter_mut().map(arr));
        scenes.push(arr(&mut self.s_ndet));
        scenes.extend(self.s_totals.iter_mut().map(arr));
        scenes.extend([arr(&mut self.s_embedding), arr(&mut self.s_key), arr(&mut self.s_hash)]);

        let mut regions: Vec<ArrayRef> = vec![arr(&mut self.r_scene), arr(&mut self.r_model)];
        regions.extend(self.r_cell.iter_mut().map(arr));
        regions.extend([arr(&mut self.r_det), arr(&mut self.r_by_class), arr(&mut self.r_pred)]);
        regions.extend([arr(&mut self.r_actors), arr(&mut self.r_cost), arr(&mut self.r_loss)]);

        let mut detections: Vec<ArrayRef> =
            vec![arr(&mut self.d_scene), arr(&mut self.d_model), arr(&mut self.d_id), arr(&mut self.d_class)];
        detections.extend(self.d_f32.iter_mut().map(arr));
        detections.extend(self.d_centre.iter_mut().map(arr));
        detections.push(arr(&mut self.d_cells));
        self.scenes = 0;
        self.reserve = Some(next);

        let batch = |table: Table, cols: Vec<ArrayRef>| {
            RecordBatch::try_new(table.schema(), cols)
                .map_err(|source| StoreError::Arrow { table: table.name(), source })
        };
        Ok(ScoreBatches {
            scenes: batch(Table::Scenes, scenes)?,
            regions: batch(Table::Regions, regions)?,
            detections: batch(Table::Detections, detections)?,
        })
    }
}
