//! Issue 16 item 5: the files in `deploy/` are what the tools that read them accept —
//! `systemd-analyze verify` for the units, the Kubernetes API schemas (`kubernetes-validate`) for
//! the manifests, the compose-spec schema (`check-jsonschema`) for compose.yaml — and they agree
//! with each other, with the binary and with the transport: one system user and one iceoryx2
//! root, commands and flags the binary has, shared memory sized by the formula of
//! `deploy/sizing.py`, which a real aggregator and worker are measured against.
//!
//! No container engine runs on this machine, so the Containerfile is checked, not built: its
//! stages, and that it copies everything `cargo build` reads.

use std::collections::BTreeSet;
use std::fs;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use tessera_transport::TransportConfig;

use crate::util::{WATCHDOG, python, repo_root, temp_dir, tessera, wait};

/// Where the units expect the binary (`cargo install --root /usr/local`).
const INSTALLED: &str = "/usr/local/bin/tessera";
const UNITS: [&str; 4] = [
    "tessera-aggregator.service",
    "tessera-worker@.service",
    "tessera-select.service",
    "tessera-select.timer",
];
const DROP_IN: &str = "tessera-.service.d/10-shared-memory.conf";
/// Flags the deploy files use that other items of issue 16 add (config, metrics, acks), by
/// subcommand. Every other flag must be in today's `--help`.
const PLANNED: [(&str, &str); 0] = [];

fn deploy() -> PathBuf {
    repo_root().join("deploy")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn run(cmd: &mut Command, what: &str) -> Output {
    wait(
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap_or_else(|e| panic!("{what}: {e}")),
        what,
    )
}

fn venv_tool(name: &str) -> Command {
    let python = python().get_program().to_owned();
    let tool = Path::new(&python).with_file_name(name);
    assert!(tool.exists(), "{} missing: pip install -r python/requirements-test.txt", tool.display());
    Command::new(tool)
}

/// `key=value` lines of one section of a unit file, in order (repeated keys kept).
fn unit_entries(path: &Path, section: &str) -> Vec<(String, String)> {
    let body = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut current = String::new();
    let mut out = Vec::new();
    for line in body.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')) {
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = name.to_owned();
        } else if current == section {
            let (k, v) = line.split_once('=').unwrap_or_else(|| panic!("{}: {line}", path.display()));
            out.push((k.trim().to_owned(), v.trim().to_owned()));
        }
    }
    out
}

fn values(entries: &[(String, String)], key: &str) -> Vec<String> {
    entries.iter().filter(|(k, _)| k == key).map(|(_, v)| v.clone()).collect()
}

/// Copies `deploy/systemd` into `dir` with the binary's path replaced by the built one.
fn render_units(dir: &Path) {
    let src = deploy().join("systemd");
    fs::create_dir_all(dir.join("tessera-.service.d")).unwrap();
    for name in UNITS.iter().copied().chain([DROP_IN]) {
        let body = fs::read_to_string(src.join(name)).unwrap();
        fs::write(dir.join(name), body.replace(INSTALLED, env!("CARGO_BIN_EXE_tessera"))).unwrap();
    }
}

fn verify(dir: &Path) -> Output {
    let units = [
        "tessera-aggregator.service",
        "tessera-worker@0.service",
        "tessera-select.service",
        "tessera-select.timer",
    ];
    run(Command::new("systemd-analyze").arg("verify").args(units).current_dir(dir), "systemd-analyze verify")
}

/// Issue 16.5: every unit passes `systemd-analyze verify` with not one warning, the shared
/// drop-in included — and the check does fail on a broken directive in that drop-in.
#[test]
fn issue_16_systemd_units_pass_systemd_analyze_verify() {
    let dir = temp_dir("deploy-units");
    render_units(&dir);
    let out = verify(&dir);
    assert!(out.status.success() && out.stderr.is_empty(), "systemd-analyze verify:\n{}", text(&out));
    let conf = dir.join(DROP_IN);
    let body = fs::read_to_string(&conf).unwrap();
    fs::write(&conf, body.replace("RemoveIPC=no", "RemoveIPC=sometimes")).unwrap();
    let out = verify(&dir);
    assert!(String::from_utf8_lossy(&out.stderr).contains("10-shared-memory.conf"), "{}", text(&out));
    fs::remove_dir_all(&dir).unwrap();
}

