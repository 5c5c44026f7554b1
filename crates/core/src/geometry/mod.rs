//! Scene geometry: the BEV extent, the H×W region grid, rotated actor boxes.
//!
//! # Frame and conventions
//!
//! Everything is in the ego (SDV) frame, in metres: `x` forward, `y` left, heading in radians
//! counter-clockwise from `+x`. The extent is an axis-aligned rectangle in that frame.
//!
//! The grid has `rows` cells along `y` and `cols` cells along `x` (the paper's H×W; H = W = 1
//! is the whole scene). Region `(row, col)` covers
//! `[x_min + col·dx, x_min + (col+1)·dx) × [y_min + row·dy, y_min + (row+1)·dy)`; its bounds are
//! computed by [`Grid::bounds`] in `f64` and every other function is consistent with them.
//!
//! # Borders
//!
//! * A **point** exactly on a border between two cells belongs to the cell with the larger
//!   index (cells are half-open), except on the extent's far edges (`x_max`, `y_max`), which
//!   belong to the last cell so that the closed extent is covered. Points outside the closed
//!   extent, and NaN, have no cell ([`Grid::cell_of`] returns `None`).
//! * A **box** touches a cell when their interiors overlap by more than [`TOUCH_EPSILON`]
//!   along every separating axis; a box whose edge lies exactly on a cell border (contact of
//!   zero area) does not touch the cell on the other side. See [`cells_touched`].

mod rotated;
mod touch;

pub use rotated::{BoxError, RotatedBox, TOUCH_EPSILON, cells_touched};

use serde::{Deserialize, Serialize};
use std::{fmt, str::FromStr};

use crate::{Domain, ErrorDomain};

/// An axis-aligned rectangle in metres (ego frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    /// Smallest x (m).
    pub x_min: f64,
    /// Largest x (m).
    pub x_max: f64,
    /// Smallest y (m).
    pub y_min: f64,
    /// Largest y (m).
    pub y_max: f64,
}

/// The bird's-eye-view area a scene covers, validated: finite, with positive width and height.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Rect", into = "Rect")]
pub struct Extent(Rect);

/// Why an extent was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExtentError {
    /// A bound is NaN or infinite.
    #[error("extent bound {name} = {value} is not finite")]
    NotFinite {
        /// Which bound (`x_min`, `x_max`, `y_min`, `y_max`).
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// `max <= min` on an axis.
    #[error("extent is empty along {axis}: min {min} >= max {max}")]
    Empty {
        /// `"x"` or `"y"`.
        axis: &'static str,
        /// The minimum given.
        min: f64,
        /// The maximum given.
        max: f64,
    },
}

impl ErrorDomain for ExtentError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

impl Extent {
    /// The paper's and the simulator's default: 100 m × 100 m centred on the SDV.
    pub const DEFAULT_HALF_SIZE_M: f64 = 50.0;

    /// A validated extent.
    pub fn new(x_min: f64, x_max: f64, y_min: f64, y_max: f64) -> Result<Self, ExtentError> {
        for (name, value) in [("x_min", x_min), ("x_max", x_max), ("y_min", y_min), ("y_max", y_max)] {
            if !value.is_finite() {
                return Err(ExtentError::NotFinite { name, value });
            }
        }
        if x_max <= x_min {
            return Err(ExtentError::Empty { axis: "x", min: x_min, max: x_max });
        }
        if y_max <= y_min {
            return Err(ExtentError::Empty { axis: "y", min: y_min, max: y_max });
        }
        Ok(Self(Rect { x_min, x_max, y_min, y_max }))
    }

    /// A square extent `[-half, half]²` centred on the SDV.
    pub fn centred(half: f64) -> Result<Self, ExtentError> {
        Self::new(-half, half, -half, half)
    }

    /// The bounds.
    pub fn rect(&self) -> Rect {
        self.0
    }

    /// Width along x (m).
    pub fn width(&self) -> f64 {
        self.0.x_max - self.0.x_min
    }

    /// Height along y (m).
    pub fn height(&self) -> f64 {
        self.0.y_max - self.0.y_min
    }

    /// Whether the point lies in the closed extent.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.0.x_min && x <= self.0.x_max && y >= self.0.y_min && y <= self.0.y_max
    }
}

impl Default for Extent {
    fn default() -> Self {
        Self(Rect { x_min: -50.0, x_max: 50.0, y_min: -50.0, y_max: 50.0 })
    }
}

