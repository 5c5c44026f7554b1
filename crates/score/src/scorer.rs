//! The fast scorer.

use tessera_core::entropy::{binary_entropy_add_into, categorical_entropies_unchecked};
use tessera_core::geometry::GridShape;
use tessera_core::{CostModel, Grid, ProbabilityError, RegionId};
use tessera_message::SceneView;

/// Why a scene could not be scored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("scene {scene_id} from worker {worker_id} (sequence {sequence}): anchor class {class}: {source}")]
pub struct ScoreError {
    /// Scene.
    pub scene_id: u64,
    /// Worker.
    pub worker_id: u32,
    /// Sequence.
    pub sequence: u64,
    /// Anchor class whose map holds the invalid probability.
    pub class: usize,
    /// The invalid value and its index within the class map.
    pub source: ProbabilityError,
}

impl tessera_core::ErrorDomain for ScoreError {
    fn domain(&self) -> tessera_core::Domain {
        tessera_core::Domain::User
    }
}

/// Whole-scene totals; each detection counted once.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SceneTotals {
    /// Σ H_D over every anchor of every class (nats).
    pub det_entropy: f64,
    /// Σ H_P over every detection (nats).
    pub pred_entropy: f64,
    /// Σ predicted loss over every detection.
    pub predicted_loss: f64,
    /// Cost model applied to every detection (actors only).
    pub est_cost: f64,
}

/// One detection's scores and cells.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionScore {
    /// H_P of its mixture weights.
    pub pred_entropy: f32,
    /// Grid cell of its centre, `None` outside the extent.
    pub centre: Option<RegionId>,
    /// Range of its cells in [`SceneScores::cells`].
    pub cells: std::ops::Range<usize>,
}

/// Every score of one scene. Per-region vectors are indexed row-major (`row · cols + col`).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneScores {
    /// The grid over the scene's extent.
    pub grid: Grid,
    /// Σ H_D per region, per anchor class: one vector per class of the message, in
    /// vocabulary order.
    pub det_entropy_by_class: Vec<Vec<f32>>,
    /// Σ H_D per region, all classes.
    pub det_entropy: Vec<f32>,
    /// Σ H_P over detections touching the region.
    pub pred_entropy: Vec<f32>,
    /// Detections touching the region.
    pub est_actors: Vec<u32>,
    /// Cost model applied to the detections touching the region.
    pub est_cost: Vec<f32>,
    /// Σ predicted loss over detections touching the region.
    pub predicted_loss: Vec<f32>,
    /// Scene totals.
    pub totals: SceneTotals,
    /// Per detection, in message order.
    pub detections: Vec<DetectionScore>,
    /// Row-major indices of the cells each detection touches (see [`DetectionScore::cells`]).
    pub cells: Vec<u32>,
}

impl SceneScores {
    /// Scores of no scene (a 1 × 1 grid over a unit extent, every buffer empty): a value to
    /// pass to [`Scorer::score_into`], which sizes and fills it.
    pub fn empty() -> Self {
        let extent = tessera_core::geometry::Extent::centred(0.5).expect("a unit square is an extent");
        Self {
            grid: Grid::new(extent, GridShape::WHOLE_SCENE),
            det_entropy_by_class: Default::default(),
            det_entropy: Vec::new(),
            pred_entropy: Vec::new(),
            est_actors: Vec::new(),
            est_cost: Vec::new(),
            predicted_loss: Vec::new(),
            totals: SceneTotals::default(),
            detections: Vec::new(),
            cells: Vec::new(),
        }
    }

    fn reset(&mut self, grid: Grid, classes: usize) {
        let n = grid.len();
        self.grid = grid;
        self.det_entropy_by_class.resize_with(classes, Vec::new);
        for v in self.det_entropy_by_class.iter_mut().chain([
            &mut self.det_entropy,
            &mut self.pred_entropy,
            &mut self.est_cost,
            &mut self.predicted_loss,
        ]) {
            v.clear();
            v.resize(n, 0.0);
        }
        self.est_actors.clear();
        self.est_actors.resize(n, 0);
        self.totals = SceneTotals::default();
        self.detections.clear();
        self.cells.clear();
    }

    /// The cells of detection `i`, row-major indices.
    pub fn detection_cells(&self, i: usize) -> &[u32] {
        &self.cells[self.detections[i].cells.clone()]
    }
}

