//! Receives scenes and prints the subscriber's counters once per second (for manual runs).
//!
//! `cargo run -p tessera-transport --example subscribe_stats -- service=tessera seconds=10`

use std::ops::ControlFlow;
use std::time::{Duration, Instant};

use tessera_transport::{SceneEvent, SceneSubscriber, TransportConfig};

fn arg(name: &str, default: &str) -> String {
    let prefix = format!("{name}=");
    std::env::args()
        .skip(1)
        .find_map(|a| a.strip_prefix(&prefix).map(str::to_owned))
        .unwrap_or(default.into())
}

#[allow(clippy::print_stdout)]
fn main() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
    let config = TransportConfig::for_service(arg("service", "tessera"));
    let seconds: u64 = arg("seconds", "10").parse().expect("seconds=<n>");
    let mut sub = SceneSubscriber::open(&config, "subscribe-stats").unwrap_or_else(|e| panic!("{e}"));
    let (start, mut last) = (Instant::now(), Instant::now());
    let end = start + Duration::from_secs(seconds);
    let outcome = sub.run(|event| {
        match event {
            SceneEvent::Scene(scene) => drop(scene),
            SceneEvent::Rejected(e) => println!("rejected: {e}"),
            SceneEvent::Sequence(e) => println!("sequence: {e:?}"),
            SceneEvent::Tick | SceneEvent::CommitRequested => {}
        }
        let now = Instant::now();
        if now - last >= Duration::from_secs(1) {
            last = now;
            println!("{:?}", start.elapsed());
        }
        if now >= end { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    });
    println!("{outcome:?} {:?}", sub.stats());
}
