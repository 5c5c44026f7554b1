//! Deterministic synthetic scenes for transport tests and examples (not model output: the
//! simulator in `crates/sim` plays the model). Every value is a function of
//! `(seed, worker, index)`, computed with integer hashing and exact f32 steps, so the Python
//! mirror (`python/tessera_worker/synthetic.py`) produces the same bits and a receiver can
//! check every field of every scene.
//!
//! `h(stream, i) = mix(base ^ (stream << 56) ^ i)` with `base = mix(mix(seed) ^ scene_id)`,
//! `mix` = SplitMix64's finaliser; `u24(h) = (h >> 40) / 2^24`, `u16(h) = (h >> 48) / 2^16`.

pub mod worker;

use tessera_core::{ClassId, Extent, LogId, RotatedBox, SceneId};
use tessera_message::{Detection, EncodeError, SceneDims, SceneEncoder, SceneMeta, SceneView};

/// The model version synthetic scenes carry.
pub const MODEL_VERSION: &str = "synthetic-v1";
/// The extent synthetic scenes carry (x_min, x_max, y_min, y_max).
pub const EXTENT: (f64, f64, f64, f64) = (-64.0, 64.0, -48.0, 48.0);

/// Scene sizes used by the tests and examples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// 3 × 32 × 48 anchors, up to 24 detections with K = 6 and 8-d embeddings, 16-d scene
    /// embedding: quick in debug builds.
    Small,
    /// [`SceneDims::STANDARD`], up to 150 detections.
    Standard,
}

impl Preset {
    /// Parses `"small"` or `"standard"`.
    pub fn parse(s: &str) -> Option<Preset> {
        match s {
            "small" => Some(Preset::Small),
            "standard" => Some(Preset::Standard),
            _ => None,
        }
    }

    /// The dimensions of scene `index`: the detection count varies with the index (base,
    /// base - 1, base - 2, base - 3), so payload sizes vary.
    pub fn dims(self, index: u64) -> SceneDims {
        let base = match self {
            Preset::Small => SceneDims {
                anchor_classes: 3,
                anchor_rows: 32,
                anchor_cols: 48,
                mixture_modes: 6,
                num_detections: 24,
                det_embedding_dim: 8,
                scene_embedding_dim: 16,
            },
            Preset::Standard => SceneDims::STANDARD,
        };
        SceneDims { num_detections: base.num_detections - (index % 4) as u32, ..base }
    }
}

/// SplitMix64's finaliser.
pub const fn mix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn u24(h: u64) -> f32 {
    (h >> 40) as f32 / 16_777_216.0
}

fn u16v(h: u64) -> f32 {
    (h >> 48) as f32 / 65_536.0
}

/// The scene id of a worker's scene `index`: `worker << 40 | index`.
pub fn scene_id(worker: u32, index: u64) -> u64 {
    ((worker as u64) << 40) | (index & ((1 << 40) - 1))
}

/// The worker and index a synthetic scene id encodes.
pub fn split_scene_id(scene_id: u64) -> (u32, u64) {
    ((scene_id >> 40) as u32, scene_id & ((1 << 40) - 1))
}

struct Hasher(u64);

impl Hasher {
    fn new(seed: u64, scene_id: u64) -> Self {
        Self(mix(mix(seed) ^ scene_id))
    }
    fn h(&self, stream: u64, i: u64) -> u64 {
        mix(self.0 ^ (stream << 56) ^ i)
    }
}

/// The metadata of scene `index` of `worker`.
pub fn meta(seed: u64, worker: u32, index: u64) -> SceneMeta {
    let id = scene_id(worker, index);
    let (x0, x1, y0, y1) = EXTENT;
    SceneMeta {
        worker_id: worker,
        sequence: 0,
        scene_id: SceneId(id),
        log_id: LogId(mix(seed) % 1000),
        timestamp_us: 1_700_000_000_000_000 + index as i64 * 100_000,
        model_version: MODEL_VERSION.into(),
        extent: Extent::new(x0, x1, y0, y1).expect("constant extent is valid"),
    }
}

/// Detection `j` of a scene of `classes` anchor classes (K ≤ 8).
fn detection(hs: &Hasher, j: u64, classes: u16, out: &mut Detection) {
    let h = |f: u64| hs.h(2, j * 16 + f);
    out.class = ClassId::from_index((h(0) % classes as u64) as usize).expect("classes ≤ MAX_CLASSES");
    out.score = u24(h(1));
    out.bbox = RotatedBox::new(
        (u16v(h(2)) - 0.5) * 64.0,
        (u16v(h(3)) - 0.5) * 64.0,
        1.0 + u16v(h(4)) * 4.0,
        0.5 + u16v(h(5)) * 2.0,
        (u16v(h(6)) - 0.5) * 6.0,
    )
    .expect("finite, positive size");
    out.predicted_loss = u16v(h(7)) * 8.0;
    let k = out.mixture_weights.len();
    let mut left = 256u64;
    for (m, w) in out.mixture_weights.iter_mut().enumerate() {
        let c = if m + 1 == k { left } else { 1 + h(8 + m as u64) % 32 };
        left -= c;
        *w = c as f32 / 256.0;
    }
}

fn embedding(hs: &Hasher, stream: u64, out: &mut [f32]) {
    for (i, e) in out.iter_mut().enumerate() {
        *e = u24(hs.h(stream, i as u64)) * 2.0 - 1.0;
    }
}

