//! Property tests of the core against independent references: dense sampling and polygon
//! clipping for box/cell intersection, f64 closed forms for the entropies.

use std::collections::BTreeSet;

use proptest::prelude::*;
use tessera_core::entropy::{self, KERNEL_MAX_ABS_ERROR, reference};
use tessera_core::entropy::{binary_entropy, binary_entropy_into, categorical_entropy};
use tessera_core::geometry::GridShape;
use tessera_core::geometry::cells_touched;
use tessera_core::{Extent, Grid, Rect, RegionId, RotatedBox};
use tessera_core::{MixtureError, ProbabilityError};
use tessera_testkit::sampled_cells;

/// Area of the box clipped to an axis-aligned rectangle (Sutherland–Hodgman).
fn clipped_area(b: &RotatedBox, r: Rect) -> f64 {
    let mut poly: Vec<[f64; 2]> = b.corners().to_vec();
    let planes: [(usize, f64, bool); 4] =
        [(0, r.x_min, true), (0, r.x_max, false), (1, r.y_min, true), (1, r.y_max, false)];
    for (axis, bound, keep_above) in planes {
        let inside = |p: &[f64; 2]| if keep_above { p[axis] >= bound } else { p[axis] <= bound };
        let mut next = Vec::new();
        for i in 0..poly.len() {
            let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
            if inside(&p) {
                next.push(p);
            }
            if inside(&p) != inside(&q) {
                let t = (bound - p[axis]) / (q[axis] - p[axis]);
                next.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
            }
        }
        poly = next;
        if poly.is_empty() {
            return 0.0;
        }
    }
    let n = poly.len();
    (0..n).map(|i| poly[i][0] * poly[(i + 1) % n][1] - poly[(i + 1) % n][0] * poly[i][1]).sum::<f64>().abs()
        / 2.0
}

fn arb_grid() -> impl Strategy<Value = Grid> {
    (-60.0..0.0f64, 10.0..120.0f64, -60.0..0.0f64, 10.0..120.0f64, 1u64..30, 1u64..30).prop_map(
        |(x0, w, y0, h, rows, cols)| {
            Grid::new(Extent::new(x0, x0 + w, y0, y0 + h).unwrap(), GridShape::new(rows, cols).unwrap())
        },
    )
}

fn arb_box_in(grid: Grid) -> impl Strategy<Value = (Grid, RotatedBox)> {
    let e = grid.extent().rect();
    (e.x_min - 8.0..e.x_max + 8.0, e.y_min - 8.0..e.y_max + 8.0, 0.3..12.0f64, 0.3..5.0f64, -7.0..7.0f64)
        .prop_map(move |(x, y, l, w, h)| {
            (grid, RotatedBox::new(x as f32, y as f32, l as f32, w as f32, h as f32).unwrap())
        })
}