impl TryFrom<Rect> for Extent {
    type Error = ExtentError;
    fn try_from(r: Rect) -> Result<Self, Self::Error> {
        Self::new(r.x_min, r.x_max, r.y_min, r.y_max)
    }
}

impl From<Extent> for Rect {
    fn from(e: Extent) -> Self {
        e.0
    }
}

/// A region of the grid: `row` along y, `col` along x.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct RegionId {
    /// Row index, `0..rows`, counted from `y_min`.
    pub row: u16,
    /// Column index, `0..cols`, counted from `x_min`.
    pub col: u16,
}

impl fmt::Display for RegionId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "region ({}, {})", self.row, self.col)
    }
}

/// The grid's shape, H×W (`rows` × `cols`), written `"20x20"` on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct GridShape {
    rows: u16,
    cols: u16,
}

/// Why a grid was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GridError {
    /// Rows or columns outside `1..=MAX_SIDE`.
    #[error("grid {rows}x{cols} is out of range: rows and cols must be in 1..={max}", max = GridShape::MAX_SIDE)]
    OutOfRange {
        /// Rows requested.
        rows: u64,
        /// Columns requested.
        cols: u64,
    },
    /// The text is not of the form `HxW`.
    #[error("grid {text:?} is not of the form HxW (for example 20x20)")]
    Syntax {
        /// The text given.
        text: String,
    },
    /// A region index or id outside the grid.
    #[error("{what} is outside the {rows}x{cols} grid")]
    OutsideGrid {
        /// The index or id, rendered.
        what: String,
        /// Grid rows.
        rows: u16,
        /// Grid columns.
        cols: u16,
    },
}

impl ErrorDomain for GridError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

impl GridShape {
    /// The largest number of rows or columns (so that region indices fit in `u32` and a
    /// scene's regions stay a reasonable table).
    pub const MAX_SIDE: u16 = 1024;
    /// The paper's grid: 20 × 20 = 400 regions.
    pub const PAPER: GridShape = GridShape { rows: 20, cols: 20 };
    /// A single region: whole-scene (coarse) selection.
    pub const WHOLE_SCENE: GridShape = GridShape { rows: 1, cols: 1 };

    /// A validated shape.
    pub fn new(rows: u64, cols: u64) -> Result<Self, GridError> {
        let max = Self::MAX_SIDE as u64;
        if rows == 0 || cols == 0 || rows > max || cols > max {
            return Err(GridError::OutOfRange { rows, cols });
        }
        Ok(Self { rows: rows as u16, cols: cols as u16 })
    }

    /// H: cells along y.
    pub fn rows(&self) -> u16 {
        self.rows
    }

    /// W: cells along x.
    pub fn cols(&self) -> u16 {
        self.cols
    }

    /// H·W.
    pub fn len(&self) -> usize {
        self.rows as usize * self.cols as usize
    }

    /// Never true (a shape has at least one cell); present for API symmetry with `len`.
    pub fn is_empty(&self) -> bool {
        false
    }
}

impl Default for GridShape {
    fn default() -> Self {
        Self::PAPER
    }
}

impl fmt::Display for GridShape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}", self.rows, self.cols)
    }
}

impl FromStr for GridShape {
    type Err = GridError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let syntax = || GridError::Syntax { text: s.to_owned() };
        let (h, w) = s.trim().split_once(['x', 'X', '×']).ok_or_else(syntax)?;
        let rows: u64 = h.trim().parse().map_err(|_| syntax())?;
        let cols: u64 = w.trim().parse().map_err(|_| syntax())?;
        Self::new(rows, cols)
    }
}

