//! What an answer must account for: every requested region, and only near its own region
//! (the rules are on [`IngestOptions`]).

use std::collections::BTreeSet;

use tessera_core::{Grid, Rect, RegionId, RotatedBox};

/// The Parquet footer metadata key that declares a file's empty regions.
pub const EMPTY_REGIONS_KEY: &str = "tessera.empty_regions";

/// The default of [`IngestOptions::region_margin_m`], in metres.
pub const DEFAULT_REGION_MARGIN_M: f64 = 0.5;

/// How returned labels are checked against their request: every requested region must be
/// accounted for, and every box must lie near its own region.
///
/// A labels file lists actors. A requested region it lists no actor for is ambiguous — the
/// annotators found it empty, or never got to it — and reading it as empty would lock the
/// region as labeled at cost 0 and teach the trainer background where actors may be. So an
/// empty region must be **declared**, in one of three ways:
///
/// * JSONL: a record `{"batch_id": …, "scene_id": …, "region_row": …, "region_col": …,
///   "empty": true}` (no actor fields);
/// * Parquet: the metadata key [`EMPTY_REGIONS_KEY`] (in the file's Arrow schema metadata,
///   or its footer key-value pairs), a JSON array of `[scene_id, region_row, region_col]`:
///   what `tessera oracle` writes; pyarrow keeps it through `read_table`/`write_table` and
///   sets it with `replace_schema_metadata`, DuckDB with `COPY … (KV_METADATA {…})`; Polars
///   drops it;
/// * the caller's [`unlisted_empty`](Self::unlisted_empty) (`tessera labels ingest
///   --unlisted-empty`): every region the file lists nothing for was inspected and is empty.
///
/// Anything else is refused ([`IngestError::Unanswered`](crate::IngestError::Unanswered)),
/// naming how many regions are open and the first of them. A region declared empty that
/// also has labels is a contradiction and refused too.
///
/// A returned box must have some part within [`region_margin_m`](Self::region_margin_m) of the region
/// it was returned through (exact distance between the rotated box and the region's
/// rectangle): the oracle's rule is "any part inside", and a margin leaves room for an
/// annotator's box drawn a little loose, not for a label from elsewhere in the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IngestOptions {
    /// How far (metres) a returned box may lie outside the region it was returned through.
    pub region_margin_m: f64,
    /// Requested regions the file lists no label for were inspected and hold no actor.
    pub unlisted_empty: bool,
    /// The class vocabulary (`[classes] names`): a returned class must be one of its names
    /// (or, in JSONL, codes; in a version-1 Parquet file, a code of the default three).
    pub classes: tessera_core::ClassVocabulary,
}

impl IngestOptions {
    /// The defaults: [`DEFAULT_REGION_MARGIN_M`], unlisted regions not empty, the default
    /// three classes.
    pub const DEFAULT: IngestOptions = IngestOptions {
        region_margin_m: DEFAULT_REGION_MARGIN_M,
        unlisted_empty: false,
        classes: tessera_core::ClassVocabulary::DEFAULT,
    };
}

