//! Simulated road layouts: streets, junctions, a parking lot, and the pools of poses actors
//! are placed at.
//!
//! Streets are axis-aligned (along `x` or `y`) in the ego frame; the SDV sits at the origin in
//! the inner `+x` lane of street 0 (right-hand traffic: `+x` lanes are on the street's
//! right, negative lateral side). A street's cross-section, from its centre line outwards:
//! `lanes_per_dir` lanes of 3.5 m, an optional 2.5 m kerbside parking lane, a 3.2 m sidewalk.
//!
//! Slots (kerbside, parking-lot, lane, stop-line, junction-approach) are drawn without
//! replacement, so boxes placed from slots never overlap each other. When a pool runs dry the
//! actor is placed at a random free-form position of the same kind, where boxes may rarely
//! overlap.

use serde::{Deserialize, Serialize};
use std::f32::consts::{FRAC_PI_2, PI};
use tessera_core::Extent;

use crate::rng::SimRng;

pub(crate) const LANE_W: f32 = 3.5;
pub(crate) const PARKING_W: f32 = 2.5;
pub(crate) const SIDEWALK_W: f32 = 3.2;

/// The road layout of a simulated scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimLayout {
    /// One street along the SDV's heading, sparse traffic, kerbside parking.
    StraightRoad,
    /// The SDV's street crossed by another: turns, stop-line queues, crosswalks.
    Intersection,
    /// A parking lot beside the SDV's street: rows of parked cars (up to 100+).
    ParkingLot,
    /// A dense urban block: several streets and junctions, many pedestrians.
    UrbanBlock,
}

impl SimLayout {
    /// Every layout, in share-table order.
    pub const ALL: [SimLayout; 4] =
        [SimLayout::StraightRoad, SimLayout::Intersection, SimLayout::ParkingLot, SimLayout::UrbanBlock];
    /// Number of layouts.
    pub const COUNT: usize = 4;

    /// Position in [`Self::ALL`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The snake-case name.
    pub const fn name(self) -> &'static str {
        match self {
            SimLayout::StraightRoad => "straight_road",
            SimLayout::Intersection => "intersection",
            SimLayout::ParkingLot => "parking_lot",
            SimLayout::UrbanBlock => "urban_block",
        }
    }
}

impl std::fmt::Display for SimLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Where (in the layout) a simulated actor was placed: ground-truth context that drives its
/// behavioural ambiguity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimContext {
    /// Parked at the kerb.
    Kerbside,
    /// Parked in a parking-lot slot.
    ParkingSlot,
    /// Moving in a parking-lot aisle (or a pedestrian in the lot).
    LotAisle,
    /// In a travel lane away from junctions.
    Lane,
    /// Waiting at a junction's stop line.
    StopLine,
    /// Approaching or inside a junction.
    Junction,
    /// On a sidewalk.
    Sidewalk,
    /// On or at a crosswalk.
    Crosswalk,
}

/// A position and heading (rad, CCW from +x) in the ego frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Pose {
    pub x: f32,
    pub y: f32,
    pub heading: f32,
}

/// An axis-aligned street.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Street {
    /// Along x (`true`) or y.
    pub along_x: bool,
    /// The centre line's fixed coordinate (y for an x-street, x for a y-street).
    pub offset: f32,
    pub lanes_per_dir: u8,
    pub parking: bool,
}

impl Street {
    fn heading(&self) -> f32 {
        if self.along_x { 0.0 } else { FRAC_PI_2 }
    }

    /// The point at arc position `s` and lateral offset `lat` (positive = left of +dir).
    pub fn point(&self, s: f32, lat: f32) -> [f32; 2] {
        if self.along_x { [s, self.offset + lat] } else { [self.offset - lat, s] }
    }

    pub fn carriage_half(&self) -> f32 {
        self.lanes_per_dir as f32 * LANE_W
    }

    /// Lateral offset of a lane centre; `forward` lanes travel along +dir (right side).
    pub fn lane_lat(&self, forward: bool, lane: u8) -> f32 {
        let l = (lane as f32 + 0.5) * LANE_W;
        if forward { -l } else { l }
    }

    fn sidewalk_lat(&self, side: f32) -> f32 {
        side * (self.carriage_half() + if self.parking { PARKING_W } else { 0.0 } + SIDEWALK_W / 2.0)
    }

    /// Half-width including parking and sidewalks.
    pub fn outer_half(&self) -> f32 {
        self.carriage_half() + if self.parking { PARKING_W } else { 0.0 } + SIDEWALK_W
    }

