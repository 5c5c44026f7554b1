//! The follower against real logs: the completion rule, the checkpoint across restarts,
//! and the quarantine of torn, undecodable, empty and rewritten logs.

use std::io::Write;
use std::path::Path;
use std::time::Duration;

use tessera_follow::{FollowConfig, Follower, Next, WatchMode};
use tessera_message::{LogWriter, OwnedMessage};
use tessera_testkit::TempDir;
use tessera_transport::synthetic::{self, Preset};

/// Writes a log of `n` synthetic scenes (worker `w`, indices from `first`) to `path`.
fn write_log(path: &Path, w: u32, first: u64, n: u64) -> u64 {
    let mut log = LogWriter::new(std::fs::File::create(path).unwrap()).unwrap();
    for i in first..first + n {
        let m = OwnedMessage::encode(&synthetic::meta(5, w, i), Preset::Small.dims(i), |e| {
            synthetic::fill(e, 5, synthetic::scene_id(w, i))
        })
        .unwrap();
        log.append(&m.header, m.payload()).unwrap();
    }
    log.finish().unwrap().flush().unwrap();
    std::fs::metadata(path).unwrap().len()
}

fn config(dir: &Path) -> FollowConfig {
    FollowConfig { poll: Duration::from_millis(10), mode: WatchMode::Poll, ..FollowConfig::new(dir) }
}

/// Drains every log the follower hands out now.
fn drain(f: &mut Follower) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    while let Next::Log(log, summary) = f.next(Duration::from_millis(1)).unwrap() {
        out.push((log.name, summary.records));
    }
    out
}

fn quarantined(dir: &Path) -> Vec<String> {
    let q = dir.join(".tessera-follow/quarantine");
    let mut names: Vec<_> = std::fs::read_dir(q)
        .map(|d| d.map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    names.sort();
    names
}

#[test]
fn logs_are_handed_out_once_in_order_and_a_partial_log_waits_for_its_rename() {
    let dir = TempDir::new("follow-order");
    write_log(&dir.path().join("b.tpl"), 1, 10, 2);
    write_log(&dir.path().join("a.tpl"), 1, 0, 3);
    write_log(&dir.path().join("c.tpl.partial"), 1, 20, 4);
    let mut f = Follower::open(config(dir.path())).unwrap();
    assert_eq!(drain(&mut f), vec![("a.tpl".into(), 3), ("b.tpl".into(), 2)]);
    assert_eq!(drain(&mut f), vec![], "handed-out logs are not handed out again");
    std::fs::rename(dir.path().join("c.tpl.partial"), dir.path().join("c.tpl")).unwrap();
    assert_eq!(drain(&mut f), vec![("c.tpl".into(), 4)]);
}

#[test]
fn a_restart_resends_only_what_was_not_acknowledged() {
    let dir = TempDir::new("follow-restart");
    for (i, name) in ["a.tpl", "b.tpl", "c.tpl"].iter().enumerate() {
        write_log(&dir.path().join(name), 2, 10 * i as u64, 2);
    }
    let mut f = Follower::open(config(dir.path())).unwrap();
    let mut handed = Vec::new();
    while let Next::Log(log, s) = f.next(Duration::from_millis(1)).unwrap() {
        handed.push((log, s));
    }
    assert_eq!(handed.len(), 3);
    // a and c are acknowledged; b is not when the process "dies".
    f.acknowledged(&handed[0].0, handed[0].1.records).unwrap();
    f.acknowledged(&handed[2].0, handed[2].1.records).unwrap();
    drop(f);
    let mut f = Follower::open(config(dir.path())).unwrap();
    assert_eq!(f.checkpoint().len(), 2);
    assert_eq!(drain(&mut f), vec![("b.tpl".into(), 2)]);
    // A log removed from the directory leaves the checkpoint at the next acknowledgement.
    std::fs::remove_file(dir.path().join("a.tpl")).unwrap();
    f.acknowledged(&handed[1].0, 2).unwrap();
    assert_eq!(f.checkpoint().len(), 2);
    assert!(f.checkpoint().get("a.tpl").is_none());
}

#[test]
fn torn_undecodable_and_empty_logs_are_quarantined_whole_with_a_reason() {
    let dir = TempDir::new("follow-quarantine");
    let good = write_log(&dir.path().join("a-good.tpl"), 3, 0, 2);
    let torn = write_log(&dir.path().join("b-torn.tpl"), 3, 10, 3);
    std::fs::OpenOptions::new()
        .write(true)
        .open(dir.path().join("b-torn.tpl"))
        .unwrap()
        .set_len(torn - 24)
        .unwrap();
    // A record whose framing is intact but whose message does not decode: after the 16-byte
    // file header and the 8-byte record length, the message header's magic is overwritten.
    let bad = dir.path().join("c-bad.tpl");
    write_log(&bad, 3, 20, 1);
    let mut bytes = std::fs::read(&bad).unwrap();
    bytes[16 + 8..16 + 8 + 4].copy_from_slice(&[0xff; 4]);
    std::fs::write(&bad, bytes).unwrap();
    write_log(&dir.path().join("d-empty.tpl"), 3, 30, 0);
    let mut f = Follower::open(config(dir.path())).unwrap();
    assert_eq!(drain(&mut f), vec![("a-good.tpl".into(), 2)]);
    assert_eq!(f.quarantined(), 3);
    let q = quarantined(dir.path());
    assert_eq!(
        q,
        vec![
            "b-torn.tpl",
            "b-torn.tpl.reason.json",
            "c-bad.tpl",
            "c-bad.tpl.reason.json",
            "d-empty.tpl",
            "d-empty.tpl.reason.json"
        ]
    );
    let reason = |name: &str| -> String {
        let path = dir.path().join(".tessera-follow/quarantine").join(format!("{name}.reason.json"));
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
        v["reason"].as_str().unwrap().to_owned()
    };
    assert!(reason("b-torn.tpl").contains("torn record"), "{}", reason("b-torn.tpl"));
    assert!(reason("c-bad.tpl").contains("record 0"), "{}", reason("c-bad.tpl"));
    assert!(reason("d-empty.tpl").contains("no records"), "{}", reason("d-empty.tpl"));
    assert_eq!(std::fs::metadata(dir.path().join("a-good.tpl")).unwrap().len(), good);
}

#[test]
fn a_log_rewritten_after_its_acknowledgement_is_quarantined_not_resent() {
    let dir = TempDir::new("follow-rewritten");
    let path = dir.path().join("a.tpl");
    write_log(&path, 4, 0, 2);
    let mut f = Follower::open(config(dir.path())).unwrap();
    let Next::Log(log, s) = f.next(Duration::from_millis(1)).unwrap() else { panic!("a log") };
    f.acknowledged(&log, s.records).unwrap();
    write_log(&path, 4, 0, 3); // rewritten in place, longer
    assert_eq!(drain(&mut f), vec![]);
    assert_eq!(quarantined(dir.path()), vec!["a.tpl", "a.tpl.reason.json"]);
}

#[test]
fn a_missing_directory_is_refused_at_open() {
    let dir = TempDir::new("follow-missing");
    let err = Follower::open(config(&dir.path().join("nope"))).unwrap_err();
    assert!(err.to_string().contains("does not exist"), "{err}");
}
