use tessera_core::geometry::GridShape;
use tessera_core::{Extent, Grid, RegionId, RotatedBox};

use super::*;

fn grid() -> Grid {
    Grid::new(Extent::new(-40.0, 40.0, -20.0, 20.0).unwrap(), GridShape::new(4, 8).unwrap())
}

fn scene(actors: Vec<BevActor>) -> BevScene {
    BevScene {
        title: "scene <7> & co".into(),
        grid: grid(),
        region_scores: (0..32).map(|i| if i % 3 == 0 { 0.0 } else { i as f32 }).collect(),
        selected: vec![RegionId { row: 1, col: 2 }, RegionId { row: 3, col: 7 }],
        actors,
        detections: vec![BevDetection {
            class: "vehicle".into(),
            bbox: RotatedBox::new(1.0, 1.0, 4.0, 2.0, 0.0).unwrap(),
            score: 0.9,
        }],
        sdv: Some([0.0, 0.0]),
        map: Vec::new(),
    }
}

/// The `points` of every `<polygon class="…">` whose class starts with `class`.
fn polygons(svg: &str, class: &str) -> Vec<Vec<[f64; 2]>> {
    svg.split("<polygon class=\"")
        .skip(1)
        .filter(|p| p.starts_with(class))
        .map(|p| {
            let pts = p.split("points=\"").nth(1).unwrap().split('"').next().unwrap();
            pts.split(' ')
                .map(|xy| {
                    let (x, y) = xy.split_once(',').unwrap();
                    [x.parse().unwrap(), y.parse().unwrap()]
                })
                .collect()
        })
        .collect()
}

#[test]
fn rotated_box_corners_follow_the_closed_form() {
    let (x, y, l, w, theta) = (12.5f64, -7.25f64, 4.6f64, 1.9f64, 0.7f64);
    let bbox = RotatedBox::new(x as f32, y as f32, l as f32, w as f32, theta as f32).unwrap();
    let actor =
        BevActor { track_id: 3, class: "vehicle".into(), bbox, returned: true, lidar_points: Some(40) };
    let style = BevStyle::default();
    let svg = render_svg(&scene(vec![actor]), &style);
    let got = polygons(&svg, "actor");
    assert_eq!(got.len(), 1);
    // Closed form: corners at centre ± (l/2)·u ± (w/2)·v, u = (cos θ, sin θ), v = (−sin θ, cos θ),
    // counter-clockwise from front-left; pixels: x from x_min, y flipped from y_max.
    let (x, y, l, w, theta) =
        (x as f32 as f64, y as f32 as f64, l as f32 as f64, w as f32 as f64, theta as f32 as f64);
    let scale = style.width_px / 80.0;
    let (left, top) = (style.margin_px, style.margin_px + style.title_px);
    let (c, s) = (theta.cos(), theta.sin());
    for (k, (a, b)) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)].into_iter().enumerate() {
        let cx = x + a * l / 2.0 * c - b * w / 2.0 * s;
        let cy = y + a * l / 2.0 * s + b * w / 2.0 * c;
        let want = [left + (cx + 40.0) * scale, top + (20.0 - cy) * scale];
        for i in 0..2 {
            assert!((got[0][k][i] - want[i]).abs() <= 0.006, "corner {k}: {:?} vs {want:?}", got[0][k]);
        }
    }
}

