//! Which cells a box touches, and the cell of its centre: the per-detection geometry of
//! scoring and of the labeling oracle.
//!
//! The rule is exact rotated-rectangle / axis-aligned-cell intersection by the
//! separating-axis theorem in f64 (axes x, y and the box's two axes), with the border rule of
//! [`TOUCH_EPSILON`]. The code is shaped by where the boxes fall: on the paper's 20 × 20 grid
//! over 100 m, a 5 m vehicle spans two or four cells far more often than one, so the common
//! case is a 2 × 2 block of candidate cells, decided without a branch per cell; one-cell boxes
//! skip the test, and larger boxes take the general loop. All three paths compute the same
//! decisions with the same arithmetic (the unit tests compare them with a test of every cell).

use super::rotated::{RotatedBox, TOUCH_EPSILON};
use super::{Grid, RegionId};

/// A box's bounding box (from its corners), its centre, and its axes.
struct Placed {
    ax: (f64, f64),
    ay: (f64, f64),
    c: (f64, f64),
    half: (f64, f64),
    u: [f64; 2],
    v: [f64; 2],
}

impl Grid {
    /// [`super::cells_touched`] into a caller's buffer (cleared first), for hot loops.
    pub fn cells_touched(&self, b: &RotatedBox, out: &mut Vec<RegionId>) {
        self.place(b, out);
    }

    /// The cells `b` touches (into `out`, cleared first, row-major) and the cell of its
    /// centre ([`Grid::cell_of`]; `None` outside the extent), in one call.
    pub fn place(&self, b: &RotatedBox, out: &mut Vec<RegionId>) -> Option<RegionId> {
        out.clear();
        // One sin_cos for the corners and the SAT axes.
        let (u, v) = b.axes();
        let corners = b.corners_on(u, v);
        let (mut ax0, mut ax1, mut ay0, mut ay1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for [x, y] in corners {
            ax0 = ax0.min(x);
            ax1 = ax1.max(x);
            ay0 = ay0.min(y);
            ay1 = ay1.max(y);
        }
        let (cx, cy) = (b.x() as f64, b.y() as f64);
        let e = self.extent().rect();
        // Interiors must overlap by more than the epsilon on x and y (the first two axes).
        let (lo_x, hi_x) = (ax0.max(e.x_min), ax1.min(e.x_max));
        let (lo_y, hi_y) = (ay0.max(e.y_min), ay1.min(e.y_max));
        if hi_x - lo_x <= TOUCH_EPSILON || hi_y - lo_y <= TOUCH_EPSILON {
            return self.cell_of(cx, cy);
        }
        let (c0, c1) = (self.col_of(lo_x), self.col_of(hi_x));
        let (r0, r1) = (self.row_of(lo_y), self.row_of(hi_y));
        // The centre lies between the extreme corners (rounding is monotone), so inside the
        // extent it lies in the cells `c0..=c1`, `r0..=r1`.
        let centre = self.extent().contains(cx, cy).then(|| RegionId {
            row: self.slot_between(cy, r0, r1, |r| self.row_border(r), |y| self.row_of(y)) as u16,
            col: self.slot_between(cx, c0, c1, |c| self.col_border(c), |x| self.col_of(x)) as u16,
        });
        let half = (b.length() as f64 / 2.0, b.width() as f64 / 2.0);
        let inside_extent = ax0 >= e.x_min && ax1 <= e.x_max && ay0 >= e.y_min && ay1 <= e.y_max;
        // A box whose bounding box lies inside one cell overlaps it by its own extent on
        // every axis: a touch, no SAT — unless a side is so thin (at most 2 ε) that the
        // overlap on that box axis is within the epsilon, which the SAT below decides.
        let thick = half.0.min(half.1) > TOUCH_EPSILON;
        if c0 == c1 && r0 == r1 && inside_extent && thick {
            out.push(RegionId { row: r0 as u16, col: c0 as u16 });
            return centre;
        }
        let p = Placed { ax: (ax0, ax1), ay: (ay0, ay1), c: (cx, cy), half, u, v };
        if c1 - c0 <= 1 && r1 - r0 <= 1 {
            self.block(&p, (r0, r1), (c0, c1), out);
        } else {
            self.general(&p, (r0, r1), (c0, c1), out);
        }
        centre
    }

    /// The slot holding `v`, known to lie in `lo..=hi`: no search when that is one or two.
    fn slot_between(
        &self,
        v: f64,
        lo: u32,
        hi: u32,
        border: impl Fn(u32) -> f64,
        search: impl Fn(f64) -> u32,
    ) -> u32 {
        if hi - lo <= 1 { lo + ((hi > lo) & (v >= border(lo + 1))) as u32 } else { search(v) }
    }

    /// The candidates `r0..=r1 × c0..=c1` within the 2 × 2 block at `(r0, c0)`: every test
    /// computed, the hits kept in row-major order, no branch per cell.
    fn block(&self, p: &Placed, (r0, r1): (u32, u32), (c0, c1): (u32, u32), out: &mut Vec<RegionId>) {
        let rows =
            [0, 1].map(|k| Band::new(self.row_border(r0 + k), self.row_border(r0 + k + 1), p.ay, p.c.1));
        let cols =
            [0, 1].map(|k| Band::new(self.col_border(c0 + k), self.col_border(c0 + k + 1), p.ax, p.c.0));
        let mut hits = [RegionId { row: 0, col: 0 }; 4];
        let mut n = 0;
        for (i, row) in rows.iter().enumerate() {
            let y = p.row_terms(row);
            for (j, col) in cols.iter().enumerate() {
                let candidate = (r0 + i as u32 <= r1) & (c0 + j as u32 <= c1);
                let hit = candidate & row.on_bbox & col.on_bbox & p.on_box_axes(y, col);
                hits[n] = RegionId { row: (r0 + i as u32) as u16, col: (c0 + j as u32) as u16 };
                n += hit as usize;
            }
        }
        out.extend_from_slice(&hits[..n]);
    }

    /// Every candidate cell of a box spanning more than two rows or columns.
    fn general(&self, p: &Placed, (r0, r1): (u32, u32), (c0, c1): (u32, u32), out: &mut Vec<RegionId>) {
        for row in r0..=r1 {
            let band = Band::new(self.row_border(row), self.row_border(row + 1), p.ay, p.c.1);
            if !band.on_bbox {
                continue;
            }
            let y = p.row_terms(&band);
            for col in c0..=c1 {
                let col_band = Band::new(self.col_border(col), self.col_border(col + 1), p.ax, p.c.0);
                if col_band.on_bbox && p.on_box_axes(y, &col_band) {
                    out.push(RegionId { row: row as u16, col: col as u16 });
                }
            }
        }
    }
}

impl Placed {
    /// A row band's y terms on the box's two axes (computed once per row).
    fn row_terms(&self, row: &Band) -> [(f64, f64); 2] {
        [row.terms(self.u[1]), row.terms(self.v[1])]
    }

