//! Reading a message: every offset, length, count and value is checked before use.
//!
//! [`decode`] never panics on any input: it returns a [`SceneView`] borrowing the payload, or
//! a [`DecodeError`] naming the scene (as far as the header can be read) and the problem.
//! Anchor probabilities are the one exception to "checked here": there are 120,000 of them
//! per standard scene and the scoring kernel validates each one in the same pass that
//! computes its entropy, before any score is produced. [`SceneView::check_anchors`] does
//! the same check for any other consumer.

use tessera_core::entropy::{check_mixture, check_probability};
use tessera_core::{
    BoxError, ClassId, ClassVocabulary, Extent, ExtentError, MixtureError, ProbabilityError, RotatedBox,
};
use tessera_core::{Domain, ErrorDomain, UnknownCode};

use crate::header::{
    FLAG_DET_EMBEDDINGS, MAGIC, OLDEST_READABLE_VERSION, PredictionHeader, SCHEMA_VERSION, TIMESTAMP_US_MAX,
    TIMESTAMP_US_MIN,
};
use crate::key::{SceneKeyError, scene_key_from_bytes};
use crate::layout::{DETECTION_FIXED_SIZE, SECTION_ALIGN, SceneDims, Section};

/// A refused message: which scene (as the header claims) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("message for scene {scene_id} from worker {worker_id} (sequence {sequence}) refused: {kind}")]
pub struct DecodeError {
    /// The header's scene id (untrusted when the header itself is bad).
    pub scene_id: u64,
    /// The header's worker id.
    pub worker_id: u32,
    /// The header's sequence number.
    pub sequence: u64,
    /// The problem.
    pub kind: DecodeErrorKind,
}

impl ErrorDomain for DecodeError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

/// What is wrong with a message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeErrorKind {
    /// The magic number is not `"TSRA"`: not a Tessera message.
    #[error("bad magic 0x{found:08x} (expected 0x{MAGIC:08x}, \"TSRA\")")]
    BadMagic {
        /// The value found.
        found: u32,
    },
    /// A layout version this build does not read.
    #[error(
        "unsupported schema version {found} (this build reads versions {OLDEST_READABLE_VERSION} to {SCHEMA_VERSION})"
    )]
    UnsupportedVersion {
        /// The version found.
        found: u16,
    },
    /// Flag bits that are not defined.
    #[error("undefined flag bits 0x{flags:04x}")]
    UnknownFlags {
        /// The flags field.
        flags: u16,
    },
    /// A reserved field is not zero (in version 1, `reserved0` and `reserved1`, which
    /// version 2 uses for the scene key).
    #[error("reserved field {field} is not zero")]
    ReservedNotZero {
        /// The field.
        field: &'static str,
    },
    /// The scene key is longer than the limit, not UTF-8, or contains NUL.
    #[error("scene_key: {0}")]
    SceneKey(#[from] SceneKeyError),
    /// `timestamp_us` lies outside [`TIMESTAMP_US_MIN`] ..= [`TIMESTAMP_US_MAX`] (before
    /// 1970 or after 2262-04-11 UTC).
    #[error(
        "timestamp_us = {value} is outside {TIMESTAMP_US_MIN} ..= {TIMESTAMP_US_MAX} \
         (1970-01-01 to 2262-04-11 UTC, the range every reader of the tables represents)"
    )]
    Timestamp {
        /// The value found.
        value: i64,
    },
    /// The model version is empty, not UTF-8, or has bytes after its NUL padding.
    #[error("model version is not 1 to 32 bytes of NUL-padded UTF-8")]
    ModelVersion,
    /// The extent is invalid.
    #[error("extent: {0}")]
    Extent(#[from] ExtentError),
    /// A dimension is zero or out of range.
    #[error("{field} = {value} is invalid: {requirement}")]
    Dimension {
        /// The header field.
        field: &'static str,
        /// Its value.
        value: u64,
        /// What it must be.
        requirement: &'static str,
    },
    /// A section's length disagrees with the dimensions.
    #[error("section {section} is {found} bytes, the dimensions need {expected}")]
    SectionLength {
        /// The section.
        section: &'static str,
        /// Bytes the dimensions imply.
        expected: u64,
        /// Bytes the header declares.
        found: u64,
    },
    /// A section is misaligned, out of order, overlapping, or beyond `payload_len`.
    #[error("section {section} at offset {offset} (+{len} bytes) {problem}")]
    SectionPlacement {
        /// The section.
        section: &'static str,
        /// Its offset.
        offset: u64,
        /// Its length.
        len: u64,
        /// What is wrong.
        problem: &'static str,
    },
    /// The header's `payload_len` exceeds the bytes received.
    #[error("payload_len {payload_len} exceeds the {received} bytes received")]
    PayloadTooShort {
        /// Declared.
        payload_len: u64,
        /// Received.
        received: usize,
    },
    /// The payload does not start on a 4-byte boundary.
    #[error("payload is not 4-byte aligned")]
    Misaligned,
    /// The message's class count (`anchor_classes`) is not the receiver's vocabulary size
    /// (from [`decode_for`]): the model and the configuration `[classes] names` disagree.
    #[error(
        "the message has {found} anchor classes, the configured class vocabulary has {expected} {vocabulary} \
         (set [classes] names to the model's classes)"
    )]
    ClassCount {
        /// `anchor_classes` of the message.
        found: u16,
        /// Size of the receiver's vocabulary.
        expected: usize,
        /// The receiver's vocabulary, as `[a, b, …]`.
        vocabulary: String,
    },
    /// A detection record is invalid.
    #[error("detection {index}: {problem}")]
    Detection {
        /// The record's index.
        index: u32,
        /// What is wrong with it.
        problem: DetectionProblem,
    },
    /// An embedding value is NaN or infinite.
    #[error("{section}[{index}] = {value} is not finite")]
    Embedding {
        /// `det_embeddings` or `scene_embedding`.
        section: &'static str,
        /// Element index.
        index: usize,
        /// The value.
        value: f32,
    },
    /// An anchor probability is invalid (from [`SceneView::check_anchors`] or the scorer).
    #[error("anchors: {0}")]
    Anchor(#[from] ProbabilityError),
}

