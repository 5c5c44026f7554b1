//! Label Studio: JSON tasks out (one per scene), the JSON export back.
//!
//! Out (`--out DIR`): `tasks.json` (import it into a project), `labeling-config.xml` (the
//! project's labeling interface), `images/scene-<id>.svg` (the task images, also embedded
//! in the tasks as `data:` URIs so the server needs no file storage). Each task's `data`
//! has `image`, `scene_id`, `log_id`, `scene_key`, `batch_id`, `regions` (the requested
//! regions with their bounds in metres), `regions_text` (the same, for the annotator) and
//! `frame` (the image's extent and scale); `predictions` hold the detections touching a
//! requested region as `rectanglelabels` with `rotation` ([`frame`](crate::frame)).
//!
//! Back: the project's JSON export (`exportType=JSON`: a list of tasks with their
//! `annotations`). A task's annotation that is not cancelled is its answer; its
//! `rectanglelabels` results are the actors (class = the label, track = the result `id`,
//! box = the rectangle through the frame of the batch's scene, not the task's copy; action =
//! the per-region `action` choice with the same result id, when given); every
//! requested region none of them touches is declared empty. A task with no such annotation
//! answers nothing (its regions stay unanswered); two are refused.

use std::collections::BTreeMap;
use std::path::Path;

use base64::Engine as _;
use serde_json::{Value, json};
use tessera_core::{Action, ClassVocabulary, RotatedBox};
use tessera_labels::{IngestOptions, Location, Request, Returned, SceneRequest};

use crate::attribute::{Actor, SceneAnswer, assemble, object_id, track_of};
use crate::frame::{ImageFrame, PercentRect};
use crate::svg::scene_svg;
use crate::{Detection, ImportError, OutFile, action_of, class_of, pretty};
use tessera_store::tables::SceneMaps;

/// The control and object names of the labeling config.
const FROM_NAME: &str = "label";
/// The per-region action choice of the labeling config.
const ACTION_NAME: &str = "action";
const TO_NAME: &str = "image";

/// The project's labeling interface: the BEV image, the region list, rotatable rectangles
/// with one label per class.
pub fn labeling_config(classes: &ClassVocabulary) -> String {
    let actions: String =
        Action::ALL.iter().map(|a| format!("    <Choice value=\"{}\"/>\n", a.name())).collect();
    let labels: String = classes.names().map(|c| format!("    <Label value=\"{c}\"/>\n")).collect();
    format!(
        "<View>\n  <Header value=\"Scene $scene_id ($scene_key), batch $batch_id: box every actor with any part inside a shaded region\"/>\n  <Text name=\"regions\" value=\"$regions_text\"/>\n  <Image name=\"{TO_NAME}\" value=\"$image\" zoom=\"true\"/>\n  <RectangleLabels name=\"{FROM_NAME}\" toName=\"{TO_NAME}\" canRotate=\"true\">\n{labels}  </RectangleLabels>\n  <Choices name=\"{ACTION_NAME}\" toName=\"{TO_NAME}\" perRegion=\"true\" choice=\"single\">\n{actions}  </Choices>\n</View>\n"
    )
}

/// One `rectanglelabels` result.
pub fn rectangle(frame: &ImageFrame, id: &str, class_name: &str, b: &RotatedBox) -> Value {
    let r = frame.to_percent(b);
    json!({
        "id": id, "from_name": FROM_NAME, "to_name": TO_NAME, "type": "rectanglelabels",
        "original_width": frame.width_px().round() as u64, "original_height": frame.height_px().round() as u64,
        "image_rotation": 0,
        "value": {"x": r.x, "y": r.y, "width": r.width, "height": r.height, "rotation": r.rotation,
                  "rectanglelabels": [class_name]},
    })
}

