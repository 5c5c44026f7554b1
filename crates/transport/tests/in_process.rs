//! Publisher and subscriber in one process: timeouts, refusals, restarts, the config.

mod common;

use std::ops::ControlFlow;
use std::time::Duration;

use common::*;
use tessera_message::{Detection, SceneDims};
use tessera_transport::synthetic::{self, Preset};
use tessera_transport::*;

fn publish(p: &ScenePublisher, seed: u64, index: u64) -> Result<SendReport, SendError> {
    let m = synthetic::meta(seed, p.worker_id(), index);
    let mut loaned = p.loan(&m, Preset::Small.dims(index)).unwrap();
    synthetic::fill(&mut loaned.encoder(), seed, synthetic::scene_id(p.worker_id(), index)).unwrap();
    loaned.finish().send()
}

/// Runs the subscriber until `n` events other than ticks arrived (or `ticks` ticks passed).
fn events(sub: &mut SceneSubscriber, n: usize, ticks: usize) -> Vec<SceneEvent> {
    let (mut out, mut seen_ticks) = (Vec::new(), 0);
    sub.run(|e| {
        match e {
            SceneEvent::Tick => seen_ticks += 1,
            e => out.push(e),
        }
        if out.len() >= n || seen_ticks >= ticks { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    })
    .unwrap();
    out
}

#[test]
fn no_subscriber_is_a_typed_error_after_the_timeout() {
    let _w = Watchdog::new("no_subscriber");
    let config = TransportConfig { publish_timeout_ms: 200, ..unique_config() };
    let p = ScenePublisher::open(&config, 1).unwrap();
    match publish(&p, 1, 0) {
        Err(SendError::NoSubscriber { sequence: 0, waited, .. }) => {
            assert!(waited >= Duration::from_millis(200))
        }
        other => panic!("expected NoSubscriber, got {other:?}"),
    }
    assert_eq!(p.next_sequence(), 1, "the failed scene used its number: the receiver sees the gap");
}

#[test]
fn a_stalled_subscriber_times_the_publisher_out() {
    let _w = Watchdog::new("stalled_subscriber");
    let config = TransportConfig { publish_timeout_ms: 300, subscriber_buffer: 2, ..unique_config() };
    let mut sub = SceneSubscriber::open(&config, "stalled").unwrap();
    let p = ScenePublisher::open(&config, 2).unwrap();
    // Connect the subscriber (it connects when it receives), then stop receiving.
    events(&mut sub, 0, 1);
    let mut outcome = None;
    for i in 0..10 {
        match publish(&p, 2, i) {
            Ok(_) => continue,
            Err(e) => {
                outcome = Some((i, e));
                break;
            }
        }
    }
    match outcome {
        Some((2, SendError::Timeout { sequence: 2, waited, .. })) => {
            assert!(waited >= Duration::from_millis(300))
        }
        other => panic!("expected a timeout on the third scene, got {other:?}"),
    }
    let got = events(&mut sub, 2, 20);
    assert_eq!(got.len(), 2, "the two buffered scenes are still there: {got:?}");
}

#[test]
fn a_bad_message_is_rejected_and_the_subscriber_carries_on() {
    let _w = Watchdog::new("bad_message");
    let config = unique_config();
    let mut sub = SceneSubscriber::open(&config, "agg").unwrap();
    let p = ScenePublisher::open(&config, 3).unwrap();
    events(&mut sub, 0, 1);
    let dims = Preset::Small.dims(0);
    let m = synthetic::meta(1, 3, 0);
    let mut loaned = p.loan(&m, dims).unwrap();
    synthetic::fill(&mut loaned.encoder(), 1, synthetic::scene_id(3, 0)).unwrap();
    let bad = Detection {
        class: tessera_core::ClassId::from_index(0).unwrap(),
        score: 2.0, // not a probability
        bbox: tessera_core::RotatedBox::new(0.0, 0.0, 4.0, 2.0, 0.0).unwrap(),
        predicted_loss: 0.0,
        mixture_weights: vec![1.0 / 6.0; 6],
    };
    loaned.encoder().set_detection(5, &bad).unwrap();
    loaned.finish().send().unwrap();
    publish(&p, 1, 1).unwrap();
    let got = events(&mut sub, 2, 50);
    match &got[..] {
        [SceneEvent::Rejected(e), SceneEvent::Scene(s)] => {
            assert_eq!((e.worker_id, e.sequence), (3, 0));
            assert!(e.to_string().contains("detection 5"), "{e}");
            assert_eq!(s.header().sequence, 1);
        }
        other => panic!("expected a rejection then a scene, got {other:?}"),
    }
    let s = sub.stats();
    assert_eq!((s.received, s.rejected, s.gaps), (2, 1, 0), "a rejected scene is not also a gap: {s:?}");
}

#[test]
fn finish_checked_refuses_a_bad_anchor_at_the_source() {
    let config = unique_config();
    let p = ScenePublisher::open(&config, 4).unwrap();
    let m = synthetic::meta(1, 4, 0);
    let mut loaned = p.loan(&m, Preset::Small.dims(0)).unwrap();
    synthetic::fill(&mut loaned.encoder(), 1, synthetic::scene_id(4, 0)).unwrap();
    loaned.encoder().anchors_mut()[7] = f32::NAN;
    let err = loaned.finish_checked().unwrap_err();
    assert!(err.to_string().contains("anchors"), "{err}");
}

#[test]
fn a_restarted_worker_is_one_restart_event() {
    let _w = Watchdog::new("restart");
    let config = unique_config();
    let mut sub = SceneSubscriber::open(&config, "agg").unwrap();
    for _run in 0..2 {
        let p = ScenePublisher::open(&config, 5).unwrap();
        events(&mut sub, 0, 1);
        for i in 0..3 {
            publish(&p, 1, i).unwrap();
        }
        let got = events(&mut sub, 3 + _run, 50);
        assert!(got.iter().all(|e| !matches!(e, SceneEvent::Rejected(_))), "{got:?}");
    }
    let s = sub.stats();
    assert_eq!((s.received, s.restarts, s.duplicates, s.gaps), (6, 1, 0, 0), "{s:?}");
}

#[test]
fn loans_refuse_oversized_scenes_and_bad_metadata() {
    let config = TransportConfig { max_slice_len: 4096, ..unique_config() };
    let p = ScenePublisher::open(&config, 6).unwrap();
    let m = synthetic::meta(1, 6, 0);
    match p.loan(&m, SceneDims::STANDARD) {
        Err(LoanError::TooLarge { need: 489_536, max_slice_len: 4096, .. }) => {}
        other => panic!("{other:?}"),
    }
    let bad = tessera_message::SceneMeta { model_version: String::new(), ..m };
    let tiny = SceneDims { anchor_rows: 2, anchor_cols: 2, num_detections: 1, ..Preset::Small.dims(0) };
    assert!(matches!(p.loan(&bad, tiny), Err(LoanError::Encode { .. })));
}

#[test]
fn mismatched_options_fail_to_open_with_the_service_named() {
    let config = unique_config();
    let _p = ScenePublisher::open(&config, 7).unwrap();
    let other = TransportConfig { overflow: Overflow::DropOldest, ..config.clone() };
    let err = SceneSubscriber::open(&other, "agg").unwrap_err();
    assert!(err.to_string().contains(&config.service), "{err}");
    assert!(matches!(err, OpenError::Iceoryx { step: "publish-subscribe service", .. }), "{err}");
    let err = ScenePublisher::open(&TransportConfig::for_service("a/b"), 1).unwrap_err();
    assert!(matches!(err, OpenError::Config(TransportConfigError::Service(_))), "{err}");
}

#[test]
fn received_scenes_are_send_and_can_be_scored_on_another_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<ReceivedScene>();
    assert_send::<ScenePublisher>();
    let _w = Watchdog::new("threads");
    let config = TransportConfig { max_in_flight: 2, ..unique_config() };
    let mut sub = SceneSubscriber::open(&config, "agg").unwrap();
    let p = ScenePublisher::open(&config, 8).unwrap();
    events(&mut sub, 0, 1);
    let sender =
        std::thread::spawn(move || (0..6).map(|i| publish(&p, 9, i).unwrap().sequence).collect::<Vec<_>>());
    let (tx, rx) = std::sync::mpsc::channel::<ReceivedScene>();
    let scorer = std::thread::spawn(move || {
        rx.iter()
            .map(|s| {
                std::thread::sleep(Duration::from_millis(20));
                synthetic::check(&s.view(), 9, Preset::Small).map(|_| s.header().sequence)
            })
            .collect::<Result<Vec<_>, _>>()
    });
    let mut n = 0;
    sub.run(|e| {
        if let SceneEvent::Scene(s) = e {
            tx.send(s).unwrap();
            n += 1;
        }
        if n == 6 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    })
    .unwrap();
    drop(tx);
    assert_eq!(scorer.join().unwrap().unwrap(), vec![0, 1, 2, 3, 4, 5]);
    assert_eq!(sender.join().unwrap(), vec![0, 1, 2, 3, 4, 5]);
    assert_eq!(sub.in_flight(), 0);
}