    /// Whether the cell of a row (its [`Self::row_terms`]) and a column band overlaps the box
    /// on both of the box's axes — the SAT's last two axes (x and y are `Band::on_bbox`).
    fn on_box_axes(&self, y: [(f64, f64); 2], col: &Band) -> bool {
        overlaps(col.terms(self.u[0]), y[0], self.half.0) & overlaps(col.terms(self.v[0]), y[1], self.half.1)
    }
}

/// One row (or column) of cells, `[lo, hi]` on its axis, seen from a box.
///
/// A cell corner projects on a box axis as `(x − cx)·a₀ + (y − cy)·a₁`; the corners are every
/// pairing of the cell's two x with its two y, and rounded addition is monotone, so the
/// projection's extremes are the sums of the x and y terms' extremes — bit for bit what
/// projecting all four corners gives — with each band's terms computed once.
struct Band {
    /// Offsets of the band's borders from the box centre.
    d: (f64, f64),
    /// Whether the band overlaps the box's bounding box by more than the epsilon.
    on_bbox: bool,
}

impl Band {
    fn new(lo: f64, hi: f64, bbox: (f64, f64), centre: f64) -> Self {
        Self { d: (lo - centre, hi - centre), on_bbox: hi.min(bbox.1) - lo.max(bbox.0) > TOUCH_EPSILON }
    }

    /// The smaller and the larger of the two borders' terms on an axis component `k`.
    fn terms(&self, k: f64) -> (f64, f64) {
        let (p, q) = (self.d.0 * k, self.d.1 * k);
        (p.min(q), p.max(q))
    }
}

/// Whether a cell whose projection on an axis is `x + y` (its x and y terms' extremes, see
/// [`Band`]) overlaps the box's projection `[-half, half]` by more than the epsilon.
fn overlaps(x: (f64, f64), y: (f64, f64), half: f64) -> bool {
    (x.1 + y.1).min(half) - (x.0 + y.0).max(-half) > TOUCH_EPSILON
}
