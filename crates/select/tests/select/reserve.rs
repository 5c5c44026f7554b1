//! The budget reserve end to end (issue 15 item 11): calibrated from the ledger's estimated
//! and true costs, it charges regions without detections and keeps the true cost within
//! the budget; off, it is the selection of before.
//!
//! Written against the configuration's JSON and the summary's JSON, so the tests ran
//! (and failed) before the reserve existed.

use std::path::Path;

use serde_json::{Value, json};
use tessera_core::geometry::GridShape;
use tessera_core::{ClassId, RegionId};
use tessera_select::testing::{self, DetectionRow, RegionScores, SceneRows};
use tessera_select::{SelectConfig, no_progress, run};
use tessera_store::tables::LedgerEntry;

use crate::common::TempDir;

const MODEL: &str = "m1";
const EMPTY: u64 = 20;
const FULL: u64 = 20;

fn grid() -> GridShape {
    GridShape::new(2, 2).unwrap()
}

/// Scenes 0..20 have no detection; scenes 20..40 have 3 vehicles in region 0.
fn scene(i: usize) -> SceneRows {
    let detections = if (i as u64) < EMPTY {
        Vec::new()
    } else {
        (0..3).map(|_| DetectionRow { class: ClassId::from_index(0).unwrap(), cells: vec![0] }).collect()
    };
    SceneRows {
        scene_id: i as u64,
        log_id: 1,
        timestamp: 1_700_000_000_000_000,
        extent: [0.0, 40.0, 0.0, 40.0],
        regions: vec![RegionScores::default(); 4],
        detections,
        embedding: Vec::new(),
    }
}

fn row(scene_id: u64, cell: u16, est_cost: f64, true_cost: f64) -> LedgerEntry {
    LedgerEntry {
        iteration: 1,
        batch_id: "h1".into(),
        strategy: "random-scenes".into(),
        scene_id,
        model_version: MODEL.into(),
        grid: grid(),
        region: RegionId { row: cell / 2, col: cell % 2 },
        est_cost,
        true_cost: Some(true_cost),
        recorded_at: 1,
    }
}

/// A history of 24 whole scenes (not in the pool): 12 where the model saw nothing and the
/// annotators found 2 actors, 12 estimated at 3 that cost 4, 5 and 6 in turn.
fn history() -> Vec<LedgerEntry> {
    let mut rows = Vec::new();
    for k in 0..12u64 {
        let s = 1000 + k;
        rows.push(row(s, 0, 0.0, 2.0));
        rows.extend((1..4).map(|c| row(s, c, 0.0, 0.0)));
    }
    for k in 0..12u64 {
        let s = 2000 + k;
        rows.push(row(s, 0, 3.0, 4.0 + (k % 3) as f64));
        rows.extend((1..4).map(|c| row(s, c, 0.0, 0.0)));
    }
    rows
}

fn setup(dir: &Path) {
    testing::write_dataset(dir, MODEL, "2024-01-01", grid(), 1, (EMPTY + FULL) as usize, 64, scene).unwrap();
    let ledger = dir.join("ledger");
    std::fs::create_dir_all(&ledger).unwrap();
    testing::write_ledger(&ledger, "batch-h1", &history()).unwrap();
}

fn select(dir: &Path, out: &str, extra: Value) -> (Value, Vec<(u64, f64)>) {
    let mut config = json!({
        "data_dir": dir, "ledger_dir": dir.join("ledger"), "out_dir": dir.join(out),
        "budget": 40.0, "seed": 3, "iteration": 2, "strategy": {"name": "random-scenes"},
    });
    config.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
    let config: SelectConfig = serde_json::from_value(config).unwrap();
    let outcome = run(&config, &no_progress).unwrap();
    let text = std::fs::read_to_string(&outcome.files.summary).unwrap();
    let rows = outcome.batch.rows.iter().map(|r| (r.scene_id, r.est_cost)).collect();
    (serde_json::from_str(&text).unwrap(), rows)
}

/// Φ⁻¹(0.975), the batch quantile of q = 0.9 split over 4 parts.
const Z_975: f64 = 1.959_963_984_540_054;