fn task(
    request: &Request,
    scene: &SceneRequest,
    dets: &[Detection],
    svg: &str,
    classes: &ClassVocabulary,
) -> Value {
    let frame = ImageFrame::of(scene.grid.extent());
    let regions: Vec<Value> = scene
        .regions
        .iter()
        .map(|q| {
            let b = scene.grid.bounds(q.region).expect("a requested region lies on its grid");
            json!({"row": q.region.row, "col": q.region.col, "x_min": b.x_min, "x_max": b.x_max,
                   "y_min": b.y_min, "y_max": b.y_max, "est_cost": q.est_cost})
        })
        .collect();
    let text: Vec<String> = scene
        .regions
        .iter()
        .map(|q| {
            let b = scene.grid.bounds(q.region).expect("a requested region lies on its grid");
            format!(
                "{},{}: x {:.1}..{:.1} m, y {:.1}..{:.1} m",
                q.region.row, q.region.col, b.x_min, b.x_max, b.y_min, b.y_max
            )
        })
        .collect();
    let e = scene.grid.extent().rect();
    let inside: Vec<&Detection> = dets.iter().filter(|d| touches_request(scene, &d.bbox)).collect();
    let results: Vec<Value> = inside
        .iter()
        .map(|d| {
            let mut r = rectangle(&frame, &format!("det-{}", d.det_id), classes.name(d.class), &d.bbox);
            r["score"] = json!(d.score);
            r
        })
        .collect();
    let mut t = json!({
        "data": {
            "image": format!("data:image/svg+xml;base64,{}", base64::engine::general_purpose::STANDARD.encode(svg)),
            "scene_id": scene.scene_id, "log_id": scene.log_id,
            "scene_key": scene.scene_key.clone().unwrap_or_default(),
            "batch_id": request.batch_id, "regions": regions,
            "regions_text": format!("Requested regions (row,col): {}", text.join("; ")),
            "frame": {"x_min": e.x_min, "x_max": e.x_max, "y_min": e.y_min, "y_max": e.y_max,
                      "pixels_per_metre": frame.ppm, "width_px": frame.width_px(), "height_px": frame.height_px()},
        },
    });
    if !results.is_empty() {
        let mean = inside.iter().map(|d| d.score as f64).sum::<f64>() / inside.len() as f64;
        t["predictions"] =
            json!([{"model_version": request.model_version, "score": mean, "result": results}]);
    }
    t
}

/// Whether `b` touches a requested region of `scene`.
pub(crate) fn touches_request(scene: &SceneRequest, b: &RotatedBox) -> bool {
    let mut touched = Vec::new();
    scene.grid.cells_touched(b, &mut touched);
    touched.iter().any(|r| scene.position(*r).is_some())
}

/// The export of `request`, pre-annotated with each scene's `detections`, its images drawn
/// over each scene's street map when `maps` is given (it must cover every scene:
/// [`SceneMaps::require`]).
pub fn export(
    request: &Request,
    detections: &BTreeMap<u64, Vec<Detection>>,
    maps: Option<&SceneMaps>,
    classes: &ClassVocabulary,
) -> Vec<OutFile> {
    let mut files = Vec::new();
    let mut tasks = Vec::new();
    for scene in &request.scenes {
        let dets = detections.get(&scene.scene_id).map_or(&[][..], |d| &d[..]);
        let map = maps.and_then(|m| m.get(scene.scene_id)).unwrap_or(&[]);
        let svg = scene_svg(&ImageFrame::of(scene.grid.extent()), scene, dets, map, classes);
        tasks.push(task(request, scene, dets, &svg, classes));
        files.push(OutFile { path: format!("images/scene-{}.svg", scene.scene_id), bytes: svg.into_bytes() });
    }
    let json = pretty(&Value::Array(tasks));
    files.push(OutFile { path: "labeling-config.xml".into(), bytes: labeling_config(classes).into_bytes() });
    files.push(OutFile { path: "tasks.json".into(), bytes: json });
    files
}

/// The annotation results for an actor (what an annotator's box, and its action choice, are
/// exported as), for tests and tools that submit answers.
pub fn actor_results(
    scene: &SceneRequest,
    track_id: u64,
    class_name: &str,
    b: &RotatedBox,
    action: Option<Action>,
) -> Vec<Value> {
    let frame = ImageFrame::of(scene.grid.extent());
    let id = object_id(track_id);
    let rect = rectangle(&frame, &id, class_name, b);
    let mut out = vec![rect.clone()];
    if let Some(a) = action {
        let mut value = rect["value"].clone();
        value.as_object_mut().expect("an object").remove("rectanglelabels");
        value["choices"] = json!([a.name()]);
        out.push(json!({"id": id, "from_name": ACTION_NAME, "to_name": TO_NAME, "type": "choices",
                        "original_width": rect["original_width"], "original_height": rect["original_height"],
                        "image_rotation": 0, "value": value}));
    }
    out
}

