//! Issue 15 items 1 and 12: `schemas/` specifies the whole transport protocol — the example
//! publisher written from it alone gets every scene committed by a real `tessera aggregate` —
//! and the rules beyond the byte layout are stated and hold; an aggregator that cannot open
//! the transport says why.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;

use arrow_array::cast::AsArray;
use arrow_array::types::{UInt32Type, UInt64Type};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;
use tessera_testkit::parquet_files_under;
use tessera_transport::{SceneSubscriber, TransportConfig};

use crate::util::{WATCHDOG, exit_status, python, repo_root, temp_dir, tessera, wait};

fn service(name: &str) -> String {
    format!("tp{}{name}", std::process::id())
}

fn spec() -> Value {
    serde_json::from_str(tessera_schema::PREDICTION_MESSAGE_SPEC).unwrap()
}

fn transport_md() -> String {
    std::fs::read_to_string(repo_root().join("schemas/transport.md")).expect("schemas/transport.md")
}

const EXAMPLE: &str = "schemas/examples/minimal_publisher.py";

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// `(scene_id, worker_id)` → rows in the committed scenes table.
fn committed(root: &Path) -> BTreeMap<(u64, u32), usize> {
    let mut rows = BTreeMap::new();
    for f in parquet_files_under(&root.join("scenes")) {
        let reader =
            ParquetRecordBatchReaderBuilder::try_new(File::open(&f).unwrap()).unwrap().build().unwrap();
        for b in reader {
            let b = b.unwrap();
            let ids = b.column_by_name("scene_id").unwrap().as_primitive::<UInt64Type>();
            let workers = b.column_by_name("worker_id").unwrap().as_primitive::<UInt32Type>();
            for (id, w) in ids.values().iter().zip(workers.values()) {
                *rows.entry((*id, *w)).or_insert(0) += 1;
            }
        }
    }
    rows
}

/// The example publisher, run from a directory outside the repository with no `PYTHONPATH`,
/// so it can only use what it imports itself (never `tessera_worker`).
fn example_publisher(svc: &str, scenes: u64, worker: u32, cwd: &Path) -> Child {
    python()
        .arg(repo_root().join(EXAMPLE))
        .args([svc, &scenes.to_string(), &worker.to_string()])
        .env_remove("PYTHONPATH")
        .current_dir(cwd)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the example publisher starts")
}

