//! The message against its spec, round trips, every refusal, and a fuzz of random and
//! byte-flipped messages (no panic, a typed error each time a byte matters).

use proptest::prelude::*;
use tessera_core::{ClassId, Extent, LogId, RotatedBox, SceneId};
use tessera_message::*;

fn spec() -> serde_json::Value {
    serde_json::from_str(tessera_schema::PREDICTION_MESSAGE_SPEC).unwrap()
}

#[test]
fn header_matches_the_spec_field_by_field() {
    let spec = spec();
    let fields = spec["header"]["fields"].as_array().unwrap();
    assert_eq!(fields.len(), HEADER_FIELDS.len());
    for (f, (name, offset)) in fields.iter().zip(HEADER_FIELDS) {
        assert_eq!(f["name"].as_str().unwrap(), *name);
        assert_eq!(f["offset"].as_u64().unwrap() as usize, *offset, "{name}");
    }
    assert_eq!(spec["header"]["size"].as_u64().unwrap() as usize, HEADER_SIZE);
    assert_eq!(spec["iceoryx2"]["user_header_type_name"].as_str().unwrap(), HEADER_TYPE_NAME);
    assert_eq!(spec["version"].as_u64().unwrap(), SCHEMA_VERSION as u64);
    assert_eq!(spec["payload"]["section_alignment"].as_u64().unwrap() as usize, SECTION_ALIGN);
    assert_eq!(spec["detection_record"]["fixed_size"].as_u64().unwrap() as usize, DETECTION_FIXED_SIZE);
    assert_eq!(MAGIC, 0x4152_5354);
}

fn meta(seq: u64) -> SceneMeta {
    SceneMeta {
        worker_id: 7,
        sequence: seq,
        scene_id: SceneId(123_456),
        log_id: LogId(42),
        timestamp_us: 1_700_000_000_000_000,
        model_version: "pnp-sim-v1".into(),
        extent: Extent::default(),
    }
}

fn detection(i: u32, k: usize) -> Detection {
    let mut w = vec![0.5 / (k as f32 - 1.0).max(1.0); k];
    w[0] = if k == 1 { 1.0 } else { 0.5 };
    Detection {
        class: ClassId::from_index(i as usize % 3).unwrap(),
        score: 0.25 + (i % 3) as f32 * 0.25,
        bbox: RotatedBox::new(i as f32 - 40.0, 10.0 - i as f32 * 0.3, 4.5, 1.9, i as f32 * 0.1).unwrap(),
        predicted_loss: i as f32 * 0.01,
        mixture_weights: w,
    }
}

fn small_dims(n: u32, det_dim: u16) -> SceneDims {
    SceneDims {
        anchor_classes: 3,
        anchor_rows: 20,
        anchor_cols: 30,
        mixture_modes: 6,
        num_detections: n,
        det_embedding_dim: det_dim,
        scene_embedding_dim: 16,
    }
}

fn message(dims: SceneDims) -> OwnedMessage {
    OwnedMessage::encode(&meta(3), dims, |enc| {
        for (i, a) in enc.anchors_mut().iter_mut().enumerate() {
            *a = (i % 101) as f32 / 100.0;
        }
        for i in 0..dims.num_detections {
            enc.set_detection(i, &detection(i, dims.mixture_modes as usize))?;
        }
        for (i, e) in enc.det_embeddings_mut().iter_mut().enumerate() {
            *e = i as f32 * 0.5;
        }
        for (i, e) in enc.scene_embedding_mut().iter_mut().enumerate() {
            *e = -(i as f32);
        }
        Ok(())
    })
    .unwrap()
}

#[test]
fn every_field_round_trips_bit_identical() {
    for (n, dd) in [(0, 0), (1, 0), (17, 4)] {
        let dims = small_dims(n, dd);
        let msg = message(dims);
        let v = decode(&msg.header, msg.payload()).unwrap();
        assert_eq!(v.model_version, "pnp-sim-v1");
        assert_eq!(v.header.scene_id, 123_456);
        assert_eq!(v.header.sequence, 3);
        assert_eq!(v.dims, dims);
        assert_eq!(v.extent, Extent::default());
        assert!(
            v.anchors.iter().enumerate().all(|(i, &a)| a.to_bits() == ((i % 101) as f32 / 100.0).to_bits())
        );
        assert_eq!(v.detections.len(), n as usize);
        for (i, d) in v.detections.iter().enumerate() {
            let e = detection(i as u32, 6);
            assert_eq!(d.det_id(), i as u32);
            assert_eq!(d.class(), e.class);
            assert_eq!(d.score().to_bits(), e.score.to_bits());
            assert_eq!(d.bbox(), e.bbox);
            assert_eq!(d.predicted_loss().to_bits(), e.predicted_loss.to_bits());
            assert_eq!(d.mixture_weights(), &e.mixture_weights[..]);
        }
        assert_eq!(v.det_embeddings.len(), n as usize * dd as usize);
        assert_eq!(v.scene_embedding, (0..16).map(|i| -(i as f32)).collect::<Vec<_>>());
        v.check_anchors().unwrap();
        // The header survives its byte form.
        assert_eq!(PredictionHeader::from_bytes(msg.header.as_bytes()), msg.header);
    }
}

