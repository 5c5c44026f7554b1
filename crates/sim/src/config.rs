//! [`SimConfig`]: every knob of the simulator, with documented defaults, and its validation.
//!
//! Read from JSON (or any serde format) with unknown fields refused and missing fields taken
//! from the defaults. Nested share tables ([`LayoutShares`], [`ActionShares`]) are all-or-
//! nothing: give every field of a table, or leave the whole table out.

use serde::{Deserialize, Serialize};
use tessera_core::{Action, Domain, ErrorDomain, Extent};

use crate::streets::SimLayout;

/// The largest number of actors one scene may hold; also the stride of track ids
/// (`track_id = scene_index · TRACK_IDS_PER_SCENE + actor_index`).
pub const TRACK_IDS_PER_SCENE: u64 = 4096;

/// Shares of scenes per road layout. Non-negative, summing to 1 (within 1e-3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayoutShares {
    /// [`SimLayout::StraightRoad`]. Default 0.35.
    pub straight_road: f64,
    /// [`SimLayout::Intersection`]. Default 0.25.
    pub intersection: f64,
    /// [`SimLayout::ParkingLot`]. Default 0.15.
    pub parking_lot: f64,
    /// [`SimLayout::UrbanBlock`]. Default 0.25.
    pub urban_block: f64,
}

impl Default for LayoutShares {
    fn default() -> Self {
        Self { straight_road: 0.35, intersection: 0.25, parking_lot: 0.15, urban_block: 0.25 }
    }
}

impl LayoutShares {
    /// The shares in [`SimLayout::ALL`] order.
    pub fn as_array(&self) -> [f64; SimLayout::COUNT] {
        [self.straight_road, self.intersection, self.parking_lot, self.urban_block]
    }
}

/// Shares of one actor class's actions, pool-wide. Non-negative, summing to 1 (within 1e-3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionShares {
    /// [`Action::Stationary`].
    pub stationary: f64,
    /// [`Action::Straight`].
    pub straight: f64,
    /// [`Action::Left`].
    pub left: f64,
    /// [`Action::Right`].
    pub right: f64,
    /// [`Action::UTurn`].
    pub u_turn: f64,
}

impl ActionShares {
    /// The default for vehicles: 0.55 stationary, 0.33 straight, 0.05 left, 0.06 right,
    /// 0.01 U-turn.
    pub const VEHICLE: Self =
        Self { stationary: 0.55, straight: 0.33, left: 0.05, right: 0.06, u_turn: 0.01 };
    /// The default for pedestrians: 0.40 standing, 0.52 walking straight, 0.03 left,
    /// 0.03 right, 0.02 turning back.
    pub const PEDESTRIAN: Self =
        Self { stationary: 0.40, straight: 0.52, left: 0.03, right: 0.03, u_turn: 0.02 };
    /// The default for cyclists: 0.15 stationary, 0.70 straight, 0.06 left, 0.07 right,
    /// 0.02 U-turn.
    pub const CYCLIST: Self =
        Self { stationary: 0.15, straight: 0.70, left: 0.06, right: 0.07, u_turn: 0.02 };

    /// The shares in [`Action::ALL`] order.
    pub fn as_array(&self) -> [f64; Action::COUNT] {
        [self.stationary, self.straight, self.left, self.right, self.u_turn]
    }

    /// The share of one action.
    pub fn of(&self, action: Action) -> f64 {
        self.as_array()[action.index()]
    }
}

