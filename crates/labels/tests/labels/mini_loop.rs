//! Algorithm 1 in miniature: an initial set, then two iterations of select → oracle →
//! ingest → ledger, with the real selector reading the ledger we write.

use std::collections::BTreeSet;

use tessera_core::geometry::GridShape;
use tessera_core::rng::Rng;
use tessera_core::{Budget, CostModel, Extent, Grid};
use tessera_labels::{
    GroundTruth, InitialConfig, InitialMode, InitialScene, LedgerDir, Recorded, Request, from_answer,
    initial_set, oracle_answer,
};
use tessera_select::testing::{self, DetectionRow, RegionScores, SceneRows};
use tessera_select::{Fine, SelectConfig, StrategyConfig, no_progress};

use crate::common::{TempDir, random_actors};

const SCENES: u64 = 12;

#[test]
fn two_iterations_spend_their_budget_and_never_relabel() {
    let d = TempDir::new("loop");
    let (data, ledger_dir, out) = (d.path().join("data"), d.path().join("ledger"), d.path().join("batches"));
    let shape = GridShape::new(4, 4).unwrap();
    let extent = Extent::default();
    let grid = Grid::new(extent, shape);
    let truth = GroundTruth::from_rows((0..SCENES).flat_map(|s| random_actors(3, s, extent, 30)));
    // The "model": every actor but each fifth detected, with the cells its box touches.
    let scene = |i: usize| {
        let s = i as u64;
        let mut r = Rng::new(5, "scores", s);
        let detections = truth
            .scene(s)
            .unwrap()
            .iter()
            .filter(|a| a.track_id % 5 != 0)
            .map(|a| DetectionRow { class: a.class, cells: grid.cells_touched_indices(&a.bbox) });
        SceneRows {
            scene_id: s,
            log_id: s / 4,
            timestamp: 1_700_000_000_000_000 + s as i64,
            extent: [-50.0, 50.0, -50.0, 50.0],
            regions: (0..shape.len())
                .map(|_| RegionScores { det: 0.1, pred: 0.01 + r.below(1000) as f32 / 100.0, loss: 0.0 })
                .collect(),
            detections: detections.filter(|d| !d.cells.is_empty()).collect(),
            embedding: vec![],
        }
    };
    testing::write_dataset(&data, "sim-v1", "2026-01-01", shape, 2, SCENES as usize, 5, scene).unwrap();
    let (ledger, _) = LedgerDir::open(&ledger_dir).unwrap();
    let cm = CostModel::PAPER;

    // X_L^(0): a quarter of the regions of random scenes, up to 40 actors.
    let pool_scenes: Vec<InitialScene> = (0..SCENES)
        .map(|s| InitialScene {
            scene_id: s,
            log_id: s / 4,
            timestamp: 1_700_000_000_000_000 + s as i64,
            extent,
        })
        .collect();
    let init = initial_set(
        &pool_scenes,
        &truth,
        &InitialConfig {
            target_actors: 40,
            mode: InitialMode::Regions { density: 0.25 },
            grid: shape,
            seed: 1,
            model_version: "sim-v1".into(),
            batch_id: "initial-it0".into(),
            cost_model: cm,
        },
    )
    .unwrap();
    assert!(init.actors >= 40);
    assert!(init.batch.rows.iter().all(|r| r.est_cost >= 0.0));
    let mut seen: BTreeSet<(u64, u16, u16)> = BTreeSet::new();
    let mut record = |batch: &tessera_select::Batch| {
        let req = Request::from_batch(batch, |_| Some(extent)).unwrap();
        let returned = from_answer(&oracle_answer(&req, &truth).unwrap(), &req, &Default::default()).unwrap();
        for r in &batch.rows {
            assert!(seen.insert((r.scene_id, r.region_row, r.region_col)), "region relabeled: {r:?}");
        }
        match ledger.ingest(&req, &returned, &cm, tessera_labels::now_us()).unwrap() {
            Recorded::Appended { cost, .. } => cost,
            other => panic!("{other:?}"),
        }
    };
    let c0 = record(&init.batch);
    assert!(c0.returned_actors >= 40);

    let budget = 25.0;
    for it in 1..=2u32 {
        let config = SelectConfig {
            data_dir: data.clone(),
            more_data_dirs: Vec::new(),
            ledger_dir: Some(ledger_dir.clone()),
            out_dir: out.clone(),
            model_version: None,
            budget: Budget::new(budget).unwrap(),
            strategy: StrategyConfig::Fine(Fine {
                criterion: Default::default(),
                m: 2,
                ranking: Default::default(),
                fill: true,
            }),
            seed: it as u64,
            iteration: it,
            batch_id: None,
            cost_model: cm,
            // This test is about the ledger and the selector, not the budget reserve.
            reserve: tessera_select::ReserveConfig::Off,
            execution: Default::default(),
        };
        let outcome = tessera_select::run(&config, &no_progress).unwrap();
        assert!(!outcome.batch.rows.is_empty(), "iteration {it} selected nothing");
        assert!(outcome.summary.estimated_spend <= budget + 1e-9);
        assert!(outcome.summary.remaining < 5.0, "iteration {it} left {} unspent", outcome.summary.remaining);
        assert!(outcome.summary.exclusion.regions > 0, "the selector saw our ledger");
        let cost = record(&outcome.batch);
        assert!(cost.estimated <= budget + 1e-9);
    }
    let state = ledger.read().unwrap();
    let spend = state.spend();
    assert_eq!(spend.keys().copied().collect::<Vec<_>>(), [0, 1, 2]);
    assert!(spend[&1].estimated <= budget && spend[&2].estimated <= budget);
    assert!(spend.values().all(|s| s.pending == 0));
    assert_eq!(state.labeled_regions().len(), seen.len());
}