/// Issue 16.5: the pipeline runs as a *system* user (logind removes a normal user's shared
/// memory at logout) — created by the sysusers.d file in a scratch root — and every unit binds
/// the one runtime directory, created by the tmpfiles.d file for that user, at iceoryx2's root;
/// nothing removes IPC objects or hands out a dynamic user; workers start after the aggregator
/// (so they stop before it) without being bound to it; the timer starts a unit that exists.
#[test]
fn issue_16_systemd_units_share_one_iceoryx2_root_as_a_system_user() {
    let src = deploy().join("systemd");
    let root = temp_dir("deploy-root");
    for (file, dir) in
        [("tessera.sysusers.conf", "usr/lib/sysusers.d"), ("tessera.tmpfiles.conf", "usr/lib/tmpfiles.d")]
    {
        fs::create_dir_all(root.join(dir)).unwrap();
        fs::copy(src.join(file), root.join(dir).join("tessera.conf")).unwrap();
    }
    fs::create_dir_all(root.join("etc")).unwrap();
    let r = format!("--root={}", root.display());
    let out = run(Command::new("systemd-sysusers").arg(&r), "systemd-sysusers");
    assert!(out.status.success(), "{}", text(&out));
    let passwd = fs::read_to_string(root.join("etc/passwd")).unwrap();
    let fields: Vec<&str> =
        passwd.lines().find(|l| l.starts_with("tessera:")).expect("user tessera").split(':').collect();
    let uid: u32 = fields[2].parse().unwrap();
    assert!(uid < 1000, "tessera has UID {uid}: not a system user (logind's RemoveIPC would apply)");
    let out = run(Command::new("systemd-tmpfiles").args([&r, "--create"]), "systemd-tmpfiles");
    // Giving the directories to UID 999 takes root, as CI and the dev machines run.
    assert!(out.status.success() && out.stderr.is_empty(), "systemd-tmpfiles (needs root): {}", text(&out));

    let service = unit_entries(&src.join(DROP_IN), "Service");
    assert_eq!(values(&service, "User"), ["tessera"]);
    assert_eq!(values(&service, "PrivateTmp"), ["yes"]);
    assert_eq!(values(&service, "RemoveIPC"), ["no"]);
    let binds = values(&service, "BindPaths");
    let (from, to) = binds[0].split_once(':').expect("BindPaths=SRC:DEST");
    assert_eq!((binds.len(), to), (1, "/tmp/iceoryx2"), "iceoryx2 0.10's root is /tmp/iceoryx2");
    let shared =
        root.join(from.trim_start_matches('/')).metadata().expect("tmpfiles.d creates the iceoryx2 root");
    assert_eq!((shared.uid(), shared.permissions().mode() & 0o777), (uid, 0o700), "{from}");
    for path in values(&service, "ReadWritePaths").iter().flat_map(|v| v.split_whitespace()) {
        let m = root
            .join(path.trim_start_matches('/'))
            .metadata()
            .unwrap_or_else(|_| panic!("{path} not created"));
        assert_eq!(m.uid(), uid, "{path} belongs to tessera");
    }

    for unit in UNITS.iter().copied().chain([DROP_IN]) {
        let body = fs::read_to_string(src.join(unit)).unwrap();
        for banned in ["DynamicUser=", "RemoveIPC=yes", "RemoveIPC=true", "PrivateIPC="] {
            assert!(!body.lines().any(|l| l.starts_with(banned)), "{unit} sets {banned}");
        }
    }
    let agg = unit_entries(&src.join(UNITS[0]), "Service");
    let worker = src.join(UNITS[1]);
    let (wunit, wservice) = (unit_entries(&worker, "Unit"), unit_entries(&worker, "Service"));
    for key in ["After", "Wants"] {
        assert!(values(&wunit, key).iter().any(|v| v.contains(UNITS[0])), "worker {key}= aggregator");
    }
    for key in ["Requires", "BindsTo", "PartOf", "Requisite"] {
        assert!(values(&wunit, key).is_empty(), "a worker must survive an aggregator restart: no {key}=");
    }
    for s in [&agg, &wservice] {
        assert_eq!(values(s, "Restart"), ["on-failure"]);
        // The exit codes of src/exit.rs a retry cannot fix: refused input, usage, a bug.
        assert_eq!(values(s, "RestartPreventExitStatus"), ["1 2 70"]);
    }
    for (unit, target) in
        [(UNITS[0], "multi-user.target"), (UNITS[1], "multi-user.target"), (UNITS[3], "timers.target")]
    {
        assert_eq!(
            values(&unit_entries(&src.join(unit), "Install"), "WantedBy"),
            [target],
            "{unit} can be enabled"
        );
    }
    let timer = unit_entries(&src.join(UNITS[3]), "Timer");
    assert!(src.join(&values(&timer, "Unit")[0]).exists(), "the timer's Unit= exists");
    fs::remove_dir_all(&root).unwrap();
}

