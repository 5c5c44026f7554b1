//! The simulated map as drawable elements (the `map` table's rows): each street's bands —
//! carriageway, kerbside parking lanes, sidewalks — its centre line and lane lines, the
//! junction boxes and the parking lot, all clipped to the scene's extent.
//!
//! Streets are axis-aligned, so every area is a rectangle; lines break where they cross a
//! junction box, as painted lines do. The widths are the ones actors are placed with
//! (`streets.rs`), so a parked car lies in its parking lane and a pedestrian on its sidewalk.

use tessera_core::Extent;
use tessera_store::tables::MapElement;

use crate::streets::{LANE_W, PARKING_W, SIDEWALK_W};
use crate::track::{SimArea, SimMap, SimStreet};

/// Pieces of a line shorter than this (m) are dropped.
const MIN_LINE: f32 = 0.5;

/// A clipped rectangle `[x0, x1] × [y0, y1]` as a counter-clockwise polygon, if any of it lies
/// in `r`.
fn rect(kind: &str, [x0, x1, y0, y1]: [f32; 4], e: &Extent) -> Option<MapElement> {
    let r = e.rect();
    let (x0, x1) = (x0.max(r.x_min as f32), x1.min(r.x_max as f32));
    let (y0, y1) = (y0.max(r.y_min as f32), y1.min(r.y_max as f32));
    (x0 < x1 && y0 < y1).then(|| MapElement {
        kind: kind.to_owned(),
        closed: true,
        points: vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
    })
}

/// `[from, to]` minus the intervals in `cuts`, pieces of at least [`MIN_LINE`].
fn subtract(from: f32, to: f32, mut cuts: Vec<[f32; 2]>) -> Vec<[f32; 2]> {
    cuts.sort_by(|a, b| a[0].total_cmp(&b[0]));
    let mut out = Vec::new();
    let mut at = from;
    for [a, b] in cuts {
        if a > at {
            out.push([at, a.min(to)]);
        }
        at = at.max(b);
    }
    if at < to {
        out.push([at, to]);
    }
    out.retain(|[a, b]| b - a >= MIN_LINE);
    out
}

impl SimStreet {
    fn carriage_half(&self) -> f32 {
        self.lanes_per_dir as f32 * LANE_W
    }

    /// A band `lat0..lat1` (lateral offsets from the centre line) along the whole street.
    fn band(&self, kind: &str, lat0: f32, lat1: f32, e: &Extent) -> Option<MapElement> {
        let r = e.rect();
        let (a, b) = (self.offset + lat0, self.offset + lat1);
        if self.along_x {
            rect(kind, [r.x_min as f32, r.x_max as f32, a, b], e)
        } else {
            rect(kind, [a, b, r.y_min as f32, r.y_max as f32], e)
        }
    }

    /// The line at lateral offset `lat`, broken at the junction boxes it crosses.
    fn line(&self, kind: &str, lat: f32, junctions: &[SimArea], e: &Extent) -> Vec<MapElement> {
        let r = e.rect();
        let at = self.offset + lat;
        let (lo, hi, cross_lo, cross_hi) = if self.along_x {
            (r.x_min as f32, r.x_max as f32, r.y_min as f32, r.y_max as f32)
        } else {
            (r.y_min as f32, r.y_max as f32, r.x_min as f32, r.x_max as f32)
        };
        if !(cross_lo..=cross_hi).contains(&at) {
            return Vec::new();
        }
        let cuts = junctions
            .iter()
            .filter_map(|j| {
                let (across, along) =
                    if self.along_x { ([j.y0, j.y1], [j.x0, j.x1]) } else { ([j.x0, j.x1], [j.y0, j.y1]) };
                (across[0] <= at && at <= across[1]).then_some(along)
            })
            .collect();
        subtract(lo, hi, cuts)
            .into_iter()
            .map(|[a, b]| MapElement {
                kind: kind.to_owned(),
                closed: false,
                points: if self.along_x { vec![[a, at], [b, at]] } else { vec![[at, a], [at, b]] },
            })
            .collect()
    }
}

