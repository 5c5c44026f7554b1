//! Where each section of the payload lives, from the scene's dimensions alone.

/// Every section offset is a multiple of this (a cache line; also satisfies f32 alignment).
pub const SECTION_ALIGN: usize = 64;
/// Bytes of a detection record before its K mixture weights.
pub const DETECTION_FIXED_SIZE: usize = 36;

/// The sizes that determine a message's layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SceneDims {
    /// Anchor-map classes (C): the size of the class vocabulary (`[classes] names`; the
    /// default, the simulator's, has 3).
    pub anchor_classes: u16,
    /// Anchor rows (R, along y).
    pub anchor_rows: u16,
    /// Anchor columns (W, along x).
    pub anchor_cols: u16,
    /// Mixture modes per detection (K).
    pub mixture_modes: u16,
    /// Post-NMS detections (N).
    pub num_detections: u32,
    /// Per-detection embedding length (0 = none).
    pub det_embedding_dim: u16,
    /// Scene embedding length (0 = none).
    pub scene_embedding_dim: u16,
}

impl SceneDims {
    /// The project's standard scene: 3 × 200 × 200 anchors, 150 detections, K = 6, a 128-d
    /// scene embedding.
    pub const STANDARD: SceneDims = SceneDims {
        anchor_classes: 3,
        anchor_rows: 200,
        anchor_cols: 200,
        mixture_modes: 6,
        num_detections: 150,
        det_embedding_dim: 0,
        scene_embedding_dim: 128,
    };

    /// Anchors in the map, C·R·W.
    pub fn anchor_count(&self) -> usize {
        self.anchor_classes as usize * self.anchor_rows as usize * self.anchor_cols as usize
    }

    /// Bytes of one detection record: 36 + 4K.
    pub fn detection_record_size(&self) -> usize {
        DETECTION_FIXED_SIZE + 4 * self.mixture_modes as usize
    }
}

/// One section's place in the payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Section {
    /// Byte offset from the first payload byte (0 for an absent section).
    pub offset: usize,
    /// Byte length.
    pub len: usize,
}

impl Section {
    /// One past the last byte.
    pub fn end(&self) -> usize {
        self.offset + self.len
    }
}

/// The canonical layout a Tessera encoder writes: sections in order, each at the next
/// multiple of [`SECTION_ALIGN`]; absent sections have offset and length 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// The anchor map.
    pub anchors: Section,
    /// The detection records.
    pub detections: Section,
    /// The per-detection embeddings.
    pub det_embeddings: Section,
    /// The scene embedding.
    pub scene_embedding: Section,
    /// The scene key's UTF-8 bytes (schema version 2).
    pub scene_key: Section,
    /// Bytes in use: the end of the last present section.
    pub payload_len: usize,
}

fn align_up(n: usize) -> usize {
    n.div_ceil(SECTION_ALIGN) * SECTION_ALIGN
}

impl Layout {
    /// The layout of a scene of these dimensions without a scene key.
    pub fn of(d: &SceneDims) -> Layout {
        Self::with_key(d, 0)
    }

    /// The layout of a scene of these dimensions whose scene key is `key_len` bytes long:
    /// the key is the last section.
    pub fn with_key(d: &SceneDims, key_len: usize) -> Layout {
        let mut end = 0usize;
        let mut place = |len: usize| {
            if len == 0 {
                return Section::default();
            }
            let s = Section { offset: align_up(end), len };
            end = s.end();
            s
        };
        let anchors = place(4 * d.anchor_count());
        let detections = place(d.num_detections as usize * d.detection_record_size());
        let det_embeddings = place(4 * d.num_detections as usize * d.det_embedding_dim as usize);
        let scene_embedding = place(4 * d.scene_embedding_dim as usize);
        let scene_key = place(key_len);
        Layout { anchors, detections, det_embeddings, scene_embedding, scene_key, payload_len: end }
    }
}