/// Every knob of the simulator. Defaults are chosen so that 100,000 scenes hold about
/// 2 million actors, with the long tails of the paper's dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// The BEV area of every scene, ego frame (m). Default `Extent::default()`,
    /// 100 m × 100 m centred on the SDV.
    pub extent: Extent,
    /// Consecutive scenes per log (scene `i` is in log `i / scenes_per_log`). Default 25;
    /// range `1..=10_000`.
    pub scenes_per_log: u32,
    /// Unix time (µs, UTC) of the first scene of log 0. Default 1_600_000_000_000_000
    /// (2020-09-13T12:26:40Z); must be ≥ 0.
    pub epoch_us: i64,
    /// Time between the starts of consecutive logs (µs). Default 3_600_000_000 (1 h); must
    /// exceed `scenes_per_log · (scene_interval_us + scene_interval_jitter_us)`.
    pub log_spacing_us: i64,
    /// Smallest time between consecutive scenes of a log (µs). Default 500_000 (0.5 s);
    /// range `1..=60_000_000`.
    pub scene_interval_us: i64,
    /// Extra time between consecutive scenes, uniform in `0..=jitter` (µs). Default 500_000,
    /// so scenes are 0.5–1 s apart; range `0..=60_000_000`.
    pub scene_interval_jitter_us: i64,
    /// Shares of scenes per road layout. Default [`LayoutShares::default`].
    pub layout_shares: LayoutShares,
    /// Probability that a scene keeps the previous scene's layout within a log (otherwise
    /// it is redrawn from `layout_shares`; every scene's marginal is `layout_shares`).
    /// Default 0.7; range `[0, 1]`.
    pub layout_persistence: f64,
    /// Expected actors per scene over the pool. Default 20.0; range `(0, 1000]`.
    pub mean_actors_per_scene: f64,
    /// σ of the log-normal (mean 1) traffic density shared by a log's scenes. Default 0.6;
    /// range `[0, 3]`.
    pub log_density_sigma: f64,
    /// σ of the log-normal (mean 1) per-scene traffic density. Default 0.45; range `[0, 3]`.
    pub scene_density_sigma: f64,
    /// Hard cap on actors per scene. Default 400; range `1..=4096`
    /// ([`TRACK_IDS_PER_SCENE`]).
    pub max_actors_per_scene: u32,
    /// Pool-wide shares of vehicle actions. Default [`ActionShares::VEHICLE`] (U-turns 1%).
    /// Layouts tilt the mix (parking lots are mostly parked cars, intersections have more
    /// turns); the tilts are calibrated so that the pool matches these shares.
    pub vehicle_actions: ActionShares,
    /// Shares of pedestrian actions. Default [`ActionShares::PEDESTRIAN`].
    pub pedestrian_actions: ActionShares,
    /// Shares of cyclist actions. Default [`ActionShares::CYCLIST`].
    pub cyclist_actions: ActionShares,
    /// Prediction horizon (s). Default 3.0; range `(0, 30]`.
    pub horizon_s: f64,
    /// Time between trajectory points (s); `horizon_s / horizon_step_s` must be an integer
    /// in `2..=100`. Default 0.5 (6 points).
    pub horizon_step_s: f64,
    /// Gaussian-mixture modes K per detection. Default 6; range `1..=64`.
    pub mixture_modes: u32,
    /// How much the simulated model's uncertainty reflects the true difficulty: 1 = fully
    /// (mixture entropy follows behaviour ambiguity, anchor uncertainty follows distance,
    /// LiDAR points and occlusion), 0 = not at all (both drawn from the pool-wide marginal,
    /// independently of the actor). Default 1.0; range `[0, 1]`.
    pub informativeness: f64,
    /// Detector score threshold: an actor whose simulated confidence falls below it is
    /// missed. Default 0.3; range `(0, 1)`.
    pub detection_threshold: f64,
    /// Expected false-positive detections per scene (plus 2% of the scene's actor count).
    /// Default 1.0; range `[0, 100]`.
    pub false_positives_per_scene: f64,
    /// Expected uncertain "clutter" blobs per scene in the anchor maps (bushes, poles: no
    /// detection). Default 3.0; range `[0, 100]`.
    pub clutter_per_scene: f64,
    /// Anchor rows (along y). Default 200; range `1..=4096`.
    pub anchor_rows: u32,
    /// Anchor columns (along x). Default 200; range `1..=4096`.
    pub anchor_cols: u32,
    /// Mean anchor probability over empty background. Default 0.001; range `[0, 0.1]`.
    pub background_probability: f64,
    /// Scene-embedding dimension. Default 128; range `1..=4096`.
    pub scene_embedding_dim: u32,
    /// Per-detection embedding dimension; 0 (the default) turns it off. Range `0..=4096`.
    pub detection_embedding_dim: u32,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            extent: Extent::default(),
            scenes_per_log: 25,
            epoch_us: 1_600_000_000_000_000,
            log_spacing_us: 3_600_000_000,
            scene_interval_us: 500_000,
            scene_interval_jitter_us: 500_000,
            layout_shares: LayoutShares::default(),
            layout_persistence: 0.7,
            mean_actors_per_scene: 20.0,
            log_density_sigma: 0.6,
            scene_density_sigma: 0.45,
            max_actors_per_scene: 400,
            vehicle_actions: ActionShares::VEHICLE,
            pedestrian_actions: ActionShares::PEDESTRIAN,
            cyclist_actions: ActionShares::CYCLIST,
            horizon_s: 3.0,
            horizon_step_s: 0.5,
            mixture_modes: 6,
            informativeness: 1.0,
            detection_threshold: 0.3,
            false_positives_per_scene: 1.0,
            clutter_per_scene: 3.0,
            anchor_rows: 200,
            anchor_cols: 200,
            background_probability: 0.001,
            scene_embedding_dim: 128,
            detection_embedding_dim: 0,
        }
    }
}