#[test]
fn the_standard_scene_layout() {
    let l = Layout::of(&SceneDims::STANDARD);
    assert_eq!(l.anchors, Section { offset: 0, len: 480_000 });
    assert_eq!(l.detections.offset, 480_000); // already a multiple of 64
    assert_eq!(l.detections.len, 150 * 60);
    assert_eq!(l.det_embeddings, Section::default());
    assert_eq!(l.scene_embedding.offset % 64, 0);
    assert_eq!(l.payload_len, l.scene_embedding.end());
}

fn refused(h: &PredictionHeader, payload: &[u8]) -> DecodeErrorKind {
    let err = decode(h, payload).unwrap_err();
    assert_eq!(err.scene_id, h.scene_id);
    err.kind
}

#[test]
fn each_header_problem_is_named() {
    let msg = message(small_dims(5, 0));
    let p = msg.payload();
    let mut h = msg.header;
    h.magic = 0;
    assert!(matches!(refused(&h, p), DecodeErrorKind::BadMagic { found: 0 }));
    let mut h = msg.header;
    h.schema_version = 3;
    let kind = refused(&h, p);
    assert!(matches!(kind, DecodeErrorKind::UnsupportedVersion { found: 3 }));
    assert!(kind.to_string().contains("unsupported schema version 3"), "{kind}");
    h.schema_version = 0;
    assert!(matches!(refused(&h, p), DecodeErrorKind::UnsupportedVersion { found: 0 }));
    let mut h = msg.header;
    h.flags = 4;
    assert!(matches!(refused(&h, p), DecodeErrorKind::UnknownFlags { .. }));
    let mut h = msg.header;
    (h.schema_version, h.scene_key_offset) = (1, 64);
    assert!(matches!(refused(&h, p), DecodeErrorKind::ReservedNotZero { field: "reserved1" }));
    let mut h = msg.header;
    (h.schema_version, h.scene_key_len) = (1, 3);
    assert!(matches!(refused(&h, p), DecodeErrorKind::ReservedNotZero { field: "reserved0" }));
    let mut h = msg.header;
    h.model_version = [0; 32];
    assert!(matches!(refused(&h, p), DecodeErrorKind::ModelVersion));
    let mut h = msg.header;
    h.model_version[20] = b'x';
    assert!(matches!(refused(&h, p), DecodeErrorKind::ModelVersion));
    let mut h = msg.header;
    h.extent_x_max = f32::NAN;
    assert!(matches!(refused(&h, p), DecodeErrorKind::Extent(_)));
    for classes in [0, 17] {
        let mut h = msg.header;
        h.anchor_classes = classes;
        assert!(matches!(refused(&h, p), DecodeErrorKind::Dimension { field: "anchor_classes", .. }));
    }
    // Two classes are well-formed, but this message has a detection of class 2: refused by
    // record; with its own count, a receiver of another vocabulary refuses it by count.
    let mut h = msg.header;
    h.anchor_classes = 2;
    assert!(matches!(
        refused(&h, p),
        DecodeErrorKind::SectionLength { .. } | DecodeErrorKind::Detection { .. }
    ));
    let four = tessera_core::ClassVocabulary::new(&["a", "b", "c", "d"]).unwrap();
    let e = tessera_message::decode_for(&msg.header, p, &four).unwrap_err();
    assert!(matches!(e.kind, DecodeErrorKind::ClassCount { found: 3, expected: 4, .. }), "{e}");
    assert!(
        e.to_string()
            .contains("the message has 3 anchor classes, the configured class vocabulary has 4 [a, b, c, d]"),
        "{e}"
    );
    let mut h = msg.header;
    h.num_detections = 6;
    assert!(matches!(refused(&h, p), DecodeErrorKind::SectionLength { section: "detections", .. }));
    let mut h = msg.header;
    h.payload_len += 1;
    assert!(matches!(refused(&h, p), DecodeErrorKind::PayloadTooShort { .. }));
    let mut h = msg.header;
    h.detections_offset += 4;
    assert!(matches!(refused(&h, p), DecodeErrorKind::SectionPlacement { section: "detections", .. }));
    let mut h = msg.header;
    h.detections_offset = 0;
    assert!(matches!(
        refused(&h, p),
        DecodeErrorKind::SectionPlacement { problem: "overlaps or precedes the previous section", .. }
    ));
    let mut h = msg.header;
    h.scene_embedding_offset += 64 * 1000;
    assert!(matches!(
        refused(&h, p),
        DecodeErrorKind::SectionPlacement { problem: "ends beyond payload_len", .. }
    ));
    let mut h = msg.header;
    h.det_embeddings_offset = 64;
    assert!(matches!(refused(&h, p), DecodeErrorKind::SectionPlacement { section: "det_embeddings", .. }));
    // A payload slice that starts off a 4-byte boundary.
    let mut bytes = vec![0u8; p.len() + 8];
    let start = (4 - (bytes.as_ptr() as usize % 4)) % 4 + 1;
    bytes[start..start + p.len()].copy_from_slice(p);
    assert!(matches!(refused(&msg.header, &bytes[start..start + p.len()]), DecodeErrorKind::Misaligned));
}

