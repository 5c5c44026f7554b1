//! Writing a message in place, into any byte buffer (a loaned shared-memory sample, a
//! `Vec`, a memory-mapped log).

use tessera_core::{ClassId, Extent, LogId, RotatedBox, SceneId};

use crate::header::{FLAG_DET_EMBEDDINGS, MAGIC, MODEL_VERSION_LEN, PredictionHeader, SCHEMA_VERSION};
use crate::key::SceneKey;
use crate::layout::{DETECTION_FIXED_SIZE, Layout, SceneDims};

/// Who published a scene, what it is, and where.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneMeta {
    /// Publishing worker.
    pub worker_id: u32,
    /// The worker's message counter.
    pub sequence: u64,
    /// Scene identifier.
    pub scene_id: SceneId,
    /// Drive log.
    pub log_id: LogId,
    /// Capture time, µs since the Unix epoch, UTC.
    pub timestamp_us: i64,
    /// Model version, 1 to 32 bytes of UTF-8.
    pub model_version: String,
    /// BEV extent.
    pub extent: Extent,
}

/// One post-NMS detection as a worker publishes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Predicted class.
    pub class: ClassId,
    /// Confidence in `[0, 1]`.
    pub score: f32,
    /// Box.
    pub bbox: RotatedBox,
    /// Predicted loss (LearnLoss), ≥ 0.
    pub predicted_loss: f32,
    /// K mixture weights summing to 1.
    pub mixture_weights: Vec<f32>,
}

/// Why a message could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The buffer is shorter than the layout needs.
    #[error("buffer of {have} bytes cannot hold a {need}-byte message payload")]
    BufferTooSmall {
        /// Bytes needed.
        need: usize,
        /// Bytes available.
        have: usize,
    },
    /// The buffer does not start on a 4-byte boundary, so its f32 sections cannot be written
    /// in place.
    #[error("buffer is not 4-byte aligned")]
    Misaligned,
    /// The model version is empty, longer than 32 bytes, or contains NUL.
    #[error("model version {0:?} must be 1 to 32 bytes of UTF-8 without NUL")]
    ModelVersion(String),
    /// A detection index at or beyond N.
    #[error("detection index {index} is out of range for {count} detections")]
    DetectionIndex {
        /// The index.
        index: u32,
        /// N.
        count: u32,
    },
    /// A detection with another number of mixture weights than K.
    #[error("detection {index} has {found} mixture weights, the message has K = {expected}")]
    MixtureModes {
        /// The detection.
        index: u32,
        /// Weights given.
        found: usize,
        /// K.
        expected: u16,
    },
}

impl tessera_core::ErrorDomain for EncodeError {
    fn domain(&self) -> tessera_core::Domain {
        tessera_core::Domain::User
    }
}

/// A message being written in place. Sections are reached through typed slices; the header
/// is produced by [`SceneEncoder::finish`].
#[derive(Debug)]
pub struct SceneEncoder<'a> {
    buf: &'a mut [u8],
    header: PredictionHeader,
    layout: Layout,
    dims: SceneDims,
}

/// The header fields an encoder fills from metadata and dimensions (no scene key).
pub fn header_for(meta: &SceneMeta, dims: &SceneDims) -> Result<PredictionHeader, EncodeError> {
    header_with_key(meta, dims, &SceneKey::none())
}

