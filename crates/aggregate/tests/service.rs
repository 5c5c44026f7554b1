//! The service end to end in one process: the aggregator's receive loop, scoring and writer
//! on their threads, fed by a raw publisher (a misbehaving worker), with the log captured.

mod common;

use common::{RawPublisher, aggregator, log_lines, message, temp_dir, unique_config};
use tessera_aggregate::{Dataset, DatasetConfig};

/// Issue 15, item 3: a dropped duplicate names its scene, model version, worker and
/// sequence number (it used to move a counter only).
#[test]
fn issue_15_3_a_dropped_duplicate_names_scene_model_worker_and_sequence() {
    let (transport, out) = (unique_config(), temp_dir("dup"));
    let agg = aggregator(&transport, &out, 2);
    let p = RawPublisher::open(&transport);
    p.send_message(&message(1001, 31, 0));
    p.send_message(&message(1001, 32, 7)); // the same scene, from another worker
    p.send_message(&message(1002, 31, 1));
    let report = agg.join().unwrap().unwrap();
    assert_eq!(report.status.duplicates, 1);
    let scene_id = message(1001, 0, 0).header.scene_id;
    let lines = log_lines(&[&format!("scene {scene_id} "), "sim-v1", "worker 32", "sequence 7", "duplicate"]);
    assert_eq!(lines.len(), 1, "one line names the dropped duplicate: {:?}", log_lines(&["duplicate"]));
    std::fs::remove_dir_all(&out).unwrap();
}

/// Issue 15, item 3: a refused message is logged exactly once (the subscriber and the
/// aggregator both used to log it), and a refused bad-magic message is not followed by a
/// "scenes lost" gap warning: it took its publisher's next sequence number.
#[test]
fn issue_15_3_a_refused_bad_magic_is_logged_once_and_is_not_a_gap() {
    let (transport, out) = (unique_config(), temp_dir("magic"));
    let agg = aggregator(&transport, &out, 2);
    let p = RawPublisher::open(&transport);
    p.send_message(&message(2001, 41, 0));
    let mut bad = message(2002, 41, 1);
    bad.header.magic = 0xdead_beef;
    p.send_message(&bad);
    p.send_message(&message(2003, 41, 2));
    let report = agg.join().unwrap().unwrap();
    assert_eq!((report.status.rejected, report.status.gaps), (1, 0), "{:?}", report.status);
    let refusals = log_lines(&["0xdeadbeef"]);
    assert_eq!(refusals.len(), 1, "logged once: {refusals:?}");
    let gaps = log_lines(&["worker: 41"]);
    assert!(gaps.is_empty(), "no sequence warning for worker 41: {gaps:?}");
    std::fs::remove_dir_all(&out).unwrap();
}

/// Issue 15, item 3: a copy of a scene with other content from another worker (a buggy or
/// rogue worker under the same user) is refused, counted and logged with both workers; the
/// first copy is kept (it used to be dropped as a duplicate, unchecked).
#[test]
fn issue_15_3_a_copy_with_other_content_is_a_conflict_logged_with_both_workers() {
    let (transport, out) = (unique_config(), temp_dir("conflict"));
    let agg = aggregator(&transport, &out, 2);
    let p = RawPublisher::open(&transport);
    let first = message(3001, 51, 0);
    p.send_message(&first);
    let mut rogue = message(3001, 52, 0);
    let at = rogue.header.anchors_offset as usize;
    rogue.payload_mut()[at..at + 4].copy_from_slice(&0.125f32.to_le_bytes());
    p.send_message(&rogue);
    p.send_message(&message(3001, 53, 0)); // the same content as the first: a duplicate
    p.send_message(&message(3002, 51, 1));
    let report = agg.join().unwrap().unwrap();
    assert_eq!((report.status.conflicts, report.status.duplicates), (1, 1), "{:?}", report.status);
    let scene = first.header.scene_id;
    let lines = log_lines(&["conflict", &format!("scene {scene} "), "sim-v1", "worker 52", "worker 51"]);
    assert_eq!(lines.len(), 1, "{:?}", log_lines(&["conflict"]));
    let (ds, _) = Dataset::open(DatasetConfig::new(&out)).unwrap();
    assert_eq!(ds.content(scene, "sim-v1").map(|c| c.worker), Some(51), "the first copy is kept");
    drop(ds);
    std::fs::remove_dir_all(&out).unwrap();
}
