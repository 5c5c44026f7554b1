//! The simulated dense anchor probability map, rendered on demand into a caller's buffer.
//!
//! Layout `[class][row][col]`: row along y from `y_min`, col along x from `x_min`; anchor
//! `(r, c)` is centred at `(x_min + (c + ½)·W/cols, y_min + (r + ½)·H/rows)`, as in
//! [`tessera_core::Grid::anchor_cells`].
//!
//! Rendering is a background pass plus local blobs:
//!
//! 1. **Background**: `background_probability × U(0.3, 1.7)` per anchor, 16 random bits per
//!    anchor from the scene's own stream (four anchors per 64-bit draw).
//! 2. **Blobs** (one per actor, false positive and clutter item, plus a faint confusion blob in
//!    the other vulnerable-road-user class for pedestrians and cyclists): a flat top over the
//!    box (shrunk by 10%), falling off with the distance `d` outside it as
//!    `g = (1 − d²/(3·blur)²)⁴` — a compact, cheap stand-in for a Gaussian of standard
//!    deviation `blur` (0.62 at 1σ, 0.09 at 2σ, 0 beyond 3σ); `p = max(p, peak · g)`. Only
//!    anchors within `3·blur` of the flat top are touched.
//!
//! The peak is the model's confidence: near 1 for near, well-seen actors, near 0.5 (maximum
//! binary entropy) for far, sparse, occluded ones and at false positives and clutter.

use crate::SimClass;
use tessera_core::{Extent, RotatedBox};

use crate::rng::SimRng;

/// Why an anchor map could not be rendered.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AnchorMapError {
    /// The output buffer's length is not `classes · rows · cols`.
    #[error("anchor map buffer holds {got} values, the map needs {expected} (3 classes × rows × cols)")]
    LengthMismatch {
        /// `classes · rows · cols`.
        expected: usize,
        /// The buffer's length.
        got: usize,
    },
}

impl tessera_core::ErrorDomain for AnchorMapError {
    fn domain(&self) -> tessera_core::Domain {
        tessera_core::Domain::Internal
    }
}

/// A local probability bump in one class's map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Blob {
    x: f32,
    y: f32,
    cos: f32,
    sin: f32,
    /// Flat-top half extents along and across the heading.
    core_l: f32,
    core_w: f32,
    blur: f32,
    peak: f32,
    class: u8,
}

impl Blob {
    pub fn new(b: &RotatedBox, class: SimClass, peak: f32, blur: f32) -> Self {
        let (sin, cos) = b.heading().sin_cos();
        Self {
            x: b.x(),
            y: b.y(),
            cos,
            sin,
            core_l: 0.45 * b.length(),
            core_w: 0.45 * b.width(),
            blur: blur.max(0.05),
            peak: peak.clamp(0.0, 1.0),
            class: class.id().code(),
        }
    }
}

/// Everything needed to render a scene's anchor map (kept in the scene; the map is not).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct AnchorPlan {
    pub rows: usize,
    pub cols: usize,
    x_min: f32,
    y_min: f32,
    dx: f32,
    dy: f32,
    background: f32,
    seed: u64,
    blobs: Vec<Blob>,
}

impl AnchorPlan {
    pub fn new(rows: u32, cols: u32, extent: &Extent, background: f64, seed: u64, blobs: Vec<Blob>) -> Self {
        let r = extent.rect();
        Self {
            rows: rows as usize,
            cols: cols as usize,
            x_min: r.x_min as f32,
            y_min: r.y_min as f32,
            dx: (extent.width() / cols as f64) as f32,
            dy: (extent.height() / rows as f64) as f32,
            background: background as f32,
            seed,
            blobs,
        }
    }

    pub fn fill(&self, out: &mut [f32]) -> Result<(), AnchorMapError> {
        let plane = self.rows * self.cols;
        let expected = SimClass::COUNT * plane;
        if out.len() != expected {
            return Err(AnchorMapError::LengthMismatch { expected, got: out.len() });
        }
        let mut rng = SimRng::from_seed(self.seed);
        let scale = self.background * (1.4 / 65536.0);
        let offset = self.background * 0.3;
        for chunk in out.chunks_mut(4) {
            let bits = rng.next_u64();
            for (k, v) in chunk.iter_mut().enumerate() {
                *v = offset + scale * ((bits >> (16 * k)) & 0xffff) as f32;
            }
        }
        for b in &self.blobs {
            let start = b.class as usize * plane;
            self.paint(b, &mut out[start..start + plane]);
        }
        Ok(())
    }

