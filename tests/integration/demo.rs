//! `tessera demo` (README's run command) on its defaults: the comparison it prints is the
//! paper's finding on the simulator's informative setting, and the finding disappears when
//! the simulated model's uncertainty is unrelated to difficulty.

use std::path::Path;

use crate::util::{temp_dir, tessera};

fn demo(out: &Path, informativeness: &str) -> Vec<serde_json::Value> {
    let o = tessera()
        .args(["demo", "--out", out.to_str().unwrap(), "--informativeness", informativeness])
        .output()
        .expect("demo runs");
    assert!(o.status.success(), "demo failed: {}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    for s in ["fine", "coarse", "random-regions", "random-scenes", "moving/cost"] {
        assert!(table.contains(s), "comparison lacks {s}:\n{table}");
    }
    let text = std::fs::read_to_string(out.join("comparison.json")).unwrap();
    serde_json::from_str::<Vec<serde_json::Value>>(&text).unwrap()
}

fn by(results: &[serde_json::Value], strategy: &str) -> serde_json::Value {
    results.iter().find(|r| r["strategy"] == strategy).cloned().unwrap_or_else(|| panic!("no {strategy}"))
}

fn moving_ratio(results: &[serde_json::Value]) -> f64 {
    let f = by(results, "fine")["moving_per_cost"].as_f64().unwrap();
    let r = by(results, "random-scenes")["moving_per_cost"].as_f64().unwrap();
    f / r
}

#[test]
fn issue_7_demo_fine_buys_more_moving_actors_only_when_the_model_is_informative() {
    let dir = temp_dir("demo");
    let informative = demo(&dir.join("informative"), "1");
    let uninformative = demo(&dir.join("uninformative"), "0");
    for results in [&informative, &uninformative] {
        for r in results.iter() {
            let (cost, budget) = (r["cost"].as_f64().unwrap(), r["budget"].as_f64().unwrap());
            // Every strategy spends (nearly) its whole budget; true costs may overshoot an
            // estimate only by what the model missed.
            assert!(
                cost > 0.9 * budget && cost <= 1.1 * budget,
                "{}: cost {cost} of {budget}",
                r["strategy"]
            );
        }
        // Fine-grained selection spreads the same budget over regions, not whole scenes.
        assert!(by(results, "fine")["regions"].as_u64() < by(results, "coarse")["regions"].as_u64());
    }
    let (a, b) = (moving_ratio(&informative), moving_ratio(&uninformative));
    assert!(a >= 1.15, "informative: fine buys only {a:.2}x the moving actors per cost of random scenes");
    assert!(b <= 1.0, "uninformative: the gap should close, fine still buys {b:.2}x");
    std::fs::remove_dir_all(&dir).unwrap();
}
