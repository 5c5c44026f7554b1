//! What Tessera scores, from the learned model: per detection the K mixture weights
//! (prediction entropy, eq. 11) and the LearnLoss head's predicted loss, per scene the
//! embedding for Core-Set (the trunk features averaged over the scene's detections).
//!
//! [`learned_scene`] substitutes these into a simulated scene, which then goes through the
//! simulator's own message writer ([`SimScene::write_message`]) unchanged: detections (boxes,
//! scores) and the anchor map stay **simulated** — only the prediction outputs are learned.

use candle_core::D;
use tessera_sim::SimScene;

use crate::LearnError;
use crate::features::scene_samples;
use crate::model::{MtpModel, input_tensor};

/// The learned outputs for one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneOutputs {
    /// Per detection, in detection order: K mode probabilities (softmax, sum 1).
    pub mixture_weights: Vec<Vec<f32>>,
    /// Per detection: the LearnLoss head's predicted loss (≥ 0).
    pub predicted_loss: Vec<f32>,
    /// The scene embedding (`hidden` values; zeros for a scene without detections).
    pub scene_embedding: Vec<f32>,
}

/// Runs the model on every detection of `scene`.
pub fn predict_scene(model: &MtpModel, scene: &SimScene) -> Result<SceneOutputs, LearnError> {
    let samples = scene_samples(scene)?;
    let hidden = model.config().hidden;
    if samples.is_empty() {
        return Ok(SceneOutputs {
            mixture_weights: Vec::new(),
            predicted_loss: Vec::new(),
            scene_embedding: vec![0.0; hidden],
        });
    }
    let x = input_tensor(&samples.iter().map(|s| s.features).collect::<Vec<_>>())?;
    let fwd = model.forward(&x)?;
    let mixture_weights = candle_nn::ops::softmax(&fwd.logits, D::Minus1)?.to_vec2::<f32>()?;
    let predicted_loss = fwd.predicted_loss.to_vec1::<f32>()?;
    let scene_embedding = fwd.features.mean(0)?.to_vec1::<f32>()?;
    let out = SceneOutputs { mixture_weights, predicted_loss, scene_embedding };
    let finite = out.mixture_weights.iter().flatten().chain(&out.predicted_loss).chain(&out.scene_embedding);
    if finite.into_iter().any(|v| !v.is_finite()) {
        return Err(LearnError::NonFiniteOutput { scene_id: scene.scene_id.0 });
    }
    Ok(out)
}

/// `scene` with its prediction outputs replaced by the learned model's (see the module docs).
/// The model's modes must equal the scene's mixture size and its width the scene-embedding
/// dimension.
pub fn learned_scene(model: &MtpModel, scene: &SimScene) -> Result<SimScene, LearnError> {
    let out = predict_scene(model, scene)?;
    let mut s = scene.clone();
    if out.scene_embedding.len() != s.outputs.scene_embedding.len() {
        return Err(LearnError::OutputShape {
            what: "scene embedding",
            model: out.scene_embedding.len(),
            simulator: s.outputs.scene_embedding.len(),
        });
    }
    for (d, (w, l)) in
        s.outputs.detections.iter_mut().zip(out.mixture_weights.into_iter().zip(out.predicted_loss))
    {
        if w.len() != d.mixture_weights.len() {
            return Err(LearnError::OutputShape {
                what: "mixture modes",
                model: w.len(),
                simulator: d.mixture_weights.len(),
            });
        }
        d.mixture_weights = w;
        d.predicted_loss = l;
    }
    s.outputs.scene_embedding = out.scene_embedding;
    Ok(s)
}
