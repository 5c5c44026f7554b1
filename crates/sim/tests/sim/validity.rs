//! Every simulated value is valid: boxes, probabilities, mixtures, ids, trajectories.

use proptest::prelude::*;
use std::collections::HashSet;
use tessera_core::entropy::check_mixture;
use tessera_core::{Action, Extent, RotatedBox};
use tessera_sim::{SimConfig, SimScene, Simulator, TRACK_IDS_PER_SCENE};

use crate::sim;

fn check_scene(sim: &Simulator, s: &SimScene, map: &mut Vec<f32>) {
    let c = sim.config();
    let steps = c.horizon_steps();
    let mut tracks = HashSet::new();
    for (i, a) in s.actors.iter().enumerate() {
        let b = a.bbox;
        RotatedBox::new(b.x(), b.y(), b.length(), b.width(), b.heading()).expect("valid box");
        assert!(c.extent.contains(b.x() as f64, b.y() as f64), "actor centre outside the extent");
        assert_eq!(a.track_id, s.scene_id.0 * TRACK_IDS_PER_SCENE + i as u64);
        assert!(tracks.insert(a.track_id));
        assert!((a.distance_m - b.x().hypot(b.y())).abs() < 1e-3);
        assert!((0.0..=0.97).contains(&a.occlusion));
        let d = a.difficulty;
        assert!((0.0..=1.0).contains(&d.detection_confidence) && (0.0..=1.0).contains(&d.ambiguity));
        assert_eq!(a.future.len(), steps);
        assert!(a.future.iter().flatten().all(|v| v.is_finite()));
        let step = c.horizon_step_s as f32;
        if a.action == Action::Stationary {
            assert_eq!(a.speed_mps, 0.0);
            assert!(a.future.iter().all(|p| *p == [b.x(), b.y()]));
        } else {
            assert!(a.speed_mps > 0.0);
            // Constant speed along the path: the last segment is straight (turns are complete).
            let [p, q] = [a.future[steps - 2], a.future[steps - 1]];
            let len = (q[0] - p[0]).hypot(q[1] - p[1]);
            assert!((len - a.speed_mps * step).abs() < 1e-3 * (1.0 + a.speed_mps));
            let turned = (q[1] - p[1]).atan2(q[0] - p[0]) - b.heading();
            let turned = turned.sin().atan2(turned.cos());
            let expected = match a.action {
                Action::Straight => 0.0f32,
                Action::Left => std::f32::consts::FRAC_PI_2,
                Action::Right => -std::f32::consts::FRAC_PI_2,
                _ => std::f32::consts::PI,
            };
            let d = turned - expected;
            assert!(d.sin().abs() < 1e-2 && d.cos() > 0.0, "{} turned {turned}", a.action);
        }
    }
    let dets = &s.outputs.detections;
    for (i, det) in dets.iter().enumerate() {
        assert_eq!(det.det_id, i as u32);
        assert!(det.score > 0.0 && det.score <= 1.0 && det.score.is_finite());
        if i > 0 {
            assert!(dets[i - 1].score >= det.score, "sorted by score");
        }
        let b = det.bbox;
        RotatedBox::new(b.x(), b.y(), b.length(), b.width(), b.heading()).expect("valid box");
        check_mixture(&det.mixture_weights).expect("valid mixture");
        assert_eq!(det.mixture_weights.len(), c.mixture_modes as usize);
        let sum: f64 = det.mixture_weights.iter().map(|&w| w as f64).sum();
        assert!((sum - 1.0).abs() <= 1e-6, "mixture sums to {sum}");
        assert!(det.predicted_loss.is_finite() && det.predicted_loss >= 0.0);
        assert_eq!(det.embedding.len(), c.detection_embedding_dim as usize);
        assert!(det.embedding.iter().all(|v| v.is_finite()));
        if let Some(t) = det.matched_track {
            assert!(tracks.contains(&t));
        }
    }
    let matched: HashSet<u64> = dets.iter().filter_map(|d| d.matched_track).collect();
    assert_eq!(
        matched.len(),
        dets.iter().filter(|d| d.matched_track.is_some()).count(),
        "one detection per actor"
    );
    assert_eq!(s.outputs.scene_embedding.len(), c.scene_embedding_dim as usize);
    assert!(s.outputs.scene_embedding.iter().all(|v| v.is_finite()));
    map.resize(s.anchor_map_len(), -1.0);
    s.fill_anchor_map(map).unwrap();
    assert!(map.iter().all(|p| p.is_finite() && (0.0..=1.0).contains(p)));
}

#[test]
fn default_scenes_are_valid() {
    for iota in [1.0, 0.0] {
        let sim = sim(31, iota);
        let mut map = Vec::new();
        for s in sim.scenes(0..120) {
            check_scene(&sim, &s, &mut map);
        }
    }
}

#[test]
fn busy_scenes_are_valid_and_reach_the_standard_size() {
    let sim = sim(32, 1.0);
    let busiest = sim.scenes(0..3000).max_by_key(|s| s.outputs.detections.len()).unwrap();
    assert!(
        busiest.outputs.detections.len() >= 100,
        "busiest scene has {} detections",
        busiest.outputs.detections.len()
    );
    check_scene(&sim, &busiest, &mut Vec::new());
}

#[test]
fn lidar_points_fall_with_distance_and_misses_are_far_or_occluded() {
    let sim = sim(33, 1.0);
    let (mut near, mut far) = (Vec::new(), Vec::new());
    let (mut missed_far, mut missed) = (0u32, 0u32);
    for s in sim.scenes(0..400) {
        let detected: HashSet<u64> = s.outputs.detections.iter().filter_map(|d| d.matched_track).collect();
        for a in &s.actors {
            if a.distance_m < 15.0 {
                near.push(a.lidar_points);
            } else if a.distance_m > 35.0 {
                far.push(a.lidar_points);
            }
            if !detected.contains(&a.track_id) {
                missed += 1;
                missed_far += u32::from(a.distance_m > 30.0 || a.occlusion > 0.5);
            }
        }
    }
    near.sort_unstable();
    far.sort_unstable();
    assert!(
        near[near.len() / 2] > 10 * far[far.len() / 2],
        "median points near {} far {}",
        near[near.len() / 2],
        far[far.len() / 2]
    );
    assert!(
        missed > 0 && missed_far as f64 / missed as f64 > 0.8,
        "{missed_far} of {missed} misses far or occluded"
    );
}

#[test]
fn the_anchor_buffer_length_is_checked() {
    let s = sim(34, 1.0).scene(0);
    let err = s.fill_anchor_map(&mut [0.0; 7]).unwrap_err();
    assert!(err.to_string().contains("120000"), "{err}");
    assert_eq!(s.anchor_dims(), (3, 200, 200));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    #[test]
    fn odd_configurations_still_give_valid_scenes(
        seed in any::<u64>(),
        index in 0u64..1_000_000_000,
        half in 10.0f64..80.0,
        rows in 1u32..90,
        cols in 1u32..90,
        modes in 1u32..9,
        iota in 0.0f64..=1.0,
        emb in 0u32..5,
    ) {
        let config = SimConfig {
            extent: Extent::new(-half, 1.5 * half, -0.7 * half, half).unwrap(),
            anchor_rows: rows,
            anchor_cols: cols,
            mixture_modes: modes,
            informativeness: iota,
            detection_embedding_dim: emb,
            scene_embedding_dim: 1 + emb,
            ..SimConfig::default()
        };
        let sim = Simulator::new(config, seed).unwrap();
        check_scene(&sim, &sim.scene(index), &mut Vec::new());
    }
}
