//! Simulated embeddings for the Core-Set baseline: fixed random projections (one per
//! simulator, from its seed) of a few interpretable scene or detection features, plus noise.
//!
//! The scene embedding is `P · f + a_log + n`: `f` holds the layout one-hot (weighted 1.5,
//! so scenes of one layout cluster around a centroid), log-scaled actor and detection counts,
//! class and action fractions, the share of actors at junctions and crosswalks, and the mean
//! distance; `a_log` is a per-log appearance vector (σ 0.3: weather, city, sensor), `n` is
//! per-scene noise (σ 0.1). Similar scenes are therefore near each other, and consecutive
//! scenes of a log nearer still.

use crate::SimClass;
use tessera_core::Action;

use crate::actor::SimActor;
use crate::rng::SimRng;
use crate::streets::{SimContext, SimLayout};

/// Scene features fed to the projection.
pub(crate) const SCENE_FEATURES: usize = 17;
/// Detection features fed to the projection.
pub(crate) const DETECTION_FEATURES: usize = 8;

/// A fixed `dim × features` Gaussian projection (entries N(0, 1/features)).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Projection {
    dim: usize,
    features: usize,
    matrix: Vec<f32>,
}

impl Projection {
    pub fn new(dim: usize, features: usize, rng: &mut SimRng) -> Self {
        let sd = 1.0 / (features as f64).sqrt();
        let matrix = (0..dim * features).map(|_| rng.gaussian(0.0, sd) as f32).collect();
        Self { dim, features, matrix }
    }

    /// `P · f` plus N(0, noise_sd) per dimension; empty when `dim` is 0.
    pub fn project(&self, f: &[f32], noise_sd: f64, rng: &mut SimRng) -> Vec<f32> {
        debug_assert_eq!(f.len(), self.features);
        self.matrix
            .chunks_exact(self.features.max(1))
            .take(self.dim)
            .map(|row| {
                row.iter().zip(f).map(|(p, x)| p * x).sum::<f32>() + rng.gaussian(0.0, noise_sd) as f32
            })
            .collect()
    }
}

/// The scene embedding: projection of the scene's features, plus the log's appearance
/// (drawn from `log_rng`) and per-scene noise (from `rng`).
pub(crate) fn scene_embedding(
    projection: &Projection,
    layout: SimLayout,
    actors: &[SimActor],
    detections: usize,
    log_rng: &mut SimRng,
    rng: &mut SimRng,
) -> Vec<f32> {
    let mut f = [0.0f32; SCENE_FEATURES];
    f[layout.index()] = 1.5;
    let n = actors.len() as f32;
    f[4] = (1.0 + n).ln() / 100f32.ln();
    f[5] = (1.0 + detections as f32).ln() / 100f32.ln();
    if !actors.is_empty() {
        for a in actors {
            f[6 + a.class.index()] += 1.0 / n;
            f[9 + a.action.index()] += 1.0 / n;
            if matches!(a.context, SimContext::Junction | SimContext::StopLine | SimContext::Crosswalk) {
                f[14] += 1.0 / n;
            }
            f[15] += a.distance_m / 50.0 / n;
        }
        f[16] =
            actors.iter().filter(|a| a.class == SimClass::Vehicle && a.action == Action::Stationary).count()
                as f32
                / n;
    }
    let mut e = projection.project(&f, 0.1, rng);
    for v in &mut e {
        *v += 0.3 * log_rng.normal() as f32;
    }
    e
}