    /// The heading of travel in a lane.
    pub fn travel_heading(&self, forward: bool) -> f32 {
        if forward { self.heading() } else { wrap(self.heading() + PI) }
    }

    /// The range of `s` inside the extent.
    fn s_range(&self, e: &Extent) -> (f32, f32) {
        let r = e.rect();
        if self.along_x { (r.x_min as f32, r.x_max as f32) } else { (r.y_min as f32, r.y_max as f32) }
    }
}

/// Wraps an angle to `(-π, π]`.
pub(crate) fn wrap(a: f32) -> f32 {
    let mut a = a % std::f32::consts::TAU;
    if a > PI {
        a -= std::f32::consts::TAU;
    } else if a <= -PI {
        a += std::f32::consts::TAU;
    }
    a
}

/// An axis-aligned rectangle (junction box, lot area).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Area {
    pub x0: f32,
    pub x1: f32,
    pub y0: f32,
    pub y1: f32,
}

impl Area {
    fn contains(&self, x: f32, y: f32, margin: f32) -> bool {
        x >= self.x0 - margin && x <= self.x1 + margin && y >= self.y0 - margin && y <= self.y1 + margin
    }
}

/// A travel-lane slot, with the street it belongs to.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LaneSlot {
    pub pose: Pose,
    /// Distance to the next junction ahead (m), if one is within 40 m.
    pub to_junction: Option<f32>,
}

/// The simulated geometry of one scene and the pools actors are drawn from.
#[derive(Debug, Clone)]
pub(crate) struct Plan {
    pub layout: SimLayout,
    pub extent: Extent,
    pub streets: Vec<Street>,
    pub junctions: Vec<Area>,
    pub lot: Option<Area>,
    /// y of the lot's aisles.
    pub lot_aisles: Vec<f32>,
    pub kerb_slots: Vec<Pose>,
    pub lot_slots: Vec<Pose>,
    pub lane_slots: Vec<LaneSlot>,
    pub queue_slots: Vec<Pose>,
    /// Base of the static (buildings, vegetation) occlusion drawn per actor.
    pub static_occlusion: f32,
}

/// Draws one index of a pool and removes it.
pub(crate) fn take<T: Copy>(pool: &mut Vec<T>, rng: &mut SimRng) -> Option<T> {
    if pool.is_empty() {
        return None;
    }
    let i = rng.below(pool.len() as u64) as usize;
    Some(pool.swap_remove(i))
}

/// Whether a point is clear of the SDV's own footprint (with a margin).
pub(crate) fn clear_of_sdv(x: f32, y: f32) -> bool {
    x.abs() > 5.0 || y.abs() > 2.6
}