/// The header fields an encoder fills from metadata, dimensions and the scene key.
pub fn header_with_key(
    meta: &SceneMeta,
    dims: &SceneDims,
    key: &SceneKey,
) -> Result<PredictionHeader, EncodeError> {
    let mv = meta.model_version.as_bytes();
    if mv.is_empty() || mv.len() > MODEL_VERSION_LEN || mv.contains(&0) {
        return Err(EncodeError::ModelVersion(meta.model_version.clone()));
    }
    let layout = Layout::with_key(dims, key.len());
    let e = meta.extent.rect();
    let mut h = PredictionHeader::zeroed();
    h.magic = MAGIC;
    h.schema_version = SCHEMA_VERSION;
    h.flags = if dims.det_embedding_dim > 0 { FLAG_DET_EMBEDDINGS } else { 0 };
    h.worker_id = meta.worker_id;
    h.anchor_classes = dims.anchor_classes;
    h.mixture_modes = dims.mixture_modes;
    h.sequence = meta.sequence;
    h.scene_id = meta.scene_id.0;
    h.log_id = meta.log_id.0;
    h.timestamp_us = meta.timestamp_us;
    h.model_version[..mv.len()].copy_from_slice(mv);
    (h.extent_x_min, h.extent_x_max) = (e.x_min as f32, e.x_max as f32);
    (h.extent_y_min, h.extent_y_max) = (e.y_min as f32, e.y_max as f32);
    h.anchor_rows = dims.anchor_rows;
    h.anchor_cols = dims.anchor_cols;
    h.num_detections = dims.num_detections;
    h.det_embedding_dim = dims.det_embedding_dim;
    h.scene_embedding_dim = dims.scene_embedding_dim;
    (h.anchors_offset, h.anchors_len) = (layout.anchors.offset as u64, layout.anchors.len as u64);
    (h.detections_offset, h.detections_len) = (layout.detections.offset as u64, layout.detections.len as u64);
    (h.det_embeddings_offset, h.det_embeddings_len) =
        (layout.det_embeddings.offset as u64, layout.det_embeddings.len as u64);
    (h.scene_embedding_offset, h.scene_embedding_len) =
        (layout.scene_embedding.offset as u64, layout.scene_embedding.len as u64);
    h.scene_key_len = layout.scene_key.len as u32; // <= MAX_SCENE_KEY_LEN
    h.scene_key_offset = layout.scene_key.offset as u64;
    h.payload_len = layout.payload_len as u64;
    Ok(h)
}

fn f32s_mut(bytes: &mut [u8]) -> &mut [f32] {
    // SAFETY: every bit pattern is a valid f32; the encoder checked 4-byte alignment of the
    // buffer and every section offset and length is a multiple of 4.
    let (pre, mid, post) = unsafe { bytes.align_to_mut::<f32>() };
    debug_assert!(pre.is_empty() && post.is_empty());
    mid
}

impl<'a> SceneEncoder<'a> {
    /// Starts a message without a scene key in `buf`, which must hold at least
    /// `Layout::of(&dims).payload_len` bytes and be 4-byte aligned. The sections' previous
    /// contents are left as they are: the caller overwrites every section.
    pub fn new(buf: &'a mut [u8], meta: &SceneMeta, dims: SceneDims) -> Result<Self, EncodeError> {
        Self::with_key(buf, meta, dims, &SceneKey::none())
    }

    /// Starts a message carrying `key` in `buf`, which must hold at least
    /// `Layout::with_key(&dims, key.len()).payload_len` bytes and be 4-byte aligned. The key
    /// is written here; the caller overwrites every other section.
    pub fn with_key(
        buf: &'a mut [u8],
        meta: &SceneMeta,
        dims: SceneDims,
        key: &SceneKey,
    ) -> Result<Self, EncodeError> {
        let header = header_with_key(meta, &dims, key)?;
        let layout = Layout::with_key(&dims, key.len());
        if buf.len() < layout.payload_len {
            return Err(EncodeError::BufferTooSmall { need: layout.payload_len, have: buf.len() });
        }
        if !(buf.as_ptr() as usize).is_multiple_of(4) {
            return Err(EncodeError::Misaligned);
        }
        let s = layout.scene_key;
        buf[s.offset..s.end()].copy_from_slice(key.as_str().as_bytes());
        Ok(Self { buf, header, layout, dims })
    }

    /// The dimensions being written.
    pub fn dims(&self) -> &SceneDims {
        &self.dims
    }

    /// The anchor map, `[class][row][col]`, to be written by the model.
    pub fn anchors_mut(&mut self) -> &mut [f32] {
        let s = self.layout.anchors;
        f32s_mut(&mut self.buf[s.offset..s.end()])
    }

    /// The per-detection embeddings, `[detection][dim]`.
    pub fn det_embeddings_mut(&mut self) -> &mut [f32] {
        let s = self.layout.det_embeddings;
        f32s_mut(&mut self.buf[s.offset..s.end()])
    }

    /// The scene embedding.
    pub fn scene_embedding_mut(&mut self) -> &mut [f32] {
        let s = self.layout.scene_embedding;
        f32s_mut(&mut self.buf[s.offset..s.end()])
    }

