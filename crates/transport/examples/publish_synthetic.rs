//! Publishes synthetic scenes, as a worker would (for manual runs and demos).
//!
//! `cargo run -p tessera-transport --example publish_synthetic -- service=tessera worker=1 \
//!  seed=42 first=0 count=100 preset=small pace_ms=0`
//!
//! Prints one line `sent=<n> waited_ms=<total> max_wait_ms=<max>` and exits 0, or the
//! error and exits 1.

use std::time::Duration;

use tessera_transport::synthetic::{Preset, worker};
use tessera_transport::{ScenePublisher, TransportConfig};

fn arg(name: &str, default: &str) -> String {
    let prefix = format!("{name}=");
    std::env::args()
        .skip(1)
        .find_map(|a| a.strip_prefix(&prefix).map(str::to_owned))
        .unwrap_or(default.into())
}

fn num(name: &str, default: u64) -> u64 {
    let v = arg(name, &default.to_string());
    v.parse().unwrap_or_else(|_| panic!("{name}={v} is not a number"))
}

fn main() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
    let config = TransportConfig::for_service(arg("service", "tessera"));
    let preset = Preset::parse(&arg("preset", "small")).expect("preset=small|standard");
    let plan = worker::Plan {
        seed: num("seed", 42),
        first: num("first", 0),
        count: num("count", 100),
        preset,
        pace: Duration::from_millis(num("pace_ms", 0)),
    };
    let result = ScenePublisher::open(&config, num("worker", 1) as u32)
        .map_err(Into::into)
        .and_then(|p| worker::run(&p, &plan));
    match result {
        Ok(s) => {
            let ms = |d: Duration| d.as_secs_f64() * 1e3;
            #[allow(clippy::print_stdout)]
            {
                println!("sent={} waited_ms={:.1} max_wait_ms={:.1}", s.sent, ms(s.waited), ms(s.max_wait));
            }
        }
        Err(e) => {
            eprintln!("publish_synthetic: {e}");
            std::process::exit(1);
        }
    }
}