impl TryFrom<String> for GridShape {
    type Error = GridError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<GridShape> for String {
    fn from(g: GridShape) -> Self {
        g.to_string()
    }
}

/// The H×W grid of labelable regions over a scene's extent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "GridParts", into = "GridParts")]
pub struct Grid {
    extent: Extent,
    shape: GridShape,
    /// Cell width and height, computed once (every border is `min + i · size`).
    cell_w: f64,
    cell_h: f64,
    /// Their reciprocals, for the first guess of a point's slot (a multiply, not a divide;
    /// the guess is corrected against the exact borders either way).
    inv_w: f64,
    inv_h: f64,
}

/// What a [`Grid`] is serialised as (its cell sizes are derived).
#[derive(Serialize, Deserialize)]
struct GridParts {
    extent: Extent,
    shape: GridShape,
}

impl From<GridParts> for Grid {
    fn from(p: GridParts) -> Self {
        Grid::new(p.extent, p.shape)
    }
}

impl From<Grid> for GridParts {
    fn from(g: Grid) -> Self {
        GridParts { extent: g.extent, shape: g.shape }
    }
}

impl Grid {
    /// A grid of `shape` over `extent`.
    pub fn new(extent: Extent, shape: GridShape) -> Self {
        let cell_w = extent.width() / shape.cols as f64;
        let cell_h = extent.height() / shape.rows as f64;
        Self { extent, shape, cell_w, cell_h, inv_w: 1.0 / cell_w, inv_h: 1.0 / cell_h }
    }

    /// The extent covered.
    pub fn extent(&self) -> Extent {
        self.extent
    }

    /// The shape.
    pub fn shape(&self) -> GridShape {
        self.shape
    }

    /// Number of regions, H·W.
    pub fn len(&self) -> usize {
        self.shape.len()
    }

    /// Never true; see [`GridShape::is_empty`].
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Row-major index of a region: `row · cols + col`.
    pub fn index(&self, r: RegionId) -> Result<u32, GridError> {
        if r.row >= self.shape.rows || r.col >= self.shape.cols {
            return Err(self.outside(r.to_string()));
        }
        Ok(r.row as u32 * self.shape.cols as u32 + r.col as u32)
    }

    /// The region with this row-major index.
    pub fn region(&self, index: u32) -> Result<RegionId, GridError> {
        if index as usize >= self.len() {
            return Err(self.outside(format!("region index {index}")));
        }
        let cols = self.shape.cols as u32;
        Ok(RegionId { row: (index / cols) as u16, col: (index % cols) as u16 })
    }

    /// Every region in row-major order.
    pub fn regions(&self) -> impl Iterator<Item = RegionId> + '_ {
        let cols = self.shape.cols;
        (0..self.shape.rows).flat_map(move |row| (0..cols).map(move |col| RegionId { row, col }))
    }

    fn outside(&self, what: String) -> GridError {
        GridError::OutsideGrid { what, rows: self.shape.rows, cols: self.shape.cols }
    }

    /// x coordinate of the left border of column `col` (`col == cols` gives `x_max`).
    pub(crate) fn col_border(&self, col: u32) -> f64 {
        let e = self.extent.rect();
        if col >= self.shape.cols as u32 {
            return e.x_max;
        }
        e.x_min + col as f64 * self.cell_w
    }

    /// y coordinate of the lower border of row `row` (`row == rows` gives `y_max`).
    pub(crate) fn row_border(&self, row: u32) -> f64 {
        let e = self.extent.rect();
        if row >= self.shape.rows as u32 {
            return e.y_max;
        }
        e.y_min + row as f64 * self.cell_h
    }

    /// The bounds of a region in metres. Out-of-grid ids are an error.
    pub fn bounds(&self, r: RegionId) -> Result<Rect, GridError> {
        self.index(r)?;
        Ok(Rect {
            x_min: self.col_border(r.col as u32),
            x_max: self.col_border(r.col as u32 + 1),
            y_min: self.row_border(r.row as u32),
            y_max: self.row_border(r.row as u32 + 1),
        })
    }

    /// The column containing `x` under the half-open rule, for `x` inside `[x_min, x_max]`.
    pub(crate) fn col_of(&self, x: f64) -> u32 {
        slot_of(x, self.extent.rect().x_min, self.inv_w, self.shape.cols as u32, |c| self.col_border(c))
    }

    /// The row containing `y` under the half-open rule, for `y` inside `[y_min, y_max]`.
    pub(crate) fn row_of(&self, y: f64) -> u32 {
        slot_of(y, self.extent.rect().y_min, self.inv_h, self.shape.rows as u32, |r| self.row_border(r))
    }

    /// The region containing a point (for example a detection's centre), or `None` outside
    /// the closed extent or for NaN. Borders: see the [module docs](self).
    pub fn cell_of(&self, x: f64, y: f64) -> Option<RegionId> {
        if !self.extent.contains(x, y) {
            return None;
        }
        Some(RegionId { row: self.row_of(y) as u16, col: self.col_of(x) as u16 })
    }

