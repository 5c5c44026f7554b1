//! The walk that builds chunks only when it may take them against the walk that builds every
//! chunk up front: the same batch, pick for pick, and the same skip count.

use tessera_core::cost::ClassWeights;
use tessera_core::geometry::GridShape;
use tessera_core::{Budget, ClassId, CostModel};

use super::*;
use crate::config::Criterion;
use crate::rng::Rng;
use crate::testing::{DetectionRow, RegionScores, SceneRows, pool};

fn random_pool(seed: u64) -> Pool {
    let mut r = Rng::new(seed, "fine-lazy", 0);
    let (rows, cols) = (1 + r.below(5), 1 + r.below(5));
    let grid = GridShape::new(rows, cols).unwrap();
    let hw = grid.len() as u64;
    let scenes: Vec<SceneRows> = (0..1 + r.below(40))
        .map(|i| SceneRows {
            scene_id: i,
            log_id: i / 4,
            timestamp: i as i64,
            extent: [-10.0, 10.0, -10.0, 10.0],
            // Some scenes score zero everywhere; many regions do.
            regions: (0..hw)
                .map(|_| {
                    let pred = if r.below(3) == 0 { 0.0 } else { r.below(2000) as f32 / 1000.0 };
                    RegionScores { det: 0.0, pred, loss: 0.0 }
                })
                .collect(),
            detections: (0..r.below(12))
                .map(|_| {
                    let c0 = r.below(hw) as u32;
                    let mut cells = vec![c0];
                    if r.below(2) == 0 && c0 + 1 < hw as u32 {
                        cells.push(c0 + 1);
                    }
                    if r.below(8) == 0 {
                        cells.clear(); // outside the grid
                    }
                    DetectionRow { class: ClassId::from_index(r.below(3) as usize).unwrap(), cells }
                })
                .collect(),
            embedding: Vec::new(),
        })
        .collect();
    let mut p = pool("m", grid, &scenes, Some(Criterion::Prediction), false);
    // Earlier batches: some scenes opened, a few regions labeled.
    for s in 0..scenes.len() {
        if r.below(4) == 0 {
            for _ in 0..1 + r.below(3) {
                p.mark_labeled(s, r.below(hw) as usize);
            }
        }
    }
    p
}

#[test]
fn building_chunks_only_in_the_walk_changes_nothing() {
    let weights =
        ClassWeights::from_pairs(&[("vehicle", 1.0), ("pedestrian", 0.5), ("cyclist", 2.0)]).unwrap();
    let models = [
        CostModel::PAPER,
        CostModel { class_weights: weights, per_region: 0.25, per_scene: 1.5, ..CostModel::PAPER },
        CostModel { per_actor: 0.1, per_scene: 0.3, min_cost: 0.5, ..CostModel::PAPER },
    ];
    let mut skips = 0;
    for seed in 0..300 {
        let p = random_pool(seed);
        let scores = require_scores(&p, "fine", Criterion::Prediction).unwrap();
        let mut r = Rng::new(seed, "fine-lazy-budget", 0);
        for cost_model in models {
            let budget = Budget::new(0.5 + r.below(400) as f64 / 10.0).unwrap();
            let ctx = SelectContext { budget, cost_model, seed };
            for m in [1, 3, 5] {
                for fill in [false, true] {
                    let f = Fine { criterion: Criterion::Prediction, m, ranking: SceneRanking::Score, fill };
                    let (lazy, eager) = (f.walk(&p, &ctx, scores, true), f.walk(&p, &ctx, scores, false));
                    assert_eq!(lazy.picks, eager.picks, "seed {seed}, m {m}, fill {fill}, {cost_model:?}");
                    assert_eq!(lazy.skipped, eager.skipped, "seed {seed}, m {m}, fill {fill}");
                    skips += eager.skipped;
                }
            }
        }
    }
    assert!(skips > 100, "the budgets make the walk skip chunks: {skips}");
}
