//! The fixed 192-byte message header (`schemas/prediction-message.json`, `header`).

use std::mem::{align_of, size_of};

/// `"TSRA"` read as a little-endian `u32`.
pub const MAGIC: u32 = u32::from_le_bytes(*b"TSRA");
/// The layout version this crate writes: 2, which carries the scene key.
pub const SCHEMA_VERSION: u16 = 2;
/// The oldest layout version this crate still reads: 1, identical to version 2 except that
/// its `scene_key_len` and `scene_key_offset` were the reserved fields `reserved0` and
/// `reserved1`, which had to be 0. A version-1 message therefore decodes as a version-2
/// message without a scene key.
pub const OLDEST_READABLE_VERSION: u16 = 1;
/// Flags bit 0: per-detection embeddings are present.
pub const FLAG_DET_EMBEDDINGS: u16 = 1;
/// Bytes of the model-version field.
pub const MODEL_VERSION_LEN: usize = 32;
/// The type name both Rust and Python publishers give the header in iceoryx2.
pub const HEADER_TYPE_NAME: &str = "tessera::PredictionHeader";
/// The earliest capture time a message may carry: 1970-01-01T00:00:00Z (µs since the Unix
/// epoch).
pub const TIMESTAMP_US_MIN: i64 = 0;
/// The latest capture time a message may carry: 2262-04-11T23:47:16.854775Z, the last
/// microsecond a signed 64-bit *nanosecond* timestamp holds. Every reader of the tables
/// represents `[TIMESTAMP_US_MIN, TIMESTAMP_US_MAX]` (DuckDB, Polars and pandas nanosecond
/// timestamps, pyarrow); beyond it a partition such as `date=294247-01-10` appears, which
/// DuckDB reads as `infinity`.
pub const TIMESTAMP_US_MAX: i64 = i64::MAX / 1000;

#[cfg(not(target_endian = "little"))]
compile_error!("the prediction message is little-endian and read in place; big-endian hosts are unsupported");

/// The message header: identity, geometry, dimensions and section offsets of one scene.
///
/// `repr(C)` with no padding (checked by a test against the spec), so it is the same bytes in
/// Rust, in Python's `ctypes` and in a prediction-log file. Construct it with
/// [`crate::SceneEncoder`]; read it through [`crate::decode`], which validates every field.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictionHeader {
    /// [`MAGIC`].
    pub magic: u32,
    /// [`SCHEMA_VERSION`].
    pub schema_version: u16,
    /// [`FLAG_DET_EMBEDDINGS`]; other bits zero.
    pub flags: u16,
    /// Publishing worker.
    pub worker_id: u32,
    /// Classes of the anchor map (C).
    pub anchor_classes: u16,
    /// Mixture modes per detection (K).
    pub mixture_modes: u16,
    /// Per-worker message counter, from 0.
    pub sequence: u64,
    /// Scene identifier.
    pub scene_id: u64,
    /// Drive log identifier.
    pub log_id: u64,
    /// Capture time, µs since the Unix epoch, UTC.
    pub timestamp_us: i64,
    /// Model version, UTF-8, NUL-padded.
    pub model_version: [u8; MODEL_VERSION_LEN],
    /// Extent, smallest x (m).
    pub extent_x_min: f32,
    /// Extent, largest x (m).
    pub extent_x_max: f32,
    /// Extent, smallest y (m).
    pub extent_y_min: f32,
    /// Extent, largest y (m).
    pub extent_y_max: f32,
    /// Anchor rows (R, along y).
    pub anchor_rows: u16,
    /// Anchor columns (W, along x).
    pub anchor_cols: u16,
    /// Post-NMS detections (N).
    pub num_detections: u32,
    /// Per-detection embedding length.
    pub det_embedding_dim: u16,
    /// Scene embedding length.
    pub scene_embedding_dim: u16,
    /// Bytes of the scene key (version 2; 0 = no key). `reserved0`, always 0, in version 1.
    pub scene_key_len: u32,
    /// Byte offset of the anchors.
    pub anchors_offset: u64,
    /// Byte length of the anchors.
    pub anchors_len: u64,
    /// Byte offset of the detections.
    pub detections_offset: u64,
    /// Byte length of the detections.
    pub detections_len: u64,
    /// Byte offset of the per-detection embeddings.
    pub det_embeddings_offset: u64,
    /// Byte length of the per-detection embeddings.
    pub det_embeddings_len: u64,
    /// Byte offset of the scene embedding.
    pub scene_embedding_offset: u64,
    /// Byte length of the scene embedding.
    pub scene_embedding_len: u64,
    /// Bytes of payload in use.
    pub payload_len: u64,
    /// Byte offset of the scene key in the payload (version 2; 0 when there is none).
    /// `reserved1`, always 0, in version 1.
    pub scene_key_offset: u64,
}