fn aggregator(out: &Path, svc: &str) -> Child {
    // Nothing rolls by itself within the test: the SIGTERM drain must commit every scene.
    tessera()
        .args(["aggregate", "--out", out.to_str().unwrap(), "--service", svc, "--roll-secs", "3600"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("tessera aggregate starts")
}

/// A running aggregator whose stderr is read line by line as it comes.
struct Running {
    child: Child,
    lines: mpsc::Receiver<String>,
    reader: std::thread::JoinHandle<()>,
}

impl Running {
    fn start(out: &Path, svc: &str) -> Self {
        let mut child = aggregator(out, svc);
        let stderr = BufReader::new(child.stderr.take().unwrap());
        let (tx, lines) = mpsc::channel();
        let reader =
            std::thread::spawn(move || stderr.lines().map_while(Result::ok).for_each(|l| drop(tx.send(l))));
        Self { child, lines, reader }
    }

    /// Waits for the first status line, printed on the receive loop's first tick: the
    /// aggregator has subscribed and is waiting for scenes. Returns the lines so far.
    fn ready(&self) -> String {
        let mut log = String::new();
        loop {
            let line = self.lines.recv_timeout(WATCHDOG).expect("watchdog: the aggregator printed no status");
            log.push_str(&line);
            log.push('\n');
            if line.starts_with("aggregate: ") {
                return log;
            }
        }
    }

    /// SIGTERM, then its exit status and the rest of its stderr.
    fn terminate(mut self) -> (std::process::ExitStatus, String) {
        sigterm(&self.child);
        let status = exit_status(&mut self.child, "the aggregator after SIGTERM");
        self.reader.join().unwrap();
        (status, self.lines.try_iter().collect::<Vec<_>>().join("\n"))
    }
}

fn sigterm(child: &Child) {
    let pid = child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success(), "kill -TERM {pid}");
}

/// Issue 15.1: a publisher written from `schemas/` alone — the example in
/// `schemas/examples/`, which `schemas/transport.md` walks through — delivers every scene to a
/// real `tessera aggregate`, drained by SIGTERM right after the publisher exits, so a scene
/// lost at the end would be missing: started before the aggregator (it creates the services
/// and waits for the handshake) and after it, with more scenes than the aggregator's buffer
/// holds and with fewer (5: all sent before the aggregator has connected to the publisher,
/// unless it waits for the confirmation — without the handshake none of them was committed).
#[test]
fn issue_15_1_the_example_publisher_from_schemas_gets_every_scene_committed() {
    let source = std::fs::read_to_string(repo_root().join(EXAMPLE)).expect("the example publisher");
    let imported: Vec<&str> =
        source.lines().filter(|l| l.starts_with("import ") || l.starts_with("from ")).collect();
    assert!(imported.iter().all(|l| !l.contains("tessera")), "the example imports {imported:?}");
    let readme = std::fs::read_to_string(repo_root().join("schemas/README.md")).unwrap();
    assert!(readme.contains("examples/minimal_publisher.py") && readme.contains("transport.md"), "README");
    assert!(transport_md().contains("examples/minimal_publisher.py"));
    let dir = temp_dir("transport-protocol-example");
    std::fs::create_dir_all(&dir).unwrap();
    for (round, publisher_first, scenes) in [(0, true, 20), (1, false, 20), (2, false, 5), (3, true, 5)] {
        let svc = service(&format!("ex{round}"));
        let out = dir.join(format!("dataset-{round}"));
        let (agg, publisher) = if publisher_first {
            let p = example_publisher(&svc, scenes, 7, &dir);
            (Running::start(&out, &svc), p)
        } else {
            let a = Running::start(&out, &svc);
            a.ready();
            (a, example_publisher(&svc, scenes, 7, &dir))
        };
        let p = wait(publisher, "example publisher");
        assert!(p.status.success(), "round {round}: the example publisher failed:\n{}", text(&p));
        assert!(text(&p).contains(&format!("sent {scenes} scenes")), "{}", text(&p));
        let (status, log) = agg.terminate();
        assert!(status.success(), "round {round}: {log}");
        assert!(log.contains("0 rejected"), "round {round}: the aggregator refused a scene: {log}");
        let expected: BTreeMap<(u64, u32), usize> = (0..scenes).map(|id| ((id, 7), 1)).collect();
        let what = format!("round {round}: {scenes} scenes, publisher first: {publisher_first}");
        assert_eq!(committed(&out), expected, "{what}: {log}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 15.1: the transport constants of `schemas/` are the ones every Tessera process uses
/// (`TransportConfig::service_options`), and the prose states each of them.
#[test]
fn issue_15_1_the_transport_spec_is_what_the_code_opens() {
    let t = spec()["transport"].clone();
    assert!(t.is_object(), "prediction-message.json has a transport section");
    let config = TransportConfig::default();
    let o = config.service_options();
    let named = |pattern: &Value| pattern.as_str().unwrap().replace("<service>", &config.service);
    assert_eq!(t["iceoryx2_version"], "0.10.0");
    assert_eq!(t["default_service"], config.service.as_str());
    assert_eq!(named(&t["file_prefix"]), o.prefix);
    let ps = &t["publish_subscribe"];
    assert_eq!(named(&ps["name"]), o.service_name);
    assert_eq!(ps["user_header_type_name"], o.header_type_name);
    assert_eq!(ps["user_header_size"], tessera_message::HEADER_SIZE as u64);
    assert_eq!(ps["user_header_alignment"], std::mem::align_of::<tessera_message::PredictionHeader>() as u64);
    assert_eq!(ps["payload_type_name"], "u8");
    let numbers = [
        (&ps["payload_alignment"], o.payload_alignment),
        (&ps["max_publishers"], o.max_publishers),
        (&ps["max_subscribers"], o.max_subscribers),
        (&ps["subscriber_max_buffer_size"], o.subscriber_max_buffer_size),
        (&ps["subscriber_max_borrowed_samples"], o.subscriber_max_borrowed_samples),
        (&ps["history_size"], o.history_size),
        (&ps["max_nodes"], o.max_nodes),
        (&t["event"]["max_notifiers"], o.max_notifiers),
        (&t["event"]["max_listeners"], o.max_listeners),
        (&t["event"]["max_nodes"], o.max_nodes),
        (&t["event"]["sent_event"], o.event_ids[0]),
        (&t["event"]["notifier_created_event"], o.event_ids[1]),
        (&t["event"]["notifier_dropped_event"], o.event_ids[2]),
        (&t["event"]["notifier_dead_event"], o.event_ids[3]),
        // The confirmations flow the other way: the subscriber notifies, publishers listen.
        (&t["connected"]["max_notifiers"], o.max_listeners),
        (&t["connected"]["max_listeners"], o.max_notifiers),
        (&t["connected"]["max_nodes"], o.max_nodes),
        (&t["connected"]["connected_event"], tessera_transport::event_ids::CONNECTED),
        (&t["publisher"]["initial_max_slice_len"], o.max_slice_len),
        (&t["publisher"]["max_loaned_samples"], o.max_loaned_samples),
        (&t["publisher"]["publish_timeout_ms"], config.publish_timeout_ms as usize),
        (&t["subscriber_tick_ms"], config.tick_ms as usize),
    ];
    for (i, (spec, code)) in numbers.iter().enumerate() {
        assert_eq!(spec.as_u64(), Some(*code as u64), "transport constant #{i}: spec {spec} vs code {code}");
    }
    assert_eq!(ps["enable_safe_overflow"], o.enable_safe_overflow);
    issue_16_acks_section_matches(&t["acks"], &config, &named);
    assert_eq!(named(&t["connected"]["name"]), o.connected_service_name);
    assert_eq!(named(&t["event"]["name"]), o.service_name);
    let md = transport_md();
    for stated in [
        "The iceoryx2 file prefix is `S_`",
        "`S/predictions/connected`",
        "| `payload_alignment` | 64 |",
        "| `subscriber_max_buffer_size` | 8 |",
        "| `enable_safe_overflow` | `false` |",
        "| `notifier_created_event` | 2 |",
        "Notify event 1 on the `S/predictions` event service, after every send",
        "A send that reaches 0\n   subscribers is a lost scene",
        "## 4. The connection handshake",
        "## 8. Acknowledgements (optional)",
        "| `enable_safe_overflow` | `true` |",
        "notify event 5 (`COMMIT_REQUESTED`)",
        "takes a **new sequence number**",
    ] {
        assert!(md.contains(stated), "schemas/transport.md states {stated:?}");
    }
}

/// The `payload.rules` entry of the spec that contains `phrase` (panics if none does).
fn rule(phrase: &str) -> String {
    let spec = spec();
    let rules = spec["payload"]["rules"].as_array().unwrap();
    let found = rules.iter().filter_map(Value::as_str).find(|r| r.contains(phrase));
    found.unwrap_or_else(|| panic!("prediction-message.json payload.rules states {phrase:?}")).to_owned()
}

/// Issue 15.1, the rules the byte layout left unstated: each is in the spec (JSON and prose)
/// and each holds in the decoder and the scorer.
#[test]
fn issue_15_1_the_message_rules_beyond_the_layout_are_stated_and_hold() {
    use tessera_core::geometry::GridShape;
    use tessera_core::{ClassId, CostModel, Extent, LogId, RotatedBox, SceneId};
    use tessera_message::{
        DecodeErrorKind as K, Detection, DetectionProblem, OwnedMessage, SceneDims, SceneMeta,
    };
    use tessera_message::{TIMESTAMP_US_MAX, TIMESTAMP_US_MIN, decode};

    let md = transport_md();
    for stated in [
        "Empty sections have offset 0 and length 0",
        "`anchor_classes` must equal the number of configured classes",
        "A receiver accepts a\n  larger `payload_len`",
        "The anchor map need not divide evenly by the region grid",
        "Prediction entropy uses the mixture weights as sent",
        "`det_id` must equal the record's index",
        "`timestamp_us` must lie in",
        "Replay rewrites `worker_id` and `sequence`",
        "A scene's `est_cost` counts every detection once",
    ] {
        assert!(md.contains(stated), "schemas/transport.md states {stated:?}");
    }
    let meta = |timestamp_us| SceneMeta {
        worker_id: 1,
        sequence: 0,
        scene_id: SceneId(9),
        log_id: LogId(1),
        timestamp_us,
        model_version: "m".into(),
        extent: Extent::new(-10.0, 10.0, -10.0, 10.0).unwrap(),
    };
    let dims = |n| SceneDims {
        anchor_classes: 3,
        anchor_rows: 3,
        anchor_cols: 3,
        mixture_modes: 2,
        num_detections: n,
        det_embedding_dim: 0,
        scene_embedding_dim: 0,
    };
    let det = |x: f32, weights: [f32; 2]| Detection {
        class: ClassId::from_index(0).unwrap(),
        score: 0.5,
        bbox: RotatedBox::new(x, -5.0, 2.0, 1.0, 0.0).unwrap(),
        predicted_loss: 0.0,
        mixture_weights: weights.to_vec(),
    };
    let encode = |ts, dets: &[Detection]| {
        OwnedMessage::encode(&meta(ts), dims(dets.len() as u32), |e| {
            e.anchors_mut().fill(0.5);
            dets.iter().enumerate().try_for_each(|(i, d)| e.set_detection(i as u32, d))
        })
        .unwrap()
    };
    let refused = |m: &OwnedMessage| decode(&m.header, m.payload()).map(drop).unwrap_err().kind;

    // Empty sections, detections too, have offset 0; a non-zero offset is refused.
    rule("An empty section (length 0) has offset 0");
    let mut m = encode(0, &[]);
    assert_eq!((m.header.detections_offset, m.header.scene_embedding_offset), (0, 0));
    decode(&m.header, m.payload()).unwrap();
    m.header.detections_offset = 64 * 8;
    assert!(matches!(refused(&m), K::SectionPlacement { section: "detections", .. }));

    // The anchor map's class count is a requirement.
    rule("must equal the number of configured classes");
    let mut m = encode(0, &[]);
    m.header.anchor_classes = 17;
    assert!(matches!(refused(&m), K::Dimension { field: "anchor_classes", .. }));
    let m = encode(0, &[]);
    let four = tessera_core::ClassVocabulary::new(&["vehicle", "pedestrian", "cyclist", "truck"]).unwrap();
    let e = tessera_message::decode_for(&m.header, m.payload(), &four).unwrap_err();
    assert!(matches!(e.kind, K::ClassCount { found: 3, expected: 4, .. }), "{e}");
    tessera_message::decode_for(&m.header, m.payload(), &Default::default()).unwrap();

    // payload_len may exceed the last section (up to the slice); bytes past it are ignored.
    rule("a receiver accepts a larger payload_len");
    let mut m = encode(0, &[]);
    let end = m.payload().len();
    m.resize(end + 64);
    m.payload_mut()[end..].fill(0xAB);
    m.header.payload_len += 64;
    let view = decode(&m.header, m.payload()).expect("a longer payload_len is accepted");
    assert_eq!((view.anchors.len(), view.detections.len()), (27, 0));
    m.header.payload_len += 1; // beyond the slice
    assert!(matches!(refused(&m), K::PayloadTooShort { .. }));

    // det_id must equal its index.
    rule("det_id equals the record's index");
    let mut m = encode(0, &[det(0.0, [0.5, 0.5])]);
    let off = m.header.detections_offset as usize;
    m.payload_mut()[off..off + 4].copy_from_slice(&5u32.to_le_bytes());
    let kind = refused(&m);
    assert!(
        matches!(kind, K::Detection { index: 0, problem: DetectionProblem::IdMismatch { found: 5 } }),
        "{kind:?}"
    );

    // The timestamp range: its ends are accepted, one microsecond beyond is refused.
    rule("timestamp_us is in [0, 9223372036854775]");
    assert_eq!((TIMESTAMP_US_MIN, TIMESTAMP_US_MAX), (0, 9_223_372_036_854_775));
    assert_eq!(tessera_core::time::rfc3339_micros(TIMESTAMP_US_MIN), "1970-01-01T00:00:00.000000Z");
    assert_eq!(tessera_core::time::rfc3339_micros(TIMESTAMP_US_MAX), "2262-04-11T23:47:16.854775Z");
    for ts in [TIMESTAMP_US_MIN, TIMESTAMP_US_MAX] {
        decode(&encode(ts, &[]).header, encode(ts, &[]).payload()).unwrap();
    }
    for ts in [TIMESTAMP_US_MIN - 1, TIMESTAMP_US_MAX + 1, i64::MIN, i64::MAX] {
        assert!(matches!(refused(&encode(ts, &[])), K::Timestamp { value } if value == ts), "{ts}");
    }

    // Prediction entropy on the weights as sent (they sum to 1.0008, within the tolerance),
    // not renormalised; a scene's est_cost counts the detection outside the extent, which
    // touches no region; a 3 × 3 anchor map on a 2 × 2 grid (not a divisor) puts anchor
    // rows and columns 0 | 1, 2 by their centres.
    rule("Mixture weights are used as sent");
    rule("counts every detection once, including detections touching no region");
    rule("The anchor map need not divide evenly by the region grid");
    let weights = [0.7004f32, 0.3004];
    let m = encode(0, &[det(-5.0, weights), det(500.0, [0.5, 0.5])]);
    let view = decode(&m.header, m.payload()).unwrap();
    let shape = GridShape::new(2, 2).unwrap();
    let scores = tessera_score::Scorer::new(shape, CostModel::PAPER).score(&view).unwrap();
    let as_sent: f64 = weights.iter().map(|&w| -(w as f64) * (w as f64).ln()).sum();
    let sum: f64 = weights.iter().map(|&w| w as f64).sum();
    let renormalised: f64 = weights.iter().map(|&w| w as f64 / sum).map(|p| -p * p.ln()).sum();
    let h = scores.detections[0].pred_entropy as f64;
    assert!(
        (h - as_sent).abs() < 1e-5 && (h - renormalised).abs() > 1e-4,
        "{h} vs {as_sent} / {renormalised}"
    );
    assert!(scores.detection_cells(1).is_empty(), "the second detection is outside the extent");
    assert_eq!(scores.totals.est_cost, 2.0, "both detections count in the scene's est_cost");
    assert_eq!(scores.est_cost.iter().map(|&c| c as f64).sum::<f64>(), 1.0, "regions: only the one inside");
    let h_half = std::f64::consts::LN_2; // every anchor is p = 0.5
    let per_region: Vec<f64> =
        scores.det_entropy.iter().map(|&e| (e as f64 / h_half / 3.0).round()).collect();
    assert_eq!(per_region, vec![1.0, 2.0, 2.0, 4.0], "anchors per region (rows 0 | 1 2, cols 0 | 1 2)");
}

/// Issue 15.12: a second aggregator on a service that already has one says what that means
/// and what to do (exit 3: a peer holds the shared memory), not iceoryx2's
/// `ExceedsMaxSupportedSubscribers`.
#[test]
fn issue_15_12_a_second_aggregator_says_another_one_holds_the_service() {
    let svc = service("second");
    let _first = SceneSubscriber::open(&TransportConfig::for_service(&svc), "first-aggregator").unwrap();
    let dir = temp_dir("transport-protocol-second");
    let out = wait(aggregator(&dir.join("dataset"), &svc), "second aggregator");
    let log = text(&out);
    assert_eq!(out.status.code(), Some(3), "{log}");
    assert!(log.contains("another aggregator is subscribed"), "{log}");
    assert!(log.contains(&format!("{svc}/predictions")) && log.contains("--service"), "{log}");
    assert!(!log.contains("ExceedsMaxSupportedSubscribers"), "{log}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 15.12: a user who may not use iceoryx2's directories (here: the binary run as
/// `nobody`, which may not enter root's `/tmp/iceoryx2/`) is told it is a permission problem
/// and what to do, not `NodeCreationFailure::InternalError`. Running as another user needs
/// root; otherwise this test says so and checks nothing (the mapping itself is unit-tested in
/// tessera-transport, `issue_15_12_an_inaccessible_iceoryx2_directory_is_a_permission_error`).
#[test]
fn issue_15_12_an_aggregator_without_access_to_shared_memory_says_so() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("not run: running the aggregator as another user needs root");
        return;
    }
    // Make sure the iceoryx2 root exists and belongs to root, as any earlier run leaves it.
    drop(SceneSubscriber::open(&TransportConfig::for_service(service("perm0")), "probe").unwrap());
    let dir = temp_dir("transport-protocol-perm");
    std::fs::create_dir_all(&dir).unwrap();
    Command::new("chmod").arg("777").arg(&dir).status().unwrap();
    let o = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(env!("CARGO_BIN_EXE_tessera"))
        .args(["aggregate", "--out", dir.join("dataset").to_str().unwrap(), "--service", &service("perm")])
        .args(["--idle-exit", "1"])
        .output()
        .expect("setpriv runs");
    let log = text(&o);
    assert_eq!(o.status.code(), Some(3), "{log}");
    assert!(log.contains("no permission") && log.contains("/tmp/iceoryx2"), "{log}");
    assert!(log.contains("run every process of the pipeline as the user"), "{log}");
    assert!(!log.contains("InternalError"), "{log}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 16.1: the `acks` part of the transport section is what the code opens and writes
/// (service options, event id, wire-format offsets and sizes).
fn issue_16_acks_section_matches(a: &Value, config: &TransportConfig, named: &dyn Fn(&Value) -> String) {
    use tessera_transport::ack::{ACK_MAGIC, ACK_VERSION, AckEntry, AckStatus, encode, encoded_len};
    let o = config.service_options();
    assert!(a.is_object(), "the transport section has an acks part");
    assert_eq!(named(&a["name"]), o.ack_service_name);
    assert_eq!(a["enable_safe_overflow"], o.ack_enable_safe_overflow);
    assert_eq!(a["magic"].as_str().unwrap().as_bytes(), &ACK_MAGIC.to_le_bytes());
    let numbers = [
        (&a["max_publishers"], o.ack_max_publishers),
        (&a["max_subscribers"], o.ack_max_subscribers),
        (&a["subscriber_max_buffer_size"], o.ack_subscriber_max_buffer_size),
        (&a["subscriber_max_borrowed_samples"], o.ack_subscriber_max_borrowed_samples),
        (&a["history_size"], o.ack_history_size),
        (&a["max_nodes"], o.max_nodes),
        (&a["initial_max_slice_len"], o.ack_max_slice_len),
        (&a["commit_requested_event"], tessera_transport::event_ids::COMMIT_REQUESTED),
        (&a["heartbeat_ms"], tessera_aggregate::ack::HEARTBEAT.as_millis() as usize),
        (&a["version"], ACK_VERSION as usize),
        (&a["header_size"], tessera_transport::ACK_HEADER_LEN),
        (&a["entry_size"], tessera_transport::ACK_ENTRY_LEN),
        (&a["max_entries"], tessera_transport::ACK_MAX_ENTRIES),
    ];
    for (i, (spec, code)) in numbers.iter().enumerate() {
        assert_eq!(spec.as_u64(), Some(*code as u64), "acks constant #{i}: spec {spec} vs code {code}");
    }
    // Every field's offset, checked against bytes the encoder wrote.
    let e = AckEntry {
        origin: 0x0102 << 64 | 0x0304,
        worker_id: 7,
        status: AckStatus::Duplicate,
        first_sequence: 9,
        count: 3,
    };
    let mut buf = vec![0xFF; encoded_len(1)];
    encode(0xABCD, 5, &[e], &mut buf);
    let field = |list: &Value, name: &str| {
        let f =
            list.as_array().unwrap().iter().find(|f| f["name"] == name).unwrap_or_else(|| panic!("{name}"));
        f["offset"].as_u64().unwrap() as usize
    };
    let u64_at = |at: usize| u64::from_le_bytes(buf[at..at + 8].try_into().unwrap());
    let u32_at = |at: usize| u32::from_le_bytes(buf[at..at + 4].try_into().unwrap());
    let h = &a["header"];
    assert_eq!(u32_at(field(h, "magic")), ACK_MAGIC);
    assert_eq!(u32_at(field(h, "entry_count")), 1);
    assert_eq!(u64_at(field(h, "instance")), 0xABCD);
    assert_eq!(u64_at(field(h, "number")), 5);
    let en = &a["entry"];
    let base = tessera_transport::ACK_HEADER_LEN;
    let at = base + field(en, "origin");
    assert_eq!(u128::from_le_bytes(buf[at..at + 16].try_into().unwrap()), e.origin);
    assert_eq!(u64_at(base + field(en, "first_sequence")), 9);
    assert_eq!(u32_at(base + field(en, "worker_id")), 7);
    assert_eq!(u32_at(base + field(en, "count")), 3);
    assert_eq!(buf[base + field(en, "status")], AckStatus::Duplicate as u8);
}
