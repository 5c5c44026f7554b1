//! Resends by reference (`tessera_transport::resend`), through iceoryx2 in one process: a
//! replayed scene, kept as its log record and not as a copy, reaches a new aggregator
//! instance byte for byte as it was first sent; a log changed under the publisher is a typed
//! error, not a different scene.

mod common;

use std::io::{Seek, SeekFrom, Write};
use std::ops::ControlFlow;
use std::time::{Duration, SystemTime};

use common::*;
use tessera_message::{HEADER_SIZE, LogWriter, OwnedMessage};
use tessera_transport::synthetic::{self, Preset};
use tessera_transport::*;

/// The payloads of the next `n` scenes the subscriber receives (within 200 ticks).
fn payloads(sub: &mut SceneSubscriber, n: usize) -> Vec<Vec<u8>> {
    let (mut out, mut ticks) = (Vec::new(), 0);
    sub.run(|e| {
        match e {
            SceneEvent::Scene(s) => out.push(s.payload().to_vec()),
            SceneEvent::Tick => ticks += 1,
            _ => {}
        }
        if out.len() >= n || ticks >= 200 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    })
    .unwrap();
    out
}

/// Heartbeats of aggregator `instance`, read by the publisher between them; returns what the
/// last wait for acknowledgements said.
fn heartbeats(config: &TransportConfig, p: &ScenePublisher, instance: u64) -> Result<AckReport, AckError> {
    let mut acks = AckPublisher::open(config, instance).unwrap();
    let mut last = p.wait_acked(Duration::from_millis(1));
    for _ in 0..10 {
        acks.publish(&[]);
        last = p.wait_acked(Duration::from_millis(10));
        if matches!(last, Err(AckError::Reproduce { .. })) {
            break;
        }
    }
    last
}

#[test]
fn a_scene_kept_by_reference_is_resent_byte_identical_and_a_changed_log_is_an_error() {
    let _w = Watchdog::new("resend_by_reference");
    let dir = std::env::temp_dir().join(format!("tessera-resend-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let msgs: Vec<OwnedMessage> = (0..3u64)
        .map(|i| {
            let m = synthetic::meta(6, 1, i);
            OwnedMessage::encode(&m, Preset::Small.dims(i), |e| {
                synthetic::fill(e, 6, synthetic::scene_id(1, i))
            })
            .unwrap()
        })
        .collect();
    let path = dir.join("a.tpl");
    let mut w = LogWriter::new(std::fs::File::create(&path).unwrap()).unwrap();
    for m in &msgs {
        w.append(&m.header, m.payload()).unwrap();
    }
    w.finish().unwrap().flush().unwrap();

    let mut config = unique_config();
    config.acks.enabled = true;
    let mut sub = SceneSubscriber::open(&config, "agg").unwrap();
    let p = ScenePublisher::open(&config, 4).unwrap();
    payloads(&mut sub, 0); // connects
    let report = replay::replay_dir(&p, &dir, &mut |_| {}).unwrap();
    assert_eq!(report.sent, 3);
    let sent = payloads(&mut sub, 3);
    let want: Vec<Vec<u8>> = msgs.iter().map(|m| m.payload().to_vec()).collect();
    assert_eq!(sent, want);
    assert_eq!(p.unacked(), Some((3, 3 * UNACKED_ENTRY_BYTES)), "references: no payload bytes held");

    // A first aggregator instance, then a second: everything sent to the first is due again.
    assert!(matches!(heartbeats(&config, &p, 11), Err(AckError::Incomplete { unacked: 3, .. })));
    payloads(&mut sub, 0);
    assert!(matches!(heartbeats(&config, &p, 12), Err(AckError::Incomplete { unacked: 3, .. })));
    assert_eq!(payloads(&mut sub, 3), want, "the resends are the bytes first sent");

    // The log changes in place (one payload byte; its modification time moves): the next
    // instance's resend refuses to send something else.
    let mut f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    f.seek(SeekFrom::Start(16 + 8 + HEADER_SIZE as u64)).unwrap();
    f.write_all(&[0xFF]).unwrap();
    f.set_modified(SystemTime::now() + Duration::from_secs(5)).unwrap();
    drop(f);
    match heartbeats(&config, &p, 13) {
        Err(AckError::Reproduce {
            scene_id,
            source: ReproduceError::Changed { path: named, offset, .. },
        }) => {
            assert_eq!((scene_id, named, offset), (msgs[0].header.scene_id, path.clone(), 16));
        }
        other => panic!("expected a changed log, got {other:?}"),
    }
    assert_eq!(p.unacked().map(|u| u.0), Some(3), "nothing was settled or dropped");
    let _ = std::fs::remove_dir_all(&dir);
}
