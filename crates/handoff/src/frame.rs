//! The BEV image frame and the one transform between metres and Label Studio's percent.
//!
//! A scene's image covers its extent at [`PIXELS_PER_METRE`], north up: pixel
//! `u = (x − x_min)·ppm` to the right, `v = (y_max − y)·ppm` down. Label Studio stores a
//! rotated rectangle as the **top-left corner of the unrotated rectangle** `(x, y)`, its
//! `width` and `height`, all in percent of the image's width (`x`, `width`) and height
//! (`y`, `height`), and a `rotation` in degrees, clockwise on screen, about that corner
//! (values in `[0, 360)`). A Tessera box's length lies along its heading (radians, CCW from
//! +x in the world, whose y points up), so on screen the length axis is rotated clockwise by
//! `−heading`: the rectangle's `width` is the box length and its `height` the box width.
//! Both directions go through f64 and are each other's inverse up to rounding; the heading
//! comes back in `(−π, π]`.

use tessera_core::{Extent, RotatedBox};

/// Image scale of the exported BEV images (pixels per metre).
pub const PIXELS_PER_METRE: f64 = 8.0;

/// A scene's BEV image: which metres each pixel shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageFrame {
    /// The scene's extent (the image covers exactly it).
    pub extent: Extent,
    /// Pixels per metre.
    pub ppm: f64,
}

/// A Label Studio rotated rectangle (`rectanglelabels` value without the labels).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PercentRect {
    /// Top-left corner of the unrotated rectangle, percent of the image width.
    pub x: f64,
    /// Top-left corner of the unrotated rectangle, percent of the image height.
    pub y: f64,
    /// Width (the box length), percent of the image width.
    pub width: f64,
    /// Height (the box width), percent of the image height.
    pub height: f64,
    /// Degrees, clockwise on screen about `(x, y)`, in `[0, 360)`.
    pub rotation: f64,
}

impl ImageFrame {
    /// The frame of a scene at [`PIXELS_PER_METRE`].
    pub fn of(extent: Extent) -> Self {
        Self { extent, ppm: PIXELS_PER_METRE }
    }

    /// Image width in pixels.
    pub fn width_px(&self) -> f64 {
        self.extent.width() * self.ppm
    }

    /// Image height in pixels.
    pub fn height_px(&self) -> f64 {
        self.extent.height() * self.ppm
    }

    /// The pixel of a world point.
    pub fn to_px(&self, x: f64, y: f64) -> [f64; 2] {
        let r = self.extent.rect();
        [(x - r.x_min) * self.ppm, (r.y_max - y) * self.ppm]
    }

    /// The world point of a pixel.
    pub fn to_world(&self, u: f64, v: f64) -> [f64; 2] {
        let r = self.extent.rect();
        [r.x_min + u / self.ppm, r.y_max - v / self.ppm]
    }

    /// The Label Studio rectangle of a box.
    pub fn to_percent(&self, b: &RotatedBox) -> PercentRect {
        let (w, h) = (self.width_px(), self.height_px());
        let phi = -(b.heading() as f64); // clockwise on screen
        let (s, c) = phi.sin_cos();
        let (len, wid) = (b.length() as f64 * self.ppm, b.width() as f64 * self.ppm);
        let [cu, cv] = self.to_px(b.x() as f64, b.y() as f64);
        // centre = corner + len/2·e1 + wid/2·e2 with e1 = (c, s), e2 = (−s, c) on screen.
        let (u0, v0) = (cu - len / 2.0 * c + wid / 2.0 * s, cv - len / 2.0 * s - wid / 2.0 * c);
        PercentRect {
            x: u0 / w * 100.0,
            y: v0 / h * 100.0,
            width: len / w * 100.0,
            height: wid / h * 100.0,
            rotation: phi.to_degrees().rem_euclid(360.0),
        }
    }

    /// The box `[x, y, length, width, heading]` of a Label Studio rectangle, unvalidated
    /// (the caller builds a [`RotatedBox`], which refuses non-finite or non-positive fields).
    pub fn to_box(&self, r: &PercentRect) -> [f64; 5] {
        let (w, h) = (self.width_px(), self.height_px());
        let (u0, v0) = (r.x / 100.0 * w, r.y / 100.0 * h);
        let (len, wid) = (r.width / 100.0 * w, r.height / 100.0 * h);
        let phi = r.rotation.to_radians();
        let (s, c) = phi.sin_cos();
        let (cu, cv) = (u0 + len / 2.0 * c - wid / 2.0 * s, v0 + len / 2.0 * s + wid / 2.0 * c);
        let [x, y] = self.to_world(cu, cv);
        let mut heading = -phi;
        // (−π, π]
        heading = (heading + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        if heading <= -std::f64::consts::PI {
            heading += std::f64::consts::TAU;
        }
        [x, y, len / self.ppm, wid / self.ppm, heading]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> ImageFrame {
        ImageFrame::of(Extent::new(-40.0, 60.0, -20.0, 30.0).unwrap())
    }

    #[test]
    fn an_axis_aligned_box_has_its_corner_top_left() {
        // A 4 m × 2 m box at (0, 0) heading +x: x from −2 to 2, y from −1 to 1. Top-left on
        // screen is (x −2, y 1) = pixel ((−2+40)·8, (30−1)·8) = (304, 232) of 800 × 400.
        let r = frame().to_percent(&RotatedBox::new(0.0, 0.0, 4.0, 2.0, 0.0).unwrap());
        assert!((r.x - 304.0 / 800.0 * 100.0).abs() < 1e-9, "{r:?}");
        assert!((r.y - 232.0 / 400.0 * 100.0).abs() < 1e-9, "{r:?}");
        assert!((r.width - 32.0 / 800.0 * 100.0).abs() < 1e-9);
        assert!((r.height - 16.0 / 400.0 * 100.0).abs() < 1e-9);
        assert_eq!(r.rotation, 0.0);
    }

    #[test]
    fn a_box_heading_north_is_rotated_270_degrees_clockwise() {
        // Heading +y (π/2) points up on screen: clockwise rotation −90° = 270°. The length
        // runs up from the unrotated corner, which is then the box's bottom-left on screen:
        // world (x −1, y −2) for a 4 × 2 box at the origin.
        let f = frame();
        let r = f.to_percent(&RotatedBox::new(0.0, 0.0, 4.0, 2.0, std::f32::consts::FRAC_PI_2).unwrap());
        // (π/2 in f32 is 4.4e-8 rad off.)
        assert!((r.rotation - 270.0).abs() < 1e-5, "{r:?}");
        let [u, v] = f.to_px(-1.0, -2.0);
        assert!((r.x / 100.0 * f.width_px() - u).abs() < 1e-5, "{r:?}");
        assert!((r.y / 100.0 * f.height_px() - v).abs() < 1e-5, "{r:?}");
    }

    #[test]
    fn percent_and_metres_round_trip() {
        let f = frame();
        for (i, h) in [-3.1f32, -1.0, 0.0, 0.3, 1.57, 2.9, 3.12].into_iter().enumerate() {
            let b = RotatedBox::new(-30.0 + 9.5 * i as f32, 12.25 - 3.0 * i as f32, 4.5, 1.9, h).unwrap();
            let back = f.to_box(&f.to_percent(&b));
            let want = [b.x(), b.y(), b.length(), b.width(), b.heading()].map(|v| v as f64);
            for (k, (a, w)) in back.iter().zip(want).enumerate() {
                assert!((a - w).abs() < 1e-6, "heading {h}: field {k}: {a} vs {w}");
                assert_eq!(*a as f32, w as f32, "heading {h}: field {k} differs in f32");
            }
        }
    }
}