fn corrupt_detection(index: u32, word: usize, value: u32) -> DecodeErrorKind {
    let mut msg = message(small_dims(5, 0));
    let off = msg.header.detections_offset as usize + index as usize * 60 + 4 * word;
    msg.payload_mut()[off..off + 4].copy_from_slice(&value.to_le_bytes());
    let kind = refused(&msg.header, msg.payload());
    match &kind {
        DecodeErrorKind::Detection { index: i, .. } => assert_eq!(*i, index),
        other => panic!("expected a detection error, got {other:?}"),
    }
    kind
}

#[test]
fn each_detection_problem_is_named() {
    use DetectionProblem as P;
    let problem = |k: DecodeErrorKind| match k {
        DecodeErrorKind::Detection { problem, .. } => problem,
        _ => unreachable!(),
    };
    assert!(matches!(problem(corrupt_detection(2, 0, 9)), P::IdMismatch { found: 9 }));
    assert!(matches!(problem(corrupt_detection(2, 1, 3)), P::Class(_)));
    assert!(matches!(problem(corrupt_detection(2, 2, f32::NAN.to_bits())), P::Score(_)));
    assert!(matches!(problem(corrupt_detection(3, 2, 1.5f32.to_bits())), P::Score(_)));
    assert!(matches!(problem(corrupt_detection(0, 5, 0f32.to_bits())), P::Box(_)));
    assert!(matches!(problem(corrupt_detection(0, 3, f32::INFINITY.to_bits())), P::Box(_)));
    assert!(matches!(problem(corrupt_detection(4, 8, (-1f32).to_bits())), P::PredictedLoss(_)));
    assert!(matches!(problem(corrupt_detection(4, 9, 0.9f32.to_bits())), P::Mixture(_)));
    assert!(matches!(problem(corrupt_detection(1, 10, f32::NAN.to_bits())), P::Mixture(_)));
}

#[test]
fn non_finite_embeddings_and_anchors_are_refused() {
    let mut msg = message(small_dims(3, 2));
    let off = msg.header.scene_embedding_offset as usize + 8;
    msg.payload_mut()[off..off + 4].copy_from_slice(&f32::NAN.to_bits().to_le_bytes());
    assert!(matches!(
        refused(&msg.header, msg.payload()),
        DecodeErrorKind::Embedding { section: "scene_embedding", index: 2, .. }
    ));
    let mut msg = message(small_dims(3, 0));
    msg.payload_mut()[40..44].copy_from_slice(&2.0f32.to_le_bytes());
    let v = decode(&msg.header, msg.payload()).unwrap();
    assert!(matches!(v.check_anchors(), Err(tessera_core::ProbabilityError::OutOfRange { index: 10, .. })));
}

