//! CVAT: a Datumaro point-cloud dataset (Datumaro's own JSON layout), and its export back.
//!
//! Out: `annotations/default.json` — `media_type` 6 (point cloud), one item per scene
//! (`id` `scene-<id>`, `point_cloud.path` `scene-<id>.pcd` below `point_clouds/default/`,
//! which the caller fills from the scene key; `attr` holds `scene_id`, `log_id`,
//! `scene_key`, `batch_id` and `regions`, `"row,col"` joined by `;`). Labels: the classes,
//! then [`IGNORE`]. Each detection touching a requested region is a `cuboid_3d`
//! pre-annotation (position `[x, y, h/2]`, rotation `[0, 0, heading]`, scale
//! `[length, width, h]`, attribute `track` = `det-<id>`; an `action` attribute, one of the
//! action names, comes back as the label's action). CVAT has no region of interest,
//! so the area outside the requested regions is covered with `ignore` cuboids: per grid
//! row, one per run of unrequested cells, [`IGNORE_HEIGHT_M`] tall.
//!
//! Back: the same layout as CVAT exports it. Every non-`ignore` cuboid of an item is an
//! actor of its scene (track from its `track` attribute, else synthetic from the item and
//! annotation id). Datumaro carries no "this frame is done" flag, so nothing is declared
//! empty: a region with no cuboid is unanswered unless the caller says unlisted regions are
//! empty (`--unlisted-empty`, once the CVAT job is accepted).

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Value, json};
use tessera_core::{ClassVocabulary, RotatedBox};
use tessera_labels::{IngestOptions, Location, Request, Returned, SceneRequest};

use crate::attribute::{SceneAnswer, assemble};
use crate::label_studio::touches_request;
use crate::{Detection, ImportError, OutFile, class_of, cuboid_actor, pretty};

/// The label of the cuboids that cover what was not requested.
pub const IGNORE: &str = "ignore";

/// Height of the `ignore` cuboids (m).
pub const IGNORE_HEIGHT_M: f64 = 10.0;

/// Datumaro's `MediaType.POINT_CLOUD`.
const POINT_CLOUD: u64 = 6;

/// A nominal height per class for the cuboids (BEV boxes have none).
pub fn class_height(class_name: &str) -> f64 {
    match class_name {
        "pedestrian" => 1.8,
        "cyclist" => 1.7,
        _ => 1.6,
    }
}

fn cuboid(id: usize, label_id: usize, pos: [f64; 3], yaw: f64, scale: [f64; 3], track: &str) -> Value {
    json!({"id": id, "type": "cuboid_3d", "label_id": label_id, "group": 0, "z_order": 0,
           "attributes": {"track": track, "occluded": false},
           "position": pos, "rotation": [0.0, 0.0, yaw], "scale": scale})
}

/// Runs of unrequested cells per grid row, as `(row, first col, last col)`.
pub fn unrequested_runs(scene: &SceneRequest) -> Vec<(u16, u16, u16)> {
    let shape = scene.grid.shape();
    let mut runs = Vec::new();
    for row in 0..shape.rows() {
        let mut start = None;
        for col in 0..=shape.cols() {
            let open = col < shape.cols() && scene.position(tessera_core::RegionId { row, col }).is_none();
            match (open, start) {
                (true, None) => start = Some(col),
                (false, Some(s)) => {
                    runs.push((row, s, col - 1));
                    start = None;
                }
                _ => {}
            }
        }
    }
    runs
}

fn item(request: &Request, scene: &SceneRequest, dets: &[Detection], classes: &ClassVocabulary) -> Value {
    let ignore = classes.len();
    let mut anns = Vec::new();
    for d in dets.iter().filter(|d| touches_request(scene, &d.bbox)) {
        let h = class_height(classes.name(d.class));
        let b = &d.bbox;
        let pos = [b.x() as f64, b.y() as f64, h / 2.0];
        let scale = [b.length() as f64, b.width() as f64, h];
        anns.push(cuboid(
            anns.len(),
            d.class.index(),
            pos,
            b.heading() as f64,
            scale,
            &format!("det-{}", d.det_id),
        ));
    }
    for (row, c0, c1) in unrequested_runs(scene) {
        let a = scene.grid.bounds(tessera_core::RegionId { row, col: c0 }).expect("on the grid");
        let b = scene.grid.bounds(tessera_core::RegionId { row, col: c1 }).expect("on the grid");
        let (w, h) = (b.x_max - a.x_min, a.y_max - a.y_min);
        let pos = [a.x_min + w / 2.0, a.y_min + h / 2.0, IGNORE_HEIGHT_M / 2.0];
        anns.push(cuboid(anns.len(), ignore, pos, 0.0, [w, h, IGNORE_HEIGHT_M], IGNORE));
    }
    let regions: Vec<String> =
        scene.regions.iter().map(|q| format!("{},{}", q.region.row, q.region.col)).collect();
    json!({
        "id": format!("scene-{}", scene.scene_id),
        "annotations": anns,
        "attr": {"scene_id": scene.scene_id, "log_id": scene.log_id,
                 "scene_key": scene.scene_key.clone().unwrap_or_default(),
                 "batch_id": request.batch_id, "regions": regions.join(";")},
        "point_cloud": {"path": format!("scene-{}.pcd", scene.scene_id)},
    })
}