/// What is wrong with one detection record.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectionProblem {
    /// `det_id` is not the record's index.
    #[error("det_id {found} is not its index")]
    IdMismatch {
        /// The id found.
        found: u32,
    },
    /// Unknown class code.
    #[error("{0}")]
    Class(#[from] UnknownCode),
    /// Score NaN, infinite or outside `[0, 1]`.
    #[error("score {0} is not in [0, 1]")]
    Score(f32),
    /// Invalid box.
    #[error("{0}")]
    Box(#[from] BoxError),
    /// Predicted loss NaN, infinite or negative.
    #[error("predicted loss {0} is not a finite non-negative number")]
    PredictedLoss(f32),
    /// Invalid mixture weights.
    #[error("{0}")]
    Mixture(#[from] MixtureError),
}

/// A validated message, borrowing the payload.
#[derive(Debug, Clone, Copy)]
pub struct SceneView<'a> {
    /// The header (validated).
    pub header: &'a PredictionHeader,
    /// The extent.
    pub extent: Extent,
    /// The model version.
    pub model_version: &'a str,
    /// The dimensions.
    pub dims: SceneDims,
    /// The anchor map `[class][row][col]` (values checked by the scorer or `check_anchors`).
    pub anchors: &'a [f32],
    /// The detection records (checked).
    pub detections: Detections<'a>,
    /// Per-detection embeddings `[detection][dim]` (checked; empty when absent).
    pub det_embeddings: &'a [f32],
    /// The scene embedding (checked; empty when absent).
    pub scene_embedding: &'a [f32],
    /// The scene key (checked; `""` when the message carries none — every version-1
    /// message).
    pub scene_key: &'a str,
}

impl SceneView<'_> {
    /// Checks every anchor probability.
    pub fn check_anchors(&self) -> Result<(), ProbabilityError> {
        self.anchors.iter().enumerate().try_for_each(|(i, &p)| check_probability(i, p))
    }

    /// The anchors of one class, `[row][col]`.
    pub fn class_anchors(&self, class: usize) -> &[f32] {
        let per = self.dims.anchor_rows as usize * self.dims.anchor_cols as usize;
        &self.anchors[class * per..(class + 1) * per]
    }
}

