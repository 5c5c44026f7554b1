//! The scene key (schema version 2): round trip, placement, every refusal, and version-1
//! messages — bytes written by the version-1 encoder — decoding with no key.

use tessera_core::{Extent, LogId, SceneId};
use tessera_message::*;

fn meta() -> SceneMeta {
    SceneMeta {
        worker_id: 3,
        sequence: 9,
        scene_id: SceneId(4031),
        log_id: LogId(17),
        timestamp_us: 1_700_000_000_000_000,
        model_version: "pnp-v7".into(),
        extent: Extent::default(),
    }
}

fn dims() -> SceneDims {
    SceneDims {
        anchor_classes: 3,
        anchor_rows: 3,
        anchor_cols: 5,
        mixture_modes: 2,
        num_detections: 0,
        det_embedding_dim: 0,
        scene_embedding_dim: 3,
    }
}

fn keyed(key: &str) -> OwnedMessage {
    let key = SceneKey::new(key).unwrap();
    OwnedMessage::encode_with_key(&meta(), dims(), &key, |enc| {
        enc.anchors_mut().fill(0.25);
        enc.scene_embedding_mut().copy_from_slice(&[1.0, 2.0, 3.0]);
        Ok::<_, EncodeError>(())
    })
    .unwrap()
}

const KEY: &str = "s3://fleet/logs/2026-03-02/drive-17.mcap#frame=4031";

#[test]
fn a_key_round_trips_as_the_last_section() {
    let msg = keyed(KEY);
    let h = msg.header;
    assert_eq!(h.schema_version, 2);
    let layout = Layout::with_key(&dims(), KEY.len());
    assert_eq!(h.scene_key_len as usize, KEY.len());
    assert_eq!(h.scene_key_offset as usize, layout.scene_key.offset);
    // 4·45 = 180 bytes of anchors at 0, the embedding at 192 (12 bytes), the key at 256.
    assert_eq!((layout.scene_embedding.offset, layout.scene_key.offset), (192, 256));
    assert_eq!(h.payload_len as usize, 256 + KEY.len());
    let v = decode(&msg.header, msg.payload()).unwrap();
    assert_eq!(v.scene_key, KEY);
    assert_eq!(v.scene_embedding, [1.0, 2.0, 3.0]);
    // Without a key: no section, and the header fields are 0.
    let plain = keyed("");
    assert_eq!((plain.header.scene_key_len, plain.header.scene_key_offset), (0, 0));
    assert_eq!(plain.header.payload_len as usize, Layout::of(&dims()).payload_len);
    assert_eq!(decode(&plain.header, plain.payload()).unwrap().scene_key, "");
}

/// The header of a 3×3×5 scene with a 3-d embedding and no detections exactly as the
/// version-1 encoder (Tessera before the scene key) wrote it: version 1 at byte 4,
/// `reserved0` (byte 108) and `reserved1` (byte 184) zero. Written out field by field from the
/// version-1 spec so that it does not depend on this build's encoder.
fn version_1_header() -> [u8; HEADER_SIZE] {
    let mut b = [0u8; HEADER_SIZE];
    let mut put = |at: usize, bytes: &[u8]| b[at..at + bytes.len()].copy_from_slice(bytes);
    put(0, b"TSRA");
    put(4, &1u16.to_le_bytes()); // schema_version
    put(8, &3u32.to_le_bytes()); // worker_id
    put(12, &3u16.to_le_bytes()); // anchor_classes
    put(14, &2u16.to_le_bytes()); // mixture_modes
    put(16, &9u64.to_le_bytes()); // sequence
    put(24, &4031u64.to_le_bytes()); // scene_id
    put(32, &17u64.to_le_bytes()); // log_id
    put(40, &1_700_000_000_000_000i64.to_le_bytes());
    put(48, b"pnp-v7");
    for (i, v) in [-50.0f32, 50.0, -50.0, 50.0].iter().enumerate() {
        put(80 + 4 * i, &v.to_le_bytes());
    }
    put(96, &3u16.to_le_bytes()); // anchor_rows
    put(98, &5u16.to_le_bytes()); // anchor_cols
    put(106, &3u16.to_le_bytes()); // scene_embedding_dim
    put(120, &180u64.to_le_bytes()); // anchors_len (offset 0)
    put(160, &192u64.to_le_bytes()); // scene_embedding_offset
    put(168, &12u64.to_le_bytes()); // scene_embedding_len
    put(176, &204u64.to_le_bytes()); // payload_len
    b
}