impl Plan {
    /// The geometry of a scene of `layout`, with layout parameters drawn from `rng`.
    pub fn build(layout: SimLayout, extent: Extent, rng: &mut SimRng) -> Plan {
        let lanes = |rng: &mut SimRng, p2: f64| if rng.bernoulli(p2) { 2 } else { 1 };
        let main = |lanes_per_dir: u8, parking: bool| Street {
            along_x: true,
            offset: LANE_W / 2.0,
            lanes_per_dir,
            parking,
        };
        let mut streets = Vec::new();
        let mut lot = None;
        let static_occlusion;
        match layout {
            SimLayout::StraightRoad => {
                let n = lanes(rng, 0.6);
                streets.push(main(n, rng.bernoulli(0.7)));
                static_occlusion = 0.1;
            }
            SimLayout::Intersection => {
                streets.push(main(lanes(rng, 0.5), rng.bernoulli(0.4)));
                let ahead = if rng.bernoulli(0.8) { 1.0 } else { -1.0 };
                let x = ahead * rng.range(10.0, 32.0) as f32;
                let n = lanes(rng, 0.4);
                streets.push(Street {
                    along_x: false,
                    offset: x,
                    lanes_per_dir: n,
                    parking: rng.bernoulli(0.3),
                });
                static_occlusion = 0.2;
            }
            SimLayout::ParkingLot => {
                let a = main(lanes(rng, 0.4), rng.bernoulli(0.5));
                streets.push(a);
                let side = if rng.bernoulli(0.5) { 1.0 } else { -1.0 };
                let r = extent.rect();
                let inner = a.offset + side * (a.outer_half() + 1.0);
                let outer = if side > 0.0 { r.y_max as f32 - 1.0 } else { r.y_min as f32 + 1.0 };
                let x0 = rng.range(r.x_min, r.x_min + 0.5 * extent.width()) as f32;
                let len = rng.range(0.5, 1.0) as f32 * extent.width() as f32;
                let x1 = (x0 + len).min(r.x_max as f32 - 1.0);
                lot = Some(Area { x0, x1, y0: inner.min(outer), y1: inner.max(outer) });
                static_occlusion = 0.25;
            }
            SimLayout::UrbanBlock => {
                streets.push(main(lanes(rng, 0.3), rng.bernoulli(0.85)));
                let x1 = rng.range(-40.0, 0.0) as f32;
                let block = rng.range(50.0, 75.0) as f32;
                for x in [x1, x1 + block] {
                    let parking = rng.bernoulli(0.7);
                    streets.push(Street { along_x: false, offset: x, lanes_per_dir: 1, parking });
                }
                let side = if rng.bernoulli(0.5) { 1.0 } else { -1.0 };
                let y = LANE_W / 2.0 + side * rng.range(38.0, 55.0) as f32;
                streets.push(Street {
                    along_x: true,
                    offset: y,
                    lanes_per_dir: 1,
                    parking: rng.bernoulli(0.7),
                });
                static_occlusion = 0.45;
            }
        }
        let mut plan = Plan {
            layout,
            extent,
            streets,
            junctions: Vec::new(),
            lot,
            lot_aisles: Vec::new(),
            kerb_slots: Vec::new(),
            lot_slots: Vec::new(),
            lane_slots: Vec::new(),
            queue_slots: Vec::new(),
            static_occlusion,
        };
        plan.find_junctions();
        plan.fill_pools(rng);
        plan
    }

    fn inside(&self, x: f32, y: f32) -> bool {
        self.extent.contains(x as f64, y as f64)
    }

    fn in_junction(&self, x: f32, y: f32, margin: f32) -> bool {
        self.junctions.iter().any(|j| j.contains(x, y, margin))
    }

    fn find_junctions(&mut self) {
        let r = self.extent.rect();
        let (xs, ys): (Vec<Street>, Vec<Street>) = self.streets.iter().partition(|s| s.along_x);
        for a in &xs {
            for b in &ys {
                let (hx, hy) = (b.carriage_half() + 1.0, a.carriage_half() + 1.0);
                let j = Area { x0: b.offset - hx, x1: b.offset + hx, y0: a.offset - hy, y1: a.offset + hy };
                let margin = 10.0;
                if j.x1 > r.x_min as f32 - margin
                    && j.x0 < r.x_max as f32 + margin
                    && j.y1 > r.y_min as f32 - margin
                    && j.y0 < r.y_max as f32 + margin
                {
                    self.junctions.push(j);
                }
            }
        }
    }

    /// The distance along travel from `(x, y)` heading `h` to the nearest junction box ahead.
    fn junction_ahead(&self, x: f32, y: f32, h: f32) -> Option<f32> {
        let (c, s) = (h.cos(), h.sin());
        self.junctions
            .iter()
            .filter_map(|j| {
                let (cx, cy) = ((j.x0 + j.x1) / 2.0, (j.y0 + j.y1) / 2.0);
                let (dx, dy) = (cx - x, cy - y);
                let along = dx * c + dy * s;
                let across = (-dx * s + dy * c).abs();
                let half_along = if c.abs() > 0.5 { (j.x1 - j.x0) / 2.0 } else { (j.y1 - j.y0) / 2.0 };
                let half_across = if c.abs() > 0.5 { (j.y1 - j.y0) / 2.0 } else { (j.x1 - j.x0) / 2.0 };
                (across <= half_across && along > half_along).then_some(along - half_along)
            })
            .min_by(|a, b| a.total_cmp(b))
            .filter(|&d| d <= 40.0)
    }