/// Reads a Label Studio JSON export (`text`, from `path`) as the answers to `request`.
pub fn import(
    path: &Path,
    text: &str,
    request: &Request,
    options: &IngestOptions,
) -> Result<Returned, ImportError> {
    let bad = |at: Location, message: String| ImportError::Json { path: path.to_owned(), at, message };
    let tasks: Vec<Value> = serde_json::from_str(text).map_err(|e| {
        bad(Location::Item(0), format!("not a Label Studio JSON export (a list of tasks): {e}"))
    })?;
    let mut answers = Vec::with_capacity(tasks.len());
    for (i, t) in tasks.iter().enumerate() {
        let at = Location::Item(i as u64);
        let scene_id = t["data"]["scene_id"].as_u64().ok_or_else(|| {
            bad(at, "data.scene_id is missing or not an integer (a task Tessera did not export?)".into())
        })?;
        let batch_id = t["data"]["batch_id"]
            .as_str()
            .ok_or_else(|| bad(at, "data.batch_id is missing or not a string".into()))?;
        let submitted: Vec<&Value> = t["annotations"]
            .as_array()
            .map(|a| a.iter().filter(|a| a["was_cancelled"] != Value::Bool(true)).collect())
            .unwrap_or_default();
        if submitted.len() > 1 {
            return Err(ImportError::SeveralAnswers {
                path: path.to_owned(),
                at,
                scene_id,
                count: submitted.len(),
            });
        }
        let mut actors = Vec::new();
        if let (Some(a), Some(scene)) = (submitted.first(), request.scene(scene_id)) {
            let frame = ImageFrame::of(scene.grid.extent());
            let results = a["result"].as_array().map_or(&[][..], |r| &r[..]);
            // Boxes first, then the per-region action choices (same result id).
            let (boxes, choices): (Vec<&Value>, Vec<&Value>) =
                results.iter().partition(|r| r["type"] != "choices");
            let mut ids = Vec::new();
            for r in boxes {
                ids.push(r["id"].as_str().unwrap_or("").to_owned());
                actors.push(actor(path, at, scene_id, &frame, r, &options.classes)?);
            }
            for c in choices {
                let id = c["id"].as_str().unwrap_or("");
                let pos = ids.iter().position(|i| i == id).filter(|_| c["from_name"] == ACTION_NAME);
                let Some(pos) = pos else {
                    let problem = format!("choices result {id:?} ({}) belongs to no box", c["from_name"]);
                    return Err(ImportError::Unsupported { path: path.to_owned(), at, problem });
                };
                let names = c["value"]["choices"].as_array().map_or(&[][..], |v| &v[..]);
                let [name] = names else {
                    let problem = format!("result {id:?} has {} actions; an actor has one", names.len());
                    return Err(ImportError::Unsupported { path: path.to_owned(), at, problem });
                };
                actors[pos].action = action_of(path, at, name.as_str())?;
            }
        }
        answers.push(SceneAnswer {
            at,
            scene_id,
            batch_id: batch_id.to_owned(),
            region: None,
            submitted: !submitted.is_empty(),
            actors,
        });
    }
    assemble(path, request, answers, options)
}

fn actor(
    path: &Path,
    at: Location,
    scene_id: u64,
    frame: &ImageFrame,
    r: &Value,
    classes: &ClassVocabulary,
) -> Result<Actor, ImportError> {
    let id = r["id"].as_str().unwrap_or("");
    if r["type"] != "rectanglelabels" {
        let problem = format!(
            "result {id:?} is a {}, not a rectanglelabels box (the only shape Tessera reads)",
            r["type"]
        );
        return Err(ImportError::Unsupported { path: path.to_owned(), at, problem });
    }
    let rect: PercentRect = serde_json::from_value(r["value"].clone()).map_err(|e| ImportError::Json {
        path: path.to_owned(),
        at,
        message: format!("result {id:?}: value: {e}"),
    })?;
    let labels = r["value"]["rectanglelabels"].as_array().map_or(&[][..], |l| &l[..]);
    let [label] = labels else {
        let problem = format!("result {id:?} has {} labels; a box has exactly one class", labels.len());
        return Err(ImportError::Unsupported { path: path.to_owned(), at, problem });
    };
    let label = label.as_str().unwrap_or("");
    let class = class_of(path, at, label, classes)?;
    let [x, y, l, w, h] = frame.to_box(&rect).map(|v| v as f32);
    let bbox = RotatedBox::new(x, y, l, w, h).map_err(|e| ImportError::Unsupported {
        path: path.to_owned(),
        at,
        problem: format!("result {id:?}: {e}"),
    })?;
    Ok(Actor { track_id: track_of(scene_id, id), class, bbox, action: None })
}
