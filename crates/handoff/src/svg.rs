//! The task image: a BEV SVG of one scene at the [`ImageFrame`]'s scale.
//!
//! What the dataset has of a scene is drawn: the region grid, the requested regions
//! outlined (and numbered `row,col`), and the model's detections as rotated boxes, coloured
//! by class. The simulator writes no point cloud or map into the dataset, so there are none
//! to draw; the scene key in the task says where the sensor data is.

use std::fmt::Write as _;

use tessera_core::{ActorClass, Grid};
use tessera_labels::SceneRequest;

use crate::Detection;
use crate::frame::ImageFrame;

fn class_colour(c: ActorClass) -> &'static str {
    match c.index() % 3 {
        0 => "#4e79a7",
        1 => "#e15759",
        _ => "#59a14f",
    }
}

/// The SVG document of `scene` with `detections` drawn.
pub fn scene_svg(frame: &ImageFrame, scene: &SceneRequest, detections: &[Detection]) -> String {
    let (w, h) = (frame.width_px(), frame.height_px());
    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}"><rect width="{w}" height="{h}" fill="#1b1b1f"/>"##
    );
    let grid: &Grid = &scene.grid;
    let shape = grid.shape();
    s.push_str(r##"<g stroke="#3a3a44" stroke-width="1">"##);
    for c in 0..=shape.cols() {
        let x = w * c as f64 / shape.cols() as f64;
        let _ = write!(s, r#"<line x1="{x:.2}" y1="0" x2="{x:.2}" y2="{h}"/>"#);
    }
    for r in 0..=shape.rows() {
        let y = h * r as f64 / shape.rows() as f64;
        let _ = write!(s, r#"<line x1="0" y1="{y:.2}" x2="{w}" y2="{y:.2}"/>"#);
    }
    s.push_str("</g>");
    for q in &scene.regions {
        let b = grid.bounds(q.region).expect("a requested region lies on its grid");
        let [u0, v0] = frame.to_px(b.x_min, b.y_max);
        let [u1, v1] = frame.to_px(b.x_max, b.y_min);
        let _ = write!(
            s,
            r##"<rect x="{u0:.2}" y="{v0:.2}" width="{:.2}" height="{:.2}" fill="#f28e2b" fill-opacity="0.12" stroke="#f28e2b" stroke-width="3"/><text x="{:.2}" y="{:.2}" fill="#f28e2b" font-family="sans-serif" font-size="12">{},{}</text>"##,
            u1 - u0,
            v1 - v0,
            u0 + 3.0,
            v0 + 13.0,
            q.region.row,
            q.region.col
        );
    }
    for d in detections {
        let pts: Vec<String> = d
            .bbox
            .corners()
            .iter()
            .map(|&[x, y]| {
                let [u, v] = frame.to_px(x, y);
                format!("{u:.2},{v:.2}")
            })
            .collect();
        let _ = write!(
            s,
            r#"<polygon points="{}" fill="none" stroke="{}" stroke-width="2"/>"#,
            pts.join(" "),
            class_colour(d.class)
        );
    }
    s.push_str("</svg>\n");
    s
}
