//! Invariants of every strategy over random instances (in memory).

use proptest::prelude::*;
use tessera_core::Budget;
use tessera_select::{
    Coarse, CoreSet, Criterion, Fine, LearnLoss, Level, RandomRegions, RandomScenes, SceneRanking,
    SelectContext, Selection, Strategy, StrategyConfig, verify,
};

use crate::common::{SMALL, by_scene, instance};

fn configs() -> Vec<StrategyConfig> {
    let mut v = Vec::new();
    for m in [0, 1, 3, 5] {
        for ranking in [SceneRanking::Score, SceneRanking::ChunkValue] {
            for fill in [false, true] {
                v.push(StrategyConfig::Fine(Fine { criterion: Criterion::Prediction, m, ranking, fill }));
            }
        }
    }
    v.push(StrategyConfig::Fine(Fine {
        criterion: Criterion::Mix(0.3),
        m: 2,
        ranking: SceneRanking::Score,
        fill: true,
    }));
    v.push(StrategyConfig::Fine(Fine {
        criterion: Criterion::Detection,
        m: 0,
        ranking: SceneRanking::Score,
        fill: true,
    }));
    v.push(StrategyConfig::Coarse(Coarse { criterion: Criterion::Prediction }));
    v.push(StrategyConfig::Coarse(Coarse { criterion: Criterion::Detection }));
    v.push(StrategyConfig::RandomScenes(RandomScenes));
    v.push(StrategyConfig::RandomRegions(RandomRegions { density: 0.25 }));
    v.push(StrategyConfig::RandomRegions(RandomRegions { density: 0.5 }));
    v.push(StrategyConfig::Learnloss(LearnLoss { level: Level::Scene, m: 5 }));
    v.push(StrategyConfig::Learnloss(LearnLoss { level: Level::Region, m: 2 }));
    v.push(StrategyConfig::Coreset(CoreSet));
    v
}

fn run(seed: u64, config: &StrategyConfig) -> (crate::common::Instance, tessera_select::Pool, Selection) {
    let inst = instance(seed, &SMALL);
    let strategy = config;
    let needs = strategy.needs();
    let pool = inst.pool(needs.scores, needs.embeddings);
    let ctx =
        SelectContext { budget: Budget::new(inst.budget).unwrap(), cost_model: inst.cm, seed: seed ^ 7 };
    let sel = strategy.select(&pool, &ctx).unwrap();
    verify(&pool, &ctx, strategy.name(), &sel).unwrap();
    let again = strategy.select(&pool, &ctx).unwrap();
    assert_eq!(sel, again, "not deterministic");
    (inst, pool, sel)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Budget never exceeded; nothing labeled reselected; fully labeled scenes drop out; each
    /// scene's marginal costs add up to the reference set cost; deterministic.
    #[test]
    fn every_strategy_respects_budget_and_ledger(seed in any::<u64>()) {
        for config in configs() {
            let (inst, pool, sel) = run(seed, &config);
            prop_assert!(sel.spend() <= inst.budget, "{config:?}: spend {} > budget {}", sel.spend(), inst.budget);
            for (s, cells, marginal_sum) in by_scene(&inst, &pool, &sel) {
                for &c in &cells {
                    prop_assert!(!inst.labeled(s, c), "{config:?}: labeled region reselected");
                }
                let hw = inst.grid.len() as u32;
                prop_assert!((0..hw).any(|c| !inst.labeled(s, c)), "{config:?}: fully labeled scene selected");
                let reference = inst.set_cost(s, &cells);
                prop_assert!((reference - marginal_sum).abs() < 1e-9, "{config:?}: cost {marginal_sum} vs {reference}");
            }
        }
    }

    /// Every scene the fine greedy selects covers at least min(M, U) new estimated actors,
    /// U being the scene's actors not returned before.
    #[test]
    fn fine_respects_the_sparsity_regularizer(seed in any::<u64>(), m in 1u32..7, fill in any::<bool>()) {
        for ranking in [SceneRanking::Score, SceneRanking::ChunkValue] {
            let config = StrategyConfig::Fine(Fine { criterion: Criterion::Prediction, m, ranking, fill });
            let (inst, pool, sel) = run(seed, &config);
            for (s, cells, _) in by_scene(&inst, &pool, &sel) {
                let (new, u) = inst.actors(s, &cells);
                prop_assert!(new >= m.min(u), "scene covers {new} of {u} actors, M = {m}");
            }
        }
    }
}
