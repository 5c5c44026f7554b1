//! The simulated model outputs as Tessera prediction messages (`schemas/prediction-message.json`):
//! what a simulated inference worker publishes.

use tessera_message::{Detection, EncodeError, SceneDims, SceneEncoder, SceneKey, SceneMeta};

use crate::{AnchorMapError, SimConfig, SimScene};

/// The model version simulated workers publish unless told otherwise.
pub const SIM_MODEL_VERSION: &str = "sim-pnp-v1";

/// Why a simulated scene could not be written as a message.
#[derive(Debug, thiserror::Error)]
pub enum SimMessageError {
    /// The encoder refused (buffer too small, bad model version…).
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// The anchor buffer does not match the configuration.
    #[error(transparent)]
    AnchorMap(#[from] AnchorMapError),
    /// A configured size does not fit the message's fields.
    #[error("simulator {field} = {value} does not fit the message header (max {max})")]
    TooLarge {
        /// The config field.
        field: &'static str,
        /// Its value.
        value: u64,
        /// The largest value the message carries.
        max: u64,
    },
}

impl tessera_core::ErrorDomain for SimMessageError {
    fn domain(&self) -> tessera_core::Domain {
        // Every case follows from the simulator's configuration.
        tessera_core::Domain::User
    }
}

fn fit16(field: &'static str, value: u32) -> Result<u16, SimMessageError> {
    u16::try_from(value).map_err(|_| SimMessageError::TooLarge {
        field,
        value: value as u64,
        max: u16::MAX as u64,
    })
}

impl crate::SimDetection {
    /// The detection as a worker publishes it (without the simulator-only match metadata).
    pub fn to_message(&self) -> Detection {
        Detection {
            class: self.class.id(),
            score: self.score,
            bbox: self.bbox,
            predicted_loss: self.predicted_loss,
            mixture_weights: self.mixture_weights.clone(),
        }
    }
}

impl SimScene {
    /// The message dimensions of this scene under `config`.
    pub fn message_dims(&self, config: &SimConfig) -> Result<SceneDims, SimMessageError> {
        Ok(SceneDims {
            anchor_classes: crate::SimClass::COUNT as u16,
            anchor_rows: fit16("anchor_rows", config.anchor_rows)?,
            anchor_cols: fit16("anchor_cols", config.anchor_cols)?,
            mixture_modes: fit16("mixture_modes", config.mixture_modes)?,
            num_detections: self.outputs.detections.len() as u32,
            det_embedding_dim: fit16("detection_embedding_dim", config.detection_embedding_dim)?,
            scene_embedding_dim: fit16("scene_embedding_dim", config.scene_embedding_dim)?,
        })
    }

    /// The message metadata of this scene as published by `worker_id` with `sequence`.
    pub fn message_meta(
        &self,
        config: &SimConfig,
        worker_id: u32,
        sequence: u64,
        model_version: &str,
    ) -> SceneMeta {
        SceneMeta {
            worker_id,
            sequence,
            scene_id: self.scene_id,
            log_id: self.log_id,
            timestamp_us: self.timestamp_us,
            model_version: model_version.to_owned(),
            extent: config.extent,
        }
    }

    /// The scene key a simulated scene carries: `sim://seed-<seed>/log-<log>/scene-<id>`, the
    /// simulator's own address of the scene (no sensor data exists; the seed and id
    /// regenerate it).
    pub fn scene_key(&self, seed: u64) -> SceneKey {
        SceneKey::new(format!("sim://seed-{seed}/log-{}/scene-{}", self.log_id.0, self.scene_id.0))
            .expect("a simulated scene key is short ASCII")
    }

    /// Writes every section of the message in place: the anchor map is rendered straight
    /// into the encoder's buffer (shared memory, for a worker), then the detections and
    /// embeddings.
    pub fn write_message(&self, enc: &mut SceneEncoder<'_>) -> Result<(), SimMessageError> {
        self.fill_anchor_map(enc.anchors_mut())?;
        let dim = enc.dims().det_embedding_dim as usize;
        for d in &self.outputs.detections {
            enc.set_detection(d.det_id, &d.to_message())?;
            if dim > 0 {
                let at = d.det_id as usize * dim;
                enc.det_embeddings_mut()[at..at + dim].copy_from_slice(&d.embedding);
            }
        }
        enc.scene_embedding_mut().copy_from_slice(&self.outputs.scene_embedding);
        Ok(())
    }
}