/// The detection records of a message.
#[derive(Debug, Clone, Copy)]
pub struct Detections<'a> {
    bytes: &'a [u8],
    k: usize,
}

/// One detection record, read in place.
#[derive(Debug, Clone, Copy)]
pub struct DetectionView<'a> {
    rec: &'a [u8],
    weights: &'a [f32],
}

#[inline]
fn word(rec: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([rec[4 * i], rec[4 * i + 1], rec[4 * i + 2], rec[4 * i + 3]])
}

impl<'a> Detections<'a> {
    /// The records' bytes as they lie in the payload (N records of
    /// `DETECTION_FIXED_SIZE + 4 K` bytes).
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// N.
    pub fn len(&self) -> usize {
        self.bytes.len() / (DETECTION_FIXED_SIZE + 4 * self.k)
    }

    /// Whether there are no detections.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// Detection `i` (panics when `i >= len()`, like slice indexing).
    #[inline]
    pub fn get(&self, i: usize) -> DetectionView<'a> {
        let size = DETECTION_FIXED_SIZE + 4 * self.k;
        let rec = &self.bytes[i * size..(i + 1) * size];
        DetectionView { rec, weights: f32s(&rec[DETECTION_FIXED_SIZE..]) }
    }

    /// All detections in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = DetectionView<'a>> + 'a {
        let this = *self;
        (0..this.len()).map(move |i| this.get(i))
    }
}

impl<'a> DetectionView<'a> {
    /// `det_id`.
    #[inline]
    pub fn det_id(&self) -> u32 {
        word(self.rec, 0)
    }
    /// Class: an index into the vocabulary, below the message's `anchor_classes` (validated
    /// by [`decode`]).
    #[inline]
    pub fn class(&self) -> ClassId {
        ClassId::from_index(word(self.rec, 1) as usize)
            .unwrap_or(ClassId::from_index(0).expect("0 is a class"))
    }
    /// Confidence.
    #[inline]
    pub fn score(&self) -> f32 {
        f32::from_bits(word(self.rec, 2))
    }
    /// The box (validated by [`decode`]).
    #[inline]
    pub fn bbox(&self) -> RotatedBox {
        self.try_bbox()
            .unwrap_or_else(|_| RotatedBox::new(0.0, 0.0, 1.0, 1.0, 0.0).expect("unit box is valid"))
    }
    #[inline]
    fn try_bbox(&self) -> Result<RotatedBox, BoxError> {
        let f = |i| f32::from_bits(word(self.rec, i));
        RotatedBox::new(f(3), f(4), f(5), f(6), f(7))
    }
    /// Predicted loss.
    #[inline]
    pub fn predicted_loss(&self) -> f32 {
        f32::from_bits(word(self.rec, 8))
    }
    /// The K mixture weights.
    #[inline]
    pub fn mixture_weights(&self) -> &'a [f32] {
        self.weights
    }

    /// An owned copy, for re-encoding (replay).
    pub fn to_detection(&self) -> crate::Detection {
        crate::Detection {
            class: self.class(),
            score: self.score(),
            bbox: self.bbox(),
            predicted_loss: self.predicted_loss(),
            mixture_weights: self.weights.to_vec(),
        }
    }

    fn check(&self, index: u32, classes: u16) -> Result<(), DetectionProblem> {
        if self.det_id() != index {
            return Err(DetectionProblem::IdMismatch { found: self.det_id() });
        }
        let code = word(self.rec, 1);
        if code >= classes as u32 {
            let max = classes as u32 - 1;
            return Err(DetectionProblem::Class(UnknownCode { vocabulary: "actor class", code, max }));
        }
        let score = self.score();
        if !(0.0..=1.0).contains(&score) {
            return Err(DetectionProblem::Score(score));
        }
        self.try_bbox()?;
        let loss = self.predicted_loss();
        if !(loss.is_finite() && loss >= 0.0) {
            return Err(DetectionProblem::PredictedLoss(loss));
        }
        check_mixture(self.weights)?;
        Ok(())
    }
}

