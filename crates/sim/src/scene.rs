//! Simulated ground truth: [`SimScene`] and the generator that places [`SimActor`]s
//! in a layout, occludes them and counts their LiDAR points.

use crate::SimClass;
use serde::Serialize;
use tessera_core::{Action, LogId, RotatedBox, SceneId};

use crate::actor::{SimActor, SimDifficulty};
use crate::anchors::{AnchorMapError, AnchorPlan};
use crate::behaviour::{self, Behaviour};
use crate::config::{SimConfig, TRACK_IDS_PER_SCENE};
use crate::detector::SimOutputs;
use crate::rng::SimRng;
use crate::streets::{LaneSlot, Plan, Pose, SimContext, SimLayout, take};

/// Actor counts of a scene per class and action.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SimCounts {
    /// `[class][action]`, indexed by `SimClass::index()` and `Action::index()`.
    pub by_class_action: [[u32; Action::COUNT]; SimClass::COUNT],
}

impl SimCounts {
    /// All actors.
    pub fn total(&self) -> u32 {
        self.by_class_action.iter().flatten().sum()
    }
    /// Actors of one class.
    pub fn class(&self, class: SimClass) -> u32 {
        self.by_class_action[class.index()].iter().sum()
    }
    /// Actors of one class doing one action.
    pub fn get(&self, class: SimClass, action: Action) -> u32 {
        self.by_class_action[class.index()][action.index()]
    }
    /// Actors doing one action, any class.
    pub fn action(&self, action: Action) -> u32 {
        self.by_class_action.iter().map(|r| r[action.index()]).sum()
    }
}

/// One simulated scene: ground truth, the simulated model's outputs, and what it takes to
/// render the dense anchor map on demand (never stored).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimScene {
    /// The scene id: its index in the pool.
    pub scene_id: SceneId,
    /// The log: `index / scenes_per_log`.
    pub log_id: LogId,
    /// Position within the log.
    pub index_in_log: u32,
    /// Capture time, unix µs UTC (saturating for absurd indices).
    pub timestamp_us: i64,
    /// The road layout.
    pub layout: SimLayout,
    /// Ground-truth actors.
    pub actors: Vec<SimActor>,
    /// What a P&P inference worker would publish (plus simulator-only match metadata).
    pub outputs: SimOutputs,
    /// The simulated map of the scene (its layout's streets, junctions and lot).
    pub map: crate::track::SimMap,
    #[serde(skip)]
    pub(crate) anchors: AnchorPlan,
}

impl SimScene {
    /// Actor counts per class and action.
    pub fn counts(&self) -> SimCounts {
        let mut c = SimCounts::default();
        for a in &self.actors {
            c.by_class_action[a.class.index()][a.action.index()] += 1;
        }
        c
    }

    /// `(classes, rows, cols)` of the anchor map: `[class][row][col]`, row along y from
    /// `y_min`, col along x from `x_min`.
    pub fn anchor_dims(&self) -> (usize, usize, usize) {
        (SimClass::COUNT, self.anchors.rows, self.anchors.cols)
    }

    /// Number of values in the anchor map (`classes · rows · cols`).
    pub fn anchor_map_len(&self) -> usize {
        SimClass::COUNT * self.anchors.rows * self.anchors.cols
    }

    /// Renders the dense per-class anchor probability map into `out` (length
    /// [`Self::anchor_map_len`]), overwriting it. Deterministic: the same scene always
    /// renders the same bytes. Every value is finite and in `[0, 1]`.
    pub fn fill_anchor_map(&self, out: &mut [f32]) -> Result<(), AnchorMapError> {
        self.anchors.fill(out)
    }

    /// The anchor map in a new buffer.
    pub fn anchor_map(&self) -> Vec<f32> {
        let mut v = vec![0.0; self.anchor_map_len()];
        self.anchors.fill(&mut v).expect("buffer has the right length");
        v
    }
}

