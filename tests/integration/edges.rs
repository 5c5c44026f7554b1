//! Edges of the command line: missing, partial or wrong input refused, with the exit code of
//! its domain (`src/exit.rs`).

use crate::util::{run, temp_dir};

#[test]
fn issue_15_4_a_loop_over_a_missing_ground_truth_is_refused() {
    let dir = temp_dir("issue-15-4-loop");
    let truth = dir.join("does-not-exist");
    let o = run(&[
        "loop",
        "--data",
        dir.join("data").to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
        "--initial",
        "0",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "a user error: {err}");
    assert!(err.contains("no such directory") && err.contains("does-not-exist"), "{err}");
    assert!(!dir.join("out/manifest").exists(), "no manifest presents unlabeled regions as labeled");
    std::fs::create_dir_all(&truth).unwrap();
    let o = run(&[
        "loop",
        "--data",
        "d",
        "--truth",
        truth.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no labels files"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_15_8_a_zero_budget_is_refused() {
    let dir = temp_dir("issue-15-8-budget");
    let o =
        run(&["select", "--data", dir.to_str().unwrap(), "--budget", "0", "--out", dir.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("--budget must be greater than 0"), "{err}");
    assert!(!dir.exists(), "nothing written");
}

/// Issue 15, item 10: a Parquet error was printed three times ("reading parquet F: Parquet
/// error: X: Parquet error: X"), because errors quote their cause and also expose it.
#[test]
fn issue_15_10_each_cause_is_printed_once() {
    let dir = temp_dir("issue-15-10-once");
    std::fs::create_dir_all(dir.join("truth")).unwrap();
    std::fs::write(dir.join("truth/labels.parquet"), "not parquet at all").unwrap();
    let p = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let o = run(&["loop", "--truth", &p("truth"), "--data", &p("data"), "--out", &p("out")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("labels.parquet"), "{err}");
    assert_eq!(err.matches("Corrupt footer").count(), 1, "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 15, item 10: `--budget -5` got clap's "unexpected argument '-5'"; it now reaches the
/// budget's own validation. A missing `--data` directory is named as missing.
#[test]
fn issue_15_10_a_negative_budget_gets_the_budgets_own_message() {
    let dir = temp_dir("issue-15-10-budget");
    let p = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let o = run(&["select", "--data", &p("data"), "--budget", "-5", "--out", &p("out")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "a refused value, not a usage error: {err}");
    assert!(!err.contains("unexpected argument") && err.contains("--budget") && err.contains("-5"), "{err}");
    std::fs::create_dir_all(&dir).unwrap();
    let o = run(&["select", "--data", &p("no-such-dataset"), "--budget", "5", "--out", &p("out")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no-such-dataset") && !err.contains("no committed"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
