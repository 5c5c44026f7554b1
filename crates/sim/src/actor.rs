//! A simulated ground-truth actor ([`SimActor`]) and its simulator-only difficulty: the
//! record the scene generator ([`crate::scene`]), the simulated detector
//! ([`crate::detector`]) and the embedding ([`crate::embedding`]) all read, kept apart so
//! that none of them imports another through it.

use crate::SimClass;
use serde::Serialize;
use tessera_core::{Action, RotatedBox};

use crate::streets::SimContext;

/// A simulated actor's true difficulty: simulator-only ground truth (no worker publishes it),
/// for evaluating what a selector picked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimDifficulty {
    /// The simulated detector's confidence in this actor, `[0, 1]`: high for near, well-seen
    /// actors, low for far, occluded ones. Below [`SimConfig::detection_threshold`](crate::SimConfig::detection_threshold) the actor
    /// is missed.
    pub detection_confidence: f32,
    /// Behavioural ambiguity, `[0, 1]`: 0 for a parked car, ~0.85 for a U-turn.
    pub ambiguity: f32,
}

/// A simulated ground-truth actor.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimActor {
    /// Unique across the pool: `scene_index · 4096 + position in the scene`
    /// ([`TRACK_IDS_PER_SCENE`](crate::TRACK_IDS_PER_SCENE)); unique for scene indices below 2⁵².
    pub track_id: u64,
    /// The class.
    pub class: SimClass,
    /// The true box (ego frame).
    pub bbox: RotatedBox,
    /// The action over the prediction horizon.
    pub action: Action,
    /// Where in the layout the actor is.
    pub context: SimContext,
    /// Speed (m/s); 0 for stationary actors.
    pub speed_mps: f32,
    /// Distance of the box centre from the SDV at the origin (m).
    pub distance_m: f32,
    /// Fraction of the actor hidden from the SDV's LiDAR, `[0, 0.97]`.
    pub occlusion: f32,
    /// Simulated LiDAR returns on the actor: falling with distance², scaled by visibility.
    pub lidar_points: u32,
    /// Future centre positions at `step, 2·step, …, horizon` (6 points by default),
    /// consistent with `action` and `speed_mps`.
    pub future: Vec<[f32; 2]>,
    /// True difficulty (simulator-only metadata).
    pub difficulty: SimDifficulty,
}