#[test]
fn encoder_refuses_what_cannot_be_written() {
    let dims = small_dims(2, 0);
    let mut small = vec![0u8; 16];
    assert!(matches!(SceneEncoder::new(&mut small, &meta(0), dims), Err(EncodeError::BufferTooSmall { .. })));
    let mut m = meta(0);
    m.model_version = "x".repeat(33);
    assert!(matches!(header_for(&m, &dims), Err(EncodeError::ModelVersion(_))));
    m.model_version = String::new();
    assert!(matches!(header_for(&m, &dims), Err(EncodeError::ModelVersion(_))));
    let r = OwnedMessage::encode(&meta(0), dims, |enc| enc.set_detection(2, &detection(0, 6)));
    assert!(matches!(r, Err(EncodeError::DetectionIndex { index: 2, count: 2 })));
    let r = OwnedMessage::encode(&meta(0), dims, |enc| enc.set_detection(0, &detection(0, 3)));
    assert!(matches!(r, Err(EncodeError::MixtureModes { found: 3, expected: 6, .. })));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Random headers over random payloads: never a panic. Half the cases keep a valid magic
    /// and version so the fuzz reaches the dimension and section checks.
    #[test]
    fn random_bytes_never_panic(header in prop::collection::vec(any::<u8>(), HEADER_SIZE), payload in prop::collection::vec(any::<u8>(), 0..4096), deep in any::<bool>()) {
        let mut h = PredictionHeader::from_bytes(header.as_slice().try_into().unwrap());
        if deep {
            (h.magic, h.schema_version, h.anchor_classes) = (MAGIC, SCHEMA_VERSION, 3);
            (h.anchor_rows, h.anchor_cols) = (h.anchor_rows % 8, h.anchor_cols % 8);
            h.num_detections %= 8;
        }
        let mut aligned = OwnedMessage::zeroed(payload.len());
        aligned.payload_mut().copy_from_slice(&payload);
        let _ = decode(&h, aligned.payload());
    }

    /// A valid message with bytes flipped anywhere in header or payload: never a panic, and
    /// either a typed error or a message that still validates as a whole.
    #[test]
    fn flipped_bytes_are_refused_or_still_valid(flips in prop::collection::vec((any::<prop::sample::Index>(), 1u8..=255, any::<bool>()), 1..6)) {
        let mut msg = message(small_dims(6, 2));
        let mut header = *msg.header.as_bytes();
        for (at, xor, in_header) in flips {
            if in_header {
                header[at.index(HEADER_SIZE)] ^= xor;
            } else {
                let len = msg.payload().len();
                msg.payload_mut()[at.index(len)] ^= xor;
            }
        }
        let h = PredictionHeader::from_bytes(&header);
        match decode(&h, msg.payload()) {
            Ok(v) => {
                // Still structurally valid: every detection passes and sections fit.
                prop_assert!(v.detections.len() as u32 == v.header.num_detections);
                prop_assert!(v.anchors.len() == v.dims.anchor_count());
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}

#[test]
fn logs_round_trip_and_report_a_torn_tail() {
    let msgs: Vec<OwnedMessage> = (0..4).map(|n| message(small_dims(n, n as u16 % 2))).collect();
    let mut w = LogWriter::new(Vec::new()).unwrap();
    for m in &msgs {
        w.append(&m.header, m.payload()).unwrap();
    }
    let bytes = w.finish().unwrap();
    let back: Vec<OwnedMessage> = LogReader::new(&bytes[..]).unwrap().map(Result::unwrap).collect();
    assert_eq!(back, msgs);
    // Cut inside the last record: the first three stand, then a torn-record error.
    let cut = &bytes[..bytes.len() - 10];
    let results: Vec<_> = LogReader::new(cut).unwrap().collect();
    assert_eq!(results.len(), 4);
    assert!(results[..3].iter().all(Result::is_ok));
    assert!(matches!(results[3], Err(LogError::TornRecord { .. })));
    // Not a log at all.
    assert!(matches!(LogReader::new(&b"PAR1...."[..]), Err(LogError::BadMagic { .. })));
    let mut v2 = bytes.clone();
    v2[8] = 2;
    assert!(matches!(LogReader::new(&v2[..]), Err(LogError::UnsupportedVersion { found: 2 })));
    // A corrupt length is refused, not allocated.
    let mut bad = bytes.clone();
    bad[16..24].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(matches!(LogReader::new(&bad[..]).unwrap().next(), Some(Err(LogError::BadLength { .. }))));
}

/// Issue 15, item 3: a capture time outside what every reader represents (2^63 - 1 µs
/// would land in partition `date=294247-01-10`, which DuckDB reads as `infinity`) is
/// refused at decode, naming the field and its value; both ends of the range decode.
#[test]
fn issue_15_3_out_of_range_timestamps_are_refused_at_decode() {
    let msg = message(small_dims(5, 0));
    let p = msg.payload();
    for bad in [i64::MAX, TIMESTAMP_US_MAX + 1, -1, i64::MIN] {
        let mut h = msg.header;
        h.timestamp_us = bad;
        let kind = refused(&h, p);
        assert_eq!(kind, DecodeErrorKind::Timestamp { value: bad });
        let text = kind.to_string();
        assert!(text.contains("timestamp_us") && text.contains(&bad.to_string()), "{text}");
    }
    for good in [0, 1_700_000_000_000_000, TIMESTAMP_US_MAX] {
        let mut h = msg.header;
        h.timestamp_us = good;
        assert!(decode(&h, p).is_ok(), "{good} is in range");
    }
    // The upper end is the last microsecond a signed 64-bit nanosecond timestamp holds.
    assert_eq!(TIMESTAMP_US_MAX, i64::MAX / 1000);
    assert_eq!(tessera_core::time::utc_date(TIMESTAMP_US_MAX), "2262-04-11");
}