    /// For an anchor map of `anchor_rows × anchor_cols` anchors evenly covering the extent,
    /// the grid row of every anchor row and the grid column of every anchor column, by the
    /// anchor's centre (anchor `(r, c)` is centred at
    /// `(x_min + (c + ½)·W/anchor_cols, y_min + (r + ½)·H/anchor_rows)`), decided exactly by
    /// [`anchor_cell`] — never by rounding the centre's coordinate in metres.
    ///
    /// This is all the aggregator needs to sum anchor entropies per region without any
    /// per-anchor geometry.
    pub fn anchor_cells(&self, anchor_rows: u32, anchor_cols: u32) -> (Vec<u16>, Vec<u16>) {
        let (grid_rows, grid_cols) = (self.shape.rows as u32, self.shape.cols as u32);
        let rows = (0..anchor_rows).map(|r| anchor_cell(r, anchor_rows, grid_rows) as u16);
        let cols = (0..anchor_cols).map(|c| anchor_cell(c, anchor_cols, grid_cols) as u16);
        (rows.collect(), cols.collect())
    }
}

/// The grid cell (row or column, of `cells` along the axis) holding the centre of anchor
/// `anchor` of `anchors` along the same axis: `⌊(2·anchor + 1)·cells / (2·anchors)⌋`.
///
/// The centre of anchor `a` lies at the fraction `(2a + 1) / (2·anchors)` of the extent and the
/// borders of the cells at the fractions `k / cells`, so this integer rule is exact whatever
/// the extent's coordinates: a centre exactly on a border belongs to the higher cell (the
/// [border rule](self)), which rounding the centre in metres does not guarantee (an extent
/// from -74.09874725341797 to -26.3153133392334 with 30 anchor rows on 20 grid rows put anchor
/// row 13, exactly on the border of rows 8 and 9, in row 8). Every anchor → region mapping
/// (the scorer, its reference, the manifest's anchor masks) uses this rule.
///
/// `anchor < anchors` and `cells ≥ 1` give a cell `< cells`; out-of-range inputs are clamped
/// to the last cell (and `anchors == 0` gives 0).
pub fn anchor_cell(anchor: u32, anchors: u32, cells: u32) -> u32 {
    if anchors == 0 || cells == 0 {
        return 0;
    }
    let num = (2 * anchor as u64 + 1) * cells as u64;
    ((num / (2 * anchors as u64)) as u32).min(cells - 1)
}

