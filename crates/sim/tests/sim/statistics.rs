//! Pool statistics over a few thousand scenes, with stated tolerances.

use tessera_core::Action;
use tessera_core::entropy::{binary_entropy, categorical_entropy};
use tessera_sim::SimClass;
use tessera_sim::{SimLayout, SimScene, Simulator};

use crate::sim;

const SCENES: u64 = 4000;

fn pool(sim: &Simulator, n: u64) -> Vec<SimScene> {
    sim.scenes(0..n).collect()
}

#[test]
fn actor_counts_are_heavy_tailed_around_twenty() {
    let scenes = pool(&sim(11, 1.0), SCENES);
    let counts: Vec<usize> = scenes.iter().map(|s| s.actors.len()).collect();
    let mean = counts.iter().sum::<usize>() as f64 / SCENES as f64;
    // 100,000 scenes ≈ 2 million actors: mean 20 within ±15%.
    assert!((17.0..=23.0).contains(&mean), "mean actors per scene {mean}");
    // Heavy tail at this size: empty-ish roads and crowded lots both occur.
    let tiny = counts.iter().filter(|&&c| c <= 2).count();
    let huge = counts.iter().filter(|&&c| c >= 100).count();
    assert!(tiny >= SCENES as usize / 50, "only {tiny} scenes with <= 2 actors");
    assert!(huge >= 5, "only {huge} scenes with >= 100 actors");
    // Crowded scenes are parking lots or urban blocks, not straight roads.
    let busiest = scenes.iter().max_by_key(|s| s.actors.len()).unwrap();
    assert_ne!(busiest.layout, SimLayout::StraightRoad);
    // The counts helper agrees with the actor list.
    for s in &scenes[..50] {
        assert_eq!(s.counts().total() as usize, s.actors.len());
    }
}

#[test]
fn action_shares_match_the_configuration() {
    let sim = sim(12, 1.0);
    let scenes = pool(&sim, SCENES);
    for class in SimClass::ALL {
        let mut by_action = [0u64; Action::COUNT];
        for s in &scenes {
            for a in s.actors.iter().filter(|a| a.class == *class) {
                by_action[a.action.index()] += 1;
            }
        }
        let n: u64 = by_action.iter().sum();
        let target = sim.config().actions_of(*class);
        for action in Action::ALL {
            let share = by_action[action.index()] as f64 / n as f64;
            let t = target.of(*action);
            // Four binomial standard errors, with a design effect of 10 for the clustering of
            // actors in scenes and logs (n_eff = n / 10).
            let tol = 4.0 * (t * (1.0 - t) / (n as f64 / 10.0)).sqrt();
            assert!(
                (share - t).abs() <= tol,
                "{class} {action}: share {share:.4}, configured {t}, tolerance {tol:.4} (n = {n})"
            );
        }
    }
}

/// Mean categorical entropy of matched vehicle detections' mixture weights,
/// `(moving, stationary)`.
fn prediction_entropy(scenes: &[SimScene]) -> (f64, f64) {
    let (mut moving, mut nm, mut still, mut ns) = (0.0, 0u32, 0.0, 0u32);
    for s in scenes {
        for d in &s.outputs.detections {
            let Some(track) = d.matched_track else { continue };
            let a = s.actors.iter().find(|a| a.track_id == track).expect("matched track exists");
            if a.class != SimClass::Vehicle {
                continue;
            }
            let h = categorical_entropy(&d.mixture_weights).unwrap() as f64;
            if a.action.is_moving() {
                moving += h;
                nm += 1;
            } else {
                still += h;
                ns += 1;
            }
        }
    }
    assert!(nm > 1000 && ns > 1000, "{nm} moving, {ns} stationary");
    (moving / nm as f64, still / ns as f64)
}

#[test]
fn prediction_entropy_follows_behaviour_only_when_informative() {
    let (moving, still) = prediction_entropy(&pool(&sim(13, 1.0), 2000));
    // Measured ≈ 2.4–2.9 over seeds; moving vehicles must be clearly more ambiguous.
    assert!(moving / still >= 2.0, "informative: moving {moving:.3} vs stationary {still:.3}");
    let (moving_u, still_u) = prediction_entropy(&pool(&sim(13, 0.0), 2000));
    let ratio = moving_u / still_u;
    // Uninformative: the gap vanishes (measured ≈ 1.00) ...
    assert!((0.85..=1.15).contains(&ratio), "uninformative ratio {ratio:.3}");
    // ... at the same marginal level (within 35% of the informative pool's mean).
    let level = (moving + still) / 2.0;
    let level_u = (moving_u + still_u) / 2.0;
    assert!((level_u / level - 1.0).abs() < 0.35, "levels {level:.3} vs {level_u:.3}");
}