#[inline]
fn f32s(bytes: &[u8]) -> &[f32] {
    // SAFETY: every bit pattern is a valid f32. `decode` checked that the payload is 4-byte
    // aligned and that every section offset, length and record size is a multiple of 4, so
    // `pre` and `post` are empty.
    let (pre, mid, post) = unsafe { bytes.align_to::<f32>() };
    debug_assert!(pre.is_empty() && post.is_empty());
    mid
}

/// Validates a message and returns a view of it, for a receiver of the class vocabulary
/// `classes`: [`decode`], and the message's class count must be `classes.len()`
/// ([`DecodeErrorKind::ClassCount`] otherwise). What the aggregator calls.
pub fn decode_for<'a>(
    header: &'a PredictionHeader,
    payload: &'a [u8],
    classes: &ClassVocabulary,
) -> Result<SceneView<'a>, DecodeError> {
    let view = decode(header, payload)?;
    if view.dims.anchor_classes as usize != classes.len() {
        return Err(DecodeError {
            scene_id: header.scene_id,
            worker_id: header.worker_id,
            sequence: header.sequence,
            kind: DecodeErrorKind::ClassCount {
                found: view.dims.anchor_classes,
                expected: classes.len(),
                vocabulary: classes.to_string(),
            },
        });
    }
    Ok(view)
}

/// Validates a message on its own terms and returns a view of it: any class count in
/// `1..=MAX_CLASSES`, every detection's class below it. Whether the count is the receiver's
/// is [`decode_for`]'s check (workers forwarding logs do not know the vocabulary).
pub fn decode<'a>(header: &'a PredictionHeader, payload: &'a [u8]) -> Result<SceneView<'a>, DecodeError> {
    let fail = |kind| DecodeError {
        scene_id: header.scene_id,
        worker_id: header.worker_id,
        sequence: header.sequence,
        kind,
    };
    decode_inner(header, payload).map_err(fail)
}

fn dim(field: &'static str, value: u64, ok: bool, requirement: &'static str) -> Result<(), DecodeErrorKind> {
    if ok { Ok(()) } else { Err(DecodeErrorKind::Dimension { field, value, requirement }) }
}