#[test]
fn issue_15_11_empty_scenes_are_charged_and_the_reserve_keeps_true_spend_within_budget() {
    let dir = TempDir::new("reserve-default");
    setup(dir.path());
    let (summary, rows) = select(dir.path(), "batches", json!({}));

    // The calibration, by hand: β = 24 actors / 48 regions; charges 2 (empty) and 5 (3 + 4β);
    // ρ = Σt / Σc = (24 + 60) / (24 + 60) = 1; residuals 0 (empty) and −1, 0, +1.
    let beta = 0.5;
    let (n, rho, s2, cbar) = (24.0, 1.0, 8.0 / 23.0, 84.0 / 24.0);
    let reserve = &summary["reserve"];
    assert_eq!(reserve["basis"], "calibrated", "{summary:#}");
    assert!((reserve["per_region_overhead"].as_f64().unwrap() - beta).abs() < 1e-12);
    let cal = &reserve["calibration"];
    assert_eq!((cal["groups"].as_u64(), cal["zero_groups"].as_u64()), (Some(24), Some(12)));
    assert!((cal["ratio"].as_f64().unwrap() - rho).abs() < 1e-12);
    assert!((cal["residual_var"].as_f64().unwrap() - s2).abs() < 1e-12);

    // The selection budget: the smaller root of ρx + z·sqrt(a x + b x²) = B, a = s²/c̄,
    // b = s²/(N c̄²), i.e. (ρ² − z²b)x² − (2Bρ + z²a)x + B² = 0.
    let (budget, z) = (40.0, Z_975);
    let (a, b) = (s2 / cbar, s2 / (n * cbar * cbar));
    let (qa, qb) = (rho * rho - z * z * b, 2.0 * budget * rho + z * z * a);
    let x = (qb - (qb * qb - 4.0 * qa * budget * budget).sqrt()) / (2.0 * qa);
    let selection_budget = reserve["selection_budget"].as_f64().unwrap();
    assert!((selection_budget - x).abs() < 1e-9 * budget, "{selection_budget} vs the closed form {x}");
    assert!(x < budget);

    // Rows carry the model's estimate; the charge adds β per region.
    let estimated: f64 = rows.iter().map(|r| r.1).sum();
    let charged = summary["charged_spend"].as_f64().unwrap();
    assert!((summary["estimated_spend"].as_f64().unwrap() - estimated).abs() < 1e-9);
    assert!((charged - (estimated + beta * rows.len() as f64)).abs() < 1e-9);
    assert!(charged <= selection_budget + 1e-9);
    let empty_taken: std::collections::BTreeSet<u64> =
        rows.iter().filter(|r| r.0 < EMPTY).map(|r| r.0).collect();
    assert!(rows.iter().filter(|r| r.0 < EMPTY).all(|r| r.1 == 0.0), "the estimate of an empty scene is 0");
    // Before: the 20 empty scenes were free, and every one was in the batch.
    assert!(
        (empty_taken.len() as f64) * 4.0 * beta <= charged && empty_taken.len() < EMPTY as usize,
        "{} empty scenes taken",
        empty_taken.len()
    );

    // The risk the summary names: 1 − Φ((B − ρc)/σ(c)), at most the batch's 2.5 %.
    let risk = summary["overshoot_risk"].as_f64().unwrap();
    let sd = (a * charged + b * charged * charged).sqrt();
    let expected = 1.0 - tessera_select::normal_cdf((budget - rho * charged) / sd);
    assert!((risk - expected).abs() < 1e-12 && risk <= 0.025 + 1e-9, "risk {risk}, expected {expected}");
}

#[test]
fn issue_15_11_reserve_off_is_the_selection_of_before() {
    let dir = TempDir::new("reserve-off");
    setup(dir.path());
    let (summary, rows) = select(dir.path(), "off", json!({"reserve": {"mode": "off"}}));
    assert_eq!(summary["reserve"]["basis"], "off");
    // Empty scenes are free again: all 20 are taken, and 40 of budget buys 13 full scenes.
    let empty: std::collections::BTreeSet<u64> = rows.iter().filter(|r| r.0 < EMPTY).map(|r| r.0).collect();
    assert_eq!(empty.len(), EMPTY as usize);
    assert_eq!(summary["estimated_spend"].as_f64(), Some(39.0));
    assert_eq!(summary["charged_spend"], summary["estimated_spend"]);
    // The calibration still says what the risk is: σ = sqrt(a·39 + b·39²), mean 39.
    assert!(summary["overshoot_risk"].as_f64().unwrap() > 0.2, "{summary:#}");
}

#[test]
fn issue_15_11_without_history_a_pilot_spends_half_the_budget() {
    let dir = TempDir::new("reserve-pilot");
    setup(dir.path());
    std::fs::remove_dir_all(dir.path().join("ledger")).unwrap();
    let (summary, rows) = select(dir.path(), "pilot", json!({}));
    assert_eq!(summary["reserve"]["basis"], "pilot");
    assert_eq!(summary["reserve"]["selection_budget"].as_f64(), Some(20.0));
    assert!(summary["overshoot_risk"].is_null());
    let spend: f64 = rows.iter().map(|r| r.1).sum();
    assert!((17.0..=20.0).contains(&spend), "{spend}");
}

#[test]
fn issue_15_11_summaries_and_inputs_of_before_the_reserve_read_as_off() {
    let inputs = json!({
        "data": "1f-00", "ledger": "none", "model_version": "m", "strategy": {"name": "coreset"},
        "budget": 10.0, "cost_model": {}, "seed": 0, "iteration": 1,
    });
    let inputs: tessera_select::BatchInputs = serde_json::from_value(inputs).unwrap();
    assert_eq!(inputs.reserve, tessera_select::ReserveConfig::Off);
    let config: SelectConfig =
        serde_json::from_value(json!({"data_dir": "d", "out_dir": "o", "budget": 5.0})).unwrap();
    assert_eq!(config.reserve, tessera_select::ReserveConfig::DEFAULT, "a new configuration reserves");
    for (bad, name) in [
        (
            json!({"mode": "calibrated", "quantile": 1.0, "parts": 4, "pilot": 0.5, "min_history": 10}),
            "quantile",
        ),
        (
            json!({"mode": "calibrated", "quantile": 0.9, "parts": 0, "pilot": 0.5, "min_history": 10}),
            "parts",
        ),
        (
            json!({"mode": "calibrated", "quantile": 0.9, "parts": 4, "pilot": 0.0, "min_history": 10}),
            "pilot",
        ),
    ] {
        let mut c = config.clone();
        c.reserve = serde_json::from_value(bad).unwrap();
        assert!(c.validate().unwrap_err().to_string().contains(&format!("reserve.{name}")));
    }
    let mut c = config.clone();
    c.reserve = tessera_select::ReserveConfig::with_quantile(f64::NAN);
    assert!(c.validate().is_err(), "NaN is refused");
}