/// Mean binary entropy of the vehicle-map anchors whose centres lie inside each vehicle's box,
/// for near (< 15 m) and far (> 35 m) vehicles.
fn detection_entropy(sim: &Simulator, n: u64) -> (f64, f64) {
    let c = sim.config();
    let e = c.extent.rect();
    let (rows, cols) = (c.anchor_rows as usize, c.anchor_cols as usize);
    let (dx, dy) = (c.extent.width() / cols as f64, c.extent.height() / rows as f64);
    let mut map = vec![0.0f32; sim.anchor_map_len()];
    let (mut near, mut nn, mut far, mut nf) = (0.0, 0u32, 0.0, 0u32);
    for s in sim.scenes(0..n) {
        s.fill_anchor_map(&mut map).unwrap();
        for a in s.actors.iter().filter(|a| a.class == SimClass::Vehicle) {
            let b = a.bbox;
            let reach = b.length().max(b.width()) as f64;
            let col = |x: f64| (((x - e.x_min) / dx).floor().max(0.0) as usize).min(cols - 1);
            let row = |y: f64| (((y - e.y_min) / dy).floor().max(0.0) as usize).min(rows - 1);
            let (mut h, mut k) = (0.0, 0u32);
            for r in row(b.y() as f64 - reach)..=row(b.y() as f64 + reach) {
                for cc in col(b.x() as f64 - reach)..=col(b.x() as f64 + reach) {
                    let (x, y) = (e.x_min + (cc as f64 + 0.5) * dx, e.y_min + (r as f64 + 0.5) * dy);
                    if b.contains(x, y) {
                        h += binary_entropy(map[r * cols + cc]).unwrap() as f64;
                        k += 1;
                    }
                }
            }
            if k == 0 {
                continue;
            }
            if a.distance_m < 15.0 {
                near += h / k as f64;
                nn += 1;
            } else if a.distance_m > 35.0 {
                far += h / k as f64;
                nf += 1;
            }
        }
    }
    assert!(nn > 100 && nf > 300, "{nn} near, {nf} far vehicles");
    (near / nn as f64, far / nf as f64)
}

#[test]
fn detection_entropy_follows_distance_only_when_informative() {
    let (near, far) = detection_entropy(&sim(14, 1.0), 150);
    // Measured ≈ 3: far vehicles' anchors are clearly more uncertain.
    assert!(far / near >= 2.0, "informative: near {near:.3} far {far:.3}");
    let (near_u, far_u) = detection_entropy(&sim(14, 0.0), 150);
    let ratio = far_u / near_u;
    assert!((0.8..=1.25).contains(&ratio), "uninformative: near {near_u:.3} far {far_u:.3}");
}

#[test]
fn ground_truth_does_not_depend_on_informativeness() {
    let (a, b) = (sim(15, 1.0), sim(15, 0.0));
    for i in [0, 7, 123] {
        assert_eq!(a.scene(i).actors, b.scene(i).actors);
    }
}

#[test]
fn scene_embeddings_cluster_by_layout() {
    let sim = sim(16, 1.0);
    let scenes = pool(&sim, 600);
    let dist = |a: &SimScene, b: &SimScene| {
        let ea = &a.outputs.scene_embedding;
        let eb = &b.outputs.scene_embedding;
        ea.iter().zip(eb).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>().sqrt()
    };
    let (mut same, mut ns, mut diff, mut nd) = (0.0, 0u32, 0.0, 0u32);
    // Pairs from different logs only, so the shared log appearance does not help.
    for (i, a) in scenes.iter().enumerate().step_by(7) {
        for b in scenes.iter().skip(i + 30).step_by(11) {
            if a.log_id == b.log_id {
                continue;
            }
            if a.layout == b.layout {
                same += dist(a, b);
                ns += 1;
            } else {
                diff += dist(a, b);
                nd += 1;
            }
        }
    }
    let (same, diff) = (same / ns as f64, diff / nd as f64);
    assert!(same < 0.8 * diff, "same-layout {same:.3} vs different {diff:.3}");
    assert_eq!(scenes[0].outputs.scene_embedding.len(), 128);
}
