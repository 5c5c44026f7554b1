//! Strategy-specific behaviour: 1×1 equivalence, random budgets and densities, Core-Set
//! against a naive reference, straddling and returned actors.

use tessera_core::geometry::GridShape;
use tessera_core::rng::Rng;
use tessera_core::{Budget, ClassId, CostModel, Extent, RegionId};
use tessera_select::sq_dist;
use tessera_select::testing::labeled;
use tessera_select::{
    Coarse, CoreSet, Criterion, Fine, Ledger, PoolBuilder, RandomRegions, RandomScenes, SceneRanking,
    SceneSpec, SelectContext, Strategy,
};

use crate::common::{Instance, SMALL, Shape, by_scene, instance};

fn ctx(inst: &Instance, seed: u64) -> SelectContext {
    SelectContext { budget: Budget::new(inst.budget).unwrap(), cost_model: inst.cm, seed }
}

#[test]
fn one_by_one_grid_makes_fine_equal_coarse() {
    let shape = Shape { max_scenes: 12, max_side: 1, max_dets: 8, labeled: true, overheads: true };
    for seed in 0..300 {
        let inst = instance(seed, &shape);
        let pool = inst.pool(Some(Criterion::Prediction), false);
        let c = ctx(&inst, seed);
        let coarse = Coarse { criterion: Criterion::Prediction }.select(&pool, &c).unwrap();
        for (m, ranking) in
            [(0, SceneRanking::Score), (5, SceneRanking::ChunkValue), (1, SceneRanking::ChunkValue)]
        {
            let fine =
                Fine { criterion: Criterion::Prediction, m, ranking, fill: true }.select(&pool, &c).unwrap();
            assert_eq!(fine.picks, coarse.picks, "seed {seed}, M = {m}, {ranking:?}");
        }
    }
}

fn unselected_eligible(inst: &Instance, chosen: &[usize]) -> Vec<usize> {
    let hw = inst.grid.len() as u32;
    (0..inst.scenes.len()).filter(|s| !chosen.contains(s) && (0..hw).any(|c| !inst.labeled(*s, c))).collect()
}

#[test]
fn random_scenes_spend_the_budget_to_within_one_scene() {
    for seed in 0..300 {
        let inst = instance(seed, &SMALL);
        let pool = inst.pool(None, false);
        let sel = RandomScenes.select(&pool, &ctx(&inst, seed)).unwrap();
        let groups = by_scene(&inst, &pool, &sel);
        let hw = inst.grid.len() as u32;
        for (s, cells, _) in &groups {
            let free = (0..hw).filter(|&c| !inst.labeled(*s, c)).count();
            assert_eq!(cells.len(), free, "whole scenes");
        }
        let left = inst.budget - sel.spend();
        let chosen: Vec<usize> = groups.iter().map(|g| g.0).collect();
        for s in unselected_eligible(&inst, &chosen) {
            let all: Vec<u32> = (0..hw).collect();
            assert!(
                inst.set_cost(s, &all) > left,
                "seed {seed}: scene {s} fits the {left} left but was not taken"
            );
        }
    }
}

#[test]
fn random_regions_have_the_density_and_spend_the_budget() {
    for density in [0.25, 0.5, 1.0 / 6.0] {
        for seed in 0..200 {
            let inst = instance(seed, &Shape { max_side: 4, ..SMALL });
            let pool = inst.pool(None, false);
            let c = ctx(&inst, seed);
            let sel = RandomRegions { density }.select(&pool, &c).unwrap();
            let hw = inst.grid.len() as u32;
            let groups = by_scene(&inst, &pool, &sel);
            let k_of = |s: usize| {
                let u = (0..hw).filter(|&c| !inst.labeled(s, c)).count();
                ((density * u as f64).round() as usize).clamp(1, u)
            };
            for (s, cells, _) in &groups {
                assert_eq!(cells.len(), k_of(*s), "seed {seed}: density {density}");
            }
            // Every scene left out had a sample (reproduced from the documented stream) that
            // did not fit what was left.
            let left = inst.budget - sel.spend();
            let chosen: Vec<usize> = groups.iter().map(|g| g.0).collect();
            for s in unselected_eligible(&inst, &chosen) {
                let mut cells: Vec<u32> = (0..hw).filter(|&c| !inst.labeled(s, c)).collect();
                let k = k_of(s);
                Rng::new(seed, "random-regions", inst.scenes[s].scene_id).partial_shuffle(&mut cells, k);
                cells.truncate(k);
                assert!(inst.set_cost(s, &cells) > left, "seed {seed}: a sample of scene {s} fits");
            }
        }
    }
}

#[test]
fn random_regions_at_density_one_are_random_scenes() {
    for seed in 0..100 {
        let inst = instance(seed, &SMALL);
        let pool = inst.pool(None, false);
        let c = ctx(&inst, seed);
        let a = RandomRegions { density: 1.0 }.select(&pool, &c).unwrap();
        let b = RandomScenes.select(&pool, &c).unwrap();
        assert_eq!(a, b);
    }
}

