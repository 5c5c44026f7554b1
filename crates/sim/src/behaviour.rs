//! Simulated behaviour: how many actors of which class a layout holds, what they do, how
//! big and fast they are, where they go over the horizon, and how ambiguous that is.
//!
//! # Action shares and layout tilts
//!
//! A layout tilts the vehicle action mix (parking lots: mostly parked; intersections: more
//! turns). The per-layout distribution is `p_L(a) ∝ q(a) · tilt_L(a)`; the base `q` is solved
//! once per simulator by iterative proportional fitting so that the pool-wide mix —
//! layouts weighted by their share of vehicles — equals the configured
//! [`SimConfig::vehicle_actions`]. Pedestrian and cyclist actions follow their configured
//! shares in every layout.
//!
//! # Trajectories
//!
//! Constant speed along a path of straight run, circular arc (±90° for turns, 180° for
//! U-turns) and straight exit, in closed form. Arcs are sized so that a turn is complete one
//! step before the horizon ends: the last segment of a left turn points 90° left of the
//! initial heading, exactly.

use crate::SimClass;
use std::f32::consts::{FRAC_PI_2, PI};
use tessera_core::Action;

use crate::config::SimConfig;
use crate::rng::SimRng;
use crate::streets::{Pose, SimContext, SimLayout};

/// Relative actor density per layout (scaled so the pool mean is the configured mean).
const REL_DENSITY: [f64; SimLayout::COUNT] = [0.35, 1.0, 3.0, 1.5];

/// Class mix `[vehicle, pedestrian, cyclist]` per layout.
const CLASS_MIX: [[f64; 3]; SimLayout::COUNT] =
    [[0.88, 0.05, 0.07], [0.70, 0.20, 0.10], [0.86, 0.12, 0.02], [0.56, 0.34, 0.10]];

/// Vehicle action tilt per layout, `[stationary, straight, left, right, u_turn]`.
const VEHICLE_TILT: [[f64; 5]; SimLayout::COUNT] = [
    [0.9, 1.6, 0.35, 0.35, 0.6],
    [0.9, 1.0, 2.6, 2.6, 1.6],
    [2.2, 0.5, 0.6, 0.6, 0.5],
    [1.0, 0.9, 1.4, 1.4, 1.0],
];

/// Per-simulator behaviour tables derived from the config.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Behaviour {
    /// Expected actors per scene of each layout (before the density factors).
    pub lambda: [f64; SimLayout::COUNT],
    /// Vehicle action distribution per layout.
    vehicle: [[f64; 5]; SimLayout::COUNT],
    pedestrian: [f64; 5],
    cyclist: [f64; 5],
}

impl Behaviour {
    pub fn new(cfg: &SimConfig) -> Self {
        let shares = cfg.layout_shares.as_array();
        let norm: f64 = shares.iter().zip(REL_DENSITY).map(|(s, r)| s * r).sum();
        let lambda = REL_DENSITY.map(|r| cfg.mean_actors_per_scene * r / norm);
        // Weight of each layout in the pool's vehicles.
        let w: [f64; SimLayout::COUNT] = std::array::from_fn(|l| shares[l] * lambda[l] * CLASS_MIX[l][0]);
        let target = cfg.vehicle_actions.as_array();
        let mut q = target;
        let dist = |q: &[f64; 5], l: usize| {
            let raw: [f64; 5] = std::array::from_fn(|a| q[a] * VEHICLE_TILT[l][a]);
            let z: f64 = raw.iter().sum();
            raw.map(|x| if z > 0.0 { x / z } else { 0.0 })
        };
        let wsum: f64 = w.iter().sum();
        for _ in 0..500 {
            let mut achieved = [0.0; 5];
            for (l, &wl) in w.iter().enumerate() {
                let p = dist(&q, l);
                for a in 0..5 {
                    achieved[a] += wl / wsum * p[a];
                }
            }
            let mut worst = 0.0f64;
            for a in 0..5 {
                if achieved[a] > 0.0 {
                    worst = worst.max((achieved[a] - target[a]).abs());
                    q[a] *= target[a] / achieved[a];
                }
            }
            if worst < 1e-12 {
                break;
            }
        }
        let vehicle = std::array::from_fn(|l| dist(&q, l));
        Self {
            lambda,
            vehicle,
            pedestrian: cfg.pedestrian_actions.as_array(),
            cyclist: cfg.cyclist_actions.as_array(),
        }
    }