/// Why a [`SimConfig`] was refused. Every variant names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimConfigError {
    /// A real-valued field is NaN or infinite.
    #[error("sim config field {field} = {value} is not finite")]
    NotFinite {
        /// The field, dotted for nested tables (`vehicle_actions.u_turn`).
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A real-valued field is outside its range.
    #[error("sim config field {field} = {value} is outside {range}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range, written as in the docs (`"[0, 1]"`, `"(0, 1000]"`).
        range: &'static str,
    },
    /// An integer field is outside its range.
    #[error("sim config field {field} = {value} is outside {min}..={max}")]
    IntOutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: i64,
        /// Smallest allowed value.
        min: i64,
        /// Largest allowed value.
        max: i64,
    },
    /// A share table does not sum to 1.
    #[error("sim config table {field} sums to {sum}, not 1 (tolerance 1e-3)")]
    SharesSum {
        /// The table (`layout_shares`, `vehicle_actions`, ...).
        field: &'static str,
        /// Its sum.
        sum: f64,
    },
    /// `horizon_s` is not a whole number (2..=100) of `horizon_step_s`.
    #[error("sim config horizon_s = {horizon_s} is not 2..=100 whole steps of horizon_step_s = {step_s}")]
    HorizonSteps {
        /// The horizon.
        horizon_s: f64,
        /// The step.
        step_s: f64,
    },
    /// Logs would overlap in time.
    #[error(
        "sim config log_spacing_us = {log_spacing_us} is shorter than a log \
         ({scenes_per_log} scenes of up to {max_interval_us} µs)"
    )]
    LogsOverlap {
        /// The spacing given.
        log_spacing_us: i64,
        /// Scenes per log.
        scenes_per_log: u32,
        /// `scene_interval_us + scene_interval_jitter_us`.
        max_interval_us: i64,
    },
}

impl ErrorDomain for SimConfigError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

fn real(field: &'static str, value: f64, ok: bool, range: &'static str) -> Result<(), SimConfigError> {
    if !value.is_finite() {
        return Err(SimConfigError::NotFinite { field, value });
    }
    if !ok {
        return Err(SimConfigError::OutOfRange { field, value, range });
    }
    Ok(())
}

fn int(field: &'static str, value: i64, min: i64, max: i64) -> Result<(), SimConfigError> {
    if value < min || value > max {
        return Err(SimConfigError::IntOutOfRange { field, value, min, max });
    }
    Ok(())
}

fn shares(table: &'static str, names: &[&'static str], values: &[f64]) -> Result<(), SimConfigError> {
    for (&field, &v) in names.iter().zip(values) {
        real(field, v, v >= 0.0, "[0, 1]")?;
    }
    let sum: f64 = values.iter().sum();
    if (sum - 1.0).abs() > 1e-3 {
        return Err(SimConfigError::SharesSum { field: table, sum });
    }
    Ok(())
}