    fn paint(&self, b: &Blob, map: &mut [f32]) {
        if b.peak <= 0.0 {
            return;
        }
        let reach = 3.0 * b.blur;
        let (eu, ev) = (b.core_l + reach, b.core_w + reach);
        let hx = b.cos.abs() * eu + b.sin.abs() * ev;
        let hy = b.sin.abs() * eu + b.cos.abs() * ev;
        let span = |centre: f32, half: f32, min: f32, step: f32, n: usize| -> Option<(usize, usize)> {
            let lo = ((centre - half - min) / step - 0.5).ceil().max(0.0);
            let hi = ((centre + half - min) / step - 0.5).floor().min(n as f32 - 1.0);
            (lo <= hi).then_some((lo as usize, hi as usize))
        };
        let Some((c0, c1)) = span(b.x, hx, self.x_min, self.dx, self.cols) else { return };
        let Some((r0, r1)) = span(b.y, hy, self.y_min, self.dy, self.rows) else { return };
        let inv_limit = 1.0 / (reach * reach);
        for r in r0..=r1 {
            let ry = self.y_min + (r as f32 + 0.5) * self.dy - b.y;
            let row = &mut map[r * self.cols + c0..=r * self.cols + c1];
            let x0 = self.x_min + (c0 as f32 + 0.5) * self.dx - b.x;
            // Branch-free so the compiler can vectorise the row.
            for (k, cell) in row.iter_mut().enumerate() {
                let rx = x0 + k as f32 * self.dx;
                let u = rx * b.cos + ry * b.sin;
                let v = ry * b.cos - rx * b.sin;
                let du = (u.abs() - b.core_l).max(0.0);
                let dv = (v.abs() - b.core_w).max(0.0);
                let t = (1.0 - (du * du + dv * dv) * inv_limit).max(0.0);
                let t2 = t * t;
                *cell = cell.max(b.peak * t2 * t2);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(blobs: Vec<Blob>) -> AnchorPlan {
        AnchorPlan::new(200, 200, &Extent::default(), 0.001, 9, blobs)
    }

    #[test]
    fn background_is_small_and_blobs_are_local() {
        let b = RotatedBox::new(10.25, -20.25, 4.5, 1.9, 0.3).unwrap();
        let p = plan(vec![Blob::new(&b, SimClass::Vehicle, 0.9, 0.4)]);
        let mut out = vec![0.0; 120_000];
        p.fill(&mut out).unwrap();
        assert!(out.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)));
        // Anchor containing the box centre: col (10.25 + 50) / 0.5 = 120, row 59.
        assert!((out[59 * 200 + 120] - 0.9).abs() < 1e-6);
        // The same anchor in the pedestrian map is background.
        assert!(out[40_000 + 59 * 200 + 120] < 0.002);
        // Far from the box: background.
        assert!(out[10 * 200 + 10] < 0.002 && out[10 * 200 + 10] >= 0.0003);
        let touched = out[..40_000].iter().filter(|&&v| v > 0.002).count();
        assert!((20..400).contains(&touched), "{touched}");
    }

    #[test]
    fn wrong_buffer_length_is_an_error() {
        let p = plan(Vec::new());
        let err = p.fill(&mut [0.0; 10]).unwrap_err();
        assert_eq!(err, AnchorMapError::LengthMismatch { expected: 120_000, got: 10 });
    }

    #[test]
    fn blobs_at_the_edge_are_clipped() {
        let b = RotatedBox::new(49.9, 49.9, 12.0, 2.5, 0.7).unwrap();
        let c = RotatedBox::new(-80.0, 0.0, 4.0, 2.0, 0.0).unwrap();
        let p = plan(vec![
            Blob::new(&b, SimClass::Cyclist, 0.5, 2.0),
            Blob::new(&c, SimClass::Vehicle, 0.5, 1.0),
        ]);
        let mut out = vec![0.0; 120_000];
        p.fill(&mut out).unwrap();
        assert!((out[119_999] - 0.5).abs() < 1e-6);
    }
}
