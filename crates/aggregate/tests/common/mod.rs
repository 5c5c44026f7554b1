//! What the service tests share: a raw iceoryx2 publisher that can send what no Tessera
//! publisher would (a bad magic, any worker id and sequence number), simulated messages,
//! and a capture of everything the libraries log, so that what an operator reads is
//! asserted too.
#![allow(dead_code)] // each test binary uses a part

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use tessera_aggregate::{AggregateConfig, DatasetConfig, Report};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_message::{HEADER_TYPE_NAME, OwnedMessage, PredictionHeader};
use tessera_sim::{SimConfig, Simulator, encode_scene};
use tessera_transport::TransportConfig;

/// A watchdog, not a performance bound.
pub const WATCHDOG: Duration = Duration::from_secs(240);

/// Every line any library logs in this test binary.
pub static LOG: Mutex<Vec<u8>> = Mutex::new(Vec::new());

struct Capture;

impl Write for Capture {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        LOG.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

pub fn capture_logs() {
    static ONCE: OnceLock<()> = OnceLock::new();
    ONCE.get_or_init(|| {
        tracing_subscriber::fmt()
            .with_max_level(tracing::Level::INFO)
            .with_ansi(false)
            .with_writer(|| Capture)
            .init();
    });
}

/// The captured lines that contain every one of `needles`.
pub fn log_lines(needles: &[&str]) -> Vec<String> {
    let log = String::from_utf8_lossy(&LOG.lock().unwrap()).into_owned();
    log.lines().filter(|l| needles.iter().all(|n| l.contains(n))).map(str::to_owned).collect()
}

pub fn unique_config() -> TransportConfig {
    static N: AtomicU32 = AtomicU32::new(0);
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
    let service = format!("ta{}x{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed));
    TransportConfig { tick_ms: 50, publish_timeout_ms: 60_000, ..TransportConfig::for_service(service) }
}

pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tessera-agg-svc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Simulated scene `index` as published by `worker` with `sequence`.
pub fn message(index: u64, worker: u32, sequence: u64) -> OwnedMessage {
    static SIM: OnceLock<Simulator> = OnceLock::new();
    let sim = SIM.get_or_init(|| {
        let mut config = SimConfig::default();
        (config.anchor_rows, config.anchor_cols) = (40, 40);
        Simulator::new(config, 11).unwrap()
    });
    let mut m = encode_scene(sim, &sim.scene(index), worker, sequence, "sim-v1").unwrap();
    m.header.worker_id = worker;
    m
}

/// The message header under the type name Tessera's publishers give it.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct RawHeader(PredictionHeader);

impl Default for RawHeader {
    fn default() -> Self {
        Self(PredictionHeader::zeroed())
    }
}

// SAFETY: `PredictionHeader` is `repr(C)`, integers, floats and bytes, no padding or pointers.
unsafe impl ZeroCopySend for RawHeader {
    unsafe fn type_name() -> &'static str {
        HEADER_TYPE_NAME
    }
}

type Ipc = ipc_threadsafe::Service;

/// A publisher on the service of `config` that sends header and payload bytes exactly as
/// given: a misbehaving worker.
pub struct RawPublisher {
    publisher: iceoryx2::port::publisher::Publisher<Ipc, [u8], RawHeader>,
    _node: Node<Ipc>,
}

impl RawPublisher {
    pub fn open(config: &TransportConfig) -> Self {
        let o = config.service_options();
        let mut cfg = Config::default();
        cfg.global.prefix = FileName::new(o.prefix.as_bytes()).unwrap();
        let node = NodeBuilder::new().config(&cfg).create::<Ipc>().unwrap();
        let service = node
            .service_builder(&ServiceName::new(&o.service_name).unwrap())
            .publish_subscribe::<[u8]>()
            .user_header::<RawHeader>()
            .payload_alignment(Alignment::new(o.payload_alignment).unwrap())
            .max_publishers(o.max_publishers)
            .max_subscribers(o.max_subscribers)
            .subscriber_max_buffer_size(o.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples(o.subscriber_max_borrowed_samples)
            .history_size(o.history_size)
            .enable_safe_overflow(o.enable_safe_overflow)
            .max_nodes(o.max_nodes)
            .open_or_create()
            .unwrap();
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(o.max_slice_len)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .create()
            .unwrap();
        Self { publisher, _node: node }
    }

    /// Sends until the aggregator takes it (it connects to a new publisher on its tick).
    pub fn send(&self, header: &PredictionHeader, payload: &[u8]) {
        let start = Instant::now();
        loop {
            let mut sample = self.publisher.loan_slice_uninit(payload.len()).unwrap();
            *sample.user_header_mut() = RawHeader(*header);
            let sample = sample.write_from_slice(payload);
            if sample.send().unwrap() > 0 {
                return;
            }
            assert!(start.elapsed() < WATCHDOG, "watchdog: no subscriber took the message");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    pub fn send_message(&self, m: &OwnedMessage) {
        self.send(&m.header, m.payload());
    }
}

/// Runs the aggregator on its own thread until `expect` scenes are committed.
pub fn aggregator(
    transport: &TransportConfig,
    out: &std::path::Path,
    expect: u64,
) -> std::thread::JoinHandle<Result<Report, tessera_aggregate::AggregateError>> {
    capture_logs();
    let config = AggregateConfig {
        transport: transport.clone(),
        dataset: DatasetConfig::new(out),
        grid: GridShape::PAPER,
        cost: CostModel::PAPER,
        expect: Some(expect),
        idle_exit: Some(WATCHDOG),
    };
    std::thread::spawn(move || tessera_aggregate::run(config, &mut |_| {}))
}
