//! The fine greedy against brute force of eq. 8 on small instances.

use tessera_core::Budget;
use tessera_select::{Criterion, Fine, SceneRanking, SelectContext, Strategy};

use crate::common::{Shape, by_scene, exhaustive, instance};

const TINY: Shape = Shape { max_scenes: 3, max_side: 2, max_dets: 5, labeled: true, overheads: true };

/// Greedy score / optimum over `n` instances: (sorted ratios, instances with optimum 0).
fn ratios(m: u32, ranking: SceneRanking, n: u64) -> Vec<f64> {
    let mut out = Vec::new();
    for seed in 0..n {
        let inst = instance(seed, &TINY);
        let fine = Fine { criterion: Criterion::Prediction, m, ranking, fill: true };
        let pool = inst.pool(Some(Criterion::Prediction), false);
        let ctx = SelectContext { budget: Budget::new(inst.budget).unwrap(), cost_model: inst.cm, seed };
        let sel = fine.select(&pool, &ctx).unwrap();
        // Feasible for eq. 8.
        assert!(sel.spend() <= inst.budget);
        for (s, cells, _) in by_scene(&inst, &pool, &sel) {
            let (new, u) = inst.actors(s, &cells);
            assert!(new >= m.min(u), "seed {seed}: infeasible for M = {m}");
        }
        let opt = exhaustive(&inst, Criterion::Prediction, m);
        let got = sel.score();
        assert!(got <= opt + 1e-6, "seed {seed}: greedy {got} beats the optimum {opt}: brute force is wrong");
        if opt > 0.0 {
            out.push(got / opt);
        }
    }
    out.sort_by(f64::total_cmp);
    out
}

/// Prints the distribution; returns (min, p10, mean).
fn report(label: &str, r: &[f64]) -> (f64, f64, f64) {
    let q = |p: f64| r[((r.len() - 1) as f64 * p) as usize];
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    let optimal = r.iter().filter(|&&x| x > 1.0 - 1e-9).count();
    eprintln!(
        "greedy/optimum {label}: n={} min={:.3} p05={:.3} p10={:.3} p25={:.3} median={:.3} mean={:.3} optimal={:.0}%",
        r.len(),
        q(0.0),
        q(0.05),
        q(0.1),
        q(0.25),
        q(0.5),
        mean,
        100.0 * optimal as f64 / r.len() as f64
    );
    (q(0.0), q(0.1), mean)
}

#[test]
fn greedy_is_feasible_and_close_to_the_optimum() {
    // Bounds observed over these 400 seeded instances per setting, with a margin. The greedy
    // is a heuristic for a knapsack-like problem with no constant worst-case guarantee: with
    // M > 0 a scene's chunk is built by value, so it can be dearer than a cheaper M-feasible
    // set and miss the budget entirely (ratio 0: two regions, the high-value one with one
    // actor and the low-value one with two, M = 2, budget for two actors only).
    for (m, ranking, min_bound, p10_bound, mean_bound) in [
        (0, SceneRanking::Score, 0.6, 0.95, 0.97),
        (2, SceneRanking::Score, 0.0, 0.7, 0.92),
        (5, SceneRanking::Score, 0.0, 0.7, 0.92),
        (2, SceneRanking::ChunkValue, 0.0, 0.7, 0.92),
        (5, SceneRanking::ChunkValue, 0.0, 0.7, 0.92),
    ] {
        let r = ratios(m, ranking, 400);
        let (min, p10, mean) = report(&format!("M={m} {ranking:?}"), &r);
        assert!(min >= min_bound, "M={m} {ranking:?}: worst ratio {min} < {min_bound}");
        assert!(p10 >= p10_bound, "M={m} {ranking:?}: p10 {p10} < {p10_bound}");
        assert!(mean >= mean_bound, "M={m} {ranking:?}: mean {mean} < {mean_bound}");
    }
}