const STEP: f64 = 0.05;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(384))]

    /// sampled(box) ⊆ touched(box) ⊆ sampled(box inflated by 2·step): no missed cell, and no
    /// extra cell beyond the sampling tolerance.
    #[test]
    fn cells_touched_agrees_with_dense_sampling((grid, b) in arb_grid().prop_flat_map(arb_box_in)) {
        let touched: BTreeSet<RegionId> = cells_touched(&b, &grid).into_iter().collect();
        let inner = sampled_cells(&b, &grid, STEP);
        prop_assert!(inner.is_subset(&touched), "missed {:?}", inner.difference(&touched).collect::<Vec<_>>());
        let grown = RotatedBox::new(b.x(), b.y(), b.length() + 4.0 * STEP as f32, b.width() + 4.0 * STEP as f32, b.heading()).unwrap();
        let outer = sampled_cells(&grown, &grid, STEP);
        prop_assert!(touched.is_subset(&outer), "extra {:?}", touched.difference(&outer).collect::<Vec<_>>());
    }

    /// A second exact method: a cell is touched iff the clipped polygon has positive area.
    #[test]
    fn cells_touched_agrees_with_polygon_clipping((grid, b) in arb_grid().prop_flat_map(arb_box_in)) {
        let touched: BTreeSet<RegionId> = cells_touched(&b, &grid).into_iter().collect();
        for r in grid.regions() {
            let area = clipped_area(&b, grid.bounds(r).unwrap());
            if area > 1e-6 {
                prop_assert!(touched.contains(&r), "{r} has area {area} but is not touched");
            }
            if touched.contains(&r) {
                prop_assert!(area > 0.0, "{r} touched with zero area");
            }
        }
    }

    /// The result is sorted row-major and has no duplicates; the centre's cell is in it.
    #[test]
    fn cells_touched_is_sorted_and_holds_the_centre((grid, b) in arb_grid().prop_flat_map(arb_box_in)) {
        let cells = cells_touched(&b, &grid);
        prop_assert!(cells.windows(2).all(|w| w[0] < w[1]));
        if let Some(c) = grid.cell_of(b.x() as f64, b.y() as f64) {
            prop_assert!(cells.contains(&c));
        }
    }

    #[test]
    fn kernel_agrees_with_reference_and_never_nans(raw in prop::collection::vec(prop_oneof![
        4 => 0.0..=1.0f32,
        1 => Just(0.0f32),
        1 => Just(1.0f32),
        1 => (0u32..0x0080_0000).prop_map(f32::from_bits),
    ], 0..3000)) {
        let mut out = vec![f32::NAN; raw.len()];
        binary_entropy_into(&raw, &mut out).unwrap();
        for (&p, &h) in raw.iter().zip(&out) {
            prop_assert!(h.is_finite() && h >= -1e-7);
            let err = (h as f64 - reference::binary_entropy(p as f64)).abs();
            prop_assert!(err <= KERNEL_MAX_ABS_ERROR as f64, "p={p}: err {err}");
            let scalar = binary_entropy(p).unwrap();
            prop_assert!((scalar - h).abs() <= KERNEL_MAX_ABS_ERROR);
        }
    }

    #[test]
    fn kernel_rejects_any_invalid_value_with_its_index(
        mut probs in prop::collection::vec(0.0..=1.0f32, 1..500),
        at in any::<prop::sample::Index>(),
        bad in prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(-f32::INFINITY), 1.0000001..1e30f32, -1e30..-1e-30f32],
    ) {
        let index = at.index(probs.len());
        probs[index] = bad;
        let mut out = vec![0.0; probs.len()];
        match binary_entropy_into(&probs, &mut out) {
            Err(ProbabilityError::NotFinite { index: i, .. }) => prop_assert!(i == index && !bad.is_finite()),
            Err(ProbabilityError::OutOfRange { index: i, .. }) => prop_assert!(i == index && bad.is_finite()),
            other => prop_assert!(false, "unexpected {other:?}"),
        }
        prop_assert!(binary_entropy(bad).is_err());
    }

    #[test]
    fn mixture_entropy_is_bounded_by_ln_k(raw in prop::collection::vec(0.0..1.0f32, 1..16)) {
        let total: f32 = raw.iter().sum();
        prop_assume!(total > 1e-3);
        let w: Vec<f32> = raw.iter().map(|x| x / total).collect();
        let h = categorical_entropy(&w).unwrap();
        prop_assert!(h.is_finite() && h >= 0.0);
        prop_assert!(h as f64 <= (w.len() as f64).ln() + 1e-5);
    }

    #[test]
    fn unnormalised_weights_are_refused(raw in prop::collection::vec(0.0..1.0f32, 2..16)) {
        let sum: f64 = raw.iter().map(|&x| x as f64).sum();
        let result = categorical_entropy(&raw);
        if (sum - 1.0).abs() > entropy::MIXTURE_SUM_TOLERANCE as f64 {
            prop_assert!(matches!(result, Err(MixtureError::SumNotOne { .. })), "{result:?}");
        } else {
            prop_assert!(result.is_ok());
        }
    }
}

#[test]
fn whole_scene_grid_recovers_scene_selection() {
    // H = W = 1: every box with any part inside the extent touches exactly the one region,
    // and every anchor belongs to it — a region *is* the scene.
    let grid = Grid::new(Extent::default(), GridShape::WHOLE_SCENE);
    for i in 0..500 {
        let t = i as f32;
        let b = RotatedBox::new((t * 7.3) % 110.0 - 55.0, (t * 3.1) % 110.0 - 55.0, 4.5, 1.9, t).unwrap();
        let inside = !sampled_cells(&b, &grid, STEP).is_empty();
        let cells = cells_touched(&b, &grid);
        if inside {
            assert_eq!(cells, vec![RegionId { row: 0, col: 0 }]);
        }
    }
    let (rows, cols) = grid.anchor_cells(200, 200);
    assert!(rows.iter().chain(&cols).all(|&c| c == 0));
}