    /// The raw detection records (N × (36 + 4K) bytes), for publishers that fill them in
    /// bulk (a structured numpy array does).
    pub fn detections_bytes_mut(&mut self) -> &mut [u8] {
        let s = self.layout.detections;
        &mut self.buf[s.offset..s.end()]
    }

    /// Writes detection `index` (its `det_id` is the index).
    pub fn set_detection(&mut self, index: u32, d: &Detection) -> Result<(), EncodeError> {
        let count = self.dims.num_detections;
        if index >= count {
            return Err(EncodeError::DetectionIndex { index, count });
        }
        let k = self.dims.mixture_modes;
        if d.mixture_weights.len() != k as usize {
            return Err(EncodeError::MixtureModes { index, found: d.mixture_weights.len(), expected: k });
        }
        let size = self.dims.detection_record_size();
        let start = self.layout.detections.offset + index as usize * size;
        let rec = &mut self.buf[start..start + size];
        let b = &d.bbox;
        let fixed: [u32; 9] = [
            index,
            d.class.code() as u32,
            d.score.to_bits(),
            b.x().to_bits(),
            b.y().to_bits(),
            b.length().to_bits(),
            b.width().to_bits(),
            b.heading().to_bits(),
            d.predicted_loss.to_bits(),
        ];
        let words = fixed.iter().copied().chain(d.mixture_weights.iter().map(|w| w.to_bits()));
        for (chunk, word) in rec.chunks_exact_mut(4).zip(words) {
            chunk.copy_from_slice(&word.to_le_bytes());
        }
        debug_assert_eq!(rec.len(), DETECTION_FIXED_SIZE + 4 * k as usize);
        Ok(())
    }

    /// The header describing what was written. The payload's first
    /// [`PredictionHeader::payload_len`] bytes are the message.
    pub fn finish(self) -> PredictionHeader {
        self.header
    }
}

/// An owned, 8-byte-aligned message: a header and its payload bytes. For logs, tests and
/// the simulator; the shared-memory path writes into loaned samples instead.
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedMessage {
    /// The header.
    pub header: PredictionHeader,
    words: Vec<u64>,
    len: usize,
}

impl OwnedMessage {
    /// A zeroed, aligned payload of `len` bytes with a zeroed header.
    pub fn zeroed(len: usize) -> Self {
        Self { header: PredictionHeader::zeroed(), words: vec![0; len.div_ceil(8)], len }
    }

    /// Makes the payload `len` bytes long, keeping the buffer (bytes beyond the old length
    /// are zero; the others keep their value until overwritten).
    pub fn resize(&mut self, len: usize) {
        self.words.resize(len.div_ceil(8), 0);
        self.len = len;
    }

    /// The payload bytes.
    pub fn payload(&self) -> &[u8] {
        // SAFETY: u64 storage reinterpreted as bytes; `len <= 8 * words.len()`.
        unsafe { std::slice::from_raw_parts(self.words.as_ptr() as *const u8, self.len) }
    }

    /// The payload bytes, mutable.
    pub fn payload_mut(&mut self) -> &mut [u8] {
        // SAFETY: as in `payload`; the borrow of `self` is exclusive.
        unsafe { std::slice::from_raw_parts_mut(self.words.as_mut_ptr() as *mut u8, self.len) }
    }

    /// Encodes a whole message without a scene key: `fill` writes the sections through the
    /// encoder.
    pub fn encode(
        meta: &SceneMeta,
        dims: SceneDims,
        fill: impl FnOnce(&mut SceneEncoder<'_>) -> Result<(), EncodeError>,
    ) -> Result<Self, EncodeError> {
        Self::encode_with_key(meta, dims, &SceneKey::none(), fill)
    }

    /// Encodes a whole message carrying `key`.
    pub fn encode_with_key<E: From<EncodeError>>(
        meta: &SceneMeta,
        dims: SceneDims,
        key: &SceneKey,
        fill: impl FnOnce(&mut SceneEncoder<'_>) -> Result<(), E>,
    ) -> Result<Self, E> {
        let mut msg = Self::zeroed(Layout::with_key(&dims, key.len()).payload_len);
        let mut enc = SceneEncoder::with_key(msg.payload_mut(), meta, dims, key)?;
        fill(&mut enc)?;
        msg.header = enc.finish();
        Ok(msg)
    }
}
