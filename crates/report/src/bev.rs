//! Bird's-eye views of one scene as SVG: the street map, the region grid, the region scores
//! as a heat map, the selected regions shaded, every ground-truth actor as its rotated box
//! (those the batch returned highlighted), the detections, and the SDV.
//!
//! Hand-written SVG rather than a plotting crate: a BEV is geometry in metres, and each shape
//! maps to one element whose coordinates follow from [`Projection`] in closed form (tested
//! against it). The API is small and stable — [`BevScene`] in, [`render_svg`] out — so other
//! renderers (a labeling tool's task image) can reuse it; [`Projection`] maps scene metres to
//! the image's pixels for whoever needs to place annotations on it.
//!
//! The simulator has no point cloud: it counts each actor's LiDAR returns. A view shows that
//! count in each actor's tooltip (`<title>`) and, when [`BevStyle::lidar_shading`] is on, as
//! the box's fill opacity; it draws no points it does not have.

use std::fmt::Write as _;

use tessera_core::RegionId;
use tessera_core::geometry::{Grid, RotatedBox};
use tessera_store::tables::MapElement;

/// One ground-truth actor in a view.
#[derive(Debug, Clone, PartialEq)]
pub struct BevActor {
    /// Actor identity (shown in the tooltip).
    pub track_id: u64,
    /// Class name (as the labels table names it).
    pub class: String,
    /// Its box.
    pub bbox: RotatedBox,
    /// Whether the batch (the strategy's ledger) returned this actor.
    pub returned: bool,
    /// Simulated LiDAR returns on the actor, when known.
    pub lidar_points: Option<u32>,
}

/// One detection of the model in a view.
#[derive(Debug, Clone, PartialEq)]
pub struct BevDetection {
    /// Class name.
    pub class: String,
    /// Its box.
    pub bbox: RotatedBox,
    /// Detector confidence in `[0, 1]`.
    pub score: f32,
}

/// Everything a view draws, in scene metres.
#[derive(Debug, Clone, PartialEq)]
pub struct BevScene {
    /// Caption drawn above the view (empty: none).
    pub title: String,
    /// The scene's extent and region grid.
    pub grid: Grid,
    /// The score of every region, row-major (`rows × cols` values), or empty for no heat map.
    pub region_scores: Vec<f32>,
    /// The regions to shade as selected.
    pub selected: Vec<RegionId>,
    /// Ground-truth actors (or, with no ground truth, what the batch returned).
    pub actors: Vec<BevActor>,
    /// The model's detections.
    pub detections: Vec<BevDetection>,
    /// The self-driving vehicle's position, if it lies in the view.
    pub sdv: Option<[f64; 2]>,
    /// The street map (the `map` table's elements of the scene), drawn first; empty: none.
    pub map: Vec<MapElement>,
}

/// How a view looks.
#[derive(Debug, Clone, PartialEq)]
pub struct BevStyle {
    /// Width of the drawing area in pixels (the height follows the extent's aspect ratio).
    pub width_px: f64,
    /// Margin around the drawing area in pixels.
    pub margin_px: f64,
    /// Height reserved above the drawing for the title, in pixels.
    pub title_px: f64,
    /// Draw the region scores as a heat map.
    pub heat_map: bool,
    /// Draw the detections.
    pub detections: bool,
    /// Fill each actor's box with an opacity growing with its LiDAR returns.
    pub lidar_shading: bool,
    /// Scores at or above this value get the heat map's darkest colour; `None`: the scene's
    /// largest score.
    pub score_max: Option<f32>,
}

impl Default for BevStyle {
    fn default() -> Self {
        Self {
            width_px: 360.0,
            margin_px: 6.0,
            title_px: 18.0,
            heat_map: true,
            detections: true,
            lidar_shading: true,
            score_max: None,
        }
    }
}

/// Scene metres to image pixels: x to the right, y up (the SVG's y axis points down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    x_min: f64,
    y_max: f64,
    scale: f64,
    left: f64,
    top: f64,
    width: f64,
    height: f64,
}

impl Projection {
    /// The projection `style` gives the extent of `grid`.
    pub fn new(grid: &Grid, style: &BevStyle) -> Self {
        let e = grid.extent().rect();
        let scale = style.width_px / (e.x_max - e.x_min);
        let top = style.margin_px + if style.title_px > 0.0 { style.title_px } else { 0.0 };
        Self {
            x_min: e.x_min,
            y_max: e.y_max,
            scale,
            left: style.margin_px,
            top,
            width: style.width_px,
            height: (e.y_max - e.y_min) * scale,
        }
    }

