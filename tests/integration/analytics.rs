//! `docs/analytics.md` (issue 18, item 3): every DuckDB, Polars and pyarrow recipe runs as
//! written on a demo's output and agrees with a second computation and with the demo's own
//! `comparison.json` (`tests/readers/run_recipes.py` holds the checks).

use crate::util::{python, repo_root, temp_dir, tessera, wait};

#[test]
fn issue_18_analytics_recipes_run_on_the_demo_output_and_agree_with_it() {
    let dir = temp_dir("analytics");
    let out = dir.join("demo");
    let demo = tessera()
        .args(["demo", "--scenes", "300", "--budget", "100", "--out", out.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let o = wait(demo, "tessera demo");
    assert!(o.status.success(), "demo failed: {}", String::from_utf8_lossy(&o.stderr));
    let o = python()
        .arg(repo_root().join("tests/readers/run_recipes.py"))
        .arg(repo_root().join("docs/analytics.md"))
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "recipes failed:\n{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(stdout.lines().filter(|l| l.ends_with("checked")).count(), 6, "{stdout}");
    std::fs::remove_dir_all(&dir).unwrap();
}
