//! Publishing one scene rendered by the simulator's message writer: what `tessera worker sim`
//! (simulated outputs) and `tessera worker model` (the learned model's outputs in a simulated
//! scene) both send.

use anyhow::{Context, Result};
use tessera_sim::{SimConfig, SimScene};
use tessera_transport::ScenePublisher;

/// Loans a sample for scene `i`, writes `scene` into it and sends it.
pub fn send_scene(
    publisher: &ScenePublisher,
    config: &SimConfig,
    scene: &SimScene,
    worker_id: u32,
    model_version: &str,
    i: u64,
) -> Result<()> {
    let dims = scene.message_dims(config)?;
    let meta = scene.message_meta(config, worker_id, 0, model_version);
    let mut loaned = publisher.loan(&meta, dims).with_context(|| format!("scene {i}"))?;
    scene.write_message(&mut loaned.encoder()).with_context(|| format!("scene {i}"))?;
    loaned.finish().send().with_context(|| format!("sending scene {i}"))?;
    Ok(())
}
