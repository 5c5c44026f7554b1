//! Per-detection inputs and targets of the learned predictor.
//!
//! Everything is expressed in the **detection's frame**: origin at the detected box centre,
//! `+x` along the detected heading. The inputs are what a P&P model has at inference time —
//! the simulated tracker's observed past ([`SimScene::observed_past`]), the detected class,
//! score and size, the map around the detection ([`tessera_sim::SimMap`]) and the other
//! detections of the scene. None of them is ground truth. The target (the future of the
//! matched ground-truth actor, in the same frame) exists only for true positives and is used
//! only where the actor is labeled.

use tessera_core::Action;
use tessera_sim::{PAST_STEPS, SimClass, SimDetection, SimMap, SimScene};

use crate::LearnError;

/// Input features per detection.
pub const FEATURES: usize = 2 * PAST_STEPS + 25;

/// One detection of a scene: the model's input, and what evaluation and training need.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Scene.
    pub scene_id: u64,
    /// Detection id within the scene.
    pub det_id: u32,
    /// Ground-truth actor the detection is of (simulator metadata; `None` = false positive).
    pub track_id: Option<u64>,
    /// The actor's true action (for evaluation by high-level action).
    pub action: Option<Action>,
    /// The model's input.
    pub features: [f32; FEATURES],
    /// The actor's true future in the detection's frame, `horizon` points (m).
    pub future: Option<Vec<[f32; 2]>>,
}

/// Rotates/translates ego-frame points into a detection's frame.
#[derive(Debug, Clone, Copy)]
struct Frame {
    x: f32,
    y: f32,
    c: f32,
    s: f32,
    heading: f32,
}

impl Frame {
    fn of(d: &SimDetection) -> Self {
        let h = d.bbox.heading();
        Frame { x: d.bbox.x(), y: d.bbox.y(), c: h.cos(), s: h.sin(), heading: h }
    }
    fn local(&self, p: [f32; 2]) -> [f32; 2] {
        let (dx, dy) = (p[0] - self.x, p[1] - self.y);
        [dx * self.c + dy * self.s, -dx * self.s + dy * self.c]
    }
}

/// One [`Sample`] per detection of `scene`, in detection order.
pub fn scene_samples(scene: &SimScene) -> Result<Vec<Sample>, LearnError> {
    let dets = &scene.outputs.detections;
    dets.iter()
        .map(|d| {
            let f = Frame::of(d);
            let features = features(scene, d, &f);
            if let Some(i) = features.iter().position(|v| !v.is_finite()) {
                return Err(LearnError::NonFiniteFeature {
                    scene_id: scene.scene_id.0,
                    det_id: d.det_id,
                    index: i,
                });
            }
            let actor = scene.actor_of(d);
            Ok(Sample {
                scene_id: scene.scene_id.0,
                det_id: d.det_id,
                track_id: actor.map(|a| a.track_id),
                action: actor.map(|a| a.action),
                features,
                future: actor.map(|a| a.future.iter().map(|&p| f.local(p)).collect()),
            })
        })
        .collect()
}

fn features(scene: &SimScene, d: &SimDetection, f: &Frame) -> [f32; FEATURES] {
    let mut out = [0.0f32; FEATURES];
    let mut i = 0;
    let mut put = |v: f32| {
        out[i] = v;
        i += 1;
    };
    for p in scene.observed_past(d) {
        let [x, y] = f.local(p);
        put(x / 10.0);
        put(y / 10.0);
    }
    for &c in SimClass::ALL {
        put(f32::from(d.class == c));
    }
    put(d.score);
    put(d.bbox.length() / 5.0);
    put(d.bbox.width() / 5.0);
    map_features(&scene.map, f, &mut put);
    // Scene context from every other detection (labeled or not: the input is never masked).
    let mut near = 0u32;
    let mut nearest: Option<([f32; 2], f32)> = None;
    for o in &scene.outputs.detections {
        if o.det_id == d.det_id {
            continue;
        }
        let l = f.local([o.bbox.x(), o.bbox.y()]);
        let r = l[0].hypot(l[1]);
        if r < 15.0 {
            near += 1;
        }
        if nearest.is_none_or(|(_, best)| r < best) {
            nearest = Some((l, r));
        }
    }
    put(near as f32 / 10.0);
    let [nx, ny] = nearest.filter(|&(_, r)| r < 30.0).map_or([0.0, 0.0], |(l, _)| l);
    put(nx / 30.0);
    put(ny / 30.0);
    debug_assert_eq!(i, FEATURES);
    out
}

