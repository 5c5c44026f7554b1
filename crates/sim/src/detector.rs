//! The simulated P&P model's outputs: post-NMS detections with Gaussian-mixture mode weights,
//! a LearnLoss-style predicted loss, embeddings, and the blobs the anchor map is rendered
//! from.
//!
//! # The model's view and informativeness
//!
//! Every actor has a true [`ModelView`] — detector confidence (from LiDAR points), anchor
//! blur (from distance and occlusion) and behavioural ambiguity. The simulated model reports
//! `ι · true + (1 − ι) · phantom`, where `ι` is [`SimConfig::informativeness`] and the phantom
//! is the true view of a random actor from independent calibration scenes: at `ι = 0` the
//! model's uncertainty has the pool's marginal level and nothing to do with the actor.
//! Misses (which actors get a detection at all) always follow the *true* confidence: they are
//! the detector's errors, not its uncertainty.

use crate::SimClass;
use serde::Serialize;
use tessera_core::RotatedBox;

use crate::actor::SimActor;
use crate::anchors::Blob;
use crate::config::SimConfig;
use crate::embedding::Projection;
use crate::rng::SimRng;

/// One simulated post-NMS detection.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimDetection {
    /// Per-scene id, `0..n`, in order of decreasing score.
    pub det_id: u32,
    /// The detected class (pedestrians and cyclists are sometimes confused when poorly seen).
    pub class: SimClass,
    /// Confidence in `(0, 1]`.
    pub score: f32,
    /// The box: the true box plus noise growing with distance and poor visibility (true
    /// positives), or a plausible box where nothing is (false positives).
    pub bbox: RotatedBox,
    /// The K Gaussian-mixture mode weights (K = [`SimConfig::mixture_modes`]); finite, in
    /// `[0, 1]`, summing to 1 within 1e-6.
    pub mixture_weights: Vec<f32>,
    /// A LearnLoss head's predicted loss (≥ 0): the model's difficulty times log-normal noise.
    pub predicted_loss: f32,
    /// Per-detection embedding; empty unless [`SimConfig::detection_embedding_dim`] > 0.
    pub embedding: Vec<f32>,
    /// The ground-truth actor this detection is of, `None` for a false positive.
    /// **Simulator-only metadata for tests**: inference workers do not publish it.
    pub matched_track: Option<u64>,
}

/// What an inference worker would publish for a scene (apart from the anchor map, which is
/// rendered on demand by [`SimScene::fill_anchor_map`](crate::SimScene::fill_anchor_map)).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimOutputs {
    /// Post-NMS detections, by decreasing score.
    pub detections: Vec<SimDetection>,
    /// The scene embedding for Core-Set ([`SimConfig::scene_embedding_dim`], 128 by default).
    pub scene_embedding: Vec<f32>,
}

/// The uncertainty-relevant view of an actor, true or as the model reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ModelView {
    /// Detector confidence, `[0, 1]`.
    pub conf: f32,
    /// Anchor-blob blur (m).
    pub blur: f32,
    /// Behavioural ambiguity, `[0, 1]`.
    pub ambiguity: f32,
}

impl ModelView {
    /// The true view of an actor.
    pub fn of(a: &SimActor) -> Self {
        Self {
            conf: a.difficulty.detection_confidence,
            blur: 0.35 + 0.012 * a.distance_m + 0.5 * a.occlusion,
            ambiguity: a.difficulty.ambiguity,
        }
    }

    fn mix(self, other: Self, iota: f32) -> Self {
        let m = |a: f32, b: f32| iota * a + (1.0 - iota) * b;
        Self {
            conf: m(self.conf, other.conf),
            blur: m(self.blur, other.blur),
            ambiguity: m(self.ambiguity, other.ambiguity),
        }
    }
}

/// Everything the model simulation needs besides the scene.
pub(crate) struct ModelCtx<'a> {
    pub cfg: &'a SimConfig,
    /// True views of calibration actors (empty when informativeness is 1).
    pub phantoms: &'a [ModelView],
    pub det_projection: &'a Projection,
}

