//! Segments.ai: point-cloud samples, one per requested region, and a release back.
//!
//! Out: `samples.json`, a list of `{name, attributes, metadata, label}` — `attributes` a
//! point-cloud sample (`pcd` {`url`: the scene key, `type` `pcd`}, `name`, `bounds`: the
//! region's rectangle, the one limiting box a sample has), `metadata` the scene, batch and
//! region, `label` the detections touching the region as cuboid pre-annotations
//! (`position` the centre, `dimensions` length × width × a class height, `yaw` the
//! heading, object attribute `track`; an object attribute `action`, one of the action names,
//! comes back as the label's action). Upload each with `add_sample(name, attributes,
//! metadata)` and `add_label(uuid, "ground-truth", label, label_status="PRELABELED")`.
//!
//! Back: a release file (`dataset.samples[]`, each with `metadata` and
//! `labels["ground-truth"]`). A sample's cuboids are actors *through its region*; a sample
//! whose label status is `LABELED`, `REVIEWED` or `VERIFIED` declares its region empty when it has no
//! cuboid; any other status answers nothing.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Value, json};
use tessera_core::{ClassVocabulary, RegionId, RotatedBox};
use tessera_labels::{IngestOptions, Location, Request, Returned};

use crate::attribute::{SceneAnswer, assemble};
use crate::cvat::class_height;
use crate::{Detection, ImportError, OutFile, class_of, cuboid_actor, pretty};

/// The label statuses that mean "annotated".
pub const DONE: [&str; 3] = ["LABELED", "REVIEWED", "VERIFIED"];

fn sample_name(scene_id: u64, r: RegionId) -> String {
    format!("scene-{scene_id}-r{}c{}", r.row, r.col)
}

/// The samples of `request`, pre-labeled with the `detections`.
pub fn export(
    request: &Request,
    detections: &BTreeMap<u64, Vec<Detection>>,
    classes: &ClassVocabulary,
) -> Vec<OutFile> {
    let categories: Vec<Value> =
        classes.ids().map(|c| json!({"id": c.index() + 1, "name": classes.name(c)})).collect();
    let mut samples = Vec::new();
    for scene in &request.scenes {
        let dets = detections.get(&scene.scene_id).map_or(&[][..], |d| &d[..]);
        for q in &scene.regions {
            let b = scene.grid.bounds(q.region).expect("a requested region lies on its grid");
            let mut touched = Vec::new();
            let mut anns = Vec::new();
            for d in dets {
                scene.grid.cells_touched(&d.bbox, &mut touched);
                if !touched.contains(&q.region) {
                    continue;
                }
                let h = class_height(classes.name(d.class));
                anns.push(json!({
                    "id": anns.len() + 1, "category_id": d.class.index() + 1, "type": "cuboid",
                    "position": {"x": d.bbox.x(), "y": d.bbox.y(), "z": h / 2.0},
                    "dimensions": {"x": d.bbox.length(), "y": d.bbox.width(), "z": h},
                    "yaw": d.bbox.heading(), "attributes": {"track": format!("det-{}", d.det_id)},
                }));
            }
            let name = sample_name(scene.scene_id, q.region);
            samples.push(json!({
                "name": name,
                "attributes": {
                    "pcd": {"url": scene.scene_key.clone().unwrap_or_default(), "type": "pcd"},
                    "name": name,
                    "bounds": {"min_x": b.x_min, "max_x": b.x_max, "min_y": b.y_min, "max_y": b.y_max},
                },
                "metadata": {"scene_id": scene.scene_id, "log_id": scene.log_id, "batch_id": request.batch_id,
                             "region_row": q.region.row, "region_col": q.region.col,
                             "scene_key": scene.scene_key.clone().unwrap_or_default()},
                "label": {"format_version": "0.2", "annotations": anns},
            }));
        }
    }
    let doc = json!({"task_type": "pointcloud-cuboid", "categories": categories, "samples": samples});
    let bytes = pretty(&doc);
    vec![OutFile { path: "samples.json".into(), bytes }]
}

/// Reads a Segments.ai release (`text`, from `path`) as the answers to `request`.
pub fn import(
    path: &Path,
    text: &str,
    request: &Request,
    options: &IngestOptions,
) -> Result<Returned, ImportError> {
    let bad = |at: Location, message: String| ImportError::Json { path: path.to_owned(), at, message };
    let doc: Value = serde_json::from_str(text)
        .map_err(|e| bad(Location::Item(0), format!("not a Segments.ai release: {e}")))?;
    let samples = doc["dataset"]["samples"]
        .as_array()
        .ok_or_else(|| bad(Location::Item(0), "dataset.samples is missing".into()))?;
    let categories: BTreeMap<u64, &str> = doc["dataset"]["task_attributes"]["categories"]
        .as_array()
        .map(|c| c.iter().filter_map(|c| Some((c["id"].as_u64()?, c["name"].as_str()?))).collect())
        .unwrap_or_default();
    let mut answers = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        let at = Location::Item(i as u64);
        let m = &s["metadata"];
        let field = |k: &str| {
            m[k].as_u64().ok_or_else(|| bad(at, format!("metadata.{k} is missing or not an integer")))
        };
        let scene_id = field("scene_id")?;
        let region = RegionId { row: field("region_row")? as u16, col: field("region_col")? as u16 };
        let batch_id =
            m["batch_id"].as_str().ok_or_else(|| bad(at, "metadata.batch_id is missing".into()))?;
        let label = &s["labels"]["ground-truth"];
        let submitted = label["label_status"].as_str().is_some_and(|st| DONE.contains(&st));
        let mut actors = Vec::new();
        for a in label["attributes"]["annotations"].as_array().map_or(&[][..], |a| &a[..]) {
            let name = a["category_id"].as_u64().and_then(|c| categories.get(&c)).copied().unwrap_or("");
            let class = class_of(path, at, name, &options.classes)?;
            let num = |v: &Value, what: &str| {
                v.as_f64()
                    .map(|v| v as f32)
                    .ok_or_else(|| bad(at, format!("annotation {}: {what} is not a number", a["id"])))
            };
            let (p, d) = (&a["position"], &a["dimensions"]);
            let bbox = RotatedBox::new(
                num(&p["x"], "position.x")?,
                num(&p["y"], "position.y")?,
                num(&d["x"], "dimensions.x")?,
                num(&d["y"], "dimensions.y")?,
                num(&a["yaw"], "yaw")?,
            );
            let sample = s["name"].as_str().unwrap_or("");
            actors.push(cuboid_actor(path, at, scene_id, a, sample, class, bbox)?);
        }
        answers.push(SceneAnswer {
            at,
            scene_id,
            batch_id: batch_id.to_owned(),
            region: Some(region),
            submitted,
            actors,
        });
    }
    assemble(path, request, answers, options)
}