impl SimConfig {
    /// Checks every field; the first problem found is returned, naming the field.
    pub fn validate(&self) -> Result<(), SimConfigError> {
        let c = self;
        int("scenes_per_log", c.scenes_per_log as i64, 1, 10_000)?;
        int("epoch_us", c.epoch_us, 0, i64::MAX)?;
        int("scene_interval_us", c.scene_interval_us, 1, 60_000_000)?;
        int("scene_interval_jitter_us", c.scene_interval_jitter_us, 0, 60_000_000)?;
        let max_interval_us = c.scene_interval_us + c.scene_interval_jitter_us;
        if c.log_spacing_us <= c.scenes_per_log as i64 * max_interval_us {
            return Err(SimConfigError::LogsOverlap {
                log_spacing_us: c.log_spacing_us,
                scenes_per_log: c.scenes_per_log,
                max_interval_us,
            });
        }
        let l = &c.layout_shares;
        shares(
            "layout_shares",
            &[
                "layout_shares.straight_road",
                "layout_shares.intersection",
                "layout_shares.parking_lot",
                "layout_shares.urban_block",
            ],
            &l.as_array(),
        )?;
        let p = c.layout_persistence;
        real("layout_persistence", p, (0.0..=1.0).contains(&p), "[0, 1]")?;
        let m = c.mean_actors_per_scene;
        real("mean_actors_per_scene", m, m > 0.0 && m <= 1000.0, "(0, 1000]")?;
        for (field, s) in
            [("log_density_sigma", c.log_density_sigma), ("scene_density_sigma", c.scene_density_sigma)]
        {
            real(field, s, (0.0..=3.0).contains(&s), "[0, 3]")?;
        }
        int("max_actors_per_scene", c.max_actors_per_scene as i64, 1, TRACK_IDS_PER_SCENE as i64)?;
        let tables: [(&'static str, [&'static str; 5], &ActionShares); 3] = [
            (
                "vehicle_actions",
                [
                    "vehicle_actions.stationary",
                    "vehicle_actions.straight",
                    "vehicle_actions.left",
                    "vehicle_actions.right",
                    "vehicle_actions.u_turn",
                ],
                &c.vehicle_actions,
            ),
            (
                "pedestrian_actions",
                [
                    "pedestrian_actions.stationary",
                    "pedestrian_actions.straight",
                    "pedestrian_actions.left",
                    "pedestrian_actions.right",
                    "pedestrian_actions.u_turn",
                ],
                &c.pedestrian_actions,
            ),
            (
                "cyclist_actions",
                [
                    "cyclist_actions.stationary",
                    "cyclist_actions.straight",
                    "cyclist_actions.left",
                    "cyclist_actions.right",
                    "cyclist_actions.u_turn",
                ],
                &c.cyclist_actions,
            ),
        ];
        for (table, names, s) in tables {
            shares(table, &names, &s.as_array())?;
        }
        let (h, st) = (c.horizon_s, c.horizon_step_s);
        real("horizon_s", h, h > 0.0 && h <= 30.0, "(0, 30]")?;
        real("horizon_step_s", st, st > 0.0 && st <= h, "(0, horizon_s]")?;
        let steps = h / st;
        if (steps - steps.round()).abs() > 1e-6 || !(2.0..=100.0).contains(&steps.round()) {
            return Err(SimConfigError::HorizonSteps { horizon_s: h, step_s: st });
        }
        int("mixture_modes", c.mixture_modes as i64, 1, 64)?;
        let i = c.informativeness;
        real("informativeness", i, (0.0..=1.0).contains(&i), "[0, 1]")?;
        let t = c.detection_threshold;
        real("detection_threshold", t, t > 0.0 && t < 1.0, "(0, 1)")?;
        for (field, v) in [
            ("false_positives_per_scene", c.false_positives_per_scene),
            ("clutter_per_scene", c.clutter_per_scene),
        ] {
            real(field, v, (0.0..=100.0).contains(&v), "[0, 100]")?;
        }
        int("anchor_rows", c.anchor_rows as i64, 1, 4096)?;
        int("anchor_cols", c.anchor_cols as i64, 1, 4096)?;
        let b = c.background_probability;
        real("background_probability", b, (0.0..=0.1).contains(&b), "[0, 0.1]")?;
        int("scene_embedding_dim", c.scene_embedding_dim as i64, 1, 4096)?;
        int("detection_embedding_dim", c.detection_embedding_dim as i64, 0, 4096)?;
        Ok(())
    }

    /// Trajectory points per actor: `horizon_s / horizon_step_s` (6 by default).
    pub fn horizon_steps(&self) -> usize {
        (self.horizon_s / self.horizon_step_s).round() as usize
    }

    /// The action shares configured for a class.
    pub fn actions_of(&self, class: crate::SimClass) -> &ActionShares {
        match class {
            crate::SimClass::Vehicle => &self.vehicle_actions,
            crate::SimClass::Pedestrian => &self.pedestrian_actions,
            crate::SimClass::Cyclist => &self.cyclist_actions,
        }
    }

    /// Values in one anchor map: `3 × anchor_rows × anchor_cols`.
    pub fn anchor_map_len(&self) -> usize {
        crate::SimClass::COUNT * self.anchor_rows as usize * self.anchor_cols as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_valid() {
        SimConfig::default().validate().unwrap();
        assert_eq!(SimConfig::default().horizon_steps(), 6);
        assert_eq!(SimConfig::default().anchor_map_len(), 120_000);
    }

    #[test]
    fn bad_values_name_their_field() {
        let with = |f: fn(&mut SimConfig)| {
            let mut c = SimConfig::default();
            f(&mut c);
            c.validate().unwrap_err()
        };
        let e = with(|c| c.informativeness = f64::NAN);
        assert!(matches!(e, SimConfigError::NotFinite { field: "informativeness", .. }), "{e}");
        let e = with(|c| c.informativeness = 1.5);
        assert!(matches!(e, SimConfigError::OutOfRange { field: "informativeness", .. }), "{e}");
        let e = with(|c| c.mean_actors_per_scene = f64::INFINITY);
        assert!(matches!(e, SimConfigError::NotFinite { field: "mean_actors_per_scene", .. }));
        let e = with(|c| c.mean_actors_per_scene = 0.0);
        assert!(matches!(e, SimConfigError::OutOfRange { field: "mean_actors_per_scene", .. }));
        let e = with(|c| c.vehicle_actions.u_turn = -0.01);
        assert!(matches!(e, SimConfigError::OutOfRange { field: "vehicle_actions.u_turn", .. }));
        let e = with(|c| c.vehicle_actions.u_turn = 0.2);
        assert!(matches!(e, SimConfigError::SharesSum { field: "vehicle_actions", .. }));
        let e = with(|c| c.layout_shares.urban_block = f64::NAN);
        assert!(matches!(e, SimConfigError::NotFinite { field: "layout_shares.urban_block", .. }));
        let e = with(|c| c.horizon_step_s = 0.7);
        assert!(matches!(e, SimConfigError::HorizonSteps { .. }), "{e}");
        let e = with(|c| c.horizon_step_s = 3.0);
        assert!(matches!(e, SimConfigError::HorizonSteps { .. }), "{e}");
        let e = with(|c| c.mixture_modes = 0);
        assert!(matches!(e, SimConfigError::IntOutOfRange { field: "mixture_modes", .. }));
        let e = with(|c| c.max_actors_per_scene = 5000);
        assert!(matches!(e, SimConfigError::IntOutOfRange { field: "max_actors_per_scene", .. }));
        let e = with(|c| c.log_spacing_us = 1_000_000);
        assert!(matches!(e, SimConfigError::LogsOverlap { .. }), "{e}");
        let e = with(|c| c.detection_threshold = 1.0);
        assert!(matches!(e, SimConfigError::OutOfRange { field: "detection_threshold", .. }));
        let e = with(|c| c.background_probability = -1e-9);
        assert!(e.to_string().contains("background_probability"), "{e}");
    }

    #[test]
    fn json_fills_defaults_and_refuses_unknown_fields() {
        let c: SimConfig = serde_json::from_str(r#"{"informativeness": 0.0}"#).unwrap();
        assert_eq!(c.informativeness, 0.0);
        assert_eq!(c.mixture_modes, 6);
        assert!(serde_json::from_str::<SimConfig>(r#"{"informativness": 0.0}"#).is_err());
        let round: SimConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(round, c);
    }
}
