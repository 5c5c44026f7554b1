//! Issue 19 part 1, first step: a batch handed over through an object store. `tessera select
//! --out s3://…` writes the batch's three objects (the summary last, each put-if-absent) to a
//! real S3-compatible server started here (moto behind `tests/objectstore/s3.py`), and
//! `oracle`, `labels ingest` and `export` read it back by URI. Checked against the same
//! selection written to a local directory: the same bytes, the same ledger.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

use crate::scene_key::{ok, s};
use crate::util::{python, repo_root, temp_dir, tessera, wait};

const BUCKET: &str = "tessera";

/// The server, killed on drop.
struct Server {
    child: Child,
    url: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn script() -> PathBuf {
    repo_root().join("tests/objectstore/s3.py")
}

/// Starts the server (down for `down_s` after a SIGUSR1) and creates the bucket.
fn server(down_s: f64) -> Server {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut child = python()
        .arg(script())
        .args(["serve", &port.to_string(), &down_s.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert!(line.starts_with("listening"), "the S3 server did not start: {line:?}");
    // Keep reading what it prints (a closed pipe would kill it at its next line).
    std::thread::spawn(move || std::io::copy(&mut out, &mut std::io::sink()));
    let server = Server { child, url: format!("http://127.0.0.1:{port}") };
    ok(&s3(&server, &["mkbucket", &server.url, BUCKET]), "mkbucket");
    server
}

fn s3(_server: &Server, args: &[&str]) -> Output {
    python().arg(script()).args(args).output().unwrap()
}

/// `tessera` with the server's endpoint and test credentials in the environment.
fn tessera_s3(server: &Server) -> Command {
    let mut c = tessera();
    c.env("AWS_ENDPOINT", &server.url)
        .env("AWS_ALLOW_HTTP", "true")
        .env("AWS_ACCESS_KEY_ID", "test")
        .env("AWS_SECRET_ACCESS_KEY", "test")
        .env("AWS_REGION", "us-east-1");
    c
}

/// The bytes of object `key`, or `None`.
fn object(server: &Server, key: &str, dir: &Path) -> Option<Vec<u8>> {
    let out = dir.join("fetched");
    let o = s3(server, &["get", &server.url, BUCKET, key, s(&out)]);
    match o.status.code() {
        Some(0) => Some(std::fs::read(&out).unwrap()),
        Some(3) => None,
        _ => panic!("get {key}: {}", String::from_utf8_lossy(&o.stderr)),
    }
}

/// A small scored pool and its ground truth: (dataset, truth labels).
fn pool(dir: &Path, name: &str) -> (PathBuf, PathBuf) {
    let config = dir.join("sim-config.json");
    std::fs::write(&config, r#"{"anchor_rows": 10, "anchor_cols": 10}"#).unwrap();
    let sim = dir.join("sim");
    let mut c = tessera();
    c.args(["sim", "--scenes", "16", "--seed", "3", "--predictions", "--config", s(&config)]);
    ok(&c.args(["--out", s(&sim)]).output().unwrap(), "tessera sim");
    let svc = format!("ios{}{name}", std::process::id());
    let data = dir.join("data");
    let agg = tessera()
        .args(["aggregate", "--out", s(&data), "--service", &svc, "--idle-exit", "3"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let replay = tessera()
        .args([
            "worker",
            "replay",
            "--service",
            &svc,
            "--worker-id",
            "1",
            "--data",
            s(&sim.join("predictions")),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    ok(&wait(replay, "replay"), "worker replay");
    ok(&wait(agg, "aggregator"), "aggregator");
    (data, sim.join("labels"))
}

fn select(c: Command, data: &Path, out: &str) -> Output {
    let mut c = c;
    c.args(["select", "--data", s(data), "--budget", "30", "--strategy", "fine", "--no-reserve"])
        .args(["--batch-id", "it1", "--out", out])
        .output()
        .unwrap()
}

#[test]
fn issue_19_a_batch_goes_through_an_object_store_whole_and_comes_back_by_uri() {
    let dir = temp_dir("object-store");
    std::fs::create_dir_all(&dir).unwrap();
    let (data, truth) = pool(&dir, "a");
    let server = server(2.0);
    let remote = format!("s3://{BUCKET}/run-1/batches");

    // The same selection, locally and on the store: byte-identical files.
    let local = dir.join("batches");
    ok(&select(tessera(), &data, s(&local)), "select to a directory");
    let o = select(tessera_s3(&server), &data, &remote);
    let err = ok(&o, "select to s3");
    assert!(err.contains(&format!("{remote}/it1.parquet")), "{err}");
    for name in ["it1.parquet", "it1.jsonl"] {
        let there = object(&server, &format!("run-1/batches/{name}"), &dir).expect(name);
        assert_eq!(there, std::fs::read(local.join(name)).unwrap(), "{name}: the same bytes");
    }
    assert!(object(&server, "run-1/batches/it1.summary.json", &dir).is_some(), "the commit point");

    // An identical rerun is a no-op that says so.
    let again = ok(&select(tessera_s3(&server), &data, &remote), "select again");
    assert!(again.contains("already"), "{again}");

    // Oracle and ingest read the batch by URI; the ledger equals the local batch's.
    let answer = |batch: &str, out: &Path| {
        let o = tessera_s3(&server)
            .args(["oracle", "--batch", batch, "--truth", s(&truth), "--data", s(&data), "--out", s(out)])
            .output()
            .unwrap();
        ok(&o, "oracle");
    };
    let ingest = |batch: &str, labels: &Path, ledger: &Path| {
        let o = tessera_s3(&server)
            .args(["labels", "ingest", "--batch", batch, "--labels", s(labels), "--data", s(&data)])
            .args(["--ledger", s(ledger)])
            .output()
            .unwrap();
        ok(&o, "ingest");
    };
    let remote_batch = format!("{remote}/it1.parquet");
    let (a_local, a_remote) = (dir.join("answer-local.parquet"), dir.join("answer-remote.parquet"));
    answer(s(&local.join("it1.parquet")), &a_local);
    answer(&remote_batch, &a_remote);
    let (l_local, l_remote) = (dir.join("ledger-local"), dir.join("ledger-remote"));
    ingest(s(&local.join("it1.parquet")), &a_local, &l_local);
    ingest(&remote_batch, &a_remote, &l_remote);
    let state = |d: &Path| {
        let mut st = tessera_labels::LedgerDir::open(d).unwrap().0.read().unwrap();
        st.entries.iter_mut().for_each(|e| e.recorded_at = 0);
        st
    };
    let (from_local, from_remote) = (state(&l_local), state(&l_remote));
    assert!(!from_local.entries.is_empty());
    assert_eq!(from_remote.entries, from_local.entries, "the same ledger rows");
    assert_eq!(from_remote.labels, from_local.labels, "the same labels");

    // A labeling tool's tasks straight into the bucket its cloud storage imports from: the
    // same files as a local export; a rerun writes nothing.
    let export = |batch: &str, out: &str| {
        let o = tessera_s3(&server)
            .args(["export", "--batch", batch, "--data", s(&data), "--format", "label-studio", "--out", out])
            .output()
            .unwrap();
        ok(&o, "export")
    };
    let tasks = dir.join("tasks");
    export(s(&local.join("it1.parquet")), s(&tasks));
    let remote_tasks = format!("s3://{BUCKET}/run-1/tasks");
    export(&remote_batch, &remote_tasks);
    for name in ["tasks.json", "labeling-config.xml"] {
        let there = object(&server, &format!("run-1/tasks/{name}"), &dir).expect(name);
        assert_eq!(there, std::fs::read(tasks.join(name)).unwrap(), "{name}");
    }
    assert!(export(&remote_batch, &remote_tasks).contains("unchanged"), "a rerun writes nothing");

    // A batch without its summary was never committed: refused by readers, rewritten by a
    // rerun of the selection.
    ok(&s3(&server, &["delete", &server.url, BUCKET, "run-1/batches/it1.summary.json"]), "delete");
    let o = tessera_s3(&server)
        .args(["oracle", "--batch", &remote_batch, "--truth", s(&truth), "--data", s(&data)])
        .args(["--out", s(&dir.join("never.parquet"))])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("never committed"), "{stderr}");
    let err = ok(&select(tessera_s3(&server), &data, &remote), "select after a torn batch");
    assert!(!err.contains("already"), "written again: {err}");
    assert!(object(&server, "run-1/batches/it1.summary.json", &dir).is_some());
    // Torn again, and rerun with other inputs: nothing is deleted or overwritten; the error
    // says what is there and what to do.
    let parquet_before = object(&server, "run-1/batches/it1.parquet", &dir).unwrap();
    ok(&s3(&server, &["delete", &server.url, BUCKET, "run-1/batches/it1.summary.json"]), "delete");
    let mut other = tessera_s3(&server);
    other.args(["select", "--data", s(&data), "--budget", "12", "--strategy", "fine", "--no-reserve"]);
    let o = other.args(["--batch-id", "it1", "--out", &remote]).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("exists without its batch's summary"), "{stderr}");
    assert_eq!(object(&server, "run-1/batches/it1.parquet", &dir).unwrap(), parquet_before, "left as it was");

    // Two selections race for one batch id with different budgets: put-if-absent lets exactly
    // one commit; the other is refused, and what is there is the winner's whole batch.
    let race = format!("s3://{BUCKET}/run-3/batches");
    let racer = |budget: &str| {
        let mut c = tessera_s3(&server);
        c.args(["select", "--data", s(&data), "--budget", budget, "--strategy", "fine", "--no-reserve"])
            .args(["--batch-id", "it1", "--out", &race])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c.spawn().unwrap()
    };
    let (a, b) = (racer("20"), racer("25"));
    let (a, b) = (wait(a, "racer a"), wait(b, "racer b"));
    assert_eq!(
        [a.status.success(), b.status.success()].iter().filter(|w| **w).count(),
        1,
        "exactly one commits:\n{}\n{}",
        String::from_utf8_lossy(&a.stderr),
        String::from_utf8_lossy(&b.stderr)
    );
    let loser = if a.status.success() { &b } else { &a };
    let why = String::from_utf8_lossy(&loser.stderr);
    assert!(
        why.contains("exists without its batch's summary")
            || why.contains("already exists")
            || why.contains("clash"),
        "{why}"
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&object(&server, "run-3/batches/it1.summary.json", &dir).unwrap()).unwrap();
    let won = if a.status.success() { 20.0 } else { 25.0 };
    assert_eq!(summary["budget"].as_f64(), Some(won), "the summary is the winner's");

    // The server restarted just as a selection writes: its requests are retried and the
    // batch lands whole.
    let restarted = format!("s3://{BUCKET}/run-2/batches");
    restart_listener(&server);
    ok(&select(tessera_s3(&server), &data, &restarted), "select across a server restart");
    for name in ["it1.parquet", "it1.jsonl", "it1.summary.json"] {
        assert!(object(&server, &format!("run-2/batches/{name}"), &dir).is_some(), "{name}");
    }
    assert_eq!(
        object(&server, "run-2/batches/it1.parquet", &dir).unwrap(),
        std::fs::read(local.join("it1.parquet")).unwrap()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_19_bad_object_store_locations_are_refused_naming_them() {
    let dir = temp_dir("object-store-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let (data, _) = pool(&dir, "b");
    let server = server(1.0);
    let cases = [
        ("gs://bucket/b", "gs://bucket/b: the scheme gs:// is not supported"),
        ("s3:///b", "no bucket: expected s3://BUCKET/PREFIX"),
        ("s3://no-such-bucket/b", "writing s3://no-such-bucket/b/it1.parquet"),
    ];
    for (out, message) in cases {
        let o = select(tessera_s3(&server), &data, out);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{out} was accepted");
        assert!(stderr.contains(message), "{out}: expected {message:?} in:\n{stderr}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Sends SIGUSR1 to the server (its listener goes down for a while, objects kept).
fn restart_listener(server: &Server) {
    let o = Command::new("kill").args(["-USR1", &server.child.id().to_string()]).output().unwrap();
    assert!(o.status.success());
    // The listener is down once the signal is handled (within milliseconds).
    std::thread::sleep(std::time::Duration::from_millis(200));
}
