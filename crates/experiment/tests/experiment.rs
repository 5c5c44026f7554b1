//! The experiment at CI size: every method and density runs end to end, the learned model's
//! outputs drive selection, and a seed fixes every result. Nothing here asserts which method
//! wins.

use tessera_experiment::{ExperimentConfig, Method, ResultRow, TrainSettings, report, run};

fn small() -> ExperimentConfig {
    ExperimentConfig {
        pool_scenes: 120,
        test_scenes: 30,
        seeds: vec![4],
        iterations: 2,
        initial_actors: 150,
        budget: 80.0,
        densities: vec![1.0, 0.25],
        train: TrainSettings { epochs: 3, batch_size: 64, ..TrainSettings::default() },
        ..ExperimentConfig::default()
    }
}

/// What must not depend on the run: everything but wall-clock timings.
fn outcome(r: &ResultRow) -> String {
    format!(
        "{} {} {} {} {} {} {} {} {:?}",
        r.experiment,
        r.method,
        r.density,
        r.iteration,
        r.labeled_actors,
        r.labeled_scenes,
        r.labeled_regions,
        r.cost,
        r.eval
    )
}

#[test]
fn every_method_runs_spends_its_budget_and_is_deterministic() {
    let dir = tessera_testkit::TempDir::new("experiment-ci");
    let config = small();
    let ckpts = dir.path().join("checkpoints");
    let a = run(&config, &dir.path().join("a"), Some(&ckpts), &mut |_| {}).unwrap();
    for m in Method::ALL {
        let model =
            tessera_learn::checkpoint::load(&ckpts.join(format!("{}-seed4.safetensors", m.key()))).unwrap();
        assert_eq!(model.config().modes, 6);
    }
    let per_method = config.iterations as usize + 1;
    assert_eq!(a.len(), Method::ALL.len() * per_method + config.densities.len());
    for m in Method::ALL {
        let rows: Vec<_> = a.iter().filter(|r| r.experiment == "active" && r.method == m.key()).collect();
        assert_eq!(rows.len(), per_method, "{m:?}");
        // Labels only grow, and each iteration spends about its budget: selection keeps the
        // *estimated* cost (post-NMS detections) within it; the true cost also counts the
        // actors the simulated detector missed, so it may exceed it somewhat.
        for w in rows.windows(2) {
            let spent = w[1].cost - w[0].cost;
            assert!(w[1].labeled_actors >= w[0].labeled_actors, "{m:?}");
            assert!(spent > 0.5 * config.budget && spent < 1.6 * config.budget, "{m:?} spent {spent}");
        }
        assert!(rows.iter().all(|r| r.eval.overall.actors > 50 && r.eval.moving.mean_ade.is_finite()));
        // Region-level methods label partial scenes: fewer regions than whole scenes hold.
        let last = rows.last().unwrap();
        if m.region_level() {
            assert!(last.labeled_regions < 400 * last.labeled_scenes, "{m:?}");
        } else {
            assert_eq!(last.labeled_regions, 400 * last.labeled_scenes, "{m:?}");
        }
    }
    let b = run(&config, &dir.path().join("b"), None, &mut |_| {}).unwrap();
    assert_eq!(a.iter().map(outcome).collect::<Vec<_>>(), b.iter().map(outcome).collect::<Vec<_>>());

    let path = dir.path().join("results.parquet");
    report::write_parquet(&a, &path).unwrap();
    assert!(std::fs::metadata(&path).unwrap().len() > 0);
    let md = report::markdown(&config, &a, "# header\n");
    for m in Method::ALL {
        assert!(md.contains(m.name()), "{}", m.name());
    }
    assert!(md.contains("Partial labeling"));
}