impl Default for IngestOptions {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Parses the value of [`EMPTY_REGIONS_KEY`]; `Err` says what is wrong with it.
pub(crate) fn parse_empty_regions(value: &str) -> Result<Vec<(u64, RegionId)>, String> {
    let triples: Vec<(u64, u16, u16)> = serde_json::from_str(value)
        .map_err(|e| format!("expected a JSON array of [scene_id, region_row, region_col]: {e}"))?;
    Ok(triples.into_iter().map(|(s, row, col)| (s, RegionId { row, col })).collect())
}

/// Renders `regions` as the value of [`EMPTY_REGIONS_KEY`].
pub fn empty_regions_value(regions: &BTreeSet<(u64, RegionId)>) -> String {
    let triples: Vec<(u64, u16, u16)> = regions.iter().map(|&(s, r)| (s, r.row, r.col)).collect();
    serde_json::to_string(&triples).expect("integers serialize")
}

/// The distance (metres) between `b` and `region` of `grid`: 0 when any part of the box is
/// inside the region (the oracle's rule, [`Grid::cells_touched`]), else the exact distance
/// between the two convex polygons.
pub(crate) fn distance_to_region(b: &RotatedBox, grid: &Grid, region: RegionId) -> f64 {
    let mut touched = Vec::new();
    grid.cells_touched(b, &mut touched);
    if touched.contains(&region) {
        return 0.0;
    }
    let rect = grid.bounds(region).expect("a requested region lies on its grid");
    polygon_distance(&b.corners(), &rect_corners(&rect))
}

fn rect_corners(r: &Rect) -> [[f64; 2]; 4] {
    [[r.x_min, r.y_min], [r.x_max, r.y_min], [r.x_max, r.y_max], [r.x_min, r.y_max]]
}

/// The distance between two disjoint convex polygons: the least distance from a vertex of
/// one to an edge of the other.
fn polygon_distance(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> f64 {
    let one_way = |p: &[[f64; 2]; 4], q: &[[f64; 2]; 4]| {
        let mut best = f64::INFINITY;
        for v in p {
            for i in 0..4 {
                best = best.min(point_segment(*v, q[i], q[(i + 1) % 4]));
            }
        }
        best
    };
    one_way(a, b).min(one_way(b, a))
}

fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t =
        if len2 == 0.0 { 0.0 } else { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0) };
    let (cx, cy) = (a[0] + t * dx, a[1] + t * dy);
    ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_core::Extent;
    use tessera_core::geometry::GridShape;

    fn grid() -> Grid {
        // 10 m cells: region (r, c) spans x in [10c, 10c+10), y in [10r, 10r+10).
        Grid::new(Extent::new(0.0, 40.0, 0.0, 40.0).unwrap(), GridShape::new(4, 4).unwrap())
    }

    #[test]
    fn a_box_inside_or_touching_its_region_is_at_distance_zero() {
        let b = RotatedBox::new(15.0, 15.0, 2.0, 1.0, 0.3).unwrap();
        assert_eq!(distance_to_region(&b, &grid(), RegionId { row: 1, col: 1 }), 0.0);
        // Straddling the border into region (1, 2).
        let b = RotatedBox::new(19.5, 15.0, 2.0, 1.0, 0.0).unwrap();
        assert_eq!(distance_to_region(&b, &grid(), RegionId { row: 1, col: 2 }), 0.0);
    }

    #[test]
    fn the_distance_is_the_gap_between_box_and_rectangle() {
        // Axis-aligned box whose right edge is at x = 18: 2 m short of region (1, 2) at x = 20.
        let b = RotatedBox::new(17.0, 15.0, 2.0, 1.0, 0.0).unwrap();
        let d = distance_to_region(&b, &grid(), RegionId { row: 1, col: 2 });
        assert!((d - 2.0).abs() < 1e-9, "{d}");
        // A 2 × 2 square at (17, 17) and region (2, 2), whose corner is (20, 20): axis-aligned,
        // corner to corner, 2√2; turned 45°, its edge x + y = 34 + √2 faces the corner at
        // (40 − 34 − √2) / √2 = 3√2 − 1.
        let corner = RegionId { row: 2, col: 2 };
        let b = RotatedBox::new(17.0, 17.0, 2.0, 2.0, 0.0).unwrap();
        let d = distance_to_region(&b, &grid(), corner);
        assert!((d - 2.0 * 2f64.sqrt()).abs() < 1e-9, "{d}");
        let b = RotatedBox::new(17.0, 17.0, 2.0, 2.0, std::f32::consts::FRAC_PI_4).unwrap();
        let d = distance_to_region(&b, &grid(), corner);
        assert!((d - (3.0 * 2f64.sqrt() - 1.0)).abs() < 1e-5, "{d}");
    }

    #[test]
    fn empty_regions_round_trip_and_bad_values_are_named() {
        let set: BTreeSet<_> = [(3, RegionId { row: 1, col: 2 }), (9, RegionId { row: 0, col: 0 })].into();
        let parsed = parse_empty_regions(&empty_regions_value(&set)).unwrap();
        assert_eq!(parsed.into_iter().collect::<BTreeSet<_>>(), set);
        assert!(parse_empty_regions(r#"{"a": 1}"#).unwrap_err().contains("JSON array"));
    }
}
