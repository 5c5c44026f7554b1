//! The walk phase's recovery: started from wrong guesses of the scenes it opens — too few,
//! too many, none of the right ones — and keeping none, some or all scenes from pass 1, the
//! streaming selection still ends with the batch of a start from nothing (which the
//! integration tests compare with the in-memory selector's).

use std::collections::BTreeSet;

use tessera_core::geometry::GridShape;
use tessera_core::rng::Rng;
use tessera_core::{Budget, ClassId, CostModel};
use tessera_testkit::TempDir;

use super::loaded::KEEP_BYTES;
use super::*;
use crate::config::Execution;
use crate::reserve::ReserveConfig;
use crate::strategies::{Coarse, RandomRegions};
use crate::testing::{DetectionRow, RegionScores, SceneRows, write_dataset};

fn scene(i: usize) -> SceneRows {
    let mut r = Rng::new(11, "stream-unit", i as u64);
    let regions =
        (0..9).map(|_| RegionScores { det: 0.0, pred: r.below(100) as f32 / 10.0, loss: 0.0 }).collect();
    let detections = (0..r.below(6))
        .map(|_| DetectionRow {
            class: ClassId::from_index(r.below(3) as usize).unwrap(),
            cells: vec![r.below(9) as u32],
        })
        .collect();
    SceneRows {
        scene_id: 500 + i as u64 * 3,
        log_id: 0,
        timestamp: 0,
        extent: [-1.0, 1.0, -1.0, 1.0],
        regions,
        detections,
        embedding: Vec::new(),
    }
}

fn rows(st: &Streamed) -> Vec<(u64, u32, u64)> {
    st.selection
        .picks
        .iter()
        .map(|p| (st.pool.scenes().id[p.scene as usize], p.cell, p.est_cost.to_bits()))
        .collect()
}

#[test]
fn wrong_first_guesses_end_in_the_same_batch() {
    let tmp = TempDir::new("select-stream-unit");
    let grid = GridShape::new(3, 3).unwrap();
    write_dataset(tmp.path(), "v0", "2026-01-01", grid, 3, 90, 7, scene).unwrap();
    let cm = CostModel { per_region: 0.1, per_scene: 0.3, ..CostModel::PAPER };
    for strategy in [
        StrategyConfig::Fine(Fine { m: 2, ..Fine::default() }),
        StrategyConfig::Coarse(Coarse::default()),
        StrategyConfig::RandomRegions(RandomRegions { density: 0.4 }),
    ] {
        let config = SelectConfig {
            data_dir: tmp.path().to_owned(),
            more_data_dirs: Vec::new(),
            ledger_dir: None,
            out_dir: tmp.path().join("out"),
            model_version: None,
            budget: Budget::new(40.0).unwrap(),
            strategy: strategy.clone(),
            seed: 4,
            iteration: 1,
            batch_id: None,
            cost_model: cm,
            reserve: ReserveConfig::Off,
            execution: Execution::default(),
        };
        let ctx = SelectContext { budget: config.budget, cost_model: cm, seed: 4 };
        let run = |guess: &BTreeSet<u32>, keep: usize| {
            select_from(&config, &Ledger::empty(), &ctx, &crate::no_progress, guess.clone(), keep).unwrap()
        };
        // Nothing kept, nothing guessed: a speculative walk, then the exact one.
        let none = run(&BTreeSet::new(), 0);
        assert!(!none.selection.picks.is_empty(), "{strategy:?}");
        assert!(none.stats.load_passes >= 1, "{strategy:?}: {:?}", none.stats);
        let guesses: [BTreeSet<u32>; 4] = [
            BTreeSet::new(),
            (0..90).step_by(2).collect(),             // half of everything
            (0..90).filter(|s| s % 7 == 3).collect(), // a few, mostly wrong
            (0..90).collect(),                        // everything
        ];
        let per_scene = 9 * 4 + 512;
        for guess in &guesses {
            for keep in [0, 5 * per_scene, 30 * per_scene, KEEP_BYTES] {
                let got = run(guess, keep);
                let what = format!("{strategy:?}, {} guessed, keeping {keep} bytes", guess.len());
                assert_eq!(rows(&got), rows(&none), "{what}");
                assert_eq!(got.selection.skipped, none.selection.skipped, "{what}");
            }
        }
    }
}