fn decode_inner<'a>(h: &'a PredictionHeader, payload: &'a [u8]) -> Result<SceneView<'a>, DecodeErrorKind> {
    use DecodeErrorKind as K;
    if h.magic != MAGIC {
        return Err(K::BadMagic { found: h.magic });
    }
    if !(OLDEST_READABLE_VERSION..=SCHEMA_VERSION).contains(&h.schema_version) {
        return Err(K::UnsupportedVersion { found: h.schema_version });
    }
    if h.flags & !FLAG_DET_EMBEDDINGS != 0 {
        return Err(K::UnknownFlags { flags: h.flags });
    }
    if h.schema_version == 1 {
        if h.scene_key_len != 0 {
            return Err(K::ReservedNotZero { field: "reserved0" });
        }
        if h.scene_key_offset != 0 {
            return Err(K::ReservedNotZero { field: "reserved1" });
        }
    } else if h.scene_key_len as usize > crate::key::MAX_SCENE_KEY_LEN {
        return Err(K::SceneKey(SceneKeyError::TooLong { len: h.scene_key_len as usize }));
    }
    let model_version = model_version(h).ok_or(K::ModelVersion)?;
    if !(TIMESTAMP_US_MIN..=TIMESTAMP_US_MAX).contains(&h.timestamp_us) {
        return Err(K::Timestamp { value: h.timestamp_us });
    }
    let extent = Extent::new(
        h.extent_x_min as f64,
        h.extent_x_max as f64,
        h.extent_y_min as f64,
        h.extent_y_max as f64,
    )?;
    dim(
        "anchor_classes",
        h.anchor_classes as u64,
        (1..=tessera_core::MAX_CLASSES as u64).contains(&(h.anchor_classes as u64)),
        "must be 1 to 16 (tessera_core::MAX_CLASSES)",
    )?;
    dim("anchor_rows", h.anchor_rows as u64, h.anchor_rows > 0, "must be positive")?;
    dim("anchor_cols", h.anchor_cols as u64, h.anchor_cols > 0, "must be positive")?;
    dim("mixture_modes", h.mixture_modes as u64, h.mixture_modes > 0, "must be positive")?;
    let has_det_emb = h.flags & FLAG_DET_EMBEDDINGS != 0;
    dim(
        "det_embedding_dim",
        h.det_embedding_dim as u64,
        (h.det_embedding_dim > 0) == has_det_emb,
        "must be positive exactly when flags bit 0 is set",
    )?;
    let dims = SceneDims {
        anchor_classes: h.anchor_classes,
        anchor_rows: h.anchor_rows,
        anchor_cols: h.anchor_cols,
        mixture_modes: h.mixture_modes,
        num_detections: h.num_detections,
        det_embedding_dim: h.det_embedding_dim,
        scene_embedding_dim: h.scene_embedding_dim,
    };
    if h.payload_len > payload.len() as u64 {
        return Err(K::PayloadTooShort { payload_len: h.payload_len, received: payload.len() });
    }
    if !(payload.as_ptr() as usize).is_multiple_of(4) {
        return Err(K::Misaligned);
    }
    let n = dims.num_detections as u64;
    let sections = [
        ("anchors", h.anchors_offset, h.anchors_len, 4 * dims.anchor_count() as u64),
        ("detections", h.detections_offset, h.detections_len, n * dims.detection_record_size() as u64),
        (
            "det_embeddings",
            h.det_embeddings_offset,
            h.det_embeddings_len,
            4 * n * dims.det_embedding_dim as u64,
        ),
        (
            "scene_embedding",
            h.scene_embedding_offset,
            h.scene_embedding_len,
            4 * dims.scene_embedding_dim as u64,
        ),
        // Its length is the header's own (checked against the limit above).
        ("scene_key", h.scene_key_offset, h.scene_key_len as u64, h.scene_key_len as u64),
    ];
    let mut placed = [Section::default(); 5];
    let mut end = 0u64;
    for (i, (section, offset, len, expected)) in sections.into_iter().enumerate() {
        if len != expected {
            return Err(K::SectionLength { section, expected, found: len });
        }
        if len == 0 {
            if offset != 0 {
                return Err(K::SectionPlacement {
                    section,
                    offset,
                    len,
                    problem: "is empty but has a non-zero offset",
                });
            }
            continue;
        }
        let problem = if !offset.is_multiple_of(SECTION_ALIGN as u64) {
            Some("is not 64-byte aligned")
        } else if offset < end {
            Some("overlaps or precedes the previous section")
        } else if offset.checked_add(len).is_none_or(|e| e > h.payload_len) {
            Some("ends beyond payload_len")
        } else {
            None
        };
        if let Some(problem) = problem {
            return Err(K::SectionPlacement { section, offset, len, problem });
        }
        end = offset + len;
        placed[i] = Section { offset: offset as usize, len: len as usize };
    }
    let bytes = |s: Section| &payload[s.offset..s.end()];
    let detections = Detections { bytes: bytes(placed[1]), k: dims.mixture_modes as usize };
    for (i, d) in detections.iter().enumerate() {
        d.check(i as u32, h.anchor_classes).map_err(|problem| K::Detection { index: i as u32, problem })?;
    }
    let det_embeddings = f32s(bytes(placed[2]));
    let scene_embedding = f32s(bytes(placed[3]));
    for (section, values) in [("det_embeddings", det_embeddings), ("scene_embedding", scene_embedding)] {
        if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(K::Embedding { section, index, value });
        }
    }
    let scene_key = scene_key_from_bytes(bytes(placed[4]))?;
    Ok(SceneView {
        header: h,
        extent,
        model_version,
        dims,
        anchors: f32s(bytes(placed[0])),
        detections,
        det_embeddings,
        scene_embedding,
        scene_key,
    })
}

fn model_version(h: &PredictionHeader) -> Option<&str> {
    let bytes = &h.model_version;
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    if end == 0 || bytes[end..].iter().any(|&b| b != 0) {
        return None;
    }
    std::str::from_utf8(&bytes[..end]).ok()
}