/// The anchor→cell maps of one geometry, as runs of consecutive anchor columns.
#[derive(Debug, Clone, PartialEq)]
struct AnchorMap {
    key: (u32, [u32; 4], u16, u16),
    row_runs: Vec<(usize, usize, u16)>,
    col_runs: Vec<(usize, usize, u16)>,
}

/// Runs of consecutive anchor rows (or columns) that fall in one grid row (or column):
/// `(first, end, cell)`. The anchor→cell maps are monotone, so every cell is one run.
fn runs(cells: &[u16]) -> Vec<(usize, usize, u16)> {
    let mut runs: Vec<(usize, usize, u16)> = Vec::new();
    for (i, &cell) in cells.iter().enumerate() {
        match runs.last_mut() {
            Some(run) if run.2 == cell => run.1 = i + 1,
            _ => runs.push((i, i + 1, cell)),
        }
    }
    runs
}

/// The sum of a run of anchor entropies in eight independent lanes (a plain `iter().sum()`
/// is one chain of dependent adds: 1,200 runs per standard scene made it 10 % of scoring).
fn run_sum(x: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let chunks = x.chunks_exact(8);
    let tail = chunks.remainder();
    for c in chunks {
        for (l, v) in lanes.iter_mut().zip(c) {
            *l += v;
        }
    }
    let mut s =
        ((lanes[0] + lanes[4]) + (lanes[1] + lanes[5])) + ((lanes[2] + lanes[6]) + (lanes[3] + lanes[7]));
    for v in tail {
        s += v;
    }
    s
}

/// The sum in f64 of f32 values, in four independent lanes (one chain of dependent f64 adds
/// over each class's 400 region sums was ~1 % of scoring).
fn sum_f64(x: &[f32]) -> f64 {
    let mut lanes = [0.0f64; 4];
    let chunks = x.chunks_exact(4);
    let tail: f64 = chunks.remainder().iter().map(|&v| v as f64).sum();
    for c in chunks {
        for (l, &v) in lanes.iter_mut().zip(c) {
            *l += v as f64;
        }
    }
    (lanes[0] + lanes[2]) + (lanes[1] + lanes[3]) + tail
}

/// A kernel error with the index shifted from the anchor row to the class map.
fn score_error(view: &SceneView<'_>, class: usize, offset: usize, source: ProbabilityError) -> ScoreError {
    let source = match source {
        ProbabilityError::NotFinite { index, value } => {
            ProbabilityError::NotFinite { index: index + offset, value }
        }
        ProbabilityError::OutOfRange { index, value } => {
            ProbabilityError::OutOfRange { index: index + offset, value }
        }
        other => other,
    };
    let h = view.header;
    ScoreError { scene_id: h.scene_id, worker_id: h.worker_id, sequence: h.sequence, class, source }
}

/// Scores scenes, reusing its buffers and the anchor maps of the last geometry seen.
#[derive(Debug, Clone)]
pub struct Scorer {
    shape: GridShape,
    cost: CostModel,
    map: Option<AnchorMap>,
    row: Vec<f32>,
    touched: Vec<RegionId>,
    weights: Vec<f32>,
    terms: Vec<f32>,
    entropies: Vec<f32>,
}

impl Scorer {
    /// A scorer for a grid shape and cost model (validate the model first).
    pub fn new(shape: GridShape, cost: CostModel) -> Self {
        Self {
            shape,
            cost,
            map: None,
            row: Vec::new(),
            touched: Vec::new(),
            weights: Vec::new(),
            terms: Vec::new(),
            entropies: Vec::new(),
        }
    }

    /// The grid shape.
    pub fn shape(&self) -> GridShape {
        self.shape
    }

    /// Scores a scene into fresh [`SceneScores`].
    pub fn score(&mut self, view: &SceneView<'_>) -> Result<SceneScores, ScoreError> {
        let mut out = SceneScores::empty();
        self.score_into(view, &mut out)?;
        Ok(out)
    }

    /// Scores a scene into `out`, reusing its allocations.
    pub fn score_into(&mut self, view: &SceneView<'_>, out: &mut SceneScores) -> Result<(), ScoreError> {
        let grid = Grid::new(view.extent, self.shape);
        out.reset(grid, view.dims.anchor_classes as usize);
        self.anchors(view, out)?;
        self.detections(view, out);
        Ok(())
    }