/// Simulates detections and anchor blobs for a scene's actors.
/// `rng` drives everything but embedding noise, which comes from `emb_rng` so that turning
/// embeddings on or off changes nothing else.
pub(crate) fn simulate(
    ctx: &ModelCtx<'_>,
    actors: &[SimActor],
    rng: &mut SimRng,
    emb_rng: &mut SimRng,
) -> (Vec<SimDetection>, Vec<Blob>) {
    let cfg = ctx.cfg;
    let iota = cfg.informativeness as f32;
    let threshold = cfg.detection_threshold as f32;
    let k = cfg.mixture_modes as usize;
    let mut dets = Vec::with_capacity(actors.len() + 4);
    let mut blobs = Vec::with_capacity(actors.len() + 8);
    for a in actors {
        let truth = ModelView::of(a);
        let view = if ctx.phantoms.is_empty() || iota >= 1.0 {
            truth
        } else {
            truth.mix(ctx.phantoms[rng.below(ctx.phantoms.len() as u64) as usize], iota)
        };
        blobs.push(Blob::new(&a.bbox, a.class, view.conf, view.blur));
        if a.class != SimClass::Vehicle {
            let other =
                if a.class == SimClass::Pedestrian { SimClass::Cyclist } else { SimClass::Pedestrian };
            blobs.push(Blob::new(&a.bbox, other, 1.2 * view.conf * (1.0 - view.conf), view.blur));
        }
        let q = truth.conf;
        if q < threshold {
            continue;
        }
        let class = if a.class != SimClass::Vehicle && rng.bernoulli((0.3 * (1.0 - q)) as f64) {
            if a.class == SimClass::Pedestrian { SimClass::Cyclist } else { SimClass::Pedestrian }
        } else {
            a.class
        };
        let poor = (1.0 - q) as f64;
        let pos_sd = 0.05 + 0.004 * a.distance_m as f64 + 0.3 * poor;
        let size_sd = 0.04 + 0.1 * poor;
        let b = &a.bbox;
        let bbox = RotatedBox::new(
            b.x() + rng.gaussian(0.0, pos_sd) as f32,
            b.y() + rng.gaussian(0.0, pos_sd) as f32,
            b.length() * rng.gaussian(0.0, size_sd).exp() as f32,
            b.width() * rng.gaussian(0.0, size_sd).exp() as f32,
            b.heading() + rng.gaussian(0.0, 0.02 + 0.2 * poor) as f32,
        )
        .expect("noisy boxes stay finite and positive");
        let mixture_weights = mixture(view.ambiguity, k, rng);
        let predicted_loss = loss(view.ambiguity, view.conf, rng);
        let features = [
            f32::from(class == SimClass::Vehicle),
            f32::from(class == SimClass::Pedestrian),
            f32::from(class == SimClass::Cyclist),
            view.conf,
            view.ambiguity,
            (a.lidar_points as f32 + 1.0).ln() / 8.0,
            a.distance_m / 50.0,
            a.speed_mps / 10.0,
        ];
        let embedding = ctx.det_projection.project(&features, 0.1, emb_rng);
        dets.push(SimDetection {
            det_id: 0,
            class,
            score: view.conf.max(1e-3),
            bbox,
            mixture_weights,
            predicted_loss,
            embedding,
            matched_track: Some(a.track_id),
        });
    }
    false_positives(ctx, actors.len(), (rng, emb_rng), &mut dets, &mut blobs);
    clutter(cfg, rng, &mut blobs);
    // Post-NMS order: decreasing score, ties in generation order (stable sort).
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));
    for (i, d) in dets.iter_mut().enumerate() {
        d.det_id = i as u32;
    }
    (dets, blobs)
}

fn random_box(cfg: &SimConfig, class: SimClass, rng: &mut SimRng) -> RotatedBox {
    let r = cfg.extent.rect();
    let (l, w) = match class {
        SimClass::Vehicle => (rng.gaussian(4.5, 0.5).max(2.0), rng.gaussian(1.9, 0.2).max(1.0)),
        SimClass::Pedestrian => (rng.range(0.4, 1.0), rng.range(0.4, 1.0)),
        SimClass::Cyclist => (rng.range(1.4, 2.0), rng.range(0.5, 0.9)),
    };
    RotatedBox::new(
        rng.range(r.x_min, r.x_max) as f32,
        rng.range(r.y_min, r.y_max) as f32,
        l as f32,
        w as f32,
        rng.range(-std::f64::consts::PI, std::f64::consts::PI) as f32,
    )
    .expect("random boxes are finite and positive")
}

fn false_positives(
    ctx: &ModelCtx<'_>,
    n_actors: usize,
    (rng, emb_rng): (&mut SimRng, &mut SimRng),
    dets: &mut Vec<SimDetection>,
    blobs: &mut Vec<Blob>,
) {
    let cfg = ctx.cfg;
    let lambda = cfg.false_positives_per_scene + 0.02 * n_actors as f64;
    let n = if cfg.false_positives_per_scene == 0.0 { 0 } else { rng.poisson(lambda) };
    let t = cfg.detection_threshold;
    for _ in 0..n {
        let class = SimClass::ALL[rng.categorical(&[0.5, 0.35, 0.15])];
        let bbox = random_box(cfg, class, rng);
        let score = rng.range(t, (t + 0.35).min(0.99)) as f32;
        let ambiguity = rng.range(0.2, 0.9) as f32;
        blobs.push(Blob::new(&bbox, class, score, 0.5));
        let mixture_weights = mixture(ambiguity, cfg.mixture_modes as usize, rng);
        let predicted_loss = loss(ambiguity, score, rng) * 1.5;
        let features = [
            f32::from(class == SimClass::Vehicle),
            f32::from(class == SimClass::Pedestrian),
            f32::from(class == SimClass::Cyclist),
            score,
            ambiguity,
            rng.range(0.0, 0.5) as f32,
            bbox.x().hypot(bbox.y()) / 50.0,
            rng.range(0.0, 0.5) as f32,
        ];
        let embedding = ctx.det_projection.project(&features, 0.1, emb_rng);
        dets.push(SimDetection {
            det_id: 0,
            class,
            score,
            bbox,
            mixture_weights,
            predicted_loss,
            embedding,
            matched_track: None,
        });
    }
}