    /// The pixel position of the scene point `(x, y)`.
    pub fn to_px(&self, x: f64, y: f64) -> [f64; 2] {
        [self.left + (x - self.x_min) * self.scale, self.top + (self.y_max - y) * self.scale]
    }

    /// Pixels per metre.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The whole image's width and height in pixels.
    pub fn image_size(&self) -> [f64; 2] {
        [self.width + 2.0 * self.left, self.top + self.height + self.left]
    }

    /// The drawing area: left, top, width, height in pixels.
    pub fn area(&self) -> [f64; 4] {
        [self.left, self.top, self.width, self.height]
    }
}

/// The colour of a class name: the three classes Tessera ships with get fixed colours, any
/// other name one of a small palette chosen by its bytes (stable across runs).
pub fn class_colour(class: &str) -> &'static str {
    const PALETTE: [&str; 6] = ["#8c564b", "#9467bd", "#17becf", "#bcbd22", "#7f7f7f", "#e377c2"];
    match class {
        "vehicle" => "#1f77b4",
        "pedestrian" => "#d62728",
        "cyclist" => "#2ca02c",
        other => PALETTE[other.bytes().fold(0usize, |h, b| h.wrapping_mul(31).wrapping_add(b as usize)) % 6],
    }
}

/// The heat map's colour for a score `t` in `[0, 1]` (white → orange → dark red).
pub fn heat_colour(t: f64) -> String {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let lerp = |a: f64, b: f64, s: f64| a + (b - a) * s;
    let (r, g, b) = if t < 0.5 {
        let s = t / 0.5;
        (lerp(255.0, 253.0, s), lerp(255.0, 174.0, s), lerp(255.0, 97.0, s))
    } else {
        let s = (t - 0.5) / 0.5;
        (lerp(253.0, 165.0, s), lerp(174.0, 0.0, s), lerp(97.0, 38.0, s))
    };
    format!("#{:02x}{:02x}{:02x}", r.round() as u8, g.round() as u8, b.round() as u8)
}

/// Escapes text for SVG/HTML content and attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// The SVG `points` attribute of a box's four corners (counter-clockwise in the scene, as
/// [`RotatedBox::corners`] lists them), in pixels with two decimals.
pub fn polygon_points(bbox: &RotatedBox, p: &Projection) -> String {
    let pts: Vec<String> = bbox
        .corners()
        .iter()
        .map(|c| {
            let [x, y] = p.to_px(c[0], c[1]);
            format!("{x:.2},{y:.2}")
        })
        .collect();
    pts.join(" ")
}

/// The scene as one standalone SVG document.
pub fn render_svg(scene: &BevScene, style: &BevStyle) -> String {
    let p = Projection::new(&scene.grid, style);
    let [w, h] = p.image_size();
    let [left, top, aw, ah] = p.area();
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" class="bev" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.2} {h:.2}" font-family="sans-serif">"#
    );
    let _ = write!(s, r##"<rect x="0" y="0" width="{w:.2}" height="{h:.2}" fill="#ffffff"/>"##);
    if style.title_px > 0.0 && !scene.title.is_empty() {
        let _ = write!(
            s,
            r##"<text x="{left:.2}" y="{:.2}" font-size="12" fill="#222">{}</text>"##,
            style.margin_px + style.title_px - 5.0,
            escape(&scene.title)
        );
    }
    let _ = write!(
        s,
        r##"<rect x="{left:.2}" y="{top:.2}" width="{aw:.2}" height="{ah:.2}" fill="#fafafa" stroke="#999" stroke-width="1"/>"##
    );
    map_layer(&mut s, &scene.map, &p);
    heat_map(&mut s, scene, style, &p);
    selected(&mut s, scene, &p);
    grid_lines(&mut s, &scene.grid, &p);
    for a in &scene.actors {
        actor(&mut s, a, style, &p);
    }
    if style.detections {
        for d in &scene.detections {
            let _ = write!(
                s,
                r##"<polygon class="detection" points="{}" fill="none" stroke="#ff00ff" stroke-width="1" stroke-dasharray="3,2"><title>detection {} ({:.2})</title></polygon>"##,
                polygon_points(&d.bbox, &p),
                escape(&d.class),
                d.score
            );
        }
    }
    if let Some([x, y]) = scene.sdv
        && scene.grid.extent().contains(x, y)
    {
        let [px, py] = p.to_px(x, y);
        let _ = write!(
            s,
            r##"<polygon class="sdv" points="{:.2},{:.2} {:.2},{:.2} {:.2},{:.2}" fill="#000"><title>SDV</title></polygon>"##,
            px + 7.0,
            py,
            px - 5.0,
            py - 5.0,
            px - 5.0,
            py + 5.0
        );
    }
    s.push_str("</svg>");
    s
}