#[test]
fn config_json_has_defaults_and_refuses_unknown_fields() {
    let c: TransportConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(c, TransportConfig::default());
    let c: TransportConfig = serde_json::from_str(r#"{"service": "p2", "overflow": "drop_oldest"}"#).unwrap();
    assert_eq!((c.service.as_str(), c.overflow), ("p2", Overflow::DropOldest));
    let err = serde_json::from_str::<TransportConfig>(r#"{"max_publisher": 3}"#).unwrap_err();
    assert!(err.to_string().contains("max_publisher"), "{err}");
}

#[test]
fn a_restarted_subscriber_picks_up_a_running_worker() {
    let _w = Watchdog::new("subscriber_restart");
    let config = unique_config();
    let p = ScenePublisher::open(&config, 9).unwrap();
    let mut first = SceneSubscriber::open(&config, "agg-1").unwrap();
    for i in 0..3 {
        publish(&p, 4, i).unwrap();
    }
    assert_eq!(events(&mut first, 3, 50).len(), 3);
    drop(first);
    let mut second = SceneSubscriber::open(&config, "agg-2").unwrap();
    for i in 3..6 {
        publish(&p, 4, i).unwrap();
    }
    let got = events(&mut second, 4, 50);
    assert!(matches!(got[0], SceneEvent::Sequence(SequenceEvent::Joined { worker: 9, first: 3 })), "{got:?}");
    assert_eq!(got.iter().filter(|e| matches!(e, SceneEvent::Scene(_))).count(), 3, "{got:?}");
    assert_eq!(second.stats().gaps, 0);
}

/// `replay::loan_payload` (the replay worker's path, `loan_read`): a log's payloads are read
/// straight into loans —
/// through a reader buffer smaller than a payload and one larger than the log — arrive byte
/// for byte, and a payload cut short by the end of the file is a typed read error.
#[test]
fn loan_read_delivers_logged_payloads_and_names_a_torn_one() {
    use std::io::{BufReader, Write};
    let _w = Watchdog::new("loan_read");
    let msgs: Vec<_> = (0..3u64)
        .map(|i| {
            let m = synthetic::meta(5, 1, i);
            tessera_message::OwnedMessage::encode(&m, Preset::Small.dims(i), |e| {
                synthetic::fill(e, 5, synthetic::scene_id(1, i))
            })
            .unwrap()
        })
        .collect();
    let path = std::env::temp_dir().join(format!("tessera-loan-read-{}.tpl", std::process::id()));
    let mut w = tessera_message::LogWriter::new(std::fs::File::create(&path).unwrap()).unwrap();
    for m in &msgs {
        w.append(&m.header, m.payload()).unwrap();
    }
    w.finish().unwrap().flush().unwrap();
    let full = std::fs::metadata(&path).unwrap().len();
    // The last record loses the end of its payload.
    std::fs::OpenOptions::new().write(true).open(&path).unwrap().set_len(full - 24).unwrap();

    let config = unique_config();
    let mut sub = SceneSubscriber::open(&config, "agg").unwrap();
    let p = ScenePublisher::open(&config, 4).unwrap();
    events(&mut sub, 0, 1);
    for capacity in [64, 1 << 20] {
        let file = std::fs::File::open(&path).unwrap();
        let mut reader = tessera_message::LogReader::new(BufReader::with_capacity(capacity, file)).unwrap();
        for (i, m) in msgs.iter().enumerate() {
            let header = reader.read_header().unwrap().expect("a record");
            assert_eq!(header, m.header);
            let loan = replay::loan_payload(&p, &mut reader, &header);
            if i < 2 {
                loan.unwrap().finish().unwrap().send().unwrap();
                match &events(&mut sub, 1, 50)[..] {
                    [SceneEvent::Scene(s)] => assert_eq!(s.payload(), m.payload(), "capacity {capacity}"),
                    other => panic!("expected one scene, got {other:?}"),
                }
            } else {
                match loan {
                    Err(replay::RecordError::Read(ReadLoanError::Read { scene_id, source, .. })) => {
                        assert_eq!(scene_id, m.header.scene_id);
                        assert_eq!(source.kind(), std::io::ErrorKind::UnexpectedEof);
                    }
                    Err(other) => panic!("expected a torn read, got {other:?}"),
                    Ok(_) => panic!("a torn payload was read whole"),
                }
            }
        }
    }
    let _ = std::fs::remove_file(&path);
}

/// `replay::replay_dir` (`tessera worker replay`): the logs of a directory in file-name
/// order; a record that does not decode is refused and the replay goes on, a torn record
/// skips the rest of its log, and every other record arrives.
#[test]
fn replay_dir_sends_refuses_and_skips_as_documented() {
    use std::io::Write;
    let _w = Watchdog::new("replay_dir");
    let dir = std::env::temp_dir().join(format!("tessera-replay-dir-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let msg = |i: u64| {
        let m = synthetic::meta(6, 1, i);
        tessera_message::OwnedMessage::encode(&m, Preset::Small.dims(i), |e| {
            synthetic::fill(e, 6, synthetic::scene_id(1, i))
        })
        .unwrap()
    };
    let write = |name: &str, msgs: &[tessera_message::OwnedMessage]| {
        let path = dir.join(name);
        let mut w = tessera_message::LogWriter::new(std::fs::File::create(&path).unwrap()).unwrap();
        for m in msgs {
            w.append(&m.header, m.payload()).unwrap();
        }
        w.finish().unwrap().flush().unwrap();
        path
    };
    let mut bad = msg(1);
    bad.header.num_detections += 1; // disagrees with the payload: does not decode
    write("a.tpl", &[msg(0), bad, msg(2)]);
    let torn = write("b.tpl", &[msg(3), msg(4)]);
    let len = std::fs::metadata(&torn).unwrap().len();
    std::fs::OpenOptions::new().write(true).open(&torn).unwrap().set_len(len - 24).unwrap();
    std::fs::write(dir.join("notes.txt"), b"not a log").unwrap();

    let config = unique_config();
    let mut sub = SceneSubscriber::open(&config, "agg").unwrap();
    let p = ScenePublisher::open(&config, 4).unwrap();
    events(&mut sub, 0, 1);
    let (mut refused, mut skipped, mut sent) = (Vec::new(), Vec::new(), Vec::new());
    let report = replay::replay_dir(&p, &dir, &mut |event| match event {
        replay::ReplayEvent::Sent { scene_id, .. } => sent.push(scene_id),
        replay::ReplayEvent::Refused { path, error } => refused.push((path.to_owned(), error.scene_id)),
        replay::ReplayEvent::Skipped { path, error, .. } => {
            assert!(matches!(error, replay::RecordError::Read(ReadLoanError::Read { .. })), "{error}");
            skipped.push(path.to_owned())
        }
    })
    .unwrap();
    assert_eq!(report, replay::ReplayReport { sent: 3, refused: 1, logs: 2 });
    assert_eq!(refused, vec![(dir.join("a.tpl"), msg(1).header.scene_id)]);
    assert_eq!(skipped, vec![torn.clone()]);
    assert_eq!(sent, [0, 2, 3].map(|i| msg(i).header.scene_id), "each sent scene is told");
    let got: Vec<u64> = events(&mut sub, 3, 50)
        .iter()
        .filter_map(|e| if let SceneEvent::Scene(s) = e { Some(s.header().scene_id) } else { None })
        .collect();
    assert_eq!(got, [0, 2, 3].map(|i| msg(i).header.scene_id));
    match replay::replay_dir(&p, &dir.join("a.tpl").with_extension(""), &mut |_| {}) {
        Err(replay::ReplayError::ReadDir { .. }) => {}
        other => panic!("expected ReadDir, got {other:?}"),
    }
    std::fs::remove_file(dir.join("a.tpl")).unwrap();
    std::fs::remove_file(&torn).unwrap();
    assert!(matches!(replay::replay_dir(&p, &dir, &mut |_| {}), Err(replay::ReplayError::NoLogs { .. })));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 15.1: a publisher never reports success for a scene no subscriber took, and says
/// so within the publish timeout. A subscriber that exists but never confirms its connection
/// (here: one that never runs; in the field, a stalled or killed aggregator) gets no scene:
/// `NoSubscriber` — this send used to hang, waiting on the confirmation listener with a zero
/// timeout, which iceoryx2 takes as "forever". Once the handshake is done a scene is
/// delivered; once the only subscriber has left, the next send is `NoSubscriber` again.
#[test]
fn issue_15_1_a_send_that_reaches_no_subscriber_is_an_error() {
    let _w = Watchdog::new("issue_15_1_no_subscriber");
    let config = TransportConfig { publish_timeout_ms: 300, ..unique_config() };
    let mut sub = SceneSubscriber::open(&config, "agg").unwrap();
    let p = ScenePublisher::open(&config, 3).unwrap();
    match publish(&p, 1, 0) {
        Err(SendError::NoSubscriber { sequence: 0, .. }) => {}
        other => panic!("a subscriber that never confirmed must get nothing, got {other:?}"),
    }
    events(&mut sub, 0, 1); // the subscriber connects and confirms (the handshake)
    let sent = publish(&p, 1, 1).unwrap();
    assert_eq!((sent.sequence, sent.delivered), (1, 1));
    let got = events(&mut sub, 2, 50);
    assert_eq!(got.iter().filter(|e| matches!(e, SceneEvent::Scene(_))).count(), 1, "{got:?}");
    drop(sub);
    match publish(&p, 1, 2) {
        Err(SendError::NoSubscriber { sequence: 2, .. }) => {}
        other => panic!("a scene sent to no subscriber must fail, got {other:?}"),
    }
}

/// Issue 15.1 (stated in `schemas/transport.md`): a replayed log keeps its scenes' bytes, but
/// the replaying worker writes its own `worker_id` and numbers the scenes 0, 1, 2 … in send
/// order, whatever the log recorded.
#[test]
fn issue_15_1_replay_rewrites_worker_id_and_sequence() {
    use std::io::Write;
    let _w = Watchdog::new("issue_15_1_replay_rewrites");
    let dir = std::env::temp_dir().join(format!("tessera-replay-rewrite-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("a.tpl");
    let mut w = tessera_message::LogWriter::new(std::fs::File::create(&path).unwrap()).unwrap();
    let mut logged = Vec::new();
    for i in 0..3u64 {
        // Recorded by worker 77 with sequence numbers 500, 502, 504.
        let m =
            tessera_message::SceneMeta { worker_id: 77, sequence: 500 + 2 * i, ..synthetic::meta(6, 1, i) };
        let msg = tessera_message::OwnedMessage::encode(&m, Preset::Small.dims(i), |e| {
            synthetic::fill(e, 6, synthetic::scene_id(1, i))
        })
        .unwrap();
        assert_eq!((msg.header.worker_id, msg.header.sequence), (77, 500 + 2 * i));
        w.append(&msg.header, msg.payload()).unwrap();
        logged.push(msg);
    }
    w.finish().unwrap().flush().unwrap();
    let config = unique_config();
    let mut sub = SceneSubscriber::open(&config, "agg").unwrap();
    let p = ScenePublisher::open(&config, 4).unwrap();
    events(&mut sub, 0, 1);
    let report = replay::replay_dir(&p, &dir, &mut |e| {
        assert!(matches!(e, replay::ReplayEvent::Sent { .. }), "nothing to skip: {e:?}")
    })
    .unwrap();
    assert_eq!(report.sent, 3);
    let got: Vec<_> = events(&mut sub, 3, 50)
        .into_iter()
        .filter_map(|e| if let SceneEvent::Scene(s) = e { Some(s) } else { None })
        .collect();
    assert_eq!(got.len(), 3);
    for (i, (s, m)) in got.iter().zip(&logged).enumerate() {
        let h = s.header();
        assert_eq!((h.worker_id, h.sequence), (4, i as u64), "scene {i}: the replaying worker's identity");
        assert_eq!((h.scene_id, h.timestamp_us), (m.header.scene_id, m.header.timestamp_us));
        assert_eq!(s.payload(), m.payload(), "the payload as logged");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 15.12: a second aggregator on a service whose one subscriber slot is taken is told
/// so, not handed iceoryx2's `ExceedsMaxSupportedSubscribers`.
#[test]
fn issue_15_12_a_second_subscriber_is_told_another_aggregator_holds_the_service() {
    let config = unique_config();
    let _first = SceneSubscriber::open(&config, "agg-1").unwrap();
    let err = SceneSubscriber::open(&config, "agg-2").unwrap_err();
    let service = format!("{}/predictions", config.service);
    match &err {
        OpenError::SubscribersTaken { service: s, max_subscribers: 1 } => assert_eq!(s, &service),
        other => panic!("expected SubscribersTaken, got {other:?}"),
    }
    let text = err.to_string();
    for part in [service.as_str(), "another aggregator", "--service", "stop"] {
        assert!(text.contains(part), "{part:?} in {text}");
    }
    assert!(!text.contains("ExceedsMaxSupportedSubscribers"), "{text}");
    assert_eq!(tessera_core::ErrorDomain::domain(&err), tessera_core::Domain::External);
}