    /// The class mix of a layout.
    pub fn class_mix(layout: SimLayout) -> &'static [f64; 3] {
        &CLASS_MIX[layout.index()]
    }

    /// The action distribution of a class in a layout.
    pub fn actions(&self, class: SimClass, layout: SimLayout) -> &[f64; 5] {
        match class {
            SimClass::Vehicle => &self.vehicle[layout.index()],
            SimClass::Pedestrian => &self.pedestrian,
            SimClass::Cyclist => &self.cyclist,
        }
    }
}

/// Box size `(length, width)` in metres: cars, vans and trucks/buses; people; bicycles.
pub(crate) fn size(class: SimClass, context: SimContext, rng: &mut SimRng) -> (f32, f32) {
    let (l, w) = match class {
        SimClass::Vehicle => {
            let kind = if context == SimContext::ParkingSlot {
                rng.categorical(&[0.85, 0.15])
            } else {
                rng.categorical(&[0.75, 0.18, 0.07])
            };
            match kind {
                0 => (rng.gaussian(4.6, 0.3), rng.gaussian(1.88, 0.08)),
                1 => (rng.gaussian(5.3, 0.3), rng.gaussian(2.05, 0.08)),
                _ => (rng.range(8.0, 12.5), rng.gaussian(2.5, 0.06)),
            }
        }
        SimClass::Pedestrian => (rng.gaussian(0.72, 0.1), rng.gaussian(0.7, 0.1)),
        SimClass::Cyclist => (rng.gaussian(1.8, 0.1), rng.gaussian(0.7, 0.08)),
    };
    (l.max(0.3) as f32, w.max(0.3) as f32)
}

/// Speed (m/s) for an action; 0 for stationary.
pub(crate) fn speed(class: SimClass, action: Action, context: SimContext, rng: &mut SimRng) -> f32 {
    let v = match (class, action) {
        (_, Action::Stationary) => 0.0,
        (SimClass::Vehicle, Action::Straight) => match context {
            SimContext::LotAisle => rng.range(1.5, 4.0),
            SimContext::Junction => rng.range(4.0, 12.0),
            _ => rng.range(6.0, 15.0),
        },
        (SimClass::Vehicle, Action::Left | Action::Right) => rng.range(3.5, 8.0),
        (SimClass::Vehicle, Action::UTurn) => rng.range(4.5, 7.0),
        (SimClass::Pedestrian, _) => rng.range(0.8, 1.8),
        (SimClass::Cyclist, Action::Straight) => rng.range(3.0, 7.0),
        (SimClass::Cyclist, _) => rng.range(2.5, 5.0),
    };
    v as f32
}

/// Future centre positions at `step_s, 2·step_s, …, steps·step_s`.
pub(crate) fn trajectory(
    pose: Pose,
    speed: f32,
    action: Action,
    class: SimClass,
    (steps, step_s): (usize, f32),
    rng: &mut SimRng,
) -> Vec<[f32; 2]> {
    if action == Action::Stationary || speed <= 0.0 {
        return vec![[pose.x, pose.y]; steps];
    }
    let (angle, r_range): (f32, (f64, f64)) = match (action, class) {
        (Action::Straight, _) => (0.0, (1.0, 1.0)),
        (Action::Left, SimClass::Pedestrian) => (FRAC_PI_2, (0.6, 2.0)),
        (Action::Right, SimClass::Pedestrian) => (-FRAC_PI_2, (0.6, 2.0)),
        (Action::UTurn, SimClass::Pedestrian) => (PI, (0.3, 0.8)),
        (Action::Left, _) => (FRAC_PI_2, (5.0, 12.0)),
        (Action::Right, _) => (-FRAC_PI_2, (5.0, 12.0)),
        (Action::UTurn, _) => (PI, (4.0, 6.0)),
        (Action::Stationary, _) => unreachable!("handled above"),
    };
    // The turn must be complete one step before the horizon.
    let reach = speed * step_s * (steps as f32 - 1.0);
    let (run, radius) = if angle == 0.0 {
        (f32::INFINITY, 1.0)
    } else {
        let radius = (rng.range(r_range.0, r_range.1) as f32).min(0.8 * reach / angle.abs());
        let arc = radius * angle.abs();
        (rng.uniform() as f32 * (reach - arc).max(0.0), radius)
    };
    let (c, s) = (pose.heading.cos(), pose.heading.sin());
    (1..=steps)
        .map(|k| {
            let [lx, ly] = path_point(speed * step_s * k as f32, run, radius, angle);
            [pose.x + lx * c - ly * s, pose.y + lx * s + ly * c]
        })
        .collect()
}