fn heat_map(s: &mut String, scene: &BevScene, style: &BevStyle, p: &Projection) {
    if !style.heat_map || scene.region_scores.len() != scene.grid.len() {
        return;
    }
    let max = style
        .score_max
        .map(f64::from)
        .unwrap_or_else(|| scene.region_scores.iter().copied().fold(0.0f32, f32::max) as f64);
    if max <= 0.0 || !max.is_finite() {
        return;
    }
    // Over a map the heat map is translucent, so the streets show through.
    let opacity = if scene.map.is_empty() { String::new() } else { r#" fill-opacity="0.6""#.to_owned() };
    for (region, &score) in scene.grid.regions().zip(&scene.region_scores) {
        if score <= 0.0 {
            continue;
        }
        let Ok(b) = scene.grid.bounds(region) else { continue };
        let [x0, y0] = p.to_px(b.x_min, b.y_max);
        let [x1, y1] = p.to_px(b.x_max, b.y_min);
        let _ = write!(
            s,
            r#"<rect class="heat" x="{x0:.2}" y="{y0:.2}" width="{:.2}" height="{:.2}" fill="{}"{opacity}><title>region ({}, {}) score {score:.3}</title></rect>"#,
            x1 - x0,
            y1 - y0,
            heat_colour(score as f64 / max),
            region.row,
            region.col
        );
    }
}

/// How a map element of `kind` is drawn, and in which layer: `(layer, fill, stroke,
/// stroke width px, dash)`. Areas come first, from the widest ground (sidewalks) up to the
/// junction boxes; then lines. Kinds Tessera does not know get a neutral grey.
pub fn map_style(kind: &str, closed: bool) -> (u8, &'static str, &'static str, f64, &'static str) {
    match (kind, closed) {
        ("sidewalk", true) => (0, "#ebe7df", "none", 0.0, ""),
        ("parking_lot", true) => (1, "#e4e0d4", "#cfc9b8", 0.6, ""),
        ("parking_lane", true) => (2, "#dcdcdc", "none", 0.0, ""),
        ("road", true) => (3, "#cfd2d6", "none", 0.0, ""),
        ("junction", true) => (4, "#c6c9ce", "none", 0.0, ""),
        (_, true) => (5, "#e0e0e0", "#b0b0b0", 0.6, ""),
        ("centre_line", false) => (6, "none", "#d9a400", 1.0, ""),
        ("lane_line", false) => (6, "none", "#ffffff", 1.0, "4,3"),
        (_, false) => (7, "none", "#9a9a9a", 0.8, ""),
    }
}

/// The `points` attribute of a map element's vertices, in pixels with two decimals.
pub fn map_points(e: &MapElement, p: &Projection) -> String {
    let pts: Vec<String> = e
        .points
        .iter()
        .map(|v| {
            let [x, y] = p.to_px(v[0] as f64, v[1] as f64);
            format!("{x:.2},{y:.2}")
        })
        .collect();
    pts.join(" ")
}

/// The map, clipped to the drawing area, in [`map_style`]'s layers (elements of one layer in
/// their order).
fn map_layer(s: &mut String, map: &[MapElement], p: &Projection) {
    if map.is_empty() {
        return;
    }
    let [left, top, w, h] = p.area();
    let _ = write!(
        s,
        r#"<clipPath id="map-clip"><rect x="{left:.2}" y="{top:.2}" width="{w:.2}" height="{h:.2}"/></clipPath><g class="map" clip-path="url(#map-clip)">"#
    );
    let mut order: Vec<&MapElement> = map.iter().collect();
    order.sort_by_key(|e| map_style(&e.kind, e.closed).0);
    for e in order {
        let (_, fill, stroke, width, dash) = map_style(&e.kind, e.closed);
        let tag = if e.closed { "polygon" } else { "polyline" };
        let dash = if dash.is_empty() { String::new() } else { format!(r#" stroke-dasharray="{dash}""#) };
        let _ = write!(
            s,
            r#"<{tag} class="map-{}" points="{}" fill="{fill}" stroke="{stroke}" stroke-width="{width}"{dash}><title>{}</title></{tag}>"#,
            escape(&e.kind),
            map_points(e, p),
            escape(&e.kind)
        );
    }
    s.push_str("</g>");
}

fn selected(s: &mut String, scene: &BevScene, p: &Projection) {
    for &region in &scene.selected {
        let Ok(b) = scene.grid.bounds(region) else { continue };
        let [x0, y0] = p.to_px(b.x_min, b.y_max);
        let [x1, y1] = p.to_px(b.x_max, b.y_min);
        let _ = write!(
            s,
            r##"<rect class="selected" x="{x0:.2}" y="{y0:.2}" width="{:.2}" height="{:.2}" fill="#3b6fd4" fill-opacity="0.3" stroke="#1f4fb0" stroke-width="0.8"/>"##,
            x1 - x0,
            y1 - y0
        );
    }
}

fn grid_lines(s: &mut String, grid: &Grid, p: &Projection) {
    let e = grid.extent().rect();
    let shape = grid.shape();
    s.push_str(r##"<g class="grid" stroke="#bbb" stroke-width="0.6">"##);
    for col in 1..shape.cols() {
        let Ok(b) = grid.bounds(RegionId { row: 0, col }) else { continue };
        let [x, y0] = p.to_px(b.x_min, e.y_max);
        let [_, y1] = p.to_px(b.x_min, e.y_min);
        let _ = write!(s, r#"<line x1="{x:.2}" y1="{y0:.2}" x2="{x:.2}" y2="{y1:.2}"/>"#);
    }
    for row in 1..shape.rows() {
        let Ok(b) = grid.bounds(RegionId { row, col: 0 }) else { continue };
        let [x0, y] = p.to_px(e.x_min, b.y_min);
        let [x1, _] = p.to_px(e.x_max, b.y_min);
        let _ = write!(s, r#"<line x1="{x0:.2}" y1="{y:.2}" x2="{x1:.2}" y2="{y:.2}"/>"#);
    }
    s.push_str("</g>");
}

/// Fill opacity of a box with `points` LiDAR returns: log-scaled, 0.15 (none) to 0.85
/// (1,000 or more).
pub fn lidar_opacity(points: Option<u32>) -> f64 {
    match points {
        None => 0.35,
        Some(n) => 0.15 + 0.7 * ((n as f64 + 1.0).log10() / 3.0).min(1.0),
    }
}

fn actor(s: &mut String, a: &BevActor, style: &BevStyle, p: &Projection) {
    let colour = class_colour(&a.class);
    let opacity = if style.lidar_shading { lidar_opacity(a.lidar_points) } else { 0.35 };
    let (class, stroke, width) =
        if a.returned { ("actor returned", "#000", 1.6) } else { ("actor", colour, 0.8) };
    let fill_opacity = if a.returned { opacity } else { opacity * 0.4 };
    let lidar =
        a.lidar_points.map_or_else(|| "LiDAR points unknown".to_owned(), |n| format!("{n} LiDAR points"));
    let _ = write!(
        s,
        r#"<polygon class="{class}" points="{}" fill="{colour}" fill-opacity="{fill_opacity:.2}" stroke="{stroke}" stroke-width="{width}"><title>{} {}{}, {lidar}</title></polygon>"#,
        polygon_points(&a.bbox, p),
        escape(&a.class),
        a.track_id,
        if a.returned { " (returned)" } else { "" },
    );
    // The heading: centre to the middle of the front edge.
    let (sin, cos) = (a.bbox.heading() as f64).sin_cos();
    let (cx, cy) = (a.bbox.x() as f64, a.bbox.y() as f64);
    let half = a.bbox.length() as f64 / 2.0;
    let [x0, y0] = p.to_px(cx, cy);
    let [x1, y1] = p.to_px(cx + half * cos, cy + half * sin);
    let _ = write!(
        s,
        r#"<line class="heading" x1="{x0:.2}" y1="{y0:.2}" x2="{x1:.2}" y2="{y1:.2}" stroke="{stroke}" stroke-width="{width}"/>"#
    );
}

#[cfg(test)]
#[path = "bev_tests.rs"]
mod tests;
