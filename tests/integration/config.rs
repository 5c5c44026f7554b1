//! `tessera.toml` (issue 16, item 3): the printed defaults, the check, and each layer of
//! defaults < file < environment < flag observed through what a real command does.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use tessera_config::{Config, Layers};

use crate::util::{temp_dir, tessera, wait};

/// `tessera` with no configuration from the test's own environment.
fn clean() -> Command {
    let mut c = tessera();
    for (k, _) in std::env::vars_os() {
        if k.to_string_lossy().starts_with("TESSERA_") && k != "TESSERA_LOG" {
            c.env_remove(k);
        }
    }
    c
}

fn output(c: &mut Command) -> Output {
    wait(c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("tessera starts"), "tessera")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn issue_16_config_default_prints_a_file_that_checks_and_loads_to_the_defaults() {
    let dir = temp_dir("config-default");
    let o = output(clean().args(["config", "default"]));
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    // Every key is commented (the file is a reference), and the file is the defaults.
    assert!(text.lines().filter(|l| l.starts_with('#')).count() > 30, "{text}");
    let loaded = tessera_config::load(&Layers { file: Some(("printed".into(), text.clone())), env: vec![] });
    assert_eq!(loaded.unwrap().config, Config::default());
    let file = write(&dir, "tessera.toml", &text);
    let o = output(clean().args(["config", "check", s(&file)]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("valid; keys set: aggregate.max_pending"));
    // An empty file is valid too: all defaults.
    let empty = write(&dir, "empty.toml", "");
    let o = output(clean().args(["config", "check", s(&empty)]));
    assert!(String::from_utf8_lossy(&o.stdout).contains("keys set: none (all defaults)"), "{o:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_16_config_check_reports_every_problem_at_once_with_key_paths() {
    let dir = temp_dir("config-check");
    let bad = write(
        &dir,
        "bad.toml",
        "[transport]\nmax_slice_len = 8\npublish_timout_ms = 5\n\n[aggregate]\nroll_secs = nan\n\n\
         [cost]\nper_actor = inf\n\n[grid]\nrows = \"twenty\"\n\n[select]\nreserve_quantile = -inf\n",
    );
    let o = output(clean().args(["config", "check", s(&bad)]));
    assert_eq!(o.status.code(), Some(1), "a user error: {}", stderr(&o));
    let err = stderr(&o);
    let f = s(&bad);
    for line in [
        format!(
            "{f}:3:1: transport.publish_timout_ms: unknown key (did you mean transport.publish_timeout_ms?)"
        ),
        format!("{f}:6:1: aggregate.roll_secs: NaN is not a finite number"),
        format!("{f}:9:1: cost.per_actor: inf is not a finite number"),
        format!("{f}:12:1: grid.rows: expected integer, found string"),
        format!("{f}:15:1: select.reserve_quantile: -inf is not a finite number"),
    ] {
        assert!(err.contains(&line), "no {line:?} in\n{err}");
    }
    assert!(err.contains("invalid configuration (5 problems)"), "{err}");
    // With the types right, the range checks are reported together, max_slice_len among them.
    let ranges =
        write(&dir, "ranges.toml", "[transport]\nmax_slice_len = 8\ntick_ms = 0\n[grid]\ncols = 5000\n");
    let err = stderr(&output(clean().args(["config", "check", s(&ranges)])));
    for key in ["transport.max_slice_len", "transport.tick_ms", "grid.cols"] {
        assert!(err.contains(&format!(": {key}: ")), "no {key} in\n{err}");
    }
    // A syntax error names its line; a missing file is the user's error too.
    let broken = write(&dir, "broken.toml", "[select]\nseed = = 1\n");
    let o = output(clean().args(["config", "check", s(&broken)]));
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains(&format!("{}:2:", s(&broken))), "{}", stderr(&o));
    let o = output(clean().args(["config", "check", s(&dir.join("missing.toml"))]));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("missing.toml"), "{}", stderr(&o));
    // A command that reads the configuration refuses the same problems, environment included,
    // before doing anything.
    let o = output(
        clean()
            .args(["--config", s(&bad), "select", "--data", s(&dir), "--budget", "1", "--out", s(&dir)])
            .env("TESSERA_AGGREGATE__ROLL_SCENES", "lots")
            .env("TESSERA_GRID_ROWS", "4"),
    );
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains("invalid configuration (7 problems)"), "{err}");
    assert!(err.contains(
        "environment TESSERA_AGGREGATE__ROLL_SCENES: aggregate.roll_scenes: value is not a TOML value"
    ));
    assert!(err.contains(
        "environment TESSERA_GRID_ROWS: names no configuration key (did you mean TESSERA_GRID__ROWS?)"
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

fn service(name: &str) -> String {
    format!("itc{}{name}", std::process::id())
}

/// Removes what iceoryx2 leaves in /dev/shm of a finished pipeline `svc` (its 16-byte
/// global management file), once every process of it has exited.
fn remove_shm(svc: &str) {
    let prefix = format!("{svc}_");
    for e in std::fs::read_dir("/dev/shm").into_iter().flatten().flatten() {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Runs an aggregator and one simulated worker, both with `config` (a tessera.toml; the
/// worker with the simulator config `sim`), until `scenes` are committed.
fn pipeline(config: &Path, sim: &Path, out: &Path, scenes: u64) -> (Output, Output) {
    let agg = clean()
        .args(["--config", s(config), "aggregate", "--out", s(out)])
        .args(["--expect", &scenes.to_string(), "--idle-exit", "120"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let worker = output(
        clean().args(["--config", s(config), "worker", "sim", "--scenes", &scenes.to_string()]).args([
            "--seed",
            "9",
            "--config",
            s(sim),
        ]),
    );
    (wait(agg, "aggregator"), worker)
}

fn sim_config(dir: &Path, anchors: u32) -> PathBuf {
    write(dir, "sim.json", &format!(r#"{{"anchor_rows": {anchors}, "anchor_cols": {anchors}}}"#))
}

/// The `summary.json` of the one batch in `out`.
fn summary(out: &Path) -> serde_json::Value {
    let files: Vec<_> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".summary.json"))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    serde_json::from_str(&std::fs::read_to_string(&files[0]).unwrap()).unwrap()
}

#[test]
fn issue_16_precedence_default_file_env_flag_through_aggregate_and_select() {
    let dir = temp_dir("config-precedence");
    let data = dir.join("dataset");
    // The file sets the aggregator's grid and the selection's defaults.
    let file = write(
        &dir,
        "tessera.toml",
        &format!(
            "[transport]\nservice = \"{}\"\n[grid]\nrows = 4\ncols = 4\n[select]\nstrategy = \"coarse\"\nseed = 7\n[cost]\nper_actor = 2.0\n",
            service("prec")
        ),
    );
    let (agg, worker) = pipeline(&file, &sim_config(&dir, 50), &data, 12);
    assert!(worker.status.success(), "{}", stderr(&worker));
    assert!(agg.status.success(), "{}", stderr(&agg));
    let select = |name: &str, c: &mut Command| {
        let out = dir.join(name);
        let o = output(c.args(["select", "--data", s(&data), "--budget", "40", "--out", s(&out)]));
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let v = summary(&out);
        (
            v["strategy"].as_str().unwrap().to_owned(),
            v["seed"].as_u64().unwrap(),
            v["cost_model"]["per_actor"].as_f64().unwrap(),
            v["grid"].as_str().unwrap().to_owned(),
        )
    };
    let cfg = s(&file);
    // Defaults: no file, no environment, no flag.
    assert_eq!(select("default", &mut clean()), ("fine".into(), 0, 1.0, "4x4".into()));
    // The file, by --config and by TESSERA_CONFIG; the aggregator's grid came from it.
    let from_file = ("coarse".to_owned(), 7, 2.0, "4x4".to_owned());
    assert_eq!(select("file", clean().args(["--config", cfg])), from_file);
    assert_eq!(select("file-env", clean().env("TESSERA_CONFIG", cfg)), from_file);
    // --config wins over TESSERA_CONFIG (which names a file that would fail).
    let c = &mut clean();
    c.env("TESSERA_CONFIG", dir.join("missing.toml")).args(["--config", cfg]);
    assert_eq!(select("file-flag", c), from_file);
    // The environment over the file.
    let env = |c: &mut Command| {
        c.args(["--config", cfg])
            .env("TESSERA_SELECT__STRATEGY", "random-scenes")
            .env("TESSERA_COST__PER_ACTOR", "3");
    };
    let c = &mut clean();
    env(c);
    assert_eq!(select("env", c), ("random-scenes".into(), 7, 3.0, "4x4".into()));
    // The flags over both.
    let cost = write(&dir, "cost.json", r#"{"per_actor": 4.0}"#);
    let c = &mut clean();
    env(c);
    let out = dir.join("flag");
    let o = output(c.args(["select", "--data", s(&data), "--budget", "40", "--out", s(&out)]).args([
        "--strategy",
        "random-regions",
        "--seed",
        "11",
        "--cost-model",
        s(&cost),
    ]));
    assert!(o.status.success(), "{}", stderr(&o));
    let v = summary(&out);
    assert_eq!(
        (v["strategy"].as_str(), v["seed"].as_u64(), v["cost_model"]["per_actor"].as_f64()),
        (Some("random-regions"), Some(11), Some(4.0))
    );
    // `config show` names each value's layer.
    let c = &mut clean();
    env(c);
    let shown = String::from_utf8(output(c.args(["config", "show"])).stdout).unwrap();
    assert!(
        shown.contains("strategy = \"random-scenes\"  # environment TESSERA_SELECT__STRATEGY"),
        "{shown}"
    );
    assert!(shown.contains(&format!("seed = 7  # {cfg}:")), "{shown}");
    assert!(shown.contains("min_actors = 5  # default"), "{shown}");
    remove_shm(&service("prec"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Parses a `Duration`'s `Debug` text ("300.1ms", "1.5s") into seconds.
fn debug_secs(text: &str) -> f64 {
    let unit = text.trim_start_matches(|c: char| c.is_ascii_digit() || c == '.');
    let n: f64 = text[..text.len() - unit.len()].parse().unwrap();
    n * match unit {
        "ns" => 1e-9,
        "µs" => 1e-6,
        "ms" => 1e-3,
        "s" => 1.0,
        other => panic!("unit {other:?} in {text:?}"),
    }
}

#[test]
fn issue_16_the_environment_sets_the_workers_publish_timeout_over_the_file() {
    let dir = temp_dir("config-timeout");
    let file = write(
        &dir,
        "tessera.toml",
        &format!("[transport]\nservice = \"{}\"\npublish_timeout_ms = 200000\n", service("tmo")),
    );
    // No aggregator: the first send waits for a subscriber as long as the timeout allows.
    let o = output(
        clean()
            .args([
                "--config",
                s(&file),
                "worker",
                "sim",
                "--scenes",
                "1",
                "--config",
                s(&sim_config(&dir, 50)),
            ])
            .env("TESSERA_TRANSPORT__PUBLISH_TIMEOUT_MS", "300"),
    );
    assert!(!o.status.success());
    let err = stderr(&o);
    let waited = err.split("no subscriber connected within ").nth(1).unwrap_or_else(|| panic!("{err}"));
    let waited = waited.split(|c: char| c.is_whitespace() || c == ':' || c == ';').next().unwrap();
    // The environment's 0.3 s applied, not the file's 200 s (the watchdog is 240 s).
    assert!(debug_secs(waited) < 100.0, "waited {waited}: {err}");
    assert!(debug_secs(waited) >= 0.3, "waited {waited}: {err}");
    remove_shm(&service("tmo"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_16_a_3x400x400_anchor_map_goes_through_end_to_end_with_a_raised_limit() {
    let dir = temp_dir("config-large");
    let sim = sim_config(&dir, 400);
    // The default limit (1 MiB) refuses the scene at once, naming the key to raise.
    let o = output(clean().args([
        "worker",
        "sim",
        "--service",
        &service("lg0"),
        "--scenes",
        "1",
        "--config",
        s(&sim),
    ]));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("more than max_slice_len = 1048576"), "{}", stderr(&o));
    // One file for both processes: 4 MiB messages, a shallower buffer (fewer 4 MiB slots).
    let file = write(
        &dir,
        "tessera.toml",
        &format!(
            "[transport]\nservice = \"{}\"\nmax_slice_len = 4194304\nsubscriber_buffer = 2\nmax_in_flight = 2\n[grid]\nrows = 2\ncols = 2\n",
            service("lg")
        ),
    );
    let data = dir.join("dataset");
    let (agg, worker) = pipeline(&file, &sim, &data, 3);
    assert!(worker.status.success(), "{}", stderr(&worker));
    let log = stderr(&agg);
    assert!(agg.status.success(), "{log}");
    assert!(log.contains("3 scenes committed"), "{log}");
    // Every scene scored on the file's 2 x 2 grid.
    let out = dir.join("batch");
    let o = output(clean().args(["select", "--data", s(&data), "--budget", "1000000", "--out", s(&out)]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(summary(&out)["grid"], "2x2");
    remove_shm(&service("lg0"));
    remove_shm(&service("lg"));
    std::fs::remove_dir_all(&dir).unwrap();
}