/// Places, sizes and moves one scene's actors: ground truth only.
pub(crate) fn generate_truth(
    cfg: &SimConfig,
    behaviour: &Behaviour,
    layout: SimLayout,
    density: f64,
    scene_index: u64,
    rng: &mut SimRng,
) -> (Plan, Vec<SimActor>) {
    let mut plan = Plan::build(layout, cfg.extent, rng);
    let max = cfg.max_actors_per_scene as u64;
    let lambda = (behaviour.lambda[layout.index()] * density).min(4.0 * max as f64);
    let n = rng.poisson(lambda).min(max);
    let steps = (cfg.horizon_steps(), cfg.horizon_step_s as f32);
    let mut actors = Vec::with_capacity(n as usize);
    for i in 0..n {
        let class = SimClass::ALL[rng.categorical(Behaviour::class_mix(layout))];
        let action = Action::ALL[rng.categorical(behaviour.actions(class, layout))];
        let (pose, context) = place(&mut plan, class, action, rng);
        let (length, width) = behaviour::size(class, context, rng);
        let heading = pose.heading + rng.gaussian(0.0, 0.03) as f32;
        let pose = Pose { heading, ..pose };
        let speed = behaviour::speed(class, action, context, rng);
        let future = behaviour::trajectory(pose, speed, action, class, steps, rng);
        let bbox = RotatedBox::new(pose.x, pose.y, length, width, heading)
            .expect("simulated boxes are finite and positive");
        actors.push(SimActor {
            track_id: scene_index.wrapping_mul(TRACK_IDS_PER_SCENE).wrapping_add(i),
            class,
            bbox,
            action,
            context,
            speed_mps: speed,
            distance_m: pose.x.hypot(pose.y),
            occlusion: 0.0,
            lidar_points: 0,
            future,
            difficulty: SimDifficulty { detection_confidence: 0.0, ambiguity: 0.0 },
        });
    }
    occlude(&mut actors, plan.static_occlusion, rng);
    for a in &mut actors {
        perceive(a, rng);
    }
    (plan, actors)
}

/// Picks a pose for an actor from the plan's pools, by class, action and layout.
fn place(plan: &mut Plan, class: SimClass, action: Action, rng: &mut SimRng) -> (Pose, SimContext) {
    use SimContext as C;
    let has_junction = !plan.junctions.is_empty();
    let lane = |plan: &mut Plan, rng: &mut SimRng, want_junction: bool| -> (Pose, SimContext) {
        match take_lane(&mut plan.lane_slots, want_junction, rng) {
            Some(s) => (s.pose, if s.to_junction.is_some_and(|d| d < 25.0) { C::Junction } else { C::Lane }),
            None => (plan.free_lane_pose(rng), C::Lane),
        }
    };
    match (class, action) {
        (SimClass::Vehicle, Action::Stationary) => {
            let lot_first = plan.layout == SimLayout::ParkingLot && rng.bernoulli(0.85);
            let queue_first = has_junction && rng.bernoulli(0.45);
            let jam = plan.layout == SimLayout::StraightRoad && rng.bernoulli(0.2);
            if lot_first && let Some(p) = take(&mut plan.lot_slots, rng) {
                return (p, C::ParkingSlot);
            }
            if queue_first && let Some(p) = take(&mut plan.queue_slots, rng) {
                return (p, C::StopLine);
            }
            if !jam && let Some(p) = take(&mut plan.kerb_slots, rng) {
                return (p, C::Kerbside);
            }
            if let Some(p) = take(&mut plan.lot_slots, rng) {
                return (p, C::ParkingSlot);
            }
            if let Some(p) = take(&mut plan.queue_slots, rng) {
                return (p, C::StopLine);
            }
            if let Some(s) = take(&mut plan.lane_slots, rng) {
                return (s.pose, C::Lane);
            }
            (plan.free_lane_pose(rng), C::Lane)
        }
        (SimClass::Vehicle, Action::Straight) => {
            if rng.bernoulli(0.35)
                && let Some(p) = plan.aisle_pose(rng)
            {
                return (p, C::LotAisle);
            }
            lane(plan, rng, false)
        }
        (SimClass::Vehicle, _) => {
            if rng.bernoulli(0.4)
                && let Some(p) = plan.aisle_pose(rng)
            {
                return (p, C::LotAisle);
            }
            let want = has_junction && rng.bernoulli(0.85);
            lane(plan, rng, want)
        }
        (SimClass::Pedestrian, _) => {
            let u = rng.uniform();
            let cross_share = if action == Action::Stationary { 0.3 } else { 0.25 };
            if u < cross_share
                && let Some(p) = plan.crosswalk_pose(rng)
            {
                return (p, C::Crosswalk);
            }
            if u < 0.6
                && let Some(mut p) = plan.aisle_pose(rng)
            {
                p.heading = rng.range(-std::f64::consts::PI, std::f64::consts::PI) as f32;
                return (p, C::LotAisle);
            }
            (plan.sidewalk_pose(rng), C::Sidewalk)
        }
        (SimClass::Cyclist, Action::Stationary) => {
            if has_junction
                && rng.bernoulli(0.6)
                && let Some(p) = take(&mut plan.queue_slots, rng)
            {
                return (p, C::StopLine);
            }
            (plan.sidewalk_pose(rng), C::Sidewalk)
        }
        (SimClass::Cyclist, _) => {
            let want = has_junction && rng.bernoulli(0.5);
            lane(plan, rng, want)
        }
    }
}

