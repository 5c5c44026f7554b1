//! Arrow builders for the three score tables: one scored scene in, its rows out.

use std::sync::Arc;

use arrow_array::builder::{
    Float32Builder, Float64Builder, ListBuilder, StringBuilder, TimestampMicrosecondBuilder, UInt8Builder,
    UInt16Builder, UInt32Builder, UInt64Builder,
};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field};
use tessera_message::SceneView;
use tessera_schema::Table;
use tessera_score::SceneScores;
use tessera_store::StoreError;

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

fn list<T: arrow_array::builder::ArrayBuilder + Default>(item: DataType) -> ListBuilder<T> {
    ListBuilder::new(T::default()).with_field(Arc::new(Field::new_list_field(item, false)))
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
    // regions
    r_scene: UInt64Builder,
    r_model: StringBuilder,
    r_cell: [UInt16Builder; 2],
    r_f32: [Float32Builder; 5],
    r_actors: UInt32Builder,
    r_cost: Float32Builder,
    r_loss: Float32Builder,
    // detections
    d_scene: UInt64Builder,
    d_model: StringBuilder,
    d_id: UInt32Builder,
    d_class: UInt8Builder,
    d_f32: [Float32Builder; 8],
    d_centre: [UInt16Builder; 2],
    d_cells: ListBuilder<UInt32Builder>,
    scenes: usize,
}

impl Default for ScoreTablesBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl ScoreTablesBuilder {
    /// An empty builder.
    pub fn new() -> Self {
        Self {
            s_scene: UInt64Builder::new(),
            s_model: StringBuilder::new(),
            s_log: UInt64Builder::new(),
            s_time: TimestampMicrosecondBuilder::new().with_timezone("UTC"),
            s_worker: UInt32Builder::new(),
            s_seq: UInt64Builder::new(),
            s_grid: Default::default(),
            s_extent: Default::default(),
            s_anchor: Default::default(),
            s_ndet: UInt32Builder::new(),
            s_totals: Default::default(),
            s_embedding: list(DataType::Float32),
            r_scene: UInt64Builder::new(),
            r_model: StringBuilder::new(),
            r_cell: Default::default(),
            r_f32: Default::default(),
            r_actors: UInt32Builder::new(),
            r_cost: Float32Builder::new(),
            r_loss: Float32Builder::new(),
            d_scene: UInt64Builder::new(),
            d_model: StringBuilder::new(),
            d_id: UInt32Builder::new(),
            d_class: UInt8Builder::new(),
            d_f32: Default::default(),
            d_centre: Default::default(),
            d_cells: list(DataType::UInt32),
            scenes: 0,
        }
    }

    /// Scenes appended since the last finish.
    pub fn scenes(&self) -> usize {
        self.scenes
    }

    /// Appends one scored scene.
    pub fn push(&mut self, view: &SceneView<'_>, scores: &SceneScores) {
        let h = view.header;
        let scene = h.scene_id;
        let model = view.model_version;
        let shape = scores.grid.shape();
        self.s_scene.append_value(scene);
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
        self.s_embedding.values().append_slice(view.scene_embedding);
        self.s_embedding.append(true);

        for (i, region) in scores.grid.regions().enumerate() {
            self.r_scene.append_value(scene);
            self.r_model.append_value(model);
            self.r_cell[0].append_value(region.row);
            self.r_cell[1].append_value(region.col);
            let by = &scores.det_entropy_by_class;
            let values = [scores.det_entropy[i], by[0][i], by[1][i], by[2][i], scores.pred_entropy[i]];
            for (b, v) in self.r_f32.iter_mut().zip(values) {
                b.append_value(v);
            }
            self.r_actors.append_value(scores.est_actors[i]);
            self.r_cost.append_value(scores.est_cost[i]);
            self.r_loss.append_value(scores.predicted_loss[i]);
        }

        for (i, d) in view.detections.iter().enumerate() {
            let s = &scores.detections[i];
            let b = d.bbox();
            self.d_scene.append_value(scene);
            self.d_model.append_value(model);
            self.d_id.append_value(d.det_id());
            self.d_class.append_value(d.class().code());
            let values = [
                d.score(),
                b.x(),
                b.y(),
                b.length(),
                b.width(),
                b.heading(),
                s.pred_entropy,
                d.predicted_loss(),
            ];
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

    /// The accumulated rows; the builder is empty afterwards.
    pub fn finish(&mut self) -> Result<ScoreBatches, StoreError> {
        fn arr(b: &mut impl arrow_array::builder::ArrayBuilder) -> ArrayRef {
            b.finish()
        }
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
        scenes.push(arr(&mut self.s_embedding));

        let mut regions: Vec<ArrayRef> = vec![arr(&mut self.r_scene), arr(&mut self.r_model)];
        regions.extend(self.r_cell.iter_mut().map(arr));
        regions.extend(self.r_f32.iter_mut().map(arr));
        regions.extend([arr(&mut self.r_actors), arr(&mut self.r_cost), arr(&mut self.r_loss)]);

        let mut detections: Vec<ArrayRef> =
            vec![arr(&mut self.d_scene), arr(&mut self.d_model), arr(&mut self.d_id), arr(&mut self.d_class)];
        detections.extend(self.d_f32.iter_mut().map(arr));
        detections.extend(self.d_centre.iter_mut().map(arr));
        detections.push(arr(&mut self.d_cells));
        self.scenes = 0;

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
