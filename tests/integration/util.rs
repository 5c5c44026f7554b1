//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

/// Generous: a watchdog, not a performance bound.
pub const WATCHDOG: Duration = Duration::from_secs(240);

/// Waits for a child under the [`WATCHDOG`]; panics (after killing it) if it does not finish.
pub fn wait(child: Child, what: &str) -> Output {
    wait_until(child, what, Instant::now() + WATCHDOG)
}

/// Waits for a child until `deadline`; panics (after killing it) if it does not finish by then.
pub fn wait_until(mut child: Child, what: &str, deadline: Instant) -> Output {
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!("watchdog: {what} did not finish; stderr:\n{}", String::from_utf8_lossy(&out.stderr));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits for a child's exit status under the [`WATCHDOG`] (its output stays unread); panics
/// (after killing it) if it does not finish.
pub fn exit_status(child: &mut Child, what: &str) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if start.elapsed() > WATCHDOG {
            let _ = child.kill();
            panic!("watchdog: {what} did not finish");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Polls `done` every 50 ms until it holds; panics after the [`WATCHDOG`].
pub fn poll_until(what: &str, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < WATCHDOG, "watchdog: {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The built `tessera` binary.
pub fn tessera() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tessera"))
}

/// Runs `tessera` with arguments and returns its output.
pub fn run(args: &[&str]) -> Output {
    tessera().args(args).output().expect("tessera runs")
}

/// The repository root (for `schemas/`).
pub fn repo_root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// `schemas/tables/<name>.json`.
pub fn table_spec_path(name: &str) -> PathBuf {
    repo_root().join("schemas").join("tables").join(format!("{name}.json"))
}

/// A fresh, empty temporary directory unique to this process and name.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tessera-it-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The Python interpreter of the test environment (`TESSERA_PYTHON`, else `.venv/bin/python`).
/// Missing is a failure with instructions, never a skip.
pub fn python() -> Command {
    let path = std::env::var_os("TESSERA_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv/bin/python"));
    assert!(
        path.exists(),
        "no Python at {} — run ./scripts/test (it creates .venv) or set TESSERA_PYTHON",
        path.display()
    );
    Command::new(path)
}
