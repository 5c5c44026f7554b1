//! Publishing one scene rendered by the simulator's message writer: what `tessera worker sim`
//! (simulated outputs) and `tessera worker model` (the learned model's outputs in a simulated
//! scene) both send, each with its scene key (`SimScene::scene_key`, a `sim://` URI).
//!
//! The simulator is deterministic (same seed and index, same bytes), so `worker sim` keeps
//! no copy of a scene for a resend: [`SimSource`] renders it again. `worker model` keeps a
//! copy (the model is the part that cannot be asked again cheaply).

use std::sync::Arc;

use anyhow::{Context, Result};
use tessera_sim::{SimConfig, SimScene, Simulator};
use tessera_transport::{Resend, ScenePublisher, SceneSource, SendReport};

/// Loans a sample for scene `i`, writes `scene` (with its scene key) into it and sends it;
/// `how` tells the publisher how to produce it again for a resend. Returns what the send did.
#[allow(clippy::too_many_arguments)] // the scene's identity, its rendering and its resend
pub fn send_scene(
    publisher: &ScenePublisher,
    config: &SimConfig,
    seed: u64,
    scene: &SimScene,
    worker_id: u32,
    model_version: &str,
    i: u64,
    how: Resend,
) -> Result<SendReport> {
    let dims = scene.message_dims(config)?;
    let meta = scene.message_meta(config, worker_id, 0, model_version);
    let key = scene.scene_key(seed);
    let mut loaned = publisher.loan_with_key(&meta, dims, &key).with_context(|| format!("scene {i}"))?;
    scene.write_message(&mut loaned.encoder()).with_context(|| format!("scene {i}"))?;
    loaned.finish().send_with(how).with_context(|| format!("sending scene {i}"))
}

/// The simulator's scenes by index, rendered again for a resend exactly as [`send_scene`]
/// rendered them the first time.
#[derive(Debug)]
pub struct SimSource {
    sim: Arc<Simulator>,
    worker_id: u32,
    model_version: String,
}

impl SimSource {
    /// The source of `sim`'s scenes as worker `worker_id` sends them under `model_version`.
    pub fn new(sim: Arc<Simulator>, worker_id: u32, model_version: &str) -> Self {
        Self { sim, worker_id, model_version: model_version.to_owned() }
    }

    /// How to resend scene `i`: ask this source again.
    pub fn resend(self: &Arc<Self>, i: u64) -> Resend {
        Resend::Source { source: Arc::clone(self) as Arc<dyn SceneSource>, key: i }
    }
}

impl SceneSource for SimSource {
    fn reproduce(&self, i: u64, payload: &mut [u8]) -> Result<(), String> {
        let config = self.sim.config();
        let scene = self.sim.scene(i);
        let dims = scene.message_dims(config).map_err(|e| e.to_string())?;
        let meta = scene.message_meta(config, self.worker_id, 0, &self.model_version);
        let key = scene.scene_key(self.sim.seed());
        let mut enc = tessera_message::SceneEncoder::with_key(payload, &meta, dims, &key)
            .map_err(|e| format!("simulated scene {i}: {e}"))?;
        scene.write_message(&mut enc).map_err(|e| format!("simulated scene {i}: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scene_rendered_again_is_the_bytes_the_simulator_exports() {
        let sim = Arc::new(Simulator::new(SimConfig::default(), 7).unwrap());
        let source = SimSource::new(Arc::clone(&sim), 3, "sim-v1");
        for i in [0, 5, 41] {
            // The bytes `tessera sim --predictions` writes for it (the export's own renderer,
            // into a fresh buffer: an independent path).
            let want = tessera_sim::encode_scene(&sim, &sim.scene(i), 3, 0, "sim-v1").unwrap();
            // Zeroed and aligned, as a loan is.
            let mut again = tessera_message::OwnedMessage::zeroed(want.payload().len());
            source.reproduce(i, again.payload_mut()).unwrap();
            assert_eq!(again.payload(), want.payload(), "scene {i}");
            let key = sim.scene(i).scene_key(7);
            assert!(key.as_str().starts_with("sim://seed-7/"), "{key}");
        }
    }
}