/// Every tessera command line the deploy files run: (file, argv after the binary).
fn command_lines() -> Vec<(String, Vec<String>)> {
    let mut lines = Vec::new();
    for unit in &UNITS[..3] {
        for exec in values(&unit_entries(&deploy().join("systemd").join(unit), "Service"), "ExecStart") {
            let argv: Vec<String> = exec.split_whitespace().map(str::to_owned).collect();
            assert_eq!(argv[0], INSTALLED, "{unit}");
            lines.push((unit.to_string(), argv[1..].to_vec()));
        }
    }
    let script = r#"
import json, pathlib, sys, yaml
d = pathlib.Path(sys.argv[1]); out = []
def walk(x, f):
    if isinstance(x, dict):
        if "image" in x and ("args" in x or "command" in x):
            out.append([f, [str(a) for a in x.get("args") or x.get("command")]])
        for v in x.values(): walk(v, f)
    elif isinstance(x, list):
        for v in x: walk(v, f)
for p in [d / "compose.yaml", *sorted((d / "kubernetes").glob("*.yaml"))]:
    for doc in yaml.safe_load_all(p.read_text()): walk(doc, p.name)
print(json.dumps(out))"#;
    let out = run(python().args(["-c", script]).arg(deploy()), "listing commands");
    assert!(out.status.success(), "{}", text(&out));
    let found: Vec<(String, Vec<String>)> = serde_json::from_slice(&out.stdout).unwrap();
    lines.extend(found);
    lines
}

/// Issue 16.5: every command the units, the manifests and compose.yaml run is a real
/// subcommand, and every flag it passes is in that subcommand's `--help` or in [`PLANNED`].
#[test]
fn issue_16_deploy_files_run_real_subcommands_and_flags() {
    let lines = command_lines();
    let files: BTreeSet<&str> = lines.iter().map(|(f, _)| f.as_str()).collect();
    for f in [
        "tessera-aggregator.service",
        "tessera-worker@.service",
        "compose.yaml",
        "deployment.yaml",
        "cronjob-select.yaml",
    ] {
        assert!(files.contains(f), "no command found in {f}: {files:?}");
    }
    for (file, argv) in &lines {
        let sub: Vec<&str> = argv.iter().map(String::as_str).take_while(|a| !a.starts_with('-')).collect();
        let sub = match sub.as_slice() {
            ["worker", kind, ..] => format!("worker {kind}"),
            [one, ..] => one.to_string(),
            [] => panic!("{file}: no subcommand in {argv:?}"),
        };
        let help = run(tessera().args(sub.split(' ')).arg("--help"), "tessera --help");
        assert!(help.status.success(), "{file}: `tessera {sub}` is not a subcommand: {}", text(&help));
        let help = String::from_utf8_lossy(&help.stdout).into_owned();
        for flag in argv.iter().filter(|a| a.starts_with("--")) {
            let flag = flag.split('=').next().unwrap();
            let known = help.split(|c: char| !(c.is_ascii_alphanumeric() || c == '-')).any(|w| w == flag);
            let planned = PLANNED.contains(&(sub.as_str(), flag));
            assert!(known || planned, "{file}: `tessera {sub}` has no {flag} (and it is not in PLANNED)");
        }
    }
}