    fn fill_pools(&mut self, rng: &mut SimRng) {
        let streets = self.streets.clone();
        for st in &streets {
            let (s0, s1) = st.s_range(&self.extent);
            // Kerbside parking: cars face the direction of travel on their side.
            if st.parking {
                for side in [-1.0f32, 1.0] {
                    let lat = side * (st.carriage_half() + PARKING_W / 2.0);
                    let heading = st.travel_heading(side < 0.0);
                    let mut s = s0 + 3.0 + rng.range(0.0, 2.0) as f32;
                    while s < s1 - 3.0 {
                        let [x, y] = st.point(s, lat);
                        if self.inside(x, y) && !self.in_junction(x, y, 5.0) {
                            self.kerb_slots.push(Pose { x, y, heading });
                        }
                        s += 6.4;
                    }
                }
            }
            // Travel lanes.
            for forward in [true, false] {
                for lane in 0..st.lanes_per_dir {
                    let lat = st.lane_lat(forward, lane);
                    let heading = st.travel_heading(forward);
                    let mut s = s0 + rng.range(2.0, 12.0) as f32;
                    while s < s1 - 2.0 {
                        let [x, y] = st.point(s, lat);
                        if self.inside(x, y) && !self.in_junction(x, y, 1.0) && clear_of_sdv(x, y) {
                            let pose = Pose { x, y, heading };
                            let to_junction = self.junction_ahead(x, y, heading);
                            self.lane_slots.push(LaneSlot { pose, to_junction });
                        }
                        s += 12.5;
                    }
                }
            }
        }
        // Stop-line queues: the lanes entering each junction, up to four cars deep.
        let junctions = self.junctions.clone();
        for j in &junctions {
            for st in streets.iter() {
                let (cx, cy) = ((j.x0 + j.x1) / 2.0, (j.y0 + j.y1) / 2.0);
                let on_street =
                    if st.along_x { (st.offset - cy).abs() < 0.5 } else { (st.offset - cx).abs() < 0.5 };
                if !on_street {
                    continue;
                }
                let (centre_s, half) =
                    if st.along_x { (cx, (j.x1 - j.x0) / 2.0) } else { (cy, (j.y1 - j.y0) / 2.0) };
                for forward in [true, false] {
                    // Forward lanes approach from smaller s.
                    let dir = if forward { -1.0 } else { 1.0 };
                    for lane in 0..st.lanes_per_dir {
                        for k in 0..4 {
                            let s = centre_s + dir * (half + 3.5 + k as f32 * 7.0);
                            let [x, y] = st.point(s, st.lane_lat(forward, lane));
                            if self.inside(x, y) && clear_of_sdv(x, y) {
                                self.queue_slots.push(Pose { x, y, heading: st.travel_heading(forward) });
                            }
                        }
                    }
                }
            }
        }
        // Queue slots replace the lane slots they overlap.
        let queue = self.queue_slots.clone();
        self.lane_slots
            .retain(|l| queue.iter().all(|q| (q.x - l.pose.x).abs() + (q.y - l.pose.y).abs() > 6.0));
        if let Some(lot) = self.lot {
            self.fill_lot(lot, rng);
        }
    }

    /// Double rows of perpendicular 2.7 m × 5 m slots, separated by 6.5 m aisles.
    fn fill_lot(&mut self, lot: Area, rng: &mut SimRng) {
        let mut y = lot.y0;
        while y + 10.0 <= lot.y1 {
            for row_y in [y + 2.5, y + 7.5] {
                let mut x = lot.x0 + 1.4;
                while x + 1.4 <= lot.x1 {
                    let heading = if rng.bernoulli(0.5) { FRAC_PI_2 } else { -FRAC_PI_2 };
                    if self.inside(x, row_y) {
                        self.lot_slots.push(Pose { x, y: row_y, heading });
                    }
                    x += 2.7;
                }
            }
            if y + 16.5 <= lot.y1 {
                self.lot_aisles.push(y + 13.25);
            }
            y += 16.5;
        }
        if self.lot_aisles.is_empty() {
            self.lot_aisles.push((lot.y0 + lot.y1) / 2.0);
        }
    }

    /// A random point on a random sidewalk, with the heading of walking along it.
    pub fn sidewalk_pose(&self, rng: &mut SimRng) -> Pose {
        for _ in 0..8 {
            let st = self.streets[rng.below(self.streets.len() as u64) as usize];
            let (s0, s1) = st.s_range(&self.extent);
            let side = if rng.bernoulli(0.5) { 1.0 } else { -1.0 };
            let lat = st.sidewalk_lat(side) + rng.range(-1.2, 1.2) as f32;
            let s = rng.range(s0 as f64, s1 as f64) as f32;
            let [x, y] = st.point(s, lat);
            if self.inside(x, y) {
                return Pose { x, y, heading: st.travel_heading(rng.bernoulli(0.5)) };
            }
        }
        self.random_pose(rng)
    }

