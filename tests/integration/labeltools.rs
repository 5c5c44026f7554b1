//! Issue 18 item 2: a batch handed to real labeling tools and their exports read back.
//!
//! * Label Studio: the `label-studio` server (PyPI), started on 127.0.0.1 by
//!   `tests/labeltools/label_studio_roundtrip.py`, takes Tessera's tasks; the simulated
//!   oracle's answers are submitted as annotations through `label-studio-sdk`, exported
//!   through the API and ingested with `--format label-studio`: the ledger equals the one
//!   direct ingestion of the oracle's answers writes. A scene left unanswered and a box drawn
//!   far from its regions are refused as `tessera labels ingest` refuses them.
//! * CVAT: the Datumaro export loads with the `datumaro` package (items, regions, `ignore`
//!   cover checked against the batch); the answers written into it by Datumaro's own
//!   exporter come back as the same ledger.
//! * Segments.ai: every sample is the `segments-ai` SDK's own type, one per region with the
//!   region as its bounds; a release of the answers comes back as the same ledger.
//!
//! The tools live in their own venv (`.venv-labeltools`, python/requirements-labeltools.txt,
//! made by scripts/test); `TESSERA_LABELTOOLS_PYTHON` overrides its interpreter.
//! Run alone: `cargo test --test integration labeltools::`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use tessera_labels::{LedgerDir, LedgerState};

use crate::scene_key::{ok, s};
use crate::util::{repo_root, temp_dir, tessera, wait};

/// The Label Studio script's watchdog: a first server start runs its migrations (about
/// 1.5 min on an idle 2-core machine, more when it is busy). A watchdog, not a bound.
const SERVER_WATCHDOG: Duration = Duration::from_secs(900);

/// The labeling tools' Python (`TESSERA_LABELTOOLS_PYTHON`, else `.venv-labeltools`).
/// Missing is a failure with instructions, never a skip.
fn tools_python() -> Command {
    let path = std::env::var_os("TESSERA_LABELTOOLS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv-labeltools/bin/python"));
    assert!(
        path.exists(),
        "no labeling-tools Python at {} — run ./scripts/test (it creates .venv-labeltools from python/requirements-labeltools.txt) or set TESSERA_LABELTOOLS_PYTHON",
        path.display()
    );
    let mut c = Command::new(path);
    c.current_dir(repo_root().join("tests/labeltools"));
    c
}

fn wait_long(mut child: Child, what: &str, limit: Duration) -> Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!("watchdog: {what} did not finish; stderr:\n{}", String::from_utf8_lossy(&out.stderr));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    child.wait_with_output().unwrap()
}

fn spawn(mut c: Command) -> Child {
    c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("starts")
}

/// A simulated dataset, a batch selected from it, the oracle's answer and its direct ledger.
struct Setup {
    dir: PathBuf,
    data: PathBuf,
    batch: PathBuf,
    jsonl: PathBuf,
    answer: PathBuf,
    /// The simulator's map of the pool (`tessera sim`'s OUT/map).
    map: PathBuf,
    direct: LedgerState,
}

