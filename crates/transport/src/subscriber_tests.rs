//! The lost wake-up of issue 5, reproduced deterministically: the iceoryx2 race that leaves a
//! listener "notified" with an empty socket is forced by reading the listener's datagram from
//! outside iceoryx2 (what the racing listener pass does), then the subscriber must re-arm.

use std::ops::ControlFlow;
use std::os::fd::BorrowedFd;
use std::os::unix::net::UnixDatagram;
use std::time::Duration;

use iceoryx2::prelude::*;

use super::*;
use crate::ScenePublisher;
use crate::synthetic::{self, Preset};

fn config(tag: &str) -> TransportConfig {
    set_log_level_from_env_or(LogLevel::Warn);
    let service = format!("tu{}{tag}", std::process::id());
    TransportConfig { tick_ms: 50, publish_timeout_ms: 60_000, ..TransportConfig::for_service(service) }
}

fn publish(p: &ScenePublisher, index: u64) {
    let m = synthetic::meta(7, p.worker_id(), index);
    let mut loaned = p.loan(&m, Preset::Small.dims(index)).unwrap();
    synthetic::fill(&mut loaned.encoder(), 7, synthetic::scene_id(p.worker_id(), index)).unwrap();
    loaned.finish().send().unwrap();
}

/// Runs the subscriber until `ticks` ticks passed; returns the scenes it received.
fn run_for_ticks(sub: &mut SceneSubscriber, ticks: usize) -> usize {
    let (mut scenes, mut seen) = (0, 0);
    sub.run(|e| {
        match e {
            SceneEvent::Scene(_) => scenes += 1,
            SceneEvent::Tick => seen += 1,
            _ => {}
        }
        if seen >= ticks { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    })
    .unwrap();
    scenes
}

/// A second handle on the listener's socket (a `dup`), outside iceoryx2's bookkeeping.
fn listener_socket(sub: &SceneSubscriber) -> UnixDatagram {
    use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
    // SAFETY: the listener owns the descriptor and outlives this call (the raw value is
    // used at once, to dup it); the dup is owned separately and never closes the original.
    let owned = unsafe {
        let fd = sub.ports.listener.file_descriptor().native_handle();
        BorrowedFd::borrow_raw(fd)
    }
    .try_clone_to_owned()
    .unwrap();
    let socket = UnixDatagram::from(owned);
    // Bounds the test's own reads only; a missing datagram fails the test below.
    socket.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    socket
}

#[test]
fn issue_5_a_listener_left_notified_with_an_empty_socket_is_re_armed_by_the_tick() {
    let config = config("rearm");
    let mut sub = SceneSubscriber::open(&config, "agg").unwrap();
    let p = ScenePublisher::open(&config, 1).unwrap();
    run_for_ticks(&mut sub, 1); // connects and confirms
    let socket = listener_socket(&sub);

    // The racing interleaving's end state: the scene is in the buffer and the shared state
    // says "notified", but the socket the WaitSet watches is empty.
    publish(&p, 0);
    let mut byte = [0u8; 64];
    socket.recv(&mut byte).expect("the send put a datagram in the listener's socket");

    // No wake-up comes; the tick finds the scene, and must re-arm the listener.
    assert_eq!(run_for_ticks(&mut sub, 1), 1);
    assert_eq!(sub.stats().received_on_tick, 1, "{:?}", sub.stats());

    // Re-armed: the next send reaches the socket again (while the state stayed "notified",
    // every notifier skipped the socket and this read timed out).
    publish(&p, 1);
    socket.recv(&mut byte).expect("after the tick, a notification reaches the socket again");
}