/// Issue 16.5: every manifest validates against the Kubernetes API schemas (strict: unknown
/// fields refused) of the oldest and newest versions the pinned validator ships that have
/// native sidecars — and the validator refuses a broken copy.
#[test]
fn issue_16_kubernetes_manifests_validate_against_the_api_schemas() {
    let manifests: Vec<PathBuf> = fs::read_dir(deploy().join("kubernetes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    assert!(manifests.len() >= 5, "{manifests:?}");
    for version in ["1.33.0", "1.37.0"] {
        let out = run(
            venv_tool("kubernetes-validate").args(["--strict", "-k", version]).args(&manifests),
            "validate",
        );
        assert!(out.status.success(), "Kubernetes {version}:\n{}", text(&out));
    }
    let good = fs::read_to_string(deploy().join("kubernetes/deployment.yaml")).unwrap();
    let dir = temp_dir("deploy-k8s");
    fs::create_dir_all(&dir).unwrap();
    for (from, to, names) in [
        ("sizeLimit: 64Mi", "sizelimit: 64Mi", "sizelimit"),
        ("containerPort: 9464", "containerPort: nine", "nine"),
    ] {
        assert!(good.contains(from), "{from}");
        let broken = dir.join("broken.yaml");
        fs::write(&broken, good.replacen(from, to, 1)).unwrap();
        let out =
            run(venv_tool("kubernetes-validate").args(["--strict", "-k", "1.37.0"]).arg(&broken), "validate");
        assert!(!out.status.success() && text(&out).contains(names), "accepted {to}:\n{}", text(&out));
    }
    fs::remove_dir_all(&dir).unwrap();
}

fn check_compose(file: &Path) -> Output {
    run(
        venv_tool("check-jsonschema").args(["--builtin-schema", "vendor.compose-spec"]).arg(file),
        "check-jsonschema",
    )
}

/// Issue 16.5: compose.yaml validates against the compose-spec schema (vendored by the pinned
/// check-jsonschema), which refuses a misspelt key.
#[test]
fn issue_16_compose_file_validates_against_the_compose_spec() {
    let file = deploy().join("compose.yaml");
    let out = check_compose(&file);
    assert!(out.status.success(), "{}", text(&out));
    let dir = temp_dir("deploy-compose");
    fs::create_dir_all(&dir).unwrap();
    let broken = dir.join("compose.yaml");
    fs::write(&broken, fs::read_to_string(&file).unwrap().replacen("shm_size:", "shm_sise:", 1)).unwrap();
    let out = check_compose(&broken);
    assert!(!out.status.success() && text(&out).contains("shm_sise"), "{}", text(&out));
    fs::remove_dir_all(&dir).unwrap();
}

/// Issue 16.5: compose.yaml and the pod give every process the same /dev/shm and iceoryx2
/// root, sized by `deploy/sizing.py` from deploy/tessera.toml, whose [transport] is the
/// transport's defaults; the check refuses Docker's default 64 MiB for 16 workers.
#[test]
fn issue_16_shared_memory_is_sized_from_the_transport_config() {
    let script = "import json,sys,tomllib; print(json.dumps(tomllib.load(open(sys.argv[1],'rb'))))";
    let out = run(python().args(["-c", script]).arg(deploy().join("tessera.toml")), "reading tessera.toml");
    assert!(out.status.success(), "{}", text(&out));
    let toml: Value = serde_json::from_slice(&out.stdout).unwrap();
    let defaults = serde_json::to_value(TransportConfig::default()).unwrap();
    for (key, value) in toml["transport"].as_object().unwrap() {
        assert_eq!(value, &defaults[key], "deploy/tessera.toml [transport] {key} is not the default");
    }
    // `tessera config check` arrives with issue 16 item 3; from then on it judges the file too.
    if run(tessera().args(["config", "--help"]), "tessera config --help").status.success() {
        let out = run(tessera().args(["config", "check"]).arg(deploy().join("tessera.toml")), "config check");
        assert!(out.status.success(), "tessera config check deploy/tessera.toml: {}", text(&out));
    }
    let sizing = deploy().join("sizing.py");
    let out = run(python().arg(&sizing).arg("check").arg(deploy()), "sizing.py check");
    assert!(out.status.success(), "{}", text(&out));

    let copy = temp_dir("deploy-sizing");
    fs::create_dir_all(copy.join("kubernetes")).unwrap();
    for f in ["tessera.toml", "compose.yaml"] {
        fs::copy(deploy().join(f), copy.join(f)).unwrap();
    }
    for e in fs::read_dir(deploy().join("kubernetes")).unwrap() {
        let p = e.unwrap().path();
        fs::copy(&p, copy.join("kubernetes").join(p.file_name().unwrap())).unwrap();
    }
    let compose = fs::read_to_string(copy.join("compose.yaml")).unwrap();
    fs::write(copy.join("compose.yaml"), compose.replacen("shm_size: 320m", "shm_size: 64m", 1)).unwrap();
    let out = run(python().arg(&sizing).arg("check").arg(&copy), "sizing.py check");
    assert!(!out.status.success() && text(&out).contains("FAIL  compose: shm_size 64m"), "{}", text(&out));
    fs::remove_dir_all(&copy).unwrap();
}

/// The shared-memory files of pipeline `svc`.
fn shm_files(svc: &str) -> Vec<fs::DirEntry> {
    let prefix = format!("{svc}_");
    let entries = fs::read_dir("/dev/shm").unwrap().filter_map(|e| e.ok());
    entries.filter(|e| e.file_name().to_string_lossy().starts_with(&prefix)).collect()
}

/// Bytes allocated (not the apparent size) by the shared-memory files of pipeline `svc`.
fn shm_allocated(svc: &str) -> u64 {
    shm_files(svc).iter().filter_map(|e| e.metadata().ok()).map(|m| m.blocks() * 512).sum()
}

/// Removes what iceoryx2 leaves of a finished pipeline (its 16-byte global management file).
fn remove_shm(svc: &str) {
    shm_files(svc).iter().for_each(|e| drop(fs::remove_file(e.path())));
}

/// `deploy/sizing.py size TOML --workers 1`: the bytes /dev/shm must hold for one worker.
fn predicted(toml: &Path) -> u64 {
    let sizing = deploy().join("sizing.py");
    let out = run(python().arg(sizing).arg("size").arg(toml).args(["--workers", "1"]), "sizing.py size");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let line = stdout.lines().find_map(|l| l.strip_prefix("/dev/shm, 1 workers:"));
    line.and_then(|l| l.split_whitespace().next()?.parse().ok()).unwrap_or_else(|| panic!("{}", text(&out)))
}

/// Issue 16.5: what a real aggregator and worker allocate in /dev/shm, sampled while the worker
/// publishes standard scenes, never exceeds the formula of `deploy/sizing.py` — neither for
/// deploy/tessera.toml nor with `max_slice_len` cut to exactly one standard scene.
#[test]
fn issue_16_measured_shared_memory_fits_the_sizing_formula() {
    let loose = predicted(&deploy().join("tessera.toml"));
    let scene = tessera_message::Layout::of(&tessera_message::SceneDims::STANDARD).payload_len;
    let tight_toml = temp_dir("deploy-shm-toml");
    fs::create_dir_all(&tight_toml).unwrap();
    fs::write(tight_toml.join("t.toml"), format!("[transport]\nmax_slice_len = {scene}\n")).unwrap();
    let tight = predicted(&tight_toml.join("t.toml"));
    let svc = format!("dshm{}", std::process::id());
    let data = temp_dir("deploy-shm");
    let agg = tessera()
        .args(["aggregate", "--out", data.to_str().unwrap(), "--service", &svc, "--expect", "400"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut worker = tessera()
        .args(["worker", "--service", &svc, "sim", "--scenes", "400"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (start, mut peak) = (Instant::now(), 0);
    while worker.try_wait().unwrap().is_none() && start.elapsed() < WATCHDOG {
        peak = peak.max(shm_allocated(&svc));
        std::thread::sleep(Duration::from_millis(5));
    }
    let w = wait(worker, "worker");
    assert!(w.status.success(), "worker: {}", text(&w));
    let a = wait(agg, "aggregator");
    assert!(a.status.success(), "aggregator: {}", text(&a));
    // At least one standard scene (489,536 bytes) was in a sample while we looked.
    assert!(peak as usize >= scene, "peak {peak} B: the worker's segment was never seen");
    assert!(peak <= tight && tight < loose, "measured {peak} B; formula {tight} B (one scene), {loose} B");
    eprintln!("deploy: /dev/shm peak {peak} B; formula {tight} B for one-scene slots, {loose} B as deployed");
    fs::remove_dir_all(&data).unwrap();
    fs::remove_dir_all(&tight_toml).unwrap();
    remove_shm(&svc);
}

/// `(instruction, arguments)` of a Containerfile, continuation lines joined.
fn instructions(body: &str) -> Vec<(String, String)> {
    let joined = body.replace("\\\n", " ");
    joined
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| {
            let (i, rest) = l.split_once(char::is_whitespace).unwrap_or((l, ""));
            (i.to_ascii_uppercase(), rest.trim().to_owned())
        })
        .collect()
}

/// Paths `cargo build` reads beyond the manifests: the files that `include_str!`/`include_bytes!`
/// name in src/ and crates/, relative to the repository root.
fn included_files() -> Vec<PathBuf> {
    let root = repo_root();
    let mut found = Vec::new();
    let mut dirs = vec![root.join("src"), root.join("crates")];
    while let Some(dir) = dirs.pop() {
        for e in fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()) {
            if e.is_dir() {
                dirs.push(e);
            } else if e.extension().is_some_and(|x| x == "rs") {
                let body = fs::read_to_string(&e).unwrap();
                let macros = ["include_str!(\"", "include_bytes!(\""];
                for part in macros.iter().flat_map(|m| body.split(m).skip(1)) {
                    let rel = part.split('"').next().unwrap();
                    let path = e.parent().unwrap().join(rel).canonicalize();
                    let path = path.unwrap_or_else(|_| panic!("{}: {rel} missing", e.display()));
                    found.push(path.strip_prefix(root.canonicalize().unwrap()).unwrap().to_owned());
                }
            }
        }
    }
    found
}

/// Issue 16.5 (no container engine here, so no build): the Containerfile builds in a Rust stage
/// at least as new as the workspace's rust-version and runs on a slim stage as a numeric system
/// user; every path it copies exists; it copies everything the build reads — manifests, the
/// root package's declared test and bench targets, and every file an `include_str!` names.
#[test]
fn issue_16_containerfile_copies_what_the_build_reads() {
    let body = fs::read_to_string(deploy().join("Containerfile")).unwrap();
    let steps = instructions(&body);
    let stages: Vec<(String, String)> = steps
        .iter()
        .filter(|(i, _)| i == "FROM")
        .map(|(_, a)| {
            let w: Vec<&str> = a.split_whitespace().collect();
            assert!(w.len() == 3 && w[1].eq_ignore_ascii_case("as"), "FROM {a}: name every stage");
            (w[0].to_owned(), w[2].to_owned())
        })
        .collect();
    assert_eq!(stages.len(), 2, "{stages:?}");
    let rust = stages[0].0.strip_prefix("rust:").expect("the build stage is the Rust image");
    let manifest = fs::read_to_string(repo_root().join("Cargo.toml")).unwrap();
    let need = manifest.lines().find_map(|l| l.strip_prefix("rust-version = ")).unwrap().trim_matches('"');
    let minor = |v: &str| -> u32 { v.split(['.', '-']).nth(1).unwrap().parse().unwrap() };
    assert!(minor(rust) >= minor(need), "rust:{rust} is older than rust-version {need}");
    assert!(stages[1].0.contains("slim"), "run stage {}", stages[1].0);

    let mut copied = Vec::new();
    let mut stage = 0;
    for (i, args) in &steps {
        match i.as_str() {
            "FROM" => stage += 1,
            "COPY" if args.starts_with("--from=") => {
                let from = args.split_whitespace().next().unwrap().trim_start_matches("--from=");
                assert!(
                    stages[..stage - 1].iter().any(|(_, n)| n == from),
                    "COPY --from={from}: no earlier stage"
                );
            }
            "COPY" => {
                let words: Vec<&str> = args.split_whitespace().collect();
                for src in &words[..words.len() - 1] {
                    assert!(repo_root().join(src).exists(), "COPY {src}: not in the repository");
                    copied.push(PathBuf::from(src));
                }
            }
            "RUN" if stage == 1 && args.contains("cargo build") => {
                assert!(args.contains("--locked") && args.contains("--release"), "RUN {args}");
            }
            _ => {}
        }
    }
    let mut needed =
        vec![PathBuf::from("Cargo.toml"), PathBuf::from("Cargo.lock"), PathBuf::from("src/main.rs")];
    needed.push(PathBuf::from("tests/integration/main.rs"));
    for block in manifest.split("[[bench]]").skip(1) {
        let name = block.lines().find_map(|l| l.strip_prefix("name = ")).unwrap().trim_matches('"');
        needed.push(PathBuf::from(format!("benches/{name}.rs")));
    }
    needed.extend(included_files());
    for path in &needed {
        assert!(repo_root().join(path).exists(), "{} missing", path.display());
        let build_copies = |c: &PathBuf| path.starts_with(c);
        assert!(copied.iter().any(build_copies), "the build stage does not copy {}", path.display());
    }
    let user = steps.iter().rev().find(|(i, _)| i == "USER").map(|(_, a)| a.clone()).expect("USER");
    let uid: u32 = user.split(':').next().unwrap().parse().expect("a numeric USER (runAsNonRoot checks it)");
    assert!(uid != 0 && uid < 1000, "USER {user}");
    assert!(
        body.contains(&format!("useradd --system --uid {uid}")),
        "the run stage creates system user {uid}"
    );
    let ignore = fs::read_to_string(deploy().join("Containerfile.dockerignore")).unwrap();
    assert!(ignore.lines().any(|l| l == "target") && ignore.lines().any(|l| l == ".venv"), "{ignore}");
}

/// `tessera ARGS` in its own mount namespace with a private `/tmp` — what `PrivateTmp=yes` gives
/// each unit — and, with `root`, that directory bound at `/tmp/iceoryx2` (the drop-in's `BindPaths=`).
fn sandboxed(root: Option<&Path>, args: &[&str]) -> std::process::Child {
    let bind =
        root.map(|r| format!("mkdir /tmp/iceoryx2 && mount --bind '{}' /tmp/iceoryx2 && ", r.display()));
    let script = format!("mount -t tmpfs tmpfs /tmp && {}exec \"$@\"", bind.unwrap_or_default());
    Command::new("unshare")
        .args(["-m", "sh", "-c", &script, "sandbox", env!("CARGO_BIN_EXE_tessera")])
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("unshare (util-linux) runs")
}

/// Issue 16.5: the units' design, run: an aggregator and a worker, each with its own private
/// `/tmp`, commit every scene when one directory is bound at `/tmp/iceoryx2` in both — and
/// without that bind (a private `/tmp` alone, as `DynamicUser=` gives) the worker finds no
/// aggregator and fails after the publish timeout, although `/dev/shm` is shared.
#[test]
fn issue_16_private_tmp_works_only_with_the_shared_iceoryx2_root() {
    let base = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("deploy-ns-{}", std::process::id()));
    let (root, bound, alone) = (base.join("root"), base.join("bound"), base.join("alone"));
    fs::create_dir_all(&root).unwrap();
    let svc = |s: &str| format!("ns{}{s}", std::process::id());
    let (a, b) = (svc("a"), svc("b"));
    let lonely_agg = sandboxed(None, &["aggregate", "--out", alone.to_str().unwrap(), "--service", &a]);
    let lonely_worker = sandboxed(None, &["worker", "--service", &a, "sim", "--scenes", "5"]);
    let agg = sandboxed(
        Some(&root),
        &["aggregate", "--out", bound.to_str().unwrap(), "--service", &b, "--expect", "50"],
    );
    let worker = sandboxed(Some(&root), &["worker", "--service", &b, "sim", "--scenes", "50"]);
    let (w, a_out) = (wait(worker, "bound worker"), wait(agg, "bound aggregator"));
    assert!(w.status.success() && a_out.status.success(), "{}\n{}", text(&w), text(&a_out));
    assert!(text(&a_out).contains("50 scenes committed"), "{}", text(&a_out));
    assert!(root.join("services").is_dir(), "iceoryx2 wrote its root into the bound directory");
    let lonely = wait(lonely_worker, "worker without the shared root");
    assert_eq!(lonely.status.code(), Some(3), "{}", text(&lonely));
    assert!(text(&lonely).contains("no subscriber connected"), "{}", text(&lonely));
    let pid = lonely_agg.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let _ = wait(lonely_agg, "aggregator without the shared root");
    fs::remove_dir_all(&base).unwrap();
    remove_shm(&a);
    remove_shm(&b);
}

/// The system calls in group `group` of `systemd-analyze syscall-filter`, nested groups expanded.
fn syscall_group(listing: &str, group: &str) -> BTreeSet<String> {
    let mut members = Vec::new();
    let mut inside = false;
    for line in listing.lines() {
        if line.starts_with('@') {
            inside = line.split_whitespace().next() == Some(group);
        } else if inside && !line.trim().is_empty() && !line.trim().starts_with('#') {
            members.push(line.trim().to_owned());
        }
    }
    assert!(!members.is_empty(), "no group {group} in systemd-analyze syscall-filter");
    members
        .iter()
        .flat_map(|m| if m.starts_with('@') { syscall_group(listing, m) } else { [m.clone()].into() })
        .collect()
}

/// Issue 16.5: the drop-in's `SystemCallFilter=`, `RestrictAddressFamilies=` and
/// `MemoryDenyWriteExecute=` admit everything the aggregator, a worker and a selection do:
/// each runs under strace, and every system call is in the filter's groups as this systemd
/// expands them, every socket's family is allowed, and no mapping is writable and executable.
#[test]
fn issue_16_the_units_sandbox_admits_every_system_call_the_pipeline_makes() {
    let service = unit_entries(&deploy().join("systemd").join(DROP_IN), "Service");
    assert_eq!(values(&service, "MemoryDenyWriteExecute"), ["yes"]);
    let listing =
        run(Command::new("systemd-analyze").arg("syscall-filter"), "systemd-analyze syscall-filter");
    let listing = String::from_utf8_lossy(&listing.stdout).into_owned();
    let allowed: BTreeSet<String> = values(&service, "SystemCallFilter")
        .iter()
        .flat_map(|v| v.split_whitespace())
        .flat_map(|g| syscall_group(&listing, g))
        .collect();
    let families: Vec<String> =
        values(&service, "RestrictAddressFamilies").join(" ").split(' ').map(str::to_owned).collect();

    let dir = temp_dir("deploy-strace");
    fs::create_dir_all(&dir).unwrap();
    let (data, svc) = (dir.join("data"), format!("st{}", std::process::id()));
    let traced = |name: &str, args: &[&str]| {
        let mut c = Command::new("strace");
        c.args(["-f", "-qq", "-o"]).arg(dir.join(name)).arg(env!("CARGO_BIN_EXE_tessera")).args(args);
        c.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().expect("strace runs")
    };
    let d = data.to_str().unwrap();
    let agg = traced("aggregate", &["aggregate", "--out", d, "--service", &svc, "--expect", "30"]);
    let worker = traced("worker", &["worker", "--service", &svc, "sim", "--scenes", "30"]);
    for (child, what) in [(worker, "worker"), (agg, "aggregator")] {
        let out = wait(child, what);
        assert!(out.status.success(), "{what} under strace: {}", text(&out));
    }
    let batches = dir.join("batches");
    let select =
        traced("select", &["select", "--data", d, "--budget", "20", "--out", batches.to_str().unwrap()]);
    let out = wait(select, "select");
    assert!(out.status.success(), "select under strace: {}", text(&out));

    for name in ["aggregate", "worker", "select"] {
        let trace = fs::read_to_string(dir.join(name)).unwrap();
        let mut calls = BTreeSet::new();
        for line in trace.lines() {
            let call = line.split_once(' ').map_or(line, |(_, rest)| rest).trim_start();
            if let Some((name, _)) =
                call.split_once('(').filter(|(n, _)| n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
            {
                calls.insert(name.to_owned());
            }
            if let Some(family) = call.strip_prefix("socket(").and_then(|a| a.split(',').next()) {
                assert!(families.iter().any(|f| f == family), "{name}: socket({family}) is not allowed");
            }
            assert!(
                !(call.contains("PROT_WRITE") && call.contains("PROT_EXEC")),
                "{name}: W+X mapping: {call}"
            );
        }
        assert!(calls.len() > 20, "{name}: {calls:?}");
        let refused: Vec<&String> = calls.iter().filter(|c| !allowed.contains(*c)).collect();
        assert!(refused.is_empty(), "{name} calls {refused:?}, outside SystemCallFilter=");
    }
    fs::remove_dir_all(&dir).unwrap();
    remove_shm(&svc);
}
