//! Issue 15, item 2: every anchor centre goes to its region by one exact rule, whatever the
//! extent's coordinates and however the anchor grid divides by the region grid. Checked
//! against exact rational arithmetic (cross-multiplied in `u128`, no division).

use proptest::prelude::*;
use tessera_core::geometry::{GridShape, anchor_cell};
use tessera_core::{Extent, Grid};

/// The cell of `cells` holding the centre of anchor `a` of `anchors`, from the definition:
/// the unique `h` with `h / cells ≤ (2a + 1) / (2·anchors) < (h + 1) / cells` (the centre's
/// fraction of the extent between two borders; a centre on a border is in the higher cell).
fn exact_cell(a: u32, anchors: u32, cells: u32) -> u32 {
    let centre = (2 * a as u128 + 1, 2 * anchors as u128); // numerator, denominator
    let found: Vec<u32> = (0..cells)
        .filter(|&h| {
            let below = h as u128 * centre.1 <= centre.0 * cells as u128;
            let above = centre.0 * (cells as u128) < (h as u128 + 1) * centre.1;
            below && above
        })
        .collect();
    assert_eq!(found.len(), 1, "anchor {a} of {anchors} on {cells} cells: {found:?}");
    found[0]
}

#[test]
fn issue_15_2_an_anchor_centre_on_a_border_goes_to_the_higher_row() {
    // The extent of the report: rounding the centre in metres put anchor row 13 in row 8.
    let extent = Extent::new(-50.0, 50.0, -74.09874725341797, -26.3153133392334).unwrap();
    let grid = Grid::new(extent, GridShape::new(20, 20).unwrap());
    let (rows, cols) = grid.anchor_cells(30, 30);
    // Rows 1, 4, 7, …, 28 have their centres exactly on a border ((2r + 1)·20 / 60 is an
    // integer): each belongs to the higher cell, (2r + 1) / 3.
    for r in (1..30u32).step_by(3) {
        assert_eq!(rows[r as usize] as u32, (2 * r + 1) / 3, "anchor row {r}");
    }
    assert_eq!(rows[13], 9);
    assert_eq!(rows, cols, "the rule does not depend on the extent's coordinates");
    for (r, &cell) in rows.iter().enumerate() {
        assert_eq!(cell as u32, exact_cell(r as u32, 30, 20), "anchor row {r}");
    }
}

#[test]
fn issue_15_2_anchor_cell_matches_exact_arithmetic_exhaustively_for_small_sizes() {
    for anchors in 1..=64u32 {
        for cells in 1..=40u32 {
            for a in 0..anchors {
                assert_eq!(
                    anchor_cell(a, anchors, cells),
                    exact_cell(a, anchors, cells),
                    "{a}/{anchors} on {cells}"
                );
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn issue_15_2_anchor_cells_match_exact_arithmetic(
        x0 in -1.0e4f64..1.0e4, w in 1.0e-3f64..1.0e4,
        y0 in -1.0e4f64..1.0e4, h in 1.0e-3f64..1.0e4,
        grid_rows in 1u64..=64, grid_cols in 1u64..=64,
        anchor_rows in 1u32..=1024, anchor_cols in 1u32..=1024,
        f32_extent in any::<bool>(),
    ) {
        // Extents as they arrive in messages (f32 coordinates) and as f64.
        let round = |v: f64| if f32_extent { v as f32 as f64 } else { v };
        let (x1, y1) = (round(x0 + w), round(y0 + h));
        let (x0, y0) = (round(x0), round(y0));
        prop_assume!(x1 > x0 && y1 > y0);
        let extent = Extent::new(x0, x1, y0, y1).unwrap();
        let grid = Grid::new(extent, GridShape::new(grid_rows, grid_cols).unwrap());
        let (rows, cols) = grid.anchor_cells(anchor_rows, anchor_cols);
        prop_assert_eq!(rows.len(), anchor_rows as usize);
        prop_assert_eq!(cols.len(), anchor_cols as usize);
        for (r, &cell) in rows.iter().enumerate() {
            prop_assert_eq!(cell as u32, exact_cell(r as u32, anchor_rows, grid_rows as u32), "anchor row {}", r);
        }
        for (c, &cell) in cols.iter().enumerate() {
            prop_assert_eq!(cell as u32, exact_cell(c as u32, anchor_cols, grid_cols as u32), "anchor col {}", c);
        }
    }
}
