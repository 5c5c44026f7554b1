//! Rotated actor boxes and the exact box/cell intersection behind both the region scores and
//! the labeling oracle ("every actor whose box has **any part** inside the region").

use serde::{Deserialize, Serialize};

use super::{Grid, RegionId};
use crate::{Domain, ErrorDomain};

/// How far (m) a box must reach into a cell's interior, along every separating axis, to touch
/// it. Contact of zero area — a box edge lying exactly on a cell border — is not a touch; the
/// epsilon (one micrometre) makes that rule robust to the rounding of `sin`/`cos`.
pub const TOUCH_EPSILON: f64 = 1e-6;

/// An actor's oriented bounding box in the ego frame: centre `(x, y)` in metres, `length`
/// along the heading, `width` across it, `heading` in radians counter-clockwise from `+x`.
///
/// Constructed only through [`RotatedBox::new`], so every box in the system is finite with
/// positive size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawBox", into = "RawBox")]
pub struct RotatedBox {
    x: f32,
    y: f32,
    length: f32,
    width: f32,
    heading: f32,
}

/// The unvalidated fields of a [`RotatedBox`], as read from a file or message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBox {
    /// Centre x (m).
    pub x: f32,
    /// Centre y (m).
    pub y: f32,
    /// Length along the heading (m).
    pub length: f32,
    /// Width across the heading (m).
    pub width: f32,
    /// Heading (rad, CCW from +x).
    pub heading: f32,
}

/// Why a box was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoxError {
    /// A field is NaN or infinite.
    #[error("box {field} = {value} is not finite")]
    NotFinite {
        /// The field (`x`, `y`, `length`, `width`, `heading`).
        field: &'static str,
        /// Its value.
        value: f32,
    },
    /// Length or width is zero or negative.
    #[error("box {field} = {value} must be positive")]
    NotPositive {
        /// `length` or `width`.
        field: &'static str,
        /// Its value.
        value: f32,
    },
}

impl ErrorDomain for BoxError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

impl TryFrom<RawBox> for RotatedBox {
    type Error = BoxError;
    fn try_from(r: RawBox) -> Result<Self, BoxError> {
        RotatedBox::new(r.x, r.y, r.length, r.width, r.heading)
    }
}

impl From<RotatedBox> for RawBox {
    fn from(b: RotatedBox) -> Self {
        RawBox { x: b.x, y: b.y, length: b.length, width: b.width, heading: b.heading }
    }
}

impl RotatedBox {
    /// A validated box.
    #[inline]
    pub fn new(x: f32, y: f32, length: f32, width: f32, heading: f32) -> Result<Self, BoxError> {
        let fields = [("x", x), ("y", y), ("length", length), ("width", width), ("heading", heading)];
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(BoxError::NotFinite { field, value });
            }
        }
        for (field, value) in [("length", length), ("width", width)] {
            if value <= 0.0 {
                return Err(BoxError::NotPositive { field, value });
            }
        }
        Ok(Self { x, y, length, width, heading })
    }

    /// Centre x (m).
    pub fn x(&self) -> f32 {
        self.x
    }
    /// Centre y (m).
    pub fn y(&self) -> f32 {
        self.y
    }
    /// Length along the heading (m).
    pub fn length(&self) -> f32 {
        self.length
    }
    /// Width across the heading (m).
    pub fn width(&self) -> f32 {
        self.width
    }
    /// Heading (rad, CCW from +x).
    pub fn heading(&self) -> f32 {
        self.heading
    }

    /// Unit vectors along the length (`u`) and the width (`v`), in f64.
    pub(super) fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let (s, c) = (self.heading as f64).sin_cos();
        ([c, s], [-s, c])
    }

    /// The four corners, counter-clockwise, in f64.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (u, v) = self.axes();
        self.corners_on(u, v)
    }

    /// The corners from axes already computed by [`Self::axes`].
    pub(super) fn corners_on(&self, u: [f64; 2], v: [f64; 2]) -> [[f64; 2]; 4] {
        let (hl, hw) = (self.length as f64 / 2.0, self.width as f64 / 2.0);
        let (cx, cy) = (self.x as f64, self.y as f64);
        let at = |a: f64, b: f64| [cx + a * u[0] + b * v[0], cy + a * u[1] + b * v[1]];
        [at(hl, hw), at(-hl, hw), at(-hl, -hw), at(hl, -hw)]
    }

    /// Whether the point lies inside the closed box.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let (u, v) = self.axes();
        let (dx, dy) = (x - self.x as f64, y - self.y as f64);
        (dx * u[0] + dy * u[1]).abs() <= self.length as f64 / 2.0
            && (dx * v[0] + dy * v[1]).abs() <= self.width as f64 / 2.0
    }
}

