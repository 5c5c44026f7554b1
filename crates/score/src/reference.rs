//! The straightforward scalar scorer the fast path is tested against: every anchor's centre
//! is located by walking the cell borders in exact integer arithmetic (the centre as a
//! fraction of the extent; see `tessera_core::geometry::anchor_cell`), its entropy computed in f64 with the standard library's
//! `ln`, every sum kept in f64.

use tessera_core::entropy::reference::{binary_entropy, categorical_entropy};
use tessera_core::geometry::GridShape;
use tessera_core::{CostModel, Grid, RegionId};
use tessera_message::SceneView;

/// Region sums in f64, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceScores {
    /// Σ H_D per region, per class.
    pub det_entropy_by_class: Vec<Vec<f64>>,
    /// Σ H_P of touching detections.
    pub pred_entropy: Vec<f64>,
    /// Touching detections.
    pub est_actors: Vec<u32>,
    /// Cost of touching detections.
    pub est_cost: Vec<f64>,
    /// Σ predicted loss of touching detections.
    pub predicted_loss: Vec<f64>,
    /// Σ H_D over every anchor.
    pub total_det_entropy: f64,
    /// Σ H_P over every detection.
    pub total_pred_entropy: f64,
}

/// Scores a (decoded, anchor-checked) scene the slow, obvious way.
pub fn score(view: &SceneView<'_>, shape: GridShape, cost: &CostModel) -> ReferenceScores {
    let grid = Grid::new(view.extent, shape);
    let n = grid.len();
    let mut s = ReferenceScores {
        det_entropy_by_class: vec![vec![0.0; n]; view.dims.anchor_classes as usize],
        pred_entropy: vec![0.0; n],
        est_actors: vec![0; n],
        est_cost: vec![0.0; n],
        predicted_loss: vec![0.0; n],
        total_det_entropy: 0.0,
        total_pred_entropy: 0.0,
    };
    let (rows, cols) = (view.dims.anchor_rows as usize, view.dims.anchor_cols as usize);
    for class in 0..view.dims.anchor_classes as usize {
        let anchors = view.class_anchors(class);
        for r in 0..rows {
            for c in 0..cols {
                let cell = RegionId {
                    row: centre_cell(r as u64, rows as u64, shape.rows() as u64) as u16,
                    col: centre_cell(c as u64, cols as u64, shape.cols() as u64) as u16,
                };
                let h = binary_entropy(anchors[r * cols + c] as f64);
                s.det_entropy_by_class[class][grid.index(cell).unwrap() as usize] += h;
                s.total_det_entropy += h;
            }
        }
    }
    for d in view.detections.iter() {
        let h = categorical_entropy(d.mixture_weights());
        s.total_pred_entropy += h;
        for cell in tessera_core::geometry::cells_touched(&d.bbox(), &grid) {
            let i = grid.index(cell).unwrap() as usize;
            s.pred_entropy[i] += h;
            s.est_actors[i] += 1;
            s.est_cost[i] += cost.actor_cost(d.class());
            s.predicted_loss[i] += d.predicted_loss() as f64;
        }
    }
    s
}

/// The cell (of `cells`) holding the centre of anchor `a` (of `anchors`) along one axis, by
/// walking the borders in exact rational arithmetic: the centre lies at the fraction
/// `(2a + 1) / (2·anchors)` of the extent, border `k` at `k / cells`, and a centre on a border
/// belongs to the higher cell. (A second method beside `tessera_core::geometry::anchor_cell`.)
fn centre_cell(a: u64, anchors: u64, cells: u64) -> u64 {
    (1..cells).take_while(|&k| k * 2 * anchors <= (2 * a + 1) * cells).count() as u64
}
