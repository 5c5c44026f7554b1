//! Rust workers in their own processes publishing to a subscriber in this process.
//! (See `common` for how the workers are spawned.)

mod common;

use std::time::Duration;

use common::*;
use tessera_transport::synthetic::Preset;
use tessera_transport::{SceneSubscriber, TransportConfig};

#[test]
fn four_workers_deliver_every_scene_exactly_once() {
    let _w = Watchdog::new("four_workers");
    let config = unique_config();
    let mut sub = SceneSubscriber::open(&config, "aggregator").unwrap();
    let per_worker = 150;
    let workers: Vec<_> = (1..=4).map(|w| spawn_rust(&config, w, 11, 0, per_worker, "small", 0)).collect();
    let r = collect(
        &mut sub,
        11,
        Preset::Small,
        |r| r.scene_ids.len() == 4 * per_worker as usize,
        |_| true,
        |_, _| {},
    );
    for w in workers {
        let line = w.finish();
        assert_eq!(summary_value(&line, "sent"), per_worker as f64, "{line}");
    }
    r.assert_clean();
    assert_eq!(r.sequences.len(), 4);
    for w in 1..=4 {
        assert_eq!(r.count(w), per_worker as usize, "worker {w}");
    }
    let s = sub.stats();
    assert_eq!((s.received, s.rejected, s.gaps, s.duplicates), (4 * per_worker, 0, 0, 0), "{s:?}");
}

#[test]
fn a_killed_worker_leaves_the_others_served() {
    let _w = Watchdog::new("killed_worker");
    let config = unique_config();
    let mut sub = SceneSubscriber::open(&config, "aggregator").unwrap();
    let per_worker = 200;
    let victim = std::cell::RefCell::new(Some(spawn_rust(&config, 9, 5, 0, 1_000_000, "small", 2)));
    let others: Vec<_> = (1..=2).map(|w| spawn_rust(&config, w, 5, 0, per_worker, "small", 3)).collect();
    let others_done = |r: &Received| r.count(1) == per_worker as usize && r.count(2) == per_worker as usize;
    let r = collect(
        &mut sub,
        5,
        Preset::Small,
        |r| victim.borrow().is_none() && others_done(r),
        // The tick removed the dead worker's resources.
        |s| s.stats().dead_nodes_cleaned >= 1,
        |_, r| {
            if r.count(9) >= 30 {
                drop(victim.borrow_mut().take()); // SIGKILL, then reap
            }
        },
    );
    for w in others {
        w.finish();
    }
    r.assert_clean();
    assert!(r.count(9) >= 30, "the victim published before it was killed");
    assert!(sub.stats().publishers_died >= 1 || sub.stats().dead_nodes_cleaned >= 1, "{:?}", sub.stats());
}

#[test]
fn a_slow_subscriber_back_pressures_instead_of_losing() {
    let _w = Watchdog::new("slow_subscriber");
    let config = TransportConfig { subscriber_buffer: 2, max_in_flight: 2, ..unique_config() };
    let mut sub = SceneSubscriber::open(&config, "aggregator").unwrap();
    let count = 40u64;
    let worker = spawn_rust(&config, 1, 3, 0, count, "small", 0);
    let r = collect(
        &mut sub,
        3,
        Preset::Small,
        |r| r.count(1) == count as usize,
        |_| true,
        |_, _| std::thread::sleep(Duration::from_millis(25)),
    );
    let line = worker.finish();
    r.assert_clean();
    assert_eq!(sub.stats().gaps, 0);
    // Nothing was dropped, so the publisher must have waited for the subscriber: at least
    // (count - buffer - in flight - loans) scenes × 25 ms in total, give or take.
    let waited = summary_value(&line, "waited_ms");
    assert!(waited >= 0.5 * (count - 6) as f64 * 25.0, "publisher waited only {waited} ms: {line}");
}

#[test]
fn standard_scenes_arrive_bit_identical() {
    let _w = Watchdog::new("standard_scenes");
    let config = unique_config();
    let mut sub = SceneSubscriber::open(&config, "aggregator").unwrap();
    let worker = spawn_rust(&config, 4, 99, 1_000, 6, "standard", 0);
    let r = collect(&mut sub, 99, Preset::Standard, |r| r.count(4) == 6, |_| true, |_, _| {});
    worker.finish();
    r.assert_clean();
}