#[test]
fn a_version_1_message_decodes_without_a_key() {
    let h = PredictionHeader::from_bytes(&version_1_header());
    let mut payload = OwnedMessage::zeroed(204);
    for (i, a) in payload.payload_mut()[..180].chunks_exact_mut(4).enumerate() {
        a.copy_from_slice(&(i as f32 / 64.0).to_le_bytes());
    }
    for (i, v) in [1.0f32, 2.0, 3.0].iter().enumerate() {
        payload.payload_mut()[192 + 4 * i..196 + 4 * i].copy_from_slice(&v.to_le_bytes());
    }
    let v = decode(&h, payload.payload()).unwrap();
    assert_eq!(v.scene_key, "");
    assert_eq!(v.header.schema_version, 1);
    assert_eq!(v.model_version, "pnp-v7");
    assert_eq!(v.scene_embedding, [1.0, 2.0, 3.0]);
    assert_eq!(v.anchors[45 - 1], 44.0 / 64.0);
    // The same scene from this build's encoder, without a key, differs only in the version.
    let mut now = keyed("").header;
    assert_eq!(now.schema_version, SCHEMA_VERSION);
    now.schema_version = 1;
    assert_eq!(now.as_bytes(), &version_1_header());
}

fn refused(msg: &OwnedMessage, edit: impl FnOnce(&mut PredictionHeader, &mut [u8])) -> DecodeErrorKind {
    let mut m = msg.clone();
    let mut h = m.header;
    edit(&mut h, m.payload_mut());
    decode(&h, m.payload()).unwrap_err().kind
}

#[test]
fn a_bad_key_is_refused_with_its_reason() {
    let msg = keyed(KEY);
    let at = msg.header.scene_key_offset as usize;
    let kind = refused(&msg, |_, p| p[at + 4] = 0);
    assert_eq!(kind, DecodeErrorKind::SceneKey(SceneKeyError::Nul { at: 4 }));
    let kind = refused(&msg, |_, p| p[at + 2] = 0xff);
    assert_eq!(kind, DecodeErrorKind::SceneKey(SceneKeyError::NotUtf8 { valid_up_to: 2 }));
    let kind = refused(&msg, |h, _| h.scene_key_len = MAX_SCENE_KEY_LEN as u32 + 1);
    assert_eq!(kind, DecodeErrorKind::SceneKey(SceneKeyError::TooLong { len: MAX_SCENE_KEY_LEN + 1 }));
    assert!(kind.to_string().contains("scene_key"), "{kind}");
    let placement = |kind: DecodeErrorKind| match kind {
        DecodeErrorKind::SectionPlacement { section: "scene_key", problem, .. } => problem,
        other => panic!("expected a scene_key placement error, got {other}"),
    };
    assert_eq!(placement(refused(&msg, |h, _| h.scene_key_offset += 4)), "is not 64-byte aligned");
    assert_eq!(
        placement(refused(&msg, |h, _| h.scene_key_offset = 128)),
        "overlaps or precedes the previous section"
    );
    assert_eq!(placement(refused(&msg, |h, _| h.scene_key_len += 1)), "ends beyond payload_len");
    let plain = keyed("");
    assert_eq!(
        placement(refused(&plain, |h, _| h.scene_key_offset = 256)),
        "is empty but has a non-zero offset"
    );
}

#[test]
fn the_encoder_takes_only_valid_keys() {
    assert_eq!(SceneKey::new("a\0b"), Err(SceneKeyError::Nul { at: 1 }));
    let long = "k".repeat(MAX_SCENE_KEY_LEN + 1);
    assert_eq!(SceneKey::new(long), Err(SceneKeyError::TooLong { len: MAX_SCENE_KEY_LEN + 1 }));
    // The longest key fits and round-trips.
    let longest = "k".repeat(MAX_SCENE_KEY_LEN);
    let msg = keyed(&longest);
    assert_eq!(decode(&msg.header, msg.payload()).unwrap().scene_key, longest);
    // A buffer sized for the keyless layout is too small for a keyed message.
    let key = SceneKey::new(KEY).unwrap();
    let mut buf = OwnedMessage::zeroed(Layout::of(&dims()).payload_len);
    let r = SceneEncoder::with_key(buf.payload_mut(), &meta(), dims(), &key);
    assert!(matches!(r, Err(EncodeError::BufferTooSmall { .. })));
}

/// A prediction log holds messages of either version side by side (the log framing did not
/// change): a replayed old log is read as it was written.
#[test]
fn a_log_mixes_versions() {
    let mut old = keyed("");
    old.header.schema_version = 1;
    let new = keyed(KEY);
    let mut w = LogWriter::new(Vec::new()).unwrap();
    for m in [&old, &new] {
        w.append(&m.header, m.payload()).unwrap();
    }
    let bytes = w.finish().unwrap();
    let back: Vec<OwnedMessage> = LogReader::new(&bytes[..]).unwrap().map(Result::unwrap).collect();
    let keys: Vec<String> =
        back.iter().map(|m| decode(&m.header, m.payload()).unwrap().scene_key.to_owned()).collect();
    assert_eq!(keys, ["", KEY]);
}