/// The Datumaro dataset of `request`, pre-annotated with the `detections`.
pub fn export(
    request: &Request,
    detections: &BTreeMap<u64, Vec<Detection>>,
    classes: &ClassVocabulary,
) -> Vec<OutFile> {
    let mut labels: Vec<Value> =
        classes.names().map(|c| json!({"name": c, "parent": "", "attributes": ["track"]})).collect();
    labels.push(json!({"name": IGNORE, "parent": "", "attributes": []}));
    let items: Vec<Value> = request
        .scenes
        .iter()
        .map(|s| item(request, s, detections.get(&s.scene_id).map_or(&[][..], |d| &d[..]), classes))
        .collect();
    let doc = json!({
        "dm_format_version": "1.0",
        "media_type": POINT_CLOUD,
        "infos": {"tessera_batch": request.batch_id},
        "categories": {"label": {"labels": labels, "label_groups": [], "attributes": ["occluded"]}},
        "items": items,
    });
    let bytes = pretty(&doc);
    vec![OutFile { path: "annotations/default.json".into(), bytes }]
}

/// Reads a Datumaro export (`text`, from `path`) as the answers to `request`.
pub fn import(
    path: &Path,
    text: &str,
    request: &Request,
    options: &IngestOptions,
) -> Result<Returned, ImportError> {
    let bad = |at: Location, message: String| ImportError::Json { path: path.to_owned(), at, message };
    let doc: Value =
        serde_json::from_str(text).map_err(|e| bad(Location::Item(0), format!("not Datumaro JSON: {e}")))?;
    let labels: Vec<&str> = doc["categories"]["label"]["labels"]
        .as_array()
        .ok_or_else(|| bad(Location::Item(0), "categories.label.labels is missing".into()))?
        .iter()
        .map(|l| l["name"].as_str().unwrap_or(""))
        .collect();
    let items = doc["items"].as_array().ok_or_else(|| bad(Location::Item(0), "items is missing".into()))?;
    let mut answers = Vec::new();
    for (i, it) in items.iter().enumerate() {
        let at = Location::Item(i as u64);
        let attr = &it["attr"];
        let scene_id = attr["scene_id"]
            .as_u64()
            .ok_or_else(|| bad(at, "attr.scene_id is missing or not an integer".into()))?;
        let batch_id = attr["batch_id"].as_str().ok_or_else(|| bad(at, "attr.batch_id is missing".into()))?;
        let mut actors = Vec::new();
        for a in it["annotations"].as_array().map_or(&[][..], |a| &a[..]) {
            if a["type"] != "cuboid_3d" {
                let problem = format!("annotation {} is a {}, not a cuboid_3d", a["id"], a["type"]);
                return Err(ImportError::Unsupported { path: path.to_owned(), at, problem });
            }
            let name = a["label_id"].as_u64().and_then(|l| labels.get(l as usize)).copied().unwrap_or("");
            if name == IGNORE {
                continue;
            }
            let class = class_of(path, at, name, &options.classes)?;
            let num = |v: &Value, k: usize, field: &str| {
                v[k].as_f64()
                    .ok_or_else(|| bad(at, format!("annotation {}: {field}[{k}] is not a number", a["id"])))
            };
            let (p, r, s) = (&a["position"], &a["rotation"], &a["scale"]);
            let f = |v: f64| v as f32;
            let bbox = RotatedBox::new(
                f(num(p, 0, "position")?),
                f(num(p, 1, "position")?),
                f(num(s, 0, "scale")?),
                f(num(s, 1, "scale")?),
                f(num(r, 2, "rotation")?),
            );
            let item = it["id"].as_str().unwrap_or("");
            actors.push(cuboid_actor(path, at, scene_id, a, item, class, bbox)?);
        }
        answers.push(SceneAnswer {
            at,
            scene_id,
            batch_id: batch_id.to_owned(),
            region: None,
            submitted: false,
            actors,
        });
    }
    assemble(path, request, answers, options)
}