/// Bytes of the header.
pub const HEADER_SIZE: usize = 192;
const _: () = assert!(size_of::<PredictionHeader>() == HEADER_SIZE);
const _: () = assert!(align_of::<PredictionHeader>() == 8);

impl PredictionHeader {
    /// An all-zero header (what an encoder starts from).
    pub const fn zeroed() -> Self {
        // SAFETY: every field is an integer, a float or an array of bytes: all-zero is valid.
        unsafe { std::mem::zeroed() }
    }

    /// The header's bytes, as published and as logged.
    pub fn as_bytes(&self) -> &[u8; HEADER_SIZE] {
        // SAFETY: `repr(C)`, size 192, no padding (every field is naturally aligned and the
        // sizes sum to 192 — asserted above and checked against the spec), so every byte is
        // initialised.
        unsafe { &*(self as *const Self as *const [u8; HEADER_SIZE]) }
    }

    /// A header from its bytes (no validation: use [`crate::decode`] before trusting it).
    pub fn from_bytes(bytes: &[u8; HEADER_SIZE]) -> Self {
        let mut h = Self::zeroed();
        // SAFETY: any bit pattern is a valid header (integers, floats, bytes); sizes match.
        unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), &mut h as *mut Self as *mut u8, HEADER_SIZE) };
        h
    }

    /// The model version as text, if it is valid UTF-8 (NUL padding removed).
    pub fn model_version_str(&self) -> Option<&str> {
        let end = self.model_version.iter().position(|&b| b == 0).unwrap_or(MODEL_VERSION_LEN);
        std::str::from_utf8(&self.model_version[..end]).ok()
    }
}

/// Field names and byte offsets of the header, for checking against the spec and for other
/// languages' bindings.
pub const HEADER_FIELDS: &[(&str, usize)] = {
    use std::mem::offset_of;
    type H = PredictionHeader;
    &[
        ("magic", offset_of!(H, magic)),
        ("schema_version", offset_of!(H, schema_version)),
        ("flags", offset_of!(H, flags)),
        ("worker_id", offset_of!(H, worker_id)),
        ("anchor_classes", offset_of!(H, anchor_classes)),
        ("mixture_modes", offset_of!(H, mixture_modes)),
        ("sequence", offset_of!(H, sequence)),
        ("scene_id", offset_of!(H, scene_id)),
        ("log_id", offset_of!(H, log_id)),
        ("timestamp_us", offset_of!(H, timestamp_us)),
        ("model_version", offset_of!(H, model_version)),
        ("extent_x_min", offset_of!(H, extent_x_min)),
        ("extent_x_max", offset_of!(H, extent_x_max)),
        ("extent_y_min", offset_of!(H, extent_y_min)),
        ("extent_y_max", offset_of!(H, extent_y_max)),
        ("anchor_rows", offset_of!(H, anchor_rows)),
        ("anchor_cols", offset_of!(H, anchor_cols)),
        ("num_detections", offset_of!(H, num_detections)),
        ("det_embedding_dim", offset_of!(H, det_embedding_dim)),
        ("scene_embedding_dim", offset_of!(H, scene_embedding_dim)),
        ("scene_key_len", offset_of!(H, scene_key_len)),
        ("anchors_offset", offset_of!(H, anchors_offset)),
        ("anchors_len", offset_of!(H, anchors_len)),
        ("detections_offset", offset_of!(H, detections_offset)),
        ("detections_len", offset_of!(H, detections_len)),
        ("det_embeddings_offset", offset_of!(H, det_embeddings_offset)),
        ("det_embeddings_len", offset_of!(H, det_embeddings_len)),
        ("scene_embedding_offset", offset_of!(H, scene_embedding_offset)),
        ("scene_embedding_len", offset_of!(H, scene_embedding_len)),
        ("payload_len", offset_of!(H, payload_len)),
        ("scene_key_offset", offset_of!(H, scene_key_offset)),
    ]
};