    fn anchor_map(&mut self, view: &SceneView<'_>, grid: &Grid) -> &AnchorMap {
        let e = view.extent.rect();
        let bits = [e.x_min as f32, e.x_max as f32, e.y_min as f32, e.y_max as f32].map(f32::to_bits);
        let key = (
            self.shape.rows() as u32 * 65536 + self.shape.cols() as u32,
            bits,
            view.dims.anchor_rows,
            view.dims.anchor_cols,
        );
        if self.map.as_ref().is_none_or(|m| m.key != key) {
            let (row_cells, col_cells) =
                grid.anchor_cells(view.dims.anchor_rows as u32, view.dims.anchor_cols as u32);
            self.map = Some(AnchorMap { key, row_runs: runs(&row_cells), col_runs: runs(&col_cells) });
        }
        self.map.as_ref().expect("just set")
    }

    /// Per class and per grid row: the entropies of every anchor row in that grid row are
    /// added into one accumulator row by the vectorised kernel (no intermediate buffer), then
    /// the accumulator is summed over each grid column's run of anchors.
    fn anchors(&mut self, view: &SceneView<'_>, out: &mut SceneScores) -> Result<(), ScoreError> {
        let grid = out.grid;
        let cols = self.shape.cols() as usize;
        let width = view.dims.anchor_cols as usize;
        self.anchor_map(view, &grid);
        let map = self.map.take().expect("anchor_map sets it");
        let mut acc = std::mem::take(&mut self.row);
        acc.resize(width, 0.0);
        let result = Self::class_sums(&map, &mut acc, view, out, cols, width);
        self.row = acc;
        self.map = Some(map);
        result
    }

    /// The per-class region sums of [`Self::anchors`], with the anchor map lent out.
    fn class_sums(
        map: &AnchorMap,
        acc: &mut [f32],
        view: &SceneView<'_>,
        out: &mut SceneScores,
        cols: usize,
        width: usize,
    ) -> Result<(), ScoreError> {
        let mut total = 0.0f64;
        for class in 0..view.dims.anchor_classes as usize {
            let anchors = view.class_anchors(class);
            let sums = &mut out.det_entropy_by_class[class];
            for &(r0, r1, cell_row) in &map.row_runs {
                acc.fill(0.0);
                for r in r0..r1 {
                    binary_entropy_add_into(&anchors[r * width..(r + 1) * width], acc)
                        .map_err(|source| score_error(view, class, r * width, source))?;
                }
                let base = cell_row as usize * cols;
                for &(c0, c1, cell_col) in &map.col_runs {
                    sums[base + cell_col as usize] += run_sum(&acc[c0..c1]);
                }
            }
            total += sum_f64(sums);
        }
        for (i, d) in out.det_entropy.iter_mut().enumerate() {
            *d = out.det_entropy_by_class.iter().map(|c| c[i]).sum();
        }
        out.totals.det_entropy = total;
        Ok(())
    }

    fn detections(&mut self, view: &SceneView<'_>, out: &mut SceneScores) {
        let grid = out.grid;
        let cols = self.shape.cols() as usize;
        let k = view.dims.mixture_modes as usize;
        let n = view.detections.len();
        // Every detection's H_P in one vectorised pass (weights were validated by `decode`).
        self.weights.clear();
        for d in view.detections.iter() {
            self.weights.extend_from_slice(d.mixture_weights());
        }
        self.terms.resize(n * k, 0.0);
        self.entropies.resize(n, 0.0);
        if n > 0 {
            categorical_entropies_unchecked(&self.weights, k, &mut self.terms, &mut self.entropies);
        }
        for (d, &h) in view.detections.iter().zip(&self.entropies) {
            let bbox = d.bbox();
            let loss = d.predicted_loss();
            let cost = self.cost.actor_cost(d.class());
            let centre = grid.place(&bbox, &mut self.touched);
            let start = out.cells.len();
            for r in &self.touched {
                let i = r.row as usize * cols + r.col as usize;
                out.cells.push(i as u32);
                out.pred_entropy[i] += h;
                out.est_actors[i] += 1;
                out.est_cost[i] += cost as f32;
                out.predicted_loss[i] += loss;
            }
            out.detections.push(DetectionScore { pred_entropy: h, centre, cells: start..out.cells.len() });
            out.totals.pred_entropy += h as f64;
            out.totals.predicted_loss += loss as f64;
            out.totals.est_cost += cost;
        }
    }
}