impl SimMap {
    /// The map's elements inside `extent`, areas before lines: sidewalks, parking lanes,
    /// carriageways, the parking lot, junction boxes, then centre and lane lines.
    pub fn elements(&self, extent: &Extent) -> Vec<MapElement> {
        let mut out = Vec::new();
        let bands = |s: &SimStreet| {
            let c = s.carriage_half();
            let p = if s.parking { PARKING_W } else { 0.0 };
            (c, p)
        };
        for s in &self.streets {
            let (c, p) = bands(s);
            for side in [-1.0f32, 1.0] {
                let (a, b) = (side * (c + p), side * (c + p + SIDEWALK_W));
                out.extend(s.band("sidewalk", a.min(b), a.max(b), extent));
            }
        }
        for s in self.streets.iter().filter(|s| s.parking) {
            let (c, p) = bands(s);
            for side in [-1.0f32, 1.0] {
                let (a, b) = (side * c, side * (c + p));
                out.extend(s.band("parking_lane", a.min(b), a.max(b), extent));
            }
        }
        for s in &self.streets {
            let c = s.carriage_half();
            out.extend(s.band("road", -c, c, extent));
        }
        if let Some(l) = &self.lot {
            out.extend(rect("parking_lot", [l.x0, l.x1, l.y0, l.y1], extent));
        }
        for j in &self.junctions {
            out.extend(rect("junction", [j.x0, j.x1, j.y0, j.y1], extent));
        }
        for s in &self.streets {
            out.extend(s.line("centre_line", 0.0, &self.junctions, extent));
            for k in 1..s.lanes_per_dir {
                for side in [-1.0f32, 1.0] {
                    out.extend(s.line("lane_line", side * k as f32 * LANE_W, &self.junctions, extent));
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SimLayout;

    fn extent() -> Extent {
        Extent::new(-40.0, 60.0, -30.0, 30.0).unwrap()
    }

    #[test]
    fn a_two_lane_street_with_parking_has_its_bands_side_by_side() {
        let street = SimStreet { along_x: true, offset: 1.75, lanes_per_dir: 2, parking: true };
        let map =
            SimMap { layout: SimLayout::StraightRoad, streets: vec![street], junctions: vec![], lot: None };
        let e = map.elements(&extent());
        let ys = |kind: &str| -> Vec<[f32; 2]> {
            e.iter().filter(|m| m.kind == kind).map(|m| [m.points[0][1], m.points[2][1]]).collect()
        };
        // Carriageway 2 × 3.5 m each side of y = 1.75; parking 2.5 m; sidewalk 3.2 m.
        assert_eq!(ys("road"), vec![[1.75 - 7.0, 1.75 + 7.0]]);
        assert_eq!(ys("parking_lane"), vec![[1.75 - 9.5, 1.75 - 7.0], [1.75 + 7.0, 1.75 + 9.5]]);
        assert_eq!(ys("sidewalk"), vec![[1.75 - 12.7, 1.75 - 9.5], [1.75 + 9.5, 1.75 + 12.7]]);
        let lines: Vec<(&str, f32)> =
            e.iter().filter(|m| !m.closed).map(|m| (m.kind.as_str(), m.points[0][1])).collect();
        assert_eq!(lines, vec![("centre_line", 1.75), ("lane_line", 1.75 - 3.5), ("lane_line", 1.75 + 3.5)]);
        for m in &e {
            m.check().unwrap();
            let xs: Vec<f32> = m.points.iter().map(|p| p[0]).collect();
            assert_eq!(
                (xs.iter().copied().fold(f32::MAX, f32::min), xs.iter().copied().fold(f32::MIN, f32::max)),
                (-40.0, 60.0)
            );
        }
    }

    #[test]
    fn lines_break_at_junctions_and_everything_is_clipped_to_the_extent() {
        let main = SimStreet { along_x: true, offset: 1.75, lanes_per_dir: 1, parking: false };
        let cross = SimStreet { along_x: false, offset: 55.0, lanes_per_dir: 1, parking: false };
        let j = SimArea { x0: 50.5, x1: 59.5, y0: -2.75, y1: 6.25 };
        let map = SimMap {
            layout: SimLayout::Intersection,
            streets: vec![main, cross],
            junctions: vec![j],
            lot: None,
        };
        let e = map.elements(&extent());
        let centre: Vec<&MapElement> = e.iter().filter(|m| m.kind == "centre_line").collect();
        // The main street's centre line stops at the junction (x 50.5) and resumes after it,
        // where 0.5 m is left (59.5..60): kept, as it is not shorter than MIN_LINE.
        assert_eq!(centre[0].points, vec![[-40.0, 1.75], [50.5, 1.75]]);
        assert_eq!(centre[1].points, vec![[59.5, 1.75], [60.0, 1.75]]);
        // The cross street's centre line: y from -30 to the junction, then after it to 30.
        assert_eq!(centre[2].points, vec![[55.0, -30.0], [55.0, -2.75]]);
        assert_eq!(centre[3].points, vec![[55.0, 6.25], [55.0, 30.0]]);
        // The cross street's outer sidewalk (58.5..61.7) is cut at the extent's x = 60.
        let sidewalks: Vec<[f32; 2]> = e
            .iter()
            .filter(|m| m.kind == "sidewalk" && m.points[0][1] == -30.0)
            .map(|m| [m.points[0][0], m.points[1][0]])
            .collect();
        let expected = [[48.3, 51.5], [58.5, 60.0]];
        assert_eq!(sidewalks.len(), 2);
        for (got, want) in sidewalks.iter().zip(expected) {
            assert!(
                (got[0] - want[0]).abs() < 1e-4 && (got[1] - want[1]).abs() < 1e-4,
                "{got:?} vs {want:?}"
            );
        }
        assert_eq!(e.iter().filter(|m| m.kind == "junction").count(), 1);
    }

    #[test]
    fn subtracting_intervals_keeps_what_is_left() {
        assert_eq!(subtract(0.0, 10.0, vec![]), vec![[0.0, 10.0]]);
        assert_eq!(
            subtract(0.0, 10.0, vec![[6.0, 7.0], [2.0, 3.0]]),
            vec![[0.0, 2.0], [3.0, 6.0], [7.0, 10.0]]
        );
        assert_eq!(subtract(0.0, 10.0, vec![[-1.0, 4.0], [3.0, 11.0]]), Vec::<[f32; 2]>::new());
        assert_eq!(
            subtract(0.0, 10.0, vec![[0.2, 9.7]]),
            Vec::<[f32; 2]>::new(),
            "0.2 and 0.3 are too short"
        );
    }

    #[test]
    fn every_simulated_scene_has_a_valid_map_inside_its_extent() {
        let sim = crate::Simulator::new(crate::SimConfig::default(), 7).unwrap();
        for i in 0..200 {
            let scene = sim.scene(i);
            let e = scene.map.elements(&sim.config().extent);
            assert!(e.iter().any(|m| m.kind == "road"), "scene {i} has a road");
            let r = sim.config().extent.rect();
            for m in &e {
                m.check().unwrap();
                for p in &m.points {
                    assert!(
                        r.x_min as f32 <= p[0]
                            && p[0] <= r.x_max as f32
                            && r.y_min as f32 <= p[1]
                            && p[1] <= r.y_max as f32
                    );
                }
            }
            if scene.map.lot.is_some() {
                assert!(e.iter().any(|m| m.kind == "parking_lot"), "scene {i}");
            }
        }
    }
}
