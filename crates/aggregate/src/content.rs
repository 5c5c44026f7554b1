//! A scene's content hash: what makes two copies of one (scene, model version) the same.
//!
//! Two copies are the same when the model said the same things about the same scene: the
//! header's identity, geometry and dimensions, every byte of the four sections and the scene
//! key (when there is one: another key for the same scene is a conflict). Left out
//! are what legitimately differs between identical re-sends — the worker id and sequence
//! number (a restarted or second worker) — and the layout (section offsets, `payload_len`,
//! padding), which is the encoder's choice, not the model's.
//!
//! The hash is XXH3-64 with seed 0 (a specified algorithm: the same bits on every machine,
//! in every process and every version of this crate — it is stored in the commit log, and
//! a test pins it), over the fields in the order below, integers little-endian. Its lowest
//! bit is forced to 1, so that 0 can mean "not recorded" ([`crate::Content`]).

use std::hash::Hasher;

use tessera_message::SceneView;
use twox_hash::XxHash3_64;

/// The content hash of a validated message (never 0).
pub fn content_hash(view: &SceneView<'_>) -> u64 {
    let h = view.header;
    let mut x = XxHash3_64::with_seed(0);
    for v in [h.scene_id, h.log_id, h.timestamp_us as u64] {
        x.write(&v.to_le_bytes());
    }
    x.write(&h.model_version);
    x.write(&h.flags.to_le_bytes());
    for v in [h.extent_x_min, h.extent_x_max, h.extent_y_min, h.extent_y_max] {
        x.write(&v.to_bits().to_le_bytes());
    }
    let d = view.dims;
    for v in [d.anchor_classes, d.anchor_rows, d.anchor_cols, d.mixture_modes] {
        x.write(&v.to_le_bytes());
    }
    x.write(&d.num_detections.to_le_bytes());
    for v in [d.det_embedding_dim, d.scene_embedding_dim] {
        x.write(&v.to_le_bytes());
    }
    // The sections as they lie in the payload (little-endian f32 and u32 words).
    for section in [view.anchors, view.det_embeddings, view.scene_embedding] {
        x.write(f32_bytes(section));
    }
    x.write(view.detections.as_bytes());
    // The scene key (schema version 2) only when there is one, so that a keyless message
    // keeps the hash it had in version 1 (commit logs written before stay valid).
    if !view.scene_key.is_empty() {
        x.write(view.scene_key.as_bytes());
    }
    x.finish() | 1
}

fn f32_bytes(values: &[f32]) -> &[u8] {
    // SAFETY: any f32 slice is readable as its bytes (no padding, alignment 1 for u8).
    unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<u8>(), std::mem::size_of_val(values)) }
}

#[cfg(test)]
mod tests {
    use tessera_core::{Extent, LogId, SceneId};
    use tessera_message::{OwnedMessage, SceneDims, SceneMeta, decode};

    use super::content_hash;

    fn message(worker_id: u32, sequence: u64, anchor: f32) -> OwnedMessage {
        let meta = SceneMeta {
            worker_id,
            sequence,
            scene_id: SceneId(77),
            log_id: LogId(5),
            timestamp_us: 1_700_000_000_000_000,
            model_version: "pin-v1".into(),
            extent: Extent::default(),
        };
        let dims = SceneDims {
            anchor_classes: 3,
            anchor_rows: 4,
            anchor_cols: 5,
            mixture_modes: 2,
            num_detections: 0,
            det_embedding_dim: 0,
            scene_embedding_dim: 3,
        };
        OwnedMessage::encode(&meta, dims, |enc| {
            for (i, a) in enc.anchors_mut().iter_mut().enumerate() {
                *a = (i % 7) as f32 / 8.0;
            }
            enc.anchors_mut()[0] = anchor;
            enc.scene_embedding_mut().copy_from_slice(&[0.5, -1.0, 2.0]);
            Ok(())
        })
        .unwrap()
    }

    fn hash(m: &OwnedMessage) -> u64 {
        content_hash(&decode(&m.header, m.payload()).unwrap())
    }

    /// The hash is stored in commit logs: it must not change between processes or versions.
    /// Worker and sequence are not content; one anchor is.
    #[test]
    fn the_content_hash_is_pinned_and_ignores_worker_and_sequence() {
        let base = hash(&message(1, 0, 0.25));
        assert_eq!(base, PINNED, "the content hash changed: {base:#018x} (commit logs hold the old one)");
        assert_eq!(hash(&message(9, 41, 0.25)), base, "another worker, another sequence: same content");
        assert_ne!(hash(&message(1, 0, 0.375)), base, "another anchor value: other content");
        assert_eq!(base & 1, 1, "never 0");
    }

    /// A keyless message hashes as in schema version 1 (the pin above); a key is content.
    #[test]
    fn a_scene_key_is_content() {
        let keyed = |key: &str| {
            let m = message(1, 0, 0.25);
            let meta = SceneMeta {
                worker_id: 1,
                sequence: 0,
                scene_id: SceneId(77),
                log_id: LogId(5),
                timestamp_us: 1_700_000_000_000_000,
                model_version: "pin-v1".into(),
                extent: Extent::default(),
            };
            let key = tessera_message::SceneKey::new(key).unwrap();
            let dims = decode(&m.header, m.payload()).unwrap().dims;
            OwnedMessage::encode_with_key(&meta, dims, &key, |enc| {
                let view = decode(&m.header, m.payload()).unwrap();
                enc.anchors_mut().copy_from_slice(view.anchors);
                enc.scene_embedding_mut().copy_from_slice(view.scene_embedding);
                Ok::<_, tessera_message::EncodeError>(())
            })
            .unwrap()
        };
        assert_eq!(hash(&keyed("")), PINNED);
        let a = hash(&keyed("s3://fleet/a#frame=1"));
        assert_ne!(a, PINNED);
        assert_ne!(hash(&keyed("s3://fleet/a#frame=2")), a);
    }

    const PINNED: u64 = 0x9b01_ea5f_e2b2_7ea7;
}