#[test]
fn every_element_is_drawn_once() {
    let actors = vec![
        BevActor {
            track_id: 1,
            class: "pedestrian".into(),
            bbox: RotatedBox::new(-30.0, 10.0, 0.8, 0.8, 1.0).unwrap(),
            returned: false,
            lidar_points: None,
        },
        BevActor {
            track_id: 2,
            class: "cyclist".into(),
            bbox: RotatedBox::new(5.0, -5.0, 1.8, 0.7, -2.0).unwrap(),
            returned: true,
            lidar_points: Some(0),
        },
    ];
    let svg = render_svg(&scene(actors), &BevStyle::default());
    let count = |needle: &str| svg.matches(needle).count();
    // Scores: index i is 0 when i % 3 == 0 (11 of 32), so 21 heat cells.
    assert_eq!(count(r#"class="heat""#), 21);
    assert_eq!(count(r#"class="selected""#), 2);
    assert_eq!(count(r#"class="actor""#), 1);
    assert_eq!(count(r#"class="actor returned""#), 1);
    assert_eq!(count(r#"class="detection""#), 1);
    assert_eq!(count(r#"class="sdv""#), 1);
    // 7 inner vertical and 3 inner horizontal grid lines.
    assert_eq!(
        svg.split(r#"<g class="grid""#)
            .nth(1)
            .unwrap()
            .split("</g>")
            .next()
            .unwrap()
            .matches("<line")
            .count(),
        10
    );
    assert!(svg.contains("scene &lt;7&gt; &amp; co"));
    assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
}

#[test]
fn the_heat_map_scales_to_the_largest_score() {
    assert_eq!(heat_colour(0.0), "#ffffff");
    assert_eq!(heat_colour(1.0), "#a50026");
    assert_eq!(heat_colour(f64::NAN), "#ffffff");
    let svg = render_svg(&scene(vec![]), &BevStyle::default());
    // The largest score (31, region index 31 = row 3, col 7) is the darkest colour.
    assert!(svg.contains(r##"fill="#a50026"><title>region (3, 7) score 31.000"##));
    let off = render_svg(&scene(vec![]), &BevStyle { heat_map: false, ..BevStyle::default() });
    assert!(!off.contains(r#"class="heat""#));
}

#[test]
fn projection_maps_the_extent_corners_to_the_drawing_area() {
    let style = BevStyle { width_px: 200.0, margin_px: 10.0, title_px: 0.0, ..BevStyle::default() };
    let p = Projection::new(&grid(), &style);
    assert_eq!(p.to_px(-40.0, 20.0), [10.0, 10.0]);
    assert_eq!(p.to_px(40.0, -20.0), [210.0, 110.0]);
    assert_eq!(p.image_size(), [220.0, 120.0]);
    assert_eq!(p.scale(), 2.5);
}

fn map_element(kind: &str, closed: bool, points: &[[f32; 2]]) -> MapElement {
    MapElement { kind: kind.into(), closed, points: points.to_vec() }
}

#[test]
fn the_map_is_drawn_under_everything_in_its_layers_at_the_projected_vertices() {
    let mut s = scene(vec![]);
    // Given lines first and the sidewalk last: the view orders them by layer.
    s.map = vec![
        map_element("centre_line", false, &[[-40.0, 0.5], [40.0, 0.5]]),
        map_element("road", true, &[[-40.0, -3.5], [40.0, -3.5], [40.0, 4.5], [-40.0, 4.5]]),
        map_element("sidewalk", true, &[[-40.0, 4.5], [40.0, 4.5], [40.0, 7.7], [-40.0, 7.7]]),
        map_element("hd_map_crossing", true, &[[0.0, 0.0], [2.0, 0.0], [1.0, 1.5]]),
    ];
    let style = BevStyle::default();
    let svg = render_svg(&s, &style);
    let pos = |needle: &str| svg.find(needle).unwrap_or_else(|| panic!("{needle} missing"));
    let (sidewalk, road, other, centre) =
        (pos("map-sidewalk"), pos("map-road"), pos("map-hd_map_crossing"), pos("map-centre_line"));
    assert!(sidewalk < road && road < other && other < centre, "layer order");
    assert!(centre < pos(r#"class="heat""#) && centre < pos(r#"class="selected""#), "under the heat map");
    assert!(svg.contains(r#"<g class="map" clip-path="url(#map-clip)">"#));
    // Closed form: px = left + (x − x_min)·scale, py = top + (y_max − y)·scale.
    let scale = style.width_px / 80.0;
    let (left, top) = (style.margin_px, style.margin_px + style.title_px);
    let px = |x: f64, y: f64| [left + (x + 40.0) * scale, top + (20.0 - y) * scale];
    let road_pts = polygons(&svg, "map-road");
    assert_eq!(road_pts.len(), 1);
    let want = [px(-40.0, -3.5), px(40.0, -3.5), px(40.0, 4.5), px(-40.0, 4.5)];
    for (got, want) in road_pts[0].iter().zip(want) {
        assert!((got[0] - want[0]).abs() < 0.006 && (got[1] - want[1]).abs() < 0.006, "{got:?} vs {want:?}");
    }
    let line = svg.split(r#"<polyline class="map-centre_line" points=""#).nth(1).unwrap();
    let first = line.split(' ').next().unwrap();
    let [x, y] = px(-40.0, 0.5);
    assert_eq!(first, format!("{x:.2},{y:.2}"));
    // Over a map the heat map is translucent; without one it is opaque.
    assert!(svg.contains(r#"fill-opacity="0.6"><title>region"#));
    let plain = render_svg(&scene(vec![]), &style);
    assert!(!plain.contains("class=\"map") && !plain.contains(r#"fill-opacity="0.6"><title>region"#));
}
