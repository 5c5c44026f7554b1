//! Several datasets as one pool (`tessera select --data A --data B`): two overlapping halves of
//! an instance, written as two datasets, select exactly what the whole instance selects in
//! memory — the overlap is read once, each scene's detections and region scores from one copy.

use tessera_core::Budget;
use tessera_select::testing;
use tessera_select::{
    Criterion, Fine, Needs, Pool, RandomRegions, ReserveConfig, SceneRanking, SelectConfig, StrategyConfig,
    no_progress, run,
};

use crate::common::{SMALL, TempDir, instance};

#[test]
fn two_overlapping_datasets_select_like_the_whole() {
    let strategies = [
        StrategyConfig::Fine(Fine {
            criterion: Criterion::Mix(0.5),
            m: 2,
            ranking: SceneRanking::Score,
            fill: true,
        }),
        StrategyConfig::RandomRegions(RandomRegions { density: 0.5 }),
    ];
    for seed in 0..10 {
        let inst = instance(seed, &SMALL);
        let n = inst.scenes.len();
        let tmp = TempDir::new("datasets");
        // A holds the first two thirds, B the last two thirds: the middle third is in both.
        let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
        let (a_end, b_start) = ((2 * n).div_ceil(3), n / 3);
        for (dir, part) in [(&a, &inst.scenes[..a_end]), (&b, &inst.scenes[b_start..])] {
            let part = part.to_vec();
            testing::write_dataset(dir, "v1", "2026-01-01", inst.grid, 1, part.len(), 2, |i| part[i].clone())
                .unwrap();
        }
        let needs = Needs { scores: Some(Criterion::Mix(0.5)), embeddings: true };
        let pool = Pool::load_datasets(&[a.clone(), b.clone()], None, needs, &no_progress).unwrap();
        let whole = testing::pool("v1", inst.grid, &inst.scenes, needs.scores, true); // no ledger
        assert_eq!(pool.scenes().id, whole.scenes().id, "seed {seed}");
        assert_eq!(pool.detections().class, whole.detections().class, "seed {seed}");
        assert_eq!(pool.detections().cells, whole.detections().cells, "seed {seed}");
        for s in 0..n {
            assert_eq!(pool.scene_scores(s), whole.scene_scores(s), "seed {seed} scene {s}");
        }
        assert_eq!(pool.embeddings().unwrap().data, whole.embeddings().unwrap().data);
        assert_eq!(pool.datasets(), [a.clone(), b.clone()]);
        for strategy in &strategies {
            let cfg = SelectConfig {
                data_dir: a.clone(),
                more_data_dirs: vec![b.clone()],
                ledger_dir: None,
                out_dir: tmp.path().join("out"),
                model_version: None,
                budget: Budget::new(inst.budget).unwrap(),
                strategy: strategy.clone(),
                seed: 3,
                iteration: 1,
                batch_id: None,
                cost_model: inst.cm,
                reserve: ReserveConfig::Off,
                execution: Default::default(),
            };
            let out = run(&cfg, &no_progress).unwrap();
            let ctx = tessera_select::SelectContext { budget: cfg.budget, cost_model: inst.cm, seed: 3 };
            let sel = tessera_select::Strategy::select(strategy, &whole, &ctx).unwrap();
            let w = inst.grid.cols() as u32;
            let want: Vec<(u64, u16, u16)> = sel
                .picks
                .iter()
                .map(|p| (whole.scenes().id[p.scene as usize], (p.cell / w) as u16, (p.cell % w) as u16))
                .collect();
            let got: Vec<(u64, u16, u16)> =
                out.batch.rows.iter().map(|r| (r.scene_id, r.region_row, r.region_col)).collect();
            assert_eq!(got, want, "seed {seed} {strategy:?}");
            assert_eq!(out.summary.datasets, [a.clone(), b.clone()]);
        }
    }
}
