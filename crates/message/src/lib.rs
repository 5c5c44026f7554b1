//! The per-scene prediction message, exactly as `schemas/prediction-message.json` specifies.
//!
//! # Design
//!
//! One scene's model outputs travel as **one fixed header and one byte payload**. The header
//! is a `repr(C)` struct with no padding — the same 192 bytes in Rust, in Python's `ctypes`
//! and in a prediction-log file — carrying identity, geometry, dimensions, a per-worker
//! sequence number and the offset and length of every payload section. The payload is a flat
//! `[u8]` because an iceoryx2 sample carries one slice type and the sections have different
//! element types (f32 anchors, mixed-type detection records).
//!
//! This crate is pure: it knows bytes, not transports. [`SceneEncoder`] writes a message in
//! place into any buffer — a loaned shared-memory sample, so a model writes its anchor map
//! straight into shared memory — and [`decode`] validates a received one and returns a
//! borrowing [`SceneView`], so the aggregator scores the anchor map where it lies. The
//! scene's [`SceneKey`] (schema version 2) is the last section: a URI back to the sensor
//! data, which travels into every table an annotator or trainer reads. The
//! decoder treats every byte as hostile: it never panics, and a refused message is a
//! [`DecodeError`] that names the scene and the problem.

mod decode;
mod encode;
mod header;
mod key;
mod layout;
pub mod log;

pub use decode::{
    DecodeError, DecodeErrorKind, DetectionProblem, DetectionView, Detections, SceneView, decode, decode_for,
};
pub use encode::{
    Detection, EncodeError, OwnedMessage, SceneEncoder, SceneMeta, header_for, header_with_key,
};
pub use header::{
    FLAG_DET_EMBEDDINGS, HEADER_FIELDS, HEADER_SIZE, HEADER_TYPE_NAME, MAGIC, MODEL_VERSION_LEN,
    OLDEST_READABLE_VERSION, PredictionHeader, SCHEMA_VERSION, TIMESTAMP_US_MAX, TIMESTAMP_US_MIN,
};
pub use key::{MAX_SCENE_KEY_LEN, SceneKey, SceneKeyError, scene_key_from_bytes};
pub use layout::{DETECTION_FIXED_SIZE, Layout, SECTION_ALIGN, SceneDims, Section};
pub use log::{LogError, LogReader, LogWriter};