/// The point at arc length `d` of the path: straight for `run`, an arc of `radius` turning by
/// `angle` (left positive), then straight; local frame, starting at the origin heading +x.
fn path_point(d: f32, run: f32, radius: f32, angle: f32) -> [f32; 2] {
    if d <= run {
        return [d, 0.0];
    }
    let sign = angle.signum();
    let arc = radius * angle.abs();
    let a = ((d - run) / radius).min(angle.abs());
    let p = [run + radius * a.sin(), sign * radius * (1.0 - a.cos())];
    if d - run <= arc {
        return p;
    }
    let rest = d - run - arc;
    [p[0] + rest * angle.cos(), p[1] + rest * angle.sin()]
}

/// The true behavioural ambiguity of an actor in `[0, 1]` before perception effects:
/// parked cars are near-certain, U-turns are the most ambiguous.
pub(crate) fn ambiguity_base(class: SimClass, action: Action, context: SimContext) -> f32 {
    use SimContext as C;
    match (class, action) {
        (SimClass::Vehicle, Action::Stationary) => match context {
            C::Kerbside | C::ParkingSlot => 0.03,
            C::StopLine => 0.45,
            _ => 0.25,
        },
        (SimClass::Vehicle, Action::Straight) => match context {
            C::Junction => 0.5,
            C::LotAisle => 0.3,
            _ => 0.2,
        },
        (SimClass::Vehicle, Action::Left | Action::Right) => {
            if context == C::Junction {
                0.62
            } else {
                0.52
            }
        }
        (SimClass::Vehicle, Action::UTurn) => 0.85,
        (SimClass::Pedestrian, Action::Stationary) => match context {
            C::Crosswalk => 0.5,
            C::LotAisle => 0.2,
            _ => 0.15,
        },
        (SimClass::Pedestrian, Action::Straight) => match context {
            C::Crosswalk => 0.45,
            C::LotAisle => 0.35,
            _ => 0.3,
        },
        (SimClass::Pedestrian, Action::Left | Action::Right) => 0.55,
        (SimClass::Pedestrian, Action::UTurn) => 0.7,
        (SimClass::Cyclist, Action::Stationary) => {
            if context == C::StopLine {
                0.45
            } else {
                0.3
            }
        }
        (SimClass::Cyclist, Action::Straight) => {
            if context == C::Junction {
                0.5
            } else {
                0.3
            }
        }
        (SimClass::Cyclist, Action::Left | Action::Right) => 0.6,
        (SimClass::Cyclist, Action::UTurn) => 0.8,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibrated_tilts_reproduce_the_configured_pool_mix() {
        let cfg = SimConfig::default();
        let b = Behaviour::new(&cfg);
        let shares = cfg.layout_shares.as_array();
        let mut pooled = [0.0; 5];
        let mut total = 0.0;
        for l in SimLayout::ALL {
            let w = shares[l.index()] * b.lambda[l.index()] * CLASS_MIX[l.index()][0];
            total += w;
            for (a, p) in b.actions(SimClass::Vehicle, l).iter().enumerate() {
                pooled[a] += w * p;
            }
        }
        for (a, &t) in cfg.vehicle_actions.as_array().iter().enumerate() {
            assert!((pooled[a] / total - t).abs() < 1e-9, "action {a}");
        }
        // Parking lots park more than straight roads.
        let park = b.actions(SimClass::Vehicle, SimLayout::ParkingLot)[0];
        assert!(park > b.actions(SimClass::Vehicle, SimLayout::StraightRoad)[0] + 0.2);
        // Mean actors per scene over layouts is the configured mean.
        let mean: f64 = shares.iter().zip(b.lambda).map(|(s, l)| s * l).sum();
        assert!((mean - 20.0).abs() < 1e-9);
    }

    #[test]
    fn turns_end_at_their_angle_and_keep_their_speed() {
        let mut rng = SimRng::from_seed(3);
        let pose = Pose { x: 1.0, y: 2.0, heading: 0.4 };
        for (action, angle) in [
            (Action::Straight, 0.0),
            (Action::Left, FRAC_PI_2),
            (Action::Right, -FRAC_PI_2),
            (Action::UTurn, PI),
        ] {
            for _ in 0..50 {
                let v = rng.range(3.0, 8.0) as f32;
                let t = trajectory(pose, v, action, SimClass::Vehicle, (6, 0.5), &mut rng);
                let [a, b] = [t[4], t[5]];
                let h = (b[1] - a[1]).atan2(b[0] - a[0]);
                let turned = crate::streets::wrap(h - pose.heading);
                assert!((turned.abs() - angle.abs()).abs() < 1e-3, "{action}: {turned}");
                let step = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                assert!((step - v * 0.5).abs() < 1e-3);
            }
        }
        let still = trajectory(pose, 0.0, Action::Stationary, SimClass::Vehicle, (6, 0.5), &mut rng);
        assert_eq!(still, vec![[1.0, 2.0]; 6]);
    }
}
