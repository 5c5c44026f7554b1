//! Operating the aggregator (issue 15, item 12): one aggregator per dataset, a lock that a
//! killed aggregator does not leave behind, and the `--repair` recovery from a deleted
//! committed file. Every wait has a watchdog; no test asserts a runtime.

use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use tessera_aggregate::{Added, Dataset, DatasetConfig, LOCK_FILE};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_message::decode;
use tessera_score::Scorer;
use tessera_sim::{SimConfig, Simulator, encode_scene};
use tessera_testkit::parquet_files_under;

use crate::util::{temp_dir, tessera};

const WATCHDOG: Duration = Duration::from_secs(240);

fn service(name: &str) -> String {
    format!("ops{}{name}", std::process::id())
}

fn aggregate(out: &Path, svc: &str, idle_secs: &str) -> std::process::Command {
    let mut c = tessera();
    c.args(["aggregate", "--out", out.to_str().unwrap(), "--service", svc, "--idle-exit", idle_secs]);
    c
}

/// Waits until the dataset's lock file holds `child`'s PID (it has opened the dataset).
fn wait_for_lock(out: &Path, child: &mut Child) {
    let start = Instant::now();
    let pid = child.id().to_string();
    while std::fs::read_to_string(out.join(LOCK_FILE)).map(|s| s.trim().to_owned()).ok() != Some(pid.clone())
    {
        assert!(child.try_wait().unwrap().is_none(), "the first aggregator exited early");
        assert!(start.elapsed() < WATCHDOG, "watchdog: the aggregator never locked {}", out.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn issue_15_12_a_second_aggregator_is_refused_naming_the_first_and_a_killed_one_leaves_no_lock() {
    let dir = temp_dir("ops-lock");
    let out = dir.join("dataset");
    let svc = service("lock");
    let mut first = aggregate(&out, &svc, "600").stderr(Stdio::null()).spawn().unwrap();
    wait_for_lock(&out, &mut first);
    let o = aggregate(&out, &format!("{svc}b"), "0.1").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "refused as a request: {err}");
    assert!(err.contains(&format!("PID {}", first.id())) && err.contains(&*out.to_string_lossy()), "{err}");
    assert!(err.contains("in use by another aggregator"), "{err}");
    // SIGKILL: no chance to clean up; the OS drops the lock with the process.
    first.kill().unwrap();
    first.wait().unwrap();
    let o = aggregate(&out, &format!("{svc}c"), "0.1").output().unwrap();
    assert!(o.status.success(), "after a kill -9 the dataset opens: {}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_15_12_repair_forgets_a_commit_whose_file_was_deleted() {
    let dir = temp_dir("ops-repair");
    let out = dir.join("dataset");
    let mut config = SimConfig::default();
    (config.anchor_rows, config.anchor_cols) = (40, 40);
    let sim = Simulator::new(config, 11).unwrap();
    let msgs: Vec<_> = (0..4).map(|i| encode_scene(&sim, &sim.scene(i), 0, i, "sim-v1").unwrap()).collect();
    let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
    let mut add = |ds: &mut Dataset, m: &tessera_message::OwnedMessage| {
        let v = decode(&m.header, m.payload()).unwrap();
        ds.add(&v, &scorer.score(&v).unwrap(), Instant::now()).unwrap()
    };
    let (mut ds, _) = Dataset::open(DatasetConfig::new(&out)).unwrap();
    add(&mut ds, &msgs[0]);
    add(&mut ds, &msgs[1]);
    ds.commit_all().unwrap(); // commit 0
    add(&mut ds, &msgs[2]);
    add(&mut ds, &msgs[3]);
    ds.commit_all().unwrap(); // commit 1
    drop(ds);
    let deleted = parquet_files_under(&out.join("regions"))
        .into_iter()
        .find(|f| f.ends_with("part-00000001.parquet"))
        .unwrap();
    std::fs::remove_file(&deleted).unwrap();
    let rel = deleted.strip_prefix(&out).unwrap().to_string_lossy().into_owned();
    let o = aggregate(&out, &service("repair"), "0.1").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains(&rel) && err.contains("commit 1") && err.contains("--repair"), "{err}");
    let o = tessera().args(["aggregate", "--out", out.to_str().unwrap(), "--repair"]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{text}");
    assert!(text.contains("forgot commit 1 (2 scenes)") && text.contains(&rel), "{text}");
    assert!(text.contains("1 of 2 commits forgotten, 2 scenes to send again"), "{text}");
    let help = String::from_utf8_lossy(&tessera().args(["aggregate", "--help"]).output().unwrap().stdout)
        .into_owned();
    assert!(help.contains("--repair"), "documented in --help: {help}");
    // The dataset opens, without commit 1's scenes; sending them again commits them once.
    let (mut ds, rec) = Dataset::open(DatasetConfig::new(&out)).unwrap();
    assert_eq!(rec.scenes, 2);
    assert_eq!(add(&mut ds, &msgs[2]), Added::Accepted);
    assert_eq!(add(&mut ds, &msgs[3]), Added::Accepted);
    assert_eq!(add(&mut ds, &msgs[0]), Added::Duplicate);
    ds.commit_all().unwrap();
    drop(ds);
    for table in ["scenes", "regions", "detections"] {
        assert_eq!(
            parquet_files_under(&out.join(table)).len(),
            2,
            "{table}: commit 0 and the re-sent scenes"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
