//! The Python worker (`python/tessera_worker`) against the Rust subscriber. These tests need
//! the interpreter from `TESSERA_PYTHON` or `<repo>/.venv/bin/python` with
//! `iceoryx2==0.10.0` and numpy, and fail (never skip) without it.

mod common;

use std::process::Stdio;

use common::*;
use tessera_transport::synthetic::Preset;
use tessera_transport::{SceneSubscriber, TransportConfig};

#[test]
fn python_unit_tests_pass() {
    let out = python_command()
        .args(["-m", "unittest", "discover", "-s"])
        .arg(repo_root().join("python/tests"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .expect("running the Python unit tests");
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "python -m unittest failed:\n{text}");
}

#[test]
fn python_config_mirrors_the_rust_defaults() {
    let out = python_command()
        .args(["-c", "from tessera_worker.config import _main; _main()"])
        .output()
        .expect("running python");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON from tessera_worker.config");
    let rust = TransportConfig::default();
    assert_eq!(py["config"], serde_json::to_value(&rust).unwrap(), "TransportConfig defaults differ");
    assert_eq!(
        py["options"],
        serde_json::to_value(rust.service_options()).unwrap(),
        "service options differ"
    );
}

#[test]
fn rust_and_python_workers_arrive_bit_identical() {
    let _w = Watchdog::new("rust_and_python");
    for (preset, name, count) in [(Preset::Small, "small", 20u64), (Preset::Standard, "standard", 4)] {
        let config = unique_config();
        let mut sub = SceneSubscriber::open(&config, "aggregator").unwrap();
        let rust = spawn_rust(&config, 1, 77, 10, count, name, 0);
        let py = spawn_python(&config, 2, 77, 10, count, name, 0);
        let n = count as usize;
        let r = collect(&mut sub, 77, preset, |r| r.count(1) == n && r.count(2) == n, |_| true, |_, _| {});
        rust.finish();
        py.finish();
        r.assert_clean(); // every field of every scene checked bit for bit
        assert_eq!(r.scene_ids.len(), 2 * n, "{name}");
    }
}

#[test]
fn a_python_worker_is_back_pressured_and_loses_nothing() {
    let _w = Watchdog::new("python_backpressure");
    let config = TransportConfig { subscriber_buffer: 2, max_in_flight: 2, ..unique_config() };
    let mut sub = SceneSubscriber::open(&config, "aggregator").unwrap();
    let count = 30u64;
    let py = spawn_python(&config, 3, 8, 0, count, "small", 0);
    let r = collect(
        &mut sub,
        8,
        Preset::Small,
        |r| r.count(3) == count as usize,
        |_| true,
        |_, _| std::thread::sleep(std::time::Duration::from_millis(25)),
    );
    let line = py.finish();
    r.assert_clean();
    // The publisher resent scenes that found the buffer full (DiscardData + resend) and the
    // resent copies arrived intact (checked above).
    assert!(summary_value(&line, "resends") > 0.0, "expected resends under backpressure: {line}");
}