    /// A random point on a crosswalk next to a random junction, walking across the street;
    /// `None` without junctions or if the point falls outside the extent.
    pub fn crosswalk_pose(&self, rng: &mut SimRng) -> Option<Pose> {
        if self.junctions.is_empty() {
            return None;
        }
        let j = self.junctions[rng.below(self.junctions.len() as u64) as usize];
        let (hx, hy) = ((j.x1 - j.x0) / 2.0, (j.y1 - j.y0) / 2.0);
        let (cx, cy) = (j.x0 + hx, j.y0 + hy);
        let sign = if rng.bernoulli(0.5) { 1.0 } else { -1.0 };
        let t = rng.range(-1.15, 1.15) as f32;
        let pose = if rng.bernoulli(0.5) {
            // Across the x-street, just outside the junction.
            Pose {
                x: cx + sign * (hx + 2.5),
                y: cy + t * hy,
                heading: if rng.bernoulli(0.5) { FRAC_PI_2 } else { -FRAC_PI_2 },
            }
        } else {
            Pose {
                x: cx + t * hx,
                y: cy + sign * (hy + 2.5),
                heading: if rng.bernoulli(0.5) { 0.0 } else { PI },
            }
        };
        self.inside(pose.x, pose.y).then_some(pose)
    }

    /// A random point in a parking-lot aisle, moving along it; `None` without a lot.
    pub fn aisle_pose(&self, rng: &mut SimRng) -> Option<Pose> {
        let lot = self.lot?;
        let y = self.lot_aisles[rng.below(self.lot_aisles.len() as u64) as usize];
        let x = rng.range((lot.x0 + 2.0) as f64, (lot.x1 - 2.0).max(lot.x0 + 2.1) as f64) as f32;
        let heading = if rng.bernoulli(0.5) { 0.0 } else { PI };
        let pose = Pose { x, y: y + rng.range(-1.0, 1.0) as f32, heading };
        self.inside(pose.x, pose.y).then_some(pose)
    }

    /// A random point in a travel lane (free-form, may overlap slotted actors), moving.
    pub fn free_lane_pose(&self, rng: &mut SimRng) -> Pose {
        let st = self.streets[rng.below(self.streets.len() as u64) as usize];
        let (s0, s1) = st.s_range(&self.extent);
        let forward = rng.bernoulli(0.5);
        let lane = rng.below(st.lanes_per_dir as u64) as u8;
        for _ in 0..8 {
            let s = rng.range(s0 as f64, s1 as f64) as f32;
            let [x, y] = st.point(s, st.lane_lat(forward, lane));
            if self.inside(x, y) && clear_of_sdv(x, y) {
                return Pose { x, y, heading: st.travel_heading(forward) };
            }
        }
        self.random_pose(rng)
    }

    /// A uniformly random pose in the extent, clear of the SDV.
    pub fn random_pose(&self, rng: &mut SimRng) -> Pose {
        let r = self.extent.rect();
        loop {
            let x = rng.range(r.x_min, r.x_max) as f32;
            let y = rng.range(r.y_min, r.y_max) as f32;
            if clear_of_sdv(x, y) && self.inside(x, y) {
                return Pose { x, y, heading: rng.range(-PI as f64, PI as f64) as f32 };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_layout_builds_pools_inside_the_extent() {
        let e = Extent::default();
        for (i, layout) in SimLayout::ALL.into_iter().enumerate() {
            for k in 0..20 {
                let mut rng = SimRng::from_seed(i as u64 * 100 + k);
                let p = Plan::build(layout, e, &mut rng);
                assert!(!p.lane_slots.is_empty(), "{layout}");
                for pose in p.kerb_slots.iter().chain(&p.lot_slots).chain(&p.queue_slots) {
                    assert!(e.contains(pose.x as f64, pose.y as f64));
                    assert!(clear_of_sdv(pose.x, pose.y));
                }
                match layout {
                    SimLayout::ParkingLot => assert!(p.lot_slots.len() >= 60, "{}", p.lot_slots.len()),
                    SimLayout::Intersection => assert_eq!(p.junctions.len(), 1),
                    SimLayout::UrbanBlock => assert!(!p.junctions.is_empty()),
                    SimLayout::StraightRoad => assert!(p.junctions.is_empty()),
                }
            }
        }
    }

    #[test]
    fn wrap_stays_in_range() {
        for k in -20..20 {
            let a = wrap(k as f32 * 1.3);
            assert!(a > -PI - 1e-6 && a <= PI + 1e-6);
        }
    }
}