/// Draws a lane slot, preferring (up to 8 tries) one that approaches a junction.
fn take_lane(pool: &mut Vec<LaneSlot>, want_junction: bool, rng: &mut SimRng) -> Option<LaneSlot> {
    if pool.is_empty() {
        return None;
    }
    let mut pick = rng.below(pool.len() as u64) as usize;
    if want_junction {
        for _ in 0..8 {
            if pool[pick].to_junction.is_some() {
                break;
            }
            pick = rng.below(pool.len() as u64) as usize;
        }
    }
    Some(pool.swap_remove(pick))
}

/// Occlusion: the angular overlap with every nearer actor, combined as independent partial
/// occluders (`1 − Π(1 − opacity · overlap)`; the roof-mounted LiDAR sees partly over cars),
/// plus a static occluder (buildings, vegetation) drawn per actor.
fn occlude(actors: &mut [SimActor], static_base: f32, rng: &mut SimRng) {
    let n = actors.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| actors[a].distance_m.total_cmp(&actors[b].distance_m).then(a.cmp(&b)));
    let span = |a: &SimActor| {
        let r = 0.35 * a.bbox.length().hypot(a.bbox.width());
        let d = a.distance_m.max(0.5);
        (a.bbox.y().atan2(a.bbox.x()), (r / d).atan())
    };
    let spans: Vec<(f32, f32)> = actors.iter().map(span).collect();
    for (k, &i) in order.iter().enumerate() {
        let (ti, wi) = spans[i];
        let mut visible = 1.0f32;
        for &j in &order[..k] {
            let (tj, wj) = spans[j];
            let delta = crate::streets::wrap(tj - ti);
            let overlap = (wi.min(delta + wj) - (-wi).max(delta - wj)).max(0.0);
            if overlap > 0.0 {
                let opacity = match actors[j].class {
                    SimClass::Vehicle if actors[j].bbox.length() > 7.0 => 0.9,
                    SimClass::Vehicle => 0.6,
                    SimClass::Pedestrian => 0.3,
                    SimClass::Cyclist => 0.25,
                };
                visible *= 1.0 - opacity * (overlap / (2.0 * wi)).min(1.0);
            }
        }
        let u = rng.uniform() as f32;
        visible *= 1.0 - static_base * u * u;
        actors[i].occlusion = (1.0 - visible).clamp(0.0, 0.97);
    }
}

/// LiDAR points and the true detection confidence and ambiguity of an actor.
fn perceive(a: &mut SimActor, rng: &mut SimRng) {
    let (base, half_conf) = match a.class {
        SimClass::Vehicle => (2000.0 * (a.bbox.length() * a.bbox.width()) as f64 / 8.6, 15.0f64),
        SimClass::Pedestrian => (300.0, 6.0),
        SimClass::Cyclist => (350.0, 7.0),
    };
    let d = (a.distance_m as f64).max(4.0);
    let visible = 1.0 - a.occlusion as f64;
    let points = base * (10.0 / d).powi(2) * visible * rng.lognormal_mean_one(0.25);
    a.lidar_points = points.round().min(50_000.0) as u32;
    let z = 1.6 * ((a.lidar_points as f64 + 1.0).ln() - half_conf.ln()) + rng.gaussian(0.0, 0.35);
    // A detector is never certain that nothing is there: confidence floors at 0.12.
    let conf = (0.12 + 0.8795 / (1.0 + (-z).exp())) as f32;
    let base_ambiguity = behaviour::ambiguity_base(a.class, a.action, a.context);
    let ambiguity = (base_ambiguity + 0.15 * (1.0 - conf) + rng.gaussian(0.0, 0.04) as f32).clamp(0.0, 1.0);
    a.difficulty = SimDifficulty { detection_confidence: conf, ambiguity };
}
