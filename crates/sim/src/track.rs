//! The **simulated tracker and map**: what a real P&P model reads besides the current sweep —
//! each detection's observed past (from a tracker over earlier sweeps) and the scene's map —
//! so that a learned predictor (`tessera-learn`) has the inputs a real one has.
//!
//! Both are simulated, like everything in this crate:
//!
//! * [`SimMap`] is the layout the scene's actors were placed in (streets, junction boxes, the
//!   parking lot), published as a read-only map, as an HD map would be.
//! * [`SimScene::observed_past`] is a simulated track: the actor's true past centre positions,
//!   integrated backwards along its heading from its current speed, plus tracking noise that
//!   grows with distance and poor visibility exactly as the simulated detector's box noise
//!   does. Vehicles about to turn or U-turn were braking into the manoeuvre (they were faster
//!   in the past: a constant deceleration of 0.4–1.5 m/s²); other moving actors had a small
//!   random acceleration (σ = 0.4 m/s²); stationary actors did not move. This is the only
//!   behaviour-dependent part of the past, and it is what real drivers do. False positives
//!   have no actor: their "track" is the detection's position plus noise.
//!
//! The past is a pure function of the scene and the detection (its random stream is seeded
//! from the track id and the detection's box), so it is the same however often it is asked
//! for, in whichever process.

use crate::SimClass;
use serde::Serialize;
use tessera_core::Action;

use crate::detector::SimDetection;
use crate::rng::{SimRng, mix64};
use crate::scene::SimScene;
use crate::streets::Plan;
use crate::{SimLayout, TRACK_IDS_PER_SCENE};

/// Observed past states per detection: the positions at `−PAST_STEP_S, −2·PAST_STEP_S, …`.
pub const PAST_STEPS: usize = 4;
/// Time between observed past states (s).
pub const PAST_STEP_S: f32 = 0.5;

/// An axis-aligned street of the simulated map (ego frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimStreet {
    /// The street runs along `x` (`true`) or `y`.
    pub along_x: bool,
    /// Its centre line's fixed coordinate (`y` of an x-street, `x` of a y-street), m.
    pub offset: f32,
    /// Lanes per direction (3.5 m each).
    pub lanes_per_dir: u8,
    /// Whether it has kerbside parking lanes.
    pub parking: bool,
}

/// An axis-aligned rectangle of the simulated map (m, ego frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimArea {
    /// Least x.
    pub x0: f32,
    /// Greatest x.
    pub x1: f32,
    /// Least y.
    pub y0: f32,
    /// Greatest y.
    pub y1: f32,
}

impl SimArea {
    /// The centre.
    pub fn centre(&self) -> [f32; 2] {
        [(self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0]
    }

    /// Whether `(x, y)` lies inside.
    pub fn contains(&self, x: f32, y: f32) -> bool {
        (self.x0..=self.x1).contains(&x) && (self.y0..=self.y1).contains(&y)
    }
}

/// The simulated map of a scene: the layout its actors were placed in.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimMap {
    /// The layout kind.
    pub layout: SimLayout,
    /// Streets.
    pub streets: Vec<SimStreet>,
    /// Junction boxes (street crossings).
    pub junctions: Vec<SimArea>,
    /// The parking lot, if the layout has one.
    pub lot: Option<SimArea>,
}

impl SimMap {
    pub(crate) fn of(plan: &Plan) -> Self {
        let area = |a: &crate::streets::Area| SimArea { x0: a.x0, x1: a.x1, y0: a.y0, y1: a.y1 };
        SimMap {
            layout: plan.layout,
            streets: plan
                .streets
                .iter()
                .map(|s| SimStreet {
                    along_x: s.along_x,
                    offset: s.offset,
                    lanes_per_dir: s.lanes_per_dir,
                    parking: s.parking,
                })
                .collect(),
            junctions: plan.junctions.iter().map(area).collect(),
            lot: plan.lot.as_ref().map(area),
        }
    }
}

impl SimScene {
    /// The ground-truth actor a detection is of (`None` for a false positive).
    pub fn actor_of(&self, det: &SimDetection) -> Option<&crate::SimActor> {
        let track = det.matched_track?;
        let i = track.checked_sub(self.scene_id.0.wrapping_mul(TRACK_IDS_PER_SCENE))?;
        self.actors.get(usize::try_from(i).ok()?).filter(|a| a.track_id == track)
    }

    /// The simulated tracker's observed past of a detection: centre positions at
    /// `−k · PAST_STEP_S`, `k = 1..=PAST_STEPS` (ego frame, m). See the module docs.
    pub fn observed_past(&self, det: &SimDetection) -> [[f32; 2]; PAST_STEPS] {
        let b = &det.bbox;
        let seed = mix64(
            det.matched_track.unwrap_or(u64::MAX)
                ^ mix64(u64::from(b.x().to_bits()) << 32 | u64::from(b.y().to_bits())),
        );
        let mut rng = SimRng::from_seed(seed);
        let Some(actor) = self.actor_of(det) else {
            return std::array::from_fn(|_| {
                [b.x() + rng.gaussian(0.0, 0.3) as f32, b.y() + rng.gaussian(0.0, 0.3) as f32]
            });
        };
        let accel = match (actor.class, actor.action) {
            (_, Action::Stationary) => 0.0,
            (SimClass::Vehicle, Action::Left | Action::Right | Action::UTurn) => rng.range(0.4, 1.5),
            _ => rng.gaussian(0.0, 0.4),
        } as f32;
        let poor = 1.0 - actor.difficulty.detection_confidence;
        let sd = (0.05 + 0.004 * actor.distance_m + 0.3 * poor) as f64;
        let (c, s) = (actor.bbox.heading().cos(), actor.bbox.heading().sin());
        std::array::from_fn(|k| {
            let t = PAST_STEP_S * (k + 1) as f32;
            // Distance travelled in the last t seconds; never negative (an actor does not
            // reverse into its position).
            let d = (actor.speed_mps * t + 0.5 * accel * t * t).max(0.0);
            [
                actor.bbox.x() - d * c + rng.gaussian(0.0, sd) as f32,
                actor.bbox.y() - d * s + rng.gaussian(0.0, sd) as f32,
            ]
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::{SimConfig, Simulator};

    #[test]
    fn pasts_follow_speed_and_are_reproducible() {
        let sim = Simulator::new(SimConfig::default(), 3).unwrap();
        let mut moving = 0;
        for i in 0..40 {
            let scene = sim.scene(i);
            for d in &scene.outputs.detections {
                let past = scene.observed_past(d);
                assert_eq!(past, scene.observed_past(d), "a pure function");
                let Some(a) = scene.actor_of(d) else { continue };
                assert_eq!(Some(a.track_id), d.matched_track);
                let far = past[super::PAST_STEPS - 1];
                let travelled = (far[0] - a.bbox.x()).hypot(far[1] - a.bbox.y());
                let t = super::PAST_STEP_S * super::PAST_STEPS as f32;
                if a.speed_mps == 0.0 {
                    assert!(travelled < 2.5, "a stationary actor stays put: {travelled}");
                } else if a.speed_mps > 5.0 {
                    moving += 1;
                    // Speed · t within the acceleration term and the tracking noise.
                    assert!((travelled - a.speed_mps * t).abs() < 0.75 * t * t + 2.5, "{travelled}");
                }
            }
            assert!(scene.map.streets.iter().all(|s| s.lanes_per_dir >= 1));
        }
        assert!(moving > 20, "{moving}");
    }
}
