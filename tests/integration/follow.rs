//! Issue 16.2: `tessera worker replay --follow`. Logs appear in a directory while the worker
//! runs (written under a `.partial` name and renamed); the worker and the aggregator are each
//! kill -9ed and restarted; a torn log is quarantined with its reason; every scene is
//! committed exactly once, and a restarted worker re-sends no log it had checkpointed.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use tessera_message::{LogReader, LogWriter, OwnedMessage};

use crate::pipeline::scene_counts;
use crate::util::{poll_until, temp_dir, tessera, wait};

const LOGS: usize = 6;
const PER_LOG: usize = 10;

/// Splits the one log `tessera sim --predictions` wrote into `LOGS` logs of `PER_LOG` scenes,
/// `log-0.tpl` … in `staging`.
fn split_logs(pool: &Path, staging: &Path) -> Vec<PathBuf> {
    std::fs::create_dir_all(staging).unwrap();
    let file = File::open(pool.join("predictions/scenes-0000000000.tpl")).unwrap();
    let mut reader = LogReader::new(BufReader::new(file)).unwrap();
    let mut msg = OwnedMessage::zeroed(0);
    let mut logs = Vec::new();
    for n in 0..LOGS {
        let path = staging.join(format!("log-{n}.tpl"));
        let mut w = LogWriter::new(File::create(&path).unwrap()).unwrap();
        for _ in 0..PER_LOG {
            assert!(reader.read_into(&mut msg).unwrap(), "the pool has {} scenes", LOGS * PER_LOG);
            w.append(&msg.header, msg.payload()).unwrap();
        }
        w.finish().unwrap().flush().unwrap();
        logs.push(path);
    }
    logs
}

/// Moves a log into the followed directory as a writer should: `.partial`, then renamed.
fn deliver(log: &Path, watched: &Path) {
    let name = log.file_name().unwrap().to_str().unwrap();
    let partial = watched.join(format!("{name}.partial"));
    std::fs::copy(log, &partial).unwrap();
    std::fs::rename(&partial, watched.join(name)).unwrap();
}

fn aggregator(out: &Path, svc: &str) -> Child {
    tessera()
        .args(["aggregate", "--out", out.to_str().unwrap(), "--service", svc, "--roll-secs", "3600"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn follower(watched: &Path, svc: &str) -> Child {
    tessera()
        .args(["worker", "replay", "--service", svc, "--worker-id", "5", "--data", watched.to_str().unwrap()])
        .args(["--follow", "--poll-interval", "0.2", "--ack-timeout", "2", "--publish-timeout", "1"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The logs checkpointed so far.
fn checkpointed(watched: &Path) -> Vec<String> {
    let path = watched.join(".tessera-follow/checkpoint.json");
    let Ok(bytes) = std::fs::read(path) else { return Vec::new() };
    let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    v["logs"].as_object().unwrap().keys().cloned().collect()
}

/// Kills every process it holds when dropped: a failing test leaves no follower running.
struct Reaper(Vec<u32>);

impl Reaper {
    fn hold(&mut self, child: Child) -> Child {
        self.0.push(child.id());
        child
    }
}

impl Drop for Reaper {
    fn drop(&mut self) {
        for pid in &self.0 {
            let _ = Command::new("kill").args(["-9", &pid.to_string()]).stderr(Stdio::null()).status();
        }
    }
}

fn sigterm(child: &Child) {
    let pid = child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
}

fn kill9(mut child: Child) -> String {
    child.kill().unwrap();
    let o = child.wait_with_output().unwrap();
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn issue_16_follow_commits_every_scene_once_across_kills_and_quarantines_a_torn_log() {
    let dir = temp_dir("follow");
    std::fs::create_dir_all(&dir).unwrap();
    let (pool, staging, watched, out) =
        (dir.join("pool"), dir.join("staging"), dir.join("watched"), dir.join("dataset"));
    let o = tessera()
        .args(["sim", "--scenes", &(LOGS * PER_LOG).to_string(), "--out", pool.to_str().unwrap()])
        .arg("--predictions")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let logs = split_logs(&pool, &staging);
    std::fs::create_dir_all(&watched).unwrap();
    let svc = format!("follow{}", std::process::id());

    let mut reaper = Reaper(Vec::new());
    let agg = reaper.hold(aggregator(&out, &svc));
    let worker = reaper.hold(follower(&watched, &svc));
    deliver(&logs[0], &watched);
    deliver(&logs[1], &watched);
    poll_until("logs 0 and 1 checkpointed", || checkpointed(&watched).len() == 2);

    // kill -9 of the worker between logs; new logs arrive while it is down.
    let first_run = kill9(worker);
    deliver(&logs[2], &watched);
    deliver(&logs[3], &watched);
    let worker = reaper.hold(follower(&watched, &svc));
    poll_until("logs 2 and 3 checkpointed", || checkpointed(&watched).len() == 4);

    // kill -9 of the aggregator: what it held uncommitted (everything: it never rolls) is
    // gone; the worker keeps log 4 unacknowledged and re-sends it to the next aggregator.
    let _ = kill9(agg);
    deliver(&logs[4], &watched);
    std::thread::sleep(Duration::from_millis(800));
    assert_eq!(checkpointed(&watched).len(), 4, "nothing is checkpointed without an aggregator");
    let agg = reaper.hold(aggregator(&out, &svc));
    poll_until("log 4 checkpointed", || checkpointed(&watched).len() == 5);

    // A torn log (its writer crashed, and something renamed it anyway) and the last good one.
    let torn = watched.join("log-4b-torn.tpl");
    let bytes = std::fs::read(&logs[5]).unwrap();
    std::fs::write(staging.join("torn"), &bytes[..bytes.len() - 100]).unwrap();
    std::fs::rename(staging.join("torn"), &torn).unwrap();
    deliver(&logs[5], &watched);
    let quarantine = watched.join(".tessera-follow/quarantine");
    poll_until("log 5 checkpointed and the torn log quarantined", || {
        checkpointed(&watched).len() == LOGS && quarantine.join("log-4b-torn.tpl.reason.json").exists()
    });
    let reason: serde_json::Value =
        serde_json::from_slice(&std::fs::read(quarantine.join("log-4b-torn.tpl.reason.json")).unwrap())
            .unwrap();
    assert!(reason["reason"].as_str().unwrap().contains("torn record"), "{reason}");
    assert!(!torn.exists(), "the torn log left the followed directory");

    sigterm(&worker);
    let w = wait(worker, "the follower after SIGTERM");
    let second_run = String::from_utf8_lossy(&w.stderr).into_owned();
    assert!(w.status.success(), "SIGTERM stops the follower cleanly: {second_run}");
    sigterm(&agg);
    let a = wait(agg, "the aggregator after SIGTERM");
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));

    // The first run committed logs 0 and 1; the restarted one sent neither again.
    for n in 0..2 {
        assert!(first_run.contains(&format!("log-{n}.tpl: {PER_LOG} scenes committed")), "{first_run}");
        assert!(
            !second_run.contains(&format!("log-{n}.tpl")),
            "log {n} re-sent after the restart: {second_run}"
        );
    }
    for n in 2..LOGS {
        assert!(second_run.contains(&format!("log-{n}.tpl: {PER_LOG} scenes committed")), "{second_run}");
    }
    let expected: BTreeMap<u64, usize> = (0..(LOGS * PER_LOG) as u64).map(|i| (i, 1)).collect();
    assert_eq!(scene_counts(&out, "scenes"), expected, "every scene exactly once");
    std::fs::remove_dir_all(&dir).unwrap();
}