/// Index of the half-open slot of `n` equal slots (of size `1 / inv_size`) from `lo` that
/// holds `v`, made exactly consistent with `border` (the arithmetic estimate can be off by
/// one ulp).
fn slot_of(v: f64, lo: f64, inv_size: f64, n: u32, border: impl Fn(u32) -> f64) -> u32 {
    // A first guess (`as` truncates toward zero and saturates: negative and NaN give 0, so
    // this is `floor` and a clamp, without a libm call on baseline x86-64), then corrected
    // against the exact borders.
    let mut i = (((v - lo) * inv_size) as u32).min(n - 1);
    while i > 0 && v < border(i) {
        i -= 1;
    }
    while i + 1 < n && v >= border(i + 1) {
        i += 1;
    }
    i
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(rows: u64, cols: u64) -> Grid {
        Grid::new(Extent::default(), GridShape::new(rows, cols).unwrap())
    }

    #[test]
    fn extent_rejects_nan_inf_and_empty() {
        assert!(matches!(
            Extent::new(f64::NAN, 1.0, 0.0, 1.0),
            Err(ExtentError::NotFinite { name: "x_min", .. })
        ));
        assert!(matches!(
            Extent::new(0.0, 1.0, 0.0, f64::INFINITY),
            Err(ExtentError::NotFinite { name: "y_max", .. })
        ));
        assert!(matches!(Extent::new(1.0, 1.0, 0.0, 1.0), Err(ExtentError::Empty { axis: "x", .. })));
        assert!(matches!(Extent::new(0.0, 1.0, 2.0, 1.0), Err(ExtentError::Empty { axis: "y", .. })));
    }

    #[test]
    fn grid_shape_parses_and_rejects() {
        assert_eq!("20x20".parse::<GridShape>().unwrap(), GridShape::PAPER);
        assert_eq!(" 4 x 8 ".parse::<GridShape>().unwrap(), GridShape::new(4, 8).unwrap());
        assert!(matches!("20".parse::<GridShape>(), Err(GridError::Syntax { .. })));
        assert!(matches!("0x5".parse::<GridShape>(), Err(GridError::OutOfRange { .. })));
        assert!(matches!("5x2000".parse::<GridShape>(), Err(GridError::OutOfRange { .. })));
        assert!(matches!("-1x5".parse::<GridShape>(), Err(GridError::Syntax { .. })));
    }

    #[test]
    fn bounds_tile_the_extent_exactly() {
        let g = grid(20, 20);
        let b = g.bounds(RegionId { row: 0, col: 0 }).unwrap();
        assert_eq!((b.x_min, b.x_max, b.y_min, b.y_max), (-50.0, -45.0, -50.0, -45.0));
        let b = g.bounds(RegionId { row: 19, col: 19 }).unwrap();
        assert_eq!((b.x_max, b.y_max), (50.0, 50.0));
        // Neighbours share borders bit for bit.
        for r in g.regions() {
            let b = g.bounds(r).unwrap();
            if r.col + 1 < 20 {
                let n = g.bounds(RegionId { row: r.row, col: r.col + 1 }).unwrap();
                assert_eq!(b.x_max, n.x_min);
            }
        }
        assert!(g.bounds(RegionId { row: 20, col: 0 }).is_err());
    }

    #[test]
    fn a_grid_serialises_as_extent_and_shape_and_comes_back_whole() {
        let g = Grid::new(Extent::new(-10.0, 30.0, 0.0, 7.0).unwrap(), GridShape::new(7, 3).unwrap());
        let json = serde_json::to_value(g).unwrap();
        assert_eq!(json.as_object().unwrap().keys().collect::<Vec<_>>(), ["extent", "shape"]);
        let back: Grid = serde_json::from_value(json).unwrap();
        assert_eq!(back, g, "the derived cell sizes are recomputed");
        assert_eq!(back.bounds(RegionId { row: 6, col: 2 }).unwrap().x_max, 30.0);
    }

    #[test]
    fn cell_of_borders_are_half_open_and_far_edges_closed() {
        let g = grid(20, 20);
        // Exactly on the border between col 0 and col 1: belongs to col 1.
        assert_eq!(g.cell_of(-45.0, 0.0).unwrap().col, 1);
        assert_eq!(g.cell_of(-45.000001, 0.0).unwrap().col, 0);
        // Far edges are closed.
        assert_eq!(g.cell_of(50.0, 50.0).unwrap(), RegionId { row: 19, col: 19 });
        assert_eq!(g.cell_of(-50.0, -50.0).unwrap(), RegionId { row: 0, col: 0 });
        assert_eq!(g.cell_of(50.0001, 0.0), None);
        assert_eq!(g.cell_of(f64::NAN, 0.0), None);
        // Every cell's own lower-left corner maps to that cell (consistency with bounds).
        for r in g.regions() {
            let b = g.bounds(r).unwrap();
            assert_eq!(g.cell_of(b.x_min, b.y_min), Some(r));
        }
    }

    #[test]
    fn cell_of_is_consistent_with_bounds_on_awkward_grids() {
        let e = Extent::new(-37.3, 61.9, -12.1, 0.7).unwrap();
        let g = Grid::new(e, GridShape::new(7, 13).unwrap());
        for r in g.regions() {
            let b = g.bounds(r).unwrap();
            assert_eq!(g.cell_of(b.x_min, b.y_min), Some(r));
            let inner = g.cell_of(b.x_max - 1e-9, b.y_max - 1e-9).unwrap();
            assert_eq!(inner, r);
        }
    }

    #[test]
    fn index_round_trips() {
        let g = grid(3, 7);
        for (i, r) in g.regions().enumerate() {
            assert_eq!(g.index(r).unwrap(), i as u32);
            assert_eq!(g.region(i as u32).unwrap(), r);
        }
        assert!(g.region(21).is_err());
    }

    #[test]
    fn anchor_cells_of_200_anchors_on_20_cells_are_blocks_of_ten() {
        let g = grid(20, 20);
        let (rows, cols) = g.anchor_cells(200, 200);
        for (a, c) in cols.iter().enumerate() {
            assert_eq!(*c as usize, a / 10);
        }
        assert_eq!(rows, cols);
        let whole = grid(1, 1);
        let (rows, cols) = whole.anchor_cells(200, 200);
        assert!(rows.iter().chain(&cols).all(|&c| c == 0));
    }
}