trait CellIndices {
    fn cells_touched_indices(&self, b: &tessera_core::RotatedBox) -> Vec<u32>;
}

impl CellIndices for Grid {
    fn cells_touched_indices(&self, b: &tessera_core::RotatedBox) -> Vec<u32> {
        tessera_core::geometry::cells_touched(b, self).into_iter().map(|r| self.index(r).unwrap()).collect()
    }
}

#[test]
fn the_initial_set_of_whole_scenes_is_seeded_and_reaches_its_target() {
    let extent = Extent::default();
    let truth = GroundTruth::from_rows((0..SCENES).flat_map(|s| random_actors(8, s, extent, 30)));
    let scenes: Vec<InitialScene> =
        (0..SCENES).map(|s| InitialScene { scene_id: s, log_id: 0, timestamp: 0, extent }).collect();
    let config = |seed| InitialConfig {
        target_actors: 70,
        mode: InitialMode::Scenes,
        grid: GridShape::new(2, 3).unwrap(),
        seed,
        model_version: "m".into(),
        batch_id: "initial".into(),
        cost_model: CostModel::PAPER,
    };
    let a = initial_set(&scenes, &truth, &config(1)).unwrap();
    assert_eq!(a, initial_set(&scenes, &truth, &config(1)).unwrap(), "deterministic for a seed");
    assert_ne!(a.batch.rows, initial_set(&scenes, &truth, &config(2)).unwrap().batch.rows);
    assert!(a.actors >= 70 && a.batch.rows.len() as u64 == a.scenes * 6, "whole scenes");
    let req = Request::from_batch(&a.batch, |_| Some(extent)).unwrap();
    let answer = oracle_answer(&req, &truth).unwrap();
    assert_eq!(answer.unique().len() as u64, a.actors, "counts follow the oracle's rule");
    let est: f64 = a.batch.rows.iter().map(|r| r.est_cost).sum();
    assert_eq!(est, a.actors as f64);
    let mut big = config(1);
    big.target_actors = 10_000;
    assert!(matches!(
        initial_set(&scenes, &truth, &big),
        Err(tessera_labels::InitialError::NotEnoughActors { .. })
    ));
}