/// Naive k-center: every step recomputes each candidate's nearest-centre distance from
/// scratch over all centres.
fn naive_coreset(inst: &Instance, pool: &tessera_select::Pool, seed: u64) -> Vec<u64> {
    let emb = pool.embeddings().unwrap();
    let n = pool.len();
    let hw = inst.grid.len() as u32;
    let opened: Vec<bool> = (0..n).map(|s| pool.is_opened(s)).collect();
    let mut centres: Vec<usize> = (0..n).filter(|&s| opened[s]).collect();
    let cand: Vec<usize> = (0..n).filter(|&s| !opened[s]).collect();
    let cost = |s: usize| {
        let id = pool.scenes().id[s];
        let i = inst.input_index(id);
        inst.set_cost(i, &(0..hw).collect::<Vec<_>>())
    };
    let mut active: Vec<bool> = vec![true; cand.len()];
    let mut left = inst.budget;
    let mut picked = Vec::new();
    if centres.is_empty() && !cand.is_empty() {
        let i = Rng::new(seed, "coreset", 0).below(cand.len() as u64) as usize;
        if cost(cand[i]) <= left {
            left -= cost(cand[i]);
            picked.push(pool.scenes().id[cand[i]]);
        }
        active[i] = false;
        centres.push(cand[i]);
    }
    loop {
        let mut best: Option<(f32, usize)> = None;
        for i in 0..cand.len() {
            if !active[i] || cost(cand[i]) > left + 1e-9 {
                active[i] = false;
                continue;
            }
            let d =
                centres.iter().map(|&c| sq_dist(emb.of(cand[i]), emb.of(c))).fold(f32::INFINITY, f32::min);
            if best.is_none_or(|(bd, _)| d > bd) {
                best = Some((d, i));
            }
        }
        let Some((_, i)) = best else { break };
        active[i] = false;
        left -= cost(cand[i]);
        picked.push(pool.scenes().id[cand[i]]);
        centres.push(cand[i]);
    }
    picked
}

#[test]
fn coreset_matches_a_naive_reference() {
    for seed in 0..300 {
        let inst = instance(seed, &Shape { max_scenes: 30, ..SMALL });
        let pool = inst.pool(None, true);
        let sel = CoreSet.select(&pool, &ctx(&inst, seed)).unwrap();
        let mut got: Vec<u64> = Vec::new();
        for p in &sel.picks {
            let id = pool.scenes().id[p.scene as usize];
            if got.last() != Some(&id) {
                got.push(id);
            }
        }
        assert_eq!(got, naive_coreset(&inst, &pool, seed), "seed {seed}");
    }
}

fn two_by_two(dets: Vec<(ClassId, Vec<u32>)>, scores: Vec<f32>) -> tessera_select::Pool {
    let mut b = PoolBuilder::new("v1", GridShape::new(2, 2).unwrap(), Some(Criterion::Prediction));
    b.scene(SceneSpec {
        id: 1,
        log: 0,
        timestamp: 0,
        extent: Extent::default(),
        scores: Some(scores),
        detections: dets,
        embedding: None,
    });
    b.build()
}

#[test]
fn a_straddling_detection_is_counted_once() {
    // One vehicle across cells 0 and 1, one pedestrian in cell 1.
    let pool = two_by_two(
        vec![(ClassId::from_index(0).unwrap(), vec![0, 1]), (ClassId::from_index(1).unwrap(), vec![1])],
        vec![1.0, 3.0, 0.0, 0.0],
    );
    let c = SelectContext { budget: Budget::new(2.0).unwrap(), cost_model: CostModel::PAPER, seed: 0 };
    let sel = Fine { m: 0, ..Fine::default() }.select(&pool, &c).unwrap();
    let picks: Vec<(u32, f64)> = sel.picks.iter().map(|p| (p.cell, p.est_cost)).collect();
    // Cell 1 (value 3/2) first, then cell 0 is free: its vehicle is counted already.
    assert_eq!(picks, [(1, 2.0), (0, 0.0)]);
    assert_eq!(sel.spend(), 2.0);
    let coarse = Coarse { criterion: Criterion::Prediction }.select(&pool, &c).unwrap();
    assert_eq!(coarse.spend(), 2.0, "the whole scene costs two actors, not three");
}

#[test]
fn previously_labeled_actors_cost_nothing() {
    let mut pool = two_by_two(vec![(ClassId::from_index(0).unwrap(), vec![0, 1])], vec![1.0, 2.0, 0.0, 0.0]);
    let row = labeled(1, "m", GridShape::new(2, 2).unwrap(), RegionId { row: 0, col: 0 });
    let ex = pool.exclude(&Ledger::from_entries(vec![row]), &tessera_select::no_progress).unwrap();
    assert_eq!((ex.regions, ex.scenes_opened, ex.scenes_dropped), (1, 1, 0));
    let cm = CostModel { per_scene: 5.0, ..CostModel::PAPER };
    let c = SelectContext { budget: Budget::new(0.0).unwrap(), cost_model: cm, seed: 0 };
    let sel = Fine { m: 0, ..Fine::default() }.select(&pool, &c).unwrap();
    // Cell 1's vehicle came back with cell 0; the scene is open: cell 1 is free.
    let picks: Vec<(u32, f64)> = sel.picks.iter().map(|p| (p.cell, p.est_cost)).collect();
    assert_eq!(picks, [(1, 0.0)]);
}

#[test]
fn fully_labeled_scenes_drop_out() {
    let mut pool = two_by_two(vec![(ClassId::from_index(0).unwrap(), vec![0])], vec![1.0, 1.0, 1.0, 1.0]);
    let rows = (0..4)
        .map(|c| labeled(1, "m", GridShape::new(2, 2).unwrap(), RegionId { row: c / 2, col: c % 2 }))
        .collect();
    let ex = pool.exclude(&Ledger::from_entries(rows), &tessera_select::no_progress).unwrap();
    assert_eq!(ex.scenes_dropped, 1);
    let c = SelectContext { budget: Budget::new(100.0).unwrap(), cost_model: CostModel::PAPER, seed: 0 };
    for s in [
        Box::new(Fine::default()) as Box<dyn Strategy>,
        Box::new(Fine { m: 0, ..Fine::default() }),
        Box::new(Coarse::default()),
        Box::new(RandomScenes),
        Box::new(RandomRegions::default()),
    ] {
        assert!(s.select(&pool, &c).unwrap().picks.is_empty(), "{}", s.name());
    }
}