/// Uncertain blobs with no detection (vegetation, poles, reflections).
fn clutter(cfg: &SimConfig, rng: &mut SimRng, blobs: &mut Vec<Blob>) {
    let n = if cfg.clutter_per_scene == 0.0 { 0 } else { rng.poisson(cfg.clutter_per_scene) };
    for _ in 0..n {
        let class = SimClass::ALL[rng.categorical(&[0.4, 0.4, 0.2])];
        let bbox = random_box(cfg, class, rng);
        blobs.push(Blob::new(&bbox, class, rng.range(0.1, 0.45) as f32, 0.4));
    }
}

/// K mixture weights whose entropy grows with `ambiguity`: near one-hot at 0, near uniform
/// at 1. Softmax of `−slope · distance_k` (plus noise), the dominant mode at a random slot;
/// the dominant weight is set to `1 − Σ others` so the weights sum to 1 within 1e-7.
pub(crate) fn mixture(ambiguity: f32, k: usize, rng: &mut SimRng) -> Vec<f32> {
    if k == 1 {
        return vec![1.0];
    }
    let slope = mixture_slope(ambiguity.clamp(0.0, 1.0) as f64);
    let mut logits = vec![0.0f64; k];
    let primary = rng.below(k as u64) as usize;
    let mut rank = 0usize;
    for (i, l) in logits.iter_mut().enumerate() {
        if i == primary {
            continue;
        }
        let distance = 1.0 + 0.6 * rank as f64 + rng.range(0.0, 0.6);
        *l = -slope * distance + rng.gaussian(0.0, 0.25);
        rank += 1;
    }
    let top = logits.iter().copied().fold(f64::MIN, f64::max);
    let exps: Vec<f64> = logits.iter().map(|l| (l - top).exp()).collect();
    let z: f64 = exps.iter().sum();
    let mut w: Vec<f32> = exps.iter().map(|e| (e / z) as f32).collect();
    let argmax = (0..k).max_by(|&i, &j| w[i].total_cmp(&w[j]).then(j.cmp(&i))).unwrap_or(0);
    let others: f64 = w.iter().enumerate().filter(|&(i, _)| i != argmax).map(|(_, &x)| x as f64).sum();
    w[argmax] = (1.0 - others) as f32;
    w
}

/// Logit slope per unit of mode distance: piecewise linear in the ambiguity, calibrated so
/// that the mean entropy (K = 6) is ≈ 0.006 nats at 0.03 (parked), ≈ 0.2 at 0.2 (straight),
/// ≈ 0.6 at 0.45, ≈ 0.95 at 0.6 (turning at a junction), ≈ 1.5 at 0.85 (U-turn), ≈ 1.75 at 1.
fn mixture_slope(a: f64) -> f64 {
    const KNOTS: [(f64, f64); 6] =
        [(0.0, 6.5), (0.2, 2.6), (0.45, 1.65), (0.6, 1.2), (0.85, 0.6), (1.0, 0.15)];
    for w in KNOTS.windows(2) {
        let ((a0, s0), (a1, s1)) = (w[0], w[1]);
        if a <= a1 {
            return s0 + (s1 - s0) * (a - a0) / (a1 - a0);
        }
    }
    KNOTS[KNOTS.len() - 1].1
}

/// The LearnLoss head's prediction: higher for ambiguous and poorly seen actors.
fn loss(ambiguity: f32, conf: f32, rng: &mut SimRng) -> f32 {
    let base = 0.3 + 4.0 * ambiguity * ambiguity + 2.5 * (1.0 - conf);
    (base as f64 * rng.lognormal_mean_one(0.4)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_core::entropy::{categorical_entropy, check_mixture};

    #[test]
    fn mixture_entropy_rises_with_ambiguity_and_weights_are_valid() {
        let mut rng = SimRng::from_seed(5);
        let mut last = -1.0;
        for a in [0.0f32, 0.2, 0.4, 0.6, 0.8, 1.0] {
            let mean: f32 = (0..400)
                .map(|_| {
                    let w = mixture(a, 6, &mut rng);
                    check_mixture(&w).unwrap();
                    let s: f64 = w.iter().map(|&x| x as f64).sum();
                    assert!((s - 1.0).abs() <= 1e-6, "{s}");
                    categorical_entropy(&w).unwrap()
                })
                .sum::<f32>()
                / 400.0;
            assert!(mean > last, "ambiguity {a}: {mean} <= {last}");
            last = mean;
        }
        assert!(last > 1.5, "near-uniform at ambiguity 1: {last}");
        assert_eq!(mixture(0.5, 1, &mut rng), vec![1.0]);
    }
}