fn setup(name: &str) -> Setup {
    let dir = temp_dir(&format!("labeltools-{name}"));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("sim-config.json");
    std::fs::write(&config, r#"{"anchor_rows": 10, "anchor_cols": 10}"#).unwrap();
    // The simulator's prediction logs (with scene keys) replayed into a dataset, and its
    // ground truth.
    let sim = dir.join("sim");
    let o = tessera()
        .args(["sim", "--scenes", "12", "--seed", "4", "--predictions", "--config", s(&config)])
        .args(["--out", s(&sim)])
        .output()
        .unwrap();
    ok(&o, "tessera sim");
    let truth = sim.clone();
    let svc = format!("itl{}{name}", std::process::id());
    let data = dir.join("data");
    let mut agg = tessera();
    agg.args(["aggregate", "--out", s(&data), "--service", &svc, "--roll-scenes", "8", "--idle-exit", "3"]);
    let agg = spawn(agg);
    let mut replay = tessera();
    replay.args(["worker", "replay", "--service", &svc, "--worker-id", "1", "--data"]);
    replay.arg(sim.join("predictions"));
    ok(&wait(spawn(replay), "replay"), "worker replay");
    ok(&wait(agg, "aggregator"), "aggregator");
    let batches = dir.join("batches");
    let o = tessera()
        .args(["select", "--data", s(&data), "--budget", "40", "--strategy", "fine", "--no-reserve"])
        .args(["--out", s(&batches), "--batch-id", "handoff"])
        .output()
        .unwrap();
    ok(&o, "tessera select");
    let (batch, jsonl) = (batches.join("handoff.parquet"), batches.join("handoff.jsonl"));
    let answer = dir.join("answer.parquet");
    let o = tessera()
        .args(["oracle", "--batch", s(&batch), "--truth", s(&truth.join("labels")), "--data", s(&data)])
        .args(["--out", s(&answer)])
        .output()
        .unwrap();
    ok(&o, "tessera oracle");
    let direct = dir.join("ledger-direct");
    ok(&ingest(&batch, &data, &answer, None, &direct, &[]), "direct ingest");
    let direct = ledger(&direct);
    assert!(!direct.labels.is_empty(), "the batch returns actors");
    let map = sim.join("map");
    Setup { dir, data, batch, jsonl, answer, map, direct }
}

fn ingest(
    batch: &Path,
    data: &Path,
    labels: &Path,
    format: Option<&str>,
    ledger: &Path,
    more: &[&str],
) -> Output {
    let mut c = tessera();
    c.args(["labels", "ingest", "--batch", s(batch), "--labels", s(labels), "--data", s(data)]);
    c.args(["--ledger", s(ledger)]).args(more);
    if let Some(f) = format {
        c.args(["--format", f]);
    }
    c.output().unwrap()
}

fn ledger(dir: &Path) -> LedgerState {
    LedgerDir::open(dir).unwrap().0.read().unwrap()
}

fn export(st: &Setup, format: &str) -> PathBuf {
    let out = st.dir.join(format!("export-{format}"));
    // Label Studio's task images draw the map; the point-cloud tools take none.
    let map: &[&str] = if format == "label-studio" { &["--map", s(&st.map)] } else { &[] };
    let run = || {
        tessera()
            .args(["export", "--batch", s(&st.batch), "--data", s(&st.data), "--format", format])
            .args(map)
            .args(["--out", s(&out)])
            .output()
            .unwrap()
    };
    ok(&run(), "tessera export");
    let again = ok(&run(), "tessera export (again)");
    assert!(again.contains("unchanged"), "an identical rerun says so: {again}");
    out
}

/// The tool's ledger equals the direct one: the same rows and costs (the clock aside), and
/// the same labels (region, track, class and action exactly; boxes through the tool's
/// coordinates). The tools carry no speed, distance or trajectory; `tolerance` is what
/// the tool's number format keeps (metres and radians).
fn assert_same_ledger(direct: &LedgerState, tool: &LedgerState, what: &str, tolerance: f32) {
    let clockless = |s: &LedgerState| {
        let mut e = s.entries.clone();
        e.iter_mut().for_each(|e| e.recorded_at = 0);
        e
    };
    assert_eq!(clockless(tool), clockless(direct), "{what}: ledger rows");
    assert_eq!(tool.labels.len(), direct.labels.len(), "{what}: label count");
    for (t, d) in tool.labels.iter().zip(&direct.labels) {
        let key = |r: &tessera_store::LabelRow| {
            (r.scene_id, r.region, r.track_id, r.class, r.action, r.batch_id.clone())
        };
        assert_eq!(key(t), key(d), "{what}: label identity");
        let (a, b) = (t.bbox, d.bbox);
        let dh = (a.heading() - b.heading()).rem_euclid(std::f32::consts::TAU);
        let dh = dh.min(std::f32::consts::TAU - dh);
        let close = (a.x() - b.x()).abs() <= tolerance
            && (a.y() - b.y()).abs() <= tolerance
            && (a.length() - b.length()).abs() <= tolerance
            && (a.width() - b.width()).abs() <= tolerance
            && dh <= tolerance;
        assert!(close, "{what}: scene {} track {}: box {a:?} came back as {b:?}", d.scene_id, d.track_id);
    }
}

fn refused(o: &Output, needle: &str, what: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{what} was accepted");
    assert!(err.contains(needle), "{what}: expected {needle:?} in:\n{err}");
}

#[test]
fn label_studio_round_trip_through_a_real_server() {
    let st = setup("ls");
    let out = export(&st, "label-studio");
    let tasks: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("tasks.json")).unwrap()).unwrap();
    let scenes: std::collections::BTreeSet<u64> = st.direct.entries.iter().map(|e| e.scene_id).collect();
    assert_eq!(tasks.len(), scenes.len(), "one task per scene");
    for t in &tasks {
        let id = t["data"]["scene_id"].as_u64().unwrap();
        let want: Vec<(u64, u64)> = st
            .direct
            .entries
            .iter()
            .filter(|e| e.scene_id == id)
            .map(|e| (e.region.row as u64, e.region.col as u64))
            .collect();
        let got: Vec<(u64, u64)> = t["data"]["regions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| (r["row"].as_u64().unwrap(), r["col"].as_u64().unwrap()))
            .collect();
        assert_eq!(got, want, "scene {id}: the task lists the requested regions");
        // The simulator's scene key (closed form: seed 4, 25 scenes per log) travels.
        assert_eq!(t["data"]["scene_key"], format!("sim://seed-4/log-{}/scene-{id}", id / 25), "scene key");
        // The image draws the scene's streets: one road polygon per road row of the map table.
        let image = std::fs::read_to_string(out.join(format!("images/scene-{id}.svg"))).unwrap();
        let roads = map_rows(&st.map, id, "road");
        assert!(roads > 0, "scene {id} has roads in the map table");
        assert_eq!(image.matches(r#"<polygon class="map-road""#).count(), roads, "scene {id}: roads drawn");
    }
    let server = st.dir.join("ls-server");
    let mut c = tools_python();
    c.arg("label_studio_roundtrip.py").args([
        out.join("tasks.json"),
        out.join("labeling-config.xml"),
        st.answer.clone(),
        server.clone(),
    ]);
    let o = wait_long(spawn(c), "the Label Studio round trip", SERVER_WATCHDOG);
    ok(&o, "label_studio_roundtrip.py");
    eprintln!("label studio: {}", String::from_utf8_lossy(&o.stdout).trim());

    let via = st.dir.join("ledger-ls");
    ok(&ingest(&st.batch, &st.data, &server.join("export.json"), Some("label-studio"), &via, &[]), "ingest");
    // JSON numbers through f64: the f32 boxes come back to within their own rounding.
    assert_same_ledger(&st.direct, &ledger(&via), "label studio", 1e-4);

    let o = ingest(
        &st.batch,
        &st.data,
        &server.join("export-missing.json"),
        Some("label-studio"),
        &st.dir.join("l2"),
        &[],
    );
    refused(&o, "have no label and are not declared empty", "a scene with no annotation");
    let o = ingest(
        &st.batch,
        &st.data,
        &server.join("export-outside.json"),
        Some("label-studio"),
        &st.dir.join("l3"),
        &[],
    );
    refused(&o, "outside", "a box far from its regions");
    let _ = std::fs::remove_dir_all(&st.dir);
}

/// Rows of `kind` for `scene` in the map directory, counted by DuckDB (a second reader).
fn map_rows(map: &Path, scene: u64, kind: &str) -> usize {
    let sql = format!(
        "select count(*) from read_parquet('{}/*.parquet') where scene_id = {scene} and kind = '{kind}'",
        map.display()
    );
    let o = crate::util::python()
        .args(["-c", "import duckdb, sys; print(duckdb.sql(sys.argv[1]).fetchall()[0][0])", &sql])
        .output()
        .unwrap();
    ok(&o, "duckdb count");
    String::from_utf8_lossy(&o.stdout).trim().parse().unwrap()
}

#[test]
fn cvat_export_loads_in_datumaro_and_comes_back() {
    let st = setup("cvat");
    // The map is for task images, which CVAT's point-cloud tasks do not have.
    let o = tessera()
        .args(["export", "--batch", s(&st.batch), "--data", s(&st.data), "--format", "cvat"])
        .args(["--map", s(&st.map), "--out", s(&st.dir.join("cvat-with-map"))])
        .output()
        .unwrap();
    refused(&o, "--map is drawn into Label Studio's task images", "cvat --map");
    let out = export(&st, "cvat");
    let answered = st.dir.join("cvat-answered");
    let mut c = tools_python();
    c.arg("check_datumaro.py").args([out.clone(), st.jsonl.clone(), st.answer.clone(), answered.clone()]);
    ok(&wait(spawn(c), "datumaro check"), "check_datumaro.py");
    let file = answered.join("annotations/default.json");
    let via = st.dir.join("ledger-cvat");
    // Datumaro has no "frame done" flag: the regions with no cuboid are empty only by the
    // caller's word; without it they are unanswered.
    let empty = st
        .direct
        .entries
        .iter()
        .filter(|e| !st.direct.labels.iter().any(|l| l.scene_id == e.scene_id && l.region == Some(e.region)))
        .count();
    eprintln!("cvat: {empty} of {} requested regions are empty", st.direct.entries.len());
    let o = ingest(&st.batch, &st.data, &file, Some("cvat"), &st.dir.join("l2"), &[]);
    if empty > 0 {
        refused(&o, &format!("{empty} of the batch's"), "cvat without --unlisted-empty");
    } else {
        ok(&o, "cvat with every region labeled");
    }
    ok(&ingest(&st.batch, &st.data, &file, Some("cvat"), &via, &["--unlisted-empty"]), "ingest cvat");
    // Datumaro rounds cuboid numbers to 2 decimals (COORDINATE_ROUNDING_DIGITS).
    assert_same_ledger(&st.direct, &ledger(&via), "cvat", 0.0051);
    let _ = std::fs::remove_dir_all(&st.dir);
}

#[test]
fn segments_samples_are_the_sdk_types_and_come_back() {
    let st = setup("seg");
    let out = export(&st, "segments");
    let release = st.dir.join("segments-release.json");
    let mut c = tools_python();
    c.arg("check_segments.py").args([
        out.join("samples.json"),
        st.jsonl.clone(),
        st.answer.clone(),
        release.clone(),
    ]);
    ok(&wait(spawn(c), "segments check"), "check_segments.py");
    let via = st.dir.join("ledger-seg");
    ok(&ingest(&st.batch, &st.data, &release, Some("segments"), &via, &[]), "ingest segments");
    assert_same_ledger(&st.direct, &ledger(&via), "segments", 1e-6);
    let _ = std::fs::remove_dir_all(&st.dir);
}