/// 16 map features: layout one-hot (4), in the lot, nearest junction (flag, local x, y),
/// junction ahead (flag, distance), nearest street (lateral offset, cos/sin of the heading
/// relative to its travel direction, lanes, parking), and the distance to that street.
fn map_features(map: &SimMap, f: &Frame, put: &mut impl FnMut(f32)) {
    for l in tessera_sim::SimLayout::ALL {
        put(f32::from(map.layout == l));
    }
    put(f32::from(map.lot.is_some_and(|a| a.contains(f.x, f.y))));
    let junction = map
        .junctions
        .iter()
        .map(|j| f.local(j.centre()))
        .min_by(|a, b| a[0].hypot(a[1]).total_cmp(&b[0].hypot(b[1])))
        .filter(|l| l[0].hypot(l[1]) < 60.0);
    put(f32::from(junction.is_some()));
    let [jx, jy] = junction.unwrap_or([0.0, 0.0]);
    put(jx / 30.0);
    put(jy / 30.0);
    // A junction ahead: its centre within 40 m along the heading and 8 m across.
    let ahead = map
        .junctions
        .iter()
        .map(|j| f.local(j.centre()))
        .filter(|l| l[0] > 0.0 && l[0] < 40.0 && l[1].abs() < 8.0)
        .map(|l| l[0])
        .min_by(f32::total_cmp);
    put(f32::from(ahead.is_some()));
    put(ahead.unwrap_or(0.0) / 40.0);
    let street = map
        .streets
        .iter()
        .map(|s| {
            let lateral = if s.along_x { f.y - s.offset } else { s.offset - f.x };
            (s, lateral)
        })
        .min_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
    match street {
        Some((s, lateral)) => {
            let base = if s.along_x { 0.0 } else { std::f32::consts::FRAC_PI_2 };
            let rel = f.heading - base;
            put(lateral.clamp(-20.0, 20.0) / 10.0);
            put(rel.cos());
            put(rel.sin());
            put(s.lanes_per_dir as f32 / 3.0);
            put(f32::from(s.parking));
            put(lateral.abs().min(40.0) / 20.0);
        }
        None => (0..6).for_each(|_| put(0.0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sim::{SimConfig, Simulator};

    #[test]
    fn futures_are_in_the_detection_frame_and_features_finite() {
        let sim = Simulator::new(SimConfig::default(), 5).unwrap();
        let mut checked = 0;
        for i in 0..30 {
            let scene = sim.scene(i);
            let samples = scene_samples(&scene).unwrap();
            assert_eq!(samples.len(), scene.outputs.detections.len());
            for (s, d) in samples.iter().zip(&scene.outputs.detections) {
                assert!(s.features.iter().all(|v| v.is_finite()));
                let (Some(fut), Some(a)) = (&s.future, scene.actor_of(d)) else { continue };
                // Rotating back recovers the ego-frame future (an independent inverse).
                let (c, sn) = (d.bbox.heading().cos(), d.bbox.heading().sin());
                for (l, g) in fut.iter().zip(&a.future) {
                    let ex = d.bbox.x() + l[0] * c - l[1] * sn;
                    let ey = d.bbox.y() + l[0] * sn + l[1] * c;
                    assert!((ex - g[0]).abs() < 1e-3 && (ey - g[1]).abs() < 1e-3);
                }
                checked += 1;
            }
        }
        assert!(checked > 100, "{checked}");
    }
}
