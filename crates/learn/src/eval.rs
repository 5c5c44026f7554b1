//! Prediction metrics on a fully labeled test set, overall and by high-level action.
//!
//! For each detected ground-truth actor (detection stays simulated: actors the simulated
//! detector missed have no prediction and are counted, not scored), with `ADE_k` the mean
//! Euclidean distance between mode `k`'s trajectory and the truth over the horizon:
//!
//! * `minADE = min_k ADE_k`;
//! * `meanADE = Σ_k π_k · ADE_k`, the expected ADE of a trajectory drawn from the predicted
//!   mixture (the mean over samples of Casas et al.'s evaluation, in closed form over the
//!   mode means).

use candle_core::D;
use serde::Serialize;
use tessera_core::Action;

use crate::LearnError;
use crate::features::Sample;
use crate::model::{MtpModel, input_tensor};

/// Metrics of one group of actors.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct AdeStats {
    /// Actors scored.
    pub actors: u64,
    /// Mean minADE (m).
    pub min_ade: f64,
    /// Mean meanADE (m).
    pub mean_ade: f64,
}

/// A test set's metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Per action, in [`Action::ALL`] order.
    pub by_action: Vec<(Action, AdeStats)>,
    /// Every scored actor.
    pub overall: AdeStats,
    /// Every scored actor that moves.
    pub moving: AdeStats,
}

#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    n: u64,
    min: f64,
    mean: f64,
}

impl Acc {
    fn add(&mut self, min: f64, mean: f64) {
        self.n += 1;
        self.min += min;
        self.mean += mean;
    }
    fn stats(&self) -> AdeStats {
        let d = self.n.max(1) as f64;
        AdeStats { actors: self.n, min_ade: self.min / d, mean_ade: self.mean / d }
    }
}

/// Per-row `(minADE, meanADE)` of `samples` that have a true future, `None` for the rest.
pub fn ade_rows(model: &MtpModel, samples: &[Sample]) -> Result<Vec<Option<(f64, f64)>>, LearnError> {
    let mut out = Vec::with_capacity(samples.len());
    for chunk in samples.chunks(4096) {
        let x = input_tensor(&chunk.iter().map(|s| s.features).collect::<Vec<_>>())?;
        let fwd = model.forward(&x)?;
        let traj4 = fwd.traj.flatten_from(2)?.to_vec3::<f32>()?;
        let probs = candle_nn::ops::softmax(&fwd.logits, D::Minus1)?.to_vec2::<f32>()?;
        for (i, s) in chunk.iter().enumerate() {
            let Some(future) = &s.future else {
                out.push(None);
                continue;
            };
            let mut min = f64::INFINITY;
            let mut mean = 0.0;
            for (k, mode) in traj4[i].iter().enumerate() {
                let ade = future
                    .iter()
                    .enumerate()
                    .map(|(t, y)| {
                        let (dx, dy) = (mode[2 * t] - y[0], mode[2 * t + 1] - y[1]);
                        (dx as f64).hypot(dy as f64)
                    })
                    .sum::<f64>()
                    / future.len() as f64;
                min = min.min(ade);
                mean += probs[i][k] as f64 * ade;
            }
            out.push(Some((min, mean)));
        }
    }
    Ok(out)
}

/// Evaluates `model` on `samples` (every detection of the test scenes).
pub fn evaluate(model: &MtpModel, samples: &[Sample]) -> Result<EvalReport, LearnError> {
    let rows = ade_rows(model, samples)?;
    let mut by = [Acc::default(); Action::COUNT];
    let (mut all, mut moving) = (Acc::default(), Acc::default());
    for (s, r) in samples.iter().zip(rows) {
        let (Some((min, mean)), Some(action)) = (r, s.action) else { continue };
        by[action.index()].add(min, mean);
        all.add(min, mean);
        if action.is_moving() {
            moving.add(min, mean);
        }
    }
    Ok(EvalReport {
        by_action: Action::ALL.iter().map(|&a| (a, by[a.index()].stats())).collect(),
        overall: all.stats(),
        moving: moving.stats(),
    })
}