/// Every region of `grid` that any part of `b` overlaps, in row-major order.
///
/// Exact rotated-rectangle / axis-aligned-cell intersection by the separating-axis theorem
/// (the four candidate axes are x, y and the box's two axes), computed in f64. Parts of the
/// box outside the extent are ignored: a box straddling the extent's edge touches only cells
/// inside it, a box wholly outside touches none. Border rule: [`TOUCH_EPSILON`].
pub fn cells_touched(b: &RotatedBox, grid: &Grid) -> Vec<RegionId> {
    let mut out = Vec::new();
    grid.cells_touched(b, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Extent, GridShape};

    fn paper_grid() -> Grid {
        Grid::new(Extent::default(), GridShape::PAPER)
    }

    fn ids(v: &[(u16, u16)]) -> Vec<RegionId> {
        v.iter().map(|&(row, col)| RegionId { row, col }).collect()
    }

    #[test]
    fn box_validation_names_the_field() {
        assert!(matches!(
            RotatedBox::new(0.0, f32::NAN, 1.0, 1.0, 0.0),
            Err(BoxError::NotFinite { field: "y", .. })
        ));
        assert!(matches!(
            RotatedBox::new(0.0, 0.0, 0.0, 1.0, 0.0),
            Err(BoxError::NotPositive { field: "length", .. })
        ));
        assert!(matches!(
            RotatedBox::new(0.0, 0.0, 1.0, -1.0, 0.0),
            Err(BoxError::NotPositive { field: "width", .. })
        ));
        assert!(matches!(
            RotatedBox::new(0.0, 0.0, 1.0, 1.0, f32::INFINITY),
            Err(BoxError::NotFinite { field: "heading", .. })
        ));
    }

    #[test]
    fn a_box_inside_one_cell_touches_only_it() {
        let b = RotatedBox::new(2.5, 2.5, 4.0, 2.0, 0.7).unwrap();
        assert_eq!(cells_touched(&b, &paper_grid()), ids(&[(10, 10)]));
    }

    /// A box 1 µm wide inside one cell overlaps it by 1 µm across: within the epsilon, so
    /// by the rule it touches nothing — the one-cell shortcut used to say it touched the
    /// cell, while the same box straddling a border touched nothing.
    #[test]
    fn issue_5_a_box_thinner_than_the_epsilon_touches_no_cell() {
        let g = paper_grid();
        for (x, heading) in [(2.5, 0.0), (2.5, 0.3), (5.0, 0.0)] {
            let b = RotatedBox::new(x, 2.5, 3.0, 1e-6, heading).unwrap();
            assert_eq!(cells_touched(&b, &g), sat_only(&b, &g), "{b:?}");
            assert!(cells_touched(&b, &g).is_empty(), "{b:?}");
        }
        let b = RotatedBox::new(2.5, 2.5, 3.0, 3e-6, 0.0).unwrap();
        assert_eq!(cells_touched(&b, &g), ids(&[(10, 10)]), "3 µm across is more than the epsilon");
    }

    #[test]
    fn an_edge_exactly_on_a_border_does_not_touch_the_neighbour() {
        // Axis-aligned box [0, 5] × [0, 2]: its right edge lies on the border x = 5.
        let b = RotatedBox::new(2.5, 1.0, 5.0, 2.0, 0.0).unwrap();
        assert_eq!(cells_touched(&b, &paper_grid()), ids(&[(10, 10)]));
        // Rotated by a quarter turn (sin/cos rounding), the same holds.
        let b = RotatedBox::new(1.0, 2.5, 5.0, 2.0, std::f32::consts::FRAC_PI_2).unwrap();
        assert_eq!(cells_touched(&b, &paper_grid()), ids(&[(10, 10)]));
        // One millimetre across the border touches the neighbour.
        let b = RotatedBox::new(2.501, 1.0, 5.0, 2.0, 0.0).unwrap();
        assert_eq!(cells_touched(&b, &paper_grid()), ids(&[(10, 10), (10, 11)]));
    }

    #[test]
    fn a_diamond_near_a_corner_misses_the_diagonal_cell() {
        // A square rotated 45° whose tip sits just short of a cell's corner region: its
        // bounding box overlaps cell (11, 11), the box itself does not.
        let b = RotatedBox::new(3.0, 3.0, 2.0, 2.0, std::f32::consts::FRAC_PI_4).unwrap();
        // Tips at 3 ± 1.414: reaches x ≈ 4.414 < 5, so only cell (10, 10).
        assert_eq!(cells_touched(&b, &paper_grid()), ids(&[(10, 10)]));
        let b = RotatedBox::new(4.2, 4.2, 2.0, 2.0, std::f32::consts::FRAC_PI_4).unwrap();
        // Right and top tips cross into (10, 11) and (11, 10); the corner (11, 11) is
        // reached only if 4.2 + 4.2 + 1.414 > 10, which it is not.
        assert_eq!(cells_touched(&b, &paper_grid()), ids(&[(10, 10), (10, 11), (11, 10)]));
    }

    #[test]
    fn boxes_outside_the_extent_touch_only_inner_cells() {
        let g = paper_grid();
        let b = RotatedBox::new(51.0, 0.5, 4.0, 1.0, 0.0).unwrap(); // x in [49, 53]
        assert_eq!(cells_touched(&b, &g), ids(&[(10, 19)]));
        let b = RotatedBox::new(60.0, 0.0, 4.0, 1.0, 0.3).unwrap();
        assert!(cells_touched(&b, &g).is_empty());
        let b = RotatedBox::new(52.0, 0.0, 4.0, 1.0, 0.0).unwrap(); // edge exactly on x_max
        assert!(cells_touched(&b, &g).is_empty());
    }

    #[test]
    fn the_whole_scene_grid_holds_every_box_inside_the_extent() {
        let g = Grid::new(Extent::default(), GridShape::WHOLE_SCENE);
        let b = RotatedBox::new(-49.0, 49.0, 4.5, 1.9, 2.0).unwrap();
        assert_eq!(cells_touched(&b, &g), ids(&[(0, 0)]));
    }

    #[test]
    fn contains_matches_the_corners() {
        let b = RotatedBox::new(1.0, -2.0, 4.0, 2.0, 0.4).unwrap();
        for [x, y] in b.corners() {
            let (cx, cy) = (1.0 + (x - 1.0) * 0.999, -2.0 + (y + 2.0) * 0.999);
            assert!(b.contains(cx, cy));
            let (ox, oy) = (1.0 + (x - 1.0) * 1.001, -2.0 + (y + 2.0) * 1.001);
            assert!(!b.contains(ox, oy));
        }
    }

    /// Whether the cell's projection on `axis` (relative to the box centre) overlaps the box's
    /// projection `[-half, half]` by more than the epsilon.
    fn overlaps_on(cell: &[[f64; 2]; 4], axis: [f64; 2], cx: f64, cy: f64, half: f64) -> bool {
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for [x, y] in cell {
            let p = (x - cx) * axis[0] + (y - cy) * axis[1];
            lo = lo.min(p);
            hi = hi.max(p);
        }
        hi.min(half) - lo.max(-half) > TOUCH_EPSILON
    }

    /// Every cell of the grid through the separating-axis test, no pruning and no shortcut:
    /// the second method `cells_touched` (bounding-box candidates, the one-cell shortcut) is
    /// checked against.
    fn sat_only(b: &RotatedBox, g: &Grid) -> Vec<RegionId> {
        let (u, v) = b.axes();
        let (cx, cy) = (b.x() as f64, b.y() as f64);
        let (hl, hw) = (b.length() as f64 / 2.0, b.width() as f64 / 2.0);
        let corners = b.corners();
        let span = |k: usize| {
            let lo = corners.iter().map(|c| c[k]).fold(f64::MAX, f64::min);
            (lo, corners.iter().map(|c| c[k]).fold(f64::MIN, f64::max))
        };
        let ((ax0, ax1), (ay0, ay1)) = (span(0), span(1));
        let mut out = Vec::new();
        for row in 0..g.shape().rows() as u32 {
            for col in 0..g.shape().cols() as u32 {
                let (x0, x1) = (g.col_border(col), g.col_border(col + 1));
                let (y0, y1) = (g.row_border(row), g.row_border(row + 1));
                let cell = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]];
                let on_x = x1.min(ax1) - x0.max(ax0) > TOUCH_EPSILON;
                let on_y = y1.min(ay1) - y0.max(ay0) > TOUCH_EPSILON;
                if on_x && on_y && overlaps_on(&cell, u, cx, cy, hl) && overlaps_on(&cell, v, cx, cy, hw) {
                    out.push(RegionId { row: row as u16, col: col as u16 });
                }
            }
        }
        out
    }

    #[test]
    fn random_boxes_touch_what_the_separating_axis_test_over_every_cell_finds() {
        let g = paper_grid();
        let (mut state, mut strips) = (0x2545_f491_4f6c_dd1d_u64, 0);
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..20_000 {
            let (x, y) = (-48.0 + 96.0 * next(), -48.0 + 96.0 * next());
            let (mut length, mut width) = (0.3 + 6.0 * next(), 0.2 + 2.5 * next());
            // One box in ten has a side within a few epsilons (the shortcut's edge).
            match (next() * 20.0) as u32 {
                0 => length = 1e-9 + 4e-6 * next(),
                1 => width = 1e-9 + 4e-6 * next(),
                _ => {}
            }
            let heading = std::f64::consts::TAU * next();
            let b = RotatedBox::new(x as f32, y as f32, length as f32, width as f32, heading as f32).unwrap();
            let got = cells_touched(&b, &g);
            let rows: std::collections::BTreeSet<u16> = got.iter().map(|c| c.row).collect();
            let cols: std::collections::BTreeSet<u16> = got.iter().map(|c| c.col).collect();
            strips += (got.len() > 1 && (rows.len() == 1 || cols.len() == 1)) as usize;
            assert_eq!(got, sat_only(&b, &g), "{b:?}");
            let mut placed = Vec::new();
            let centre = g.place(&b, &mut placed);
            assert_eq!((placed, centre), (got, g.cell_of(b.x() as f64, b.y() as f64)), "{b:?}");
        }
        assert!(strips > 1_000, "the walk covers boxes straddling borders: {strips} in a strip of cells");
    }
}