/// Writes every section of scene `scene_id` through the encoder (K ≤ 8).
pub fn fill(enc: &mut SceneEncoder<'_>, seed: u64, scene_id: u64) -> Result<(), EncodeError> {
    let hs = Hasher::new(seed, scene_id);
    for (i, a) in enc.anchors_mut().iter_mut().enumerate() {
        *a = u24(hs.h(1, i as u64));
    }
    let dims = *enc.dims();
    let mut d = Detection {
        class: ClassId::from_index(0).expect("class 0"),
        score: 0.0,
        bbox: RotatedBox::new(0.0, 0.0, 1.0, 1.0, 0.0).expect("unit box"),
        predicted_loss: 0.0,
        mixture_weights: vec![0.0; dims.mixture_modes as usize],
    };
    for j in 0..dims.num_detections {
        detection(&hs, j as u64, dims.anchor_classes, &mut d);
        enc.set_detection(j, &d)?;
    }
    embedding(&hs, 3, enc.det_embeddings_mut());
    embedding(&hs, 4, enc.scene_embedding_mut());
    Ok(())
}

fn same(field: &str, got: f32, want: f32) -> Result<(), String> {
    if got.to_bits() == want.to_bits() { Ok(()) } else { Err(format!("{field}: got {got:?}, want {want:?}")) }
}

/// Checks every field of a received scene against what [`meta`] and [`fill`] produce for it
/// (bit for bit); the error names the first field that differs. The sequence number is not
/// checked (the publisher assigns it).
pub fn check(view: &SceneView<'_>, seed: u64, preset: Preset) -> Result<(), String> {
    let h = view.header;
    let (worker, index) = split_scene_id(h.scene_id);
    let m = meta(seed, worker, index);
    let dims = preset.dims(index);
    let ctx = |e: String| format!("scene {} (worker {worker}, index {index}): {e}", h.scene_id);
    let ints = [
        ("worker_id", h.worker_id as u64, worker as u64),
        ("log_id", h.log_id, m.log_id.0),
        ("timestamp_us", h.timestamp_us as u64, m.timestamp_us as u64),
    ];
    for (field, got, want) in ints {
        if got != want {
            return Err(ctx(format!("{field}: got {got}, want {want}")));
        }
    }
    if view.dims != dims {
        return Err(ctx(format!("dims: got {:?}, want {dims:?}", view.dims)));
    }
    if view.model_version != MODEL_VERSION {
        return Err(ctx(format!("model_version {:?}", view.model_version)));
    }
    let (x0, x1, y0, y1) = EXTENT;
    let ext = [(h.extent_x_min, x0), (h.extent_x_max, x1), (h.extent_y_min, y0), (h.extent_y_max, y1)];
    for (got, want) in ext {
        same("extent", got, want as f32).map_err(ctx)?;
    }
    let hs = Hasher::new(seed, h.scene_id);
    for (i, &a) in view.anchors.iter().enumerate() {
        same(&format!("anchors[{i}]"), a, u24(hs.h(1, i as u64))).map_err(ctx)?;
    }
    let mut want = Detection {
        class: ClassId::from_index(0).expect("class 0"),
        score: 0.0,
        bbox: RotatedBox::new(0.0, 0.0, 1.0, 1.0, 0.0).expect("unit box"),
        predicted_loss: 0.0,
        mixture_weights: vec![0.0; dims.mixture_modes as usize],
    };
    for (j, got) in view.detections.iter().enumerate() {
        detection(&hs, j as u64, view.dims.anchor_classes, &mut want);
        if got.det_id() != j as u32 || got.class() != want.class {
            return Err(ctx(format!("detection {j}: id {} class {:?}", got.det_id(), got.class())));
        }
        let (g, w) = (got.bbox(), want.bbox);
        let pairs = [
            ("score", got.score(), want.score),
            ("x", g.x(), w.x()),
            ("y", g.y(), w.y()),
            ("length", g.length(), w.length()),
            ("width", g.width(), w.width()),
            ("heading", g.heading(), w.heading()),
            ("predicted_loss", got.predicted_loss(), want.predicted_loss),
        ];
        for (field, a, b) in pairs {
            same(&format!("detection {j} {field}"), a, b).map_err(ctx)?;
        }
        for (k, (&a, &b)) in got.mixture_weights().iter().zip(&want.mixture_weights).enumerate() {
            same(&format!("detection {j} weight {k}"), a, b).map_err(ctx)?;
        }
    }
    for (stream, name, got) in
        [(3, "det_embeddings", view.det_embeddings), (4, "scene_embedding", view.scene_embedding)]
    {
        for (i, &e) in got.iter().enumerate() {
            same(&format!("{name}[{i}]"), e, u24(hs.h(stream, i as u64)) * 2.0 - 1.0).map_err(ctx)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_message::{OwnedMessage, decode};

    #[test]
    fn a_filled_scene_decodes_and_checks() {
        for index in 0..4 {
            let dims = Preset::Small.dims(index);
            let msg = OwnedMessage::encode(&meta(7, 3, index), dims, |enc| fill(enc, 7, scene_id(3, index)))
                .unwrap();
            let view = decode(&msg.header, msg.payload()).unwrap();
            view.check_anchors().unwrap();
            check(&view, 7, Preset::Small).unwrap();
            assert!(check(&view, 8, Preset::Small).is_err(), "another seed gives other content");
        }
    }

    #[test]
    fn mix_matches_the_reference_splitmix64() {
        // SplitMix64 seeded with 0 yields 0xE220A8397B1DCDAF first (state 0x9E37... then mixed).
        assert_eq!(mix(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(split_scene_id(scene_id(5, 123)), (5, 123));
    }
}
