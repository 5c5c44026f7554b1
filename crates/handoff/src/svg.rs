//! The task image: a BEV SVG of one scene, drawn by `tessera-report`'s renderer
//! ([`render_svg`]) at the [`ImageFrame`]'s scale with no margin or title, so the image is
//! exactly the scene's extent and Label Studio's percent coordinates are the frame's.
//!
//! What Tessera has of a scene is drawn: the street map when one is given (`tessera export
//! --map`, the `map` table), the region grid, the requested regions shaded and outlined, and
//! the model's detections as rotated boxes. The simulator has no point cloud, so there are no
//! points to draw; the scene key in the task says where the sensor data is.

use tessera_labels::SceneRequest;
use tessera_report::bev::{BevDetection, BevScene, BevStyle, render_svg};
use tessera_store::tables::MapElement;

use crate::Detection;
use crate::frame::ImageFrame;

/// The style that makes the image the frame: `frame.ppm` pixels per metre, nothing around.
pub fn style(frame: &ImageFrame) -> BevStyle {
    BevStyle {
        width_px: frame.width_px(),
        margin_px: 0.0,
        title_px: 0.0,
        heat_map: false,
        detections: true,
        lidar_shading: false,
        score_max: None,
    }
}

/// The SVG document of `scene` with `detections` drawn over its `map` (empty: none).
pub fn scene_svg(
    frame: &ImageFrame,
    scene: &SceneRequest,
    detections: &[Detection],
    map: &[MapElement],
    classes: &tessera_core::ClassVocabulary,
) -> String {
    let bev = BevScene {
        title: String::new(),
        grid: scene.grid,
        region_scores: Vec::new(),
        selected: scene.regions.iter().map(|q| q.region).collect(),
        actors: Vec::new(),
        detections: detections
            .iter()
            .map(|d| BevDetection { class: classes.name(d.class).to_owned(), bbox: d.bbox, score: d.score })
            .collect(),
        sdv: None,
        map: map.to_vec(),
    };
    let mut svg = render_svg(&bev, &style(frame));
    svg.push('\n');
    svg
}

#[cfg(test)]
mod tests {
    use tessera_core::geometry::GridShape;
    use tessera_core::{Extent, Grid, RegionId, RotatedBox};
    use tessera_labels::RequestedRegion;

    use super::*;
    use crate::frame::PIXELS_PER_METRE;

    #[test]
    fn the_image_is_the_frame() {
        let grid = Grid::new(Extent::new(-40.0, 60.0, -20.0, 30.0).unwrap(), GridShape::new(10, 20).unwrap());
        let region = RegionId { row: 2, col: 3 };
        let scene = SceneRequest {
            scene_id: 1,
            log_id: 0,
            scene_key: None,
            grid,
            regions: vec![RequestedRegion { region, index: 43, est_cost: 1.0 }],
        };
        let frame = ImageFrame::of(grid.extent());
        let det = Detection {
            det_id: 0,
            class: tessera_core::ClassVocabulary::DEFAULT.id("vehicle").unwrap(),
            score: 0.9,
            bbox: RotatedBox::new(0.0, 0.0, 4.0, 2.0, 0.0).unwrap(),
        };
        let svg = scene_svg(&frame, &scene, &[det], &[], &tessera_core::ClassVocabulary::DEFAULT);
        // 100 m × 50 m at 8 px/m.
        assert_eq!(PIXELS_PER_METRE, 8.0);
        assert!(svg.contains(r#"width="800" height="400""#), "{}", &svg[..200]);
        // The region (2, 3) (rows count up from y_min): x −25..−20, y −10..−5 → top-left
        // pixel ((−25 + 40)·8, (30 − (−5))·8) = (120, 280), 40 × 40.
        let [u, v] = frame.to_px(-25.0, -5.0);
        assert_eq!([u, v], [120.0, 280.0]);
        assert!(
            svg.contains(r#"class="selected" x="120.00" y="280.00" width="40.00" height="40.00""#),
            "{svg}"
        );
        assert!(svg.contains(r#"class="detection""#));
    }
}
