//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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
