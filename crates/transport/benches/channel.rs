//! What the transport costs: the standard scene (3 × 200 × 200 anchors, 150 detections,
//! K = 6, 128-d scene embedding; 489,536 payload bytes) moved from one process to another,
//! side by side in one run:
//!
//! * **iceoryx2** — a [`ScenePublisher`] child process loans a sample per scene, copies the
//!   prepared message's anchors, detection records and scene embedding into it through
//!   `encoder()`, and sends; this process's [`SceneSubscriber`] receives (the transport
//!   decodes each scene once) and sums the anchor bits.
//! * **Unix socket** — a child writes an 8-byte length, the 192-byte header and the payload
//!   to a `UnixStream`; this process reads them into a reused aligned buffer, decodes with
//!   `tessera_message::decode` and sums the anchor bits: the same work.
//! * **in-process** — decode and sum on a prepared message: the floor, no transport.
//!
//! and the same three with the subscriber scoring every scene (`Scorer::score_into`, 20 × 20
//! grid, paper cost model) instead of summing.
//!
//! The child is this binary re-executed with `TESSERA_CHANNEL_ROLE` set. Each repetition
//! runs every variant once (interleaved, so a noisy neighbour hits all of them alike) with a
//! fresh child and a fresh service; a repetition's time runs from the subscriber finishing
//! warm-up scene `W` to it finishing scene `W + N`. A watchdog kills the child and exits if
//! a variant takes too long; the child exits when its parent goes away.
//!
//! Knobs (environment): `TESSERA_CHANNEL_N` (timed scenes, 2000), `TESSERA_CHANNEL_WARMUP`
//! (200), `TESSERA_CHANNEL_REPS` (5), `TESSERA_CHANNEL_ONLY` (comma-separated variant names,
//! e.g. `iceoryx2` for profiling).
//!
//! Run: `cargo bench -p tessera-transport --bench channel`.

#![allow(clippy::print_stdout)]

use std::error::Error;
use std::hint::black_box;
use std::io::{ErrorKind, Read, Write};
use std::ops::ControlFlow;
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_message::{HEADER_SIZE, Layout, OwnedMessage, PredictionHeader, SceneDims, SceneView, decode};
use tessera_score::{SceneScores, Scorer};
use tessera_transport::synthetic::{self, Preset};
use tessera_transport::{SceneEvent, ScenePublisher, SceneSubscriber, TransportConfig};

type Result<T> = std::result::Result<T, Box<dyn Error + Send + Sync>>;

const ROLE: &str = "TESSERA_CHANNEL_ROLE";
const TARGET: &str = "TESSERA_CHANNEL_TARGET";
const COUNT: &str = "TESSERA_CHANNEL_COUNT";
const SEED: u64 = 2026;
const WORKER: u32 = 1;
/// Longest one variant of one repetition may take (including the child's start-up).
const VARIANT_LIMIT: Duration = Duration::from_secs(120);
/// Longest a child lives.
const CHILD_LIMIT: Duration = Duration::from_secs(300);

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// The one standard scene every variant moves (deterministic: both processes build it).
fn prepared() -> OwnedMessage {
    let dims = Preset::Standard.dims(0);
    assert_eq!(dims, SceneDims::STANDARD);
    let meta = synthetic::meta(SEED, WORKER, 0);
    OwnedMessage::encode(&meta, dims, |enc| synthetic::fill(enc, SEED, synthetic::scene_id(WORKER, 0)))
        .expect("synthetic scene encodes")
}

fn bench_config(service: &str) -> TransportConfig {
    TransportConfig { publish_timeout_ms: 20_000, ..TransportConfig::for_service(service) }
}

/// The "touch the data" work: a sum over every anchor's bits (vectorises; reads all 480 KB).
fn checksum(anchors: &[f32]) -> u32 {
    anchors.iter().fold(0u32, |acc, p| acc.wrapping_add(p.to_bits()))
}

// ---------------------------------------------------------------------------------------
// Child side: the publishers.

fn child_main(role: &str) -> Result<()> {
    let target = std::env::var(TARGET)?;
    let count: u64 = std::env::var(COUNT)?.parse()?;
    // Die with the parent: re-parenting means it is gone.
    let parent = std::os::unix::process::parent_id();
    std::thread::spawn(move || {
        let start = Instant::now();
        loop {
            std::thread::sleep(Duration::from_millis(100));
            if std::os::unix::process::parent_id() != parent {
                eprintln!("channel bench child: parent gone, exiting");
                std::process::exit(3);
            }
            if start.elapsed() > CHILD_LIMIT {
                eprintln!("channel bench child: running for {CHILD_LIMIT:?}, exiting");
                std::process::exit(4);
            }
        }
    });
    let line = match role {
        "iceoryx2" => iox_publisher(&target, count)?,
        "uds" => uds_publisher(&target, count)?,
        other => return Err(format!("unknown role {other:?}").into()),
    };
    println!("PUB {line}");
    Ok(())
}

fn iox_publisher(service: &str, count: u64) -> Result<String> {
    let msg = prepared();
    let src = decode(&msg.header, msg.payload())?;
    let layout = Layout::of(&SceneDims::STANDARD);
    let dets = &msg.payload()[layout.detections.offset..layout.detections.end()];
    let meta = synthetic::meta(SEED, WORKER, 0);
    let publisher = ScenePublisher::open(&bench_config(service), WORKER)?;
    let start = Instant::now();
    let (mut waited, mut first_wait) = (Duration::ZERO, Duration::ZERO);
    for i in 0..count {
        let mut loaned = publisher.loan(&meta, SceneDims::STANDARD)?;
        let mut enc = loaned.encoder();
        enc.anchors_mut().copy_from_slice(src.anchors);
        enc.detections_bytes_mut().copy_from_slice(dets);
        enc.scene_embedding_mut().copy_from_slice(src.scene_embedding);
        let report = loaned.finish().send()?;
        if i == 0 {
            first_wait = report.waited; // the subscriber handshake
        } else {
            waited += report.waited;
        }
    }
    let elapsed = start.elapsed();
    // Exit only once the subscriber has left, so no delivered sample goes away under it.
    let t = Instant::now();
    while publisher.subscribers() > 0 && t.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(format!(
        "elapsed_s={:.4} handshake_ms={:.2} send_waited_s={:.4}",
        elapsed.as_secs_f64(),
        first_wait.as_secs_f64() * 1e3,
        waited.as_secs_f64()
    ))
}

fn uds_publisher(path: &str, count: u64) -> Result<String> {
    let msg = prepared();
    let mut stream = UnixStream::connect(path)?;
    let mut header = msg.header;
    let mut head = [0u8; 8 + HEADER_SIZE];
    head[..8].copy_from_slice(&(msg.payload().len() as u64).to_le_bytes());
    let start = Instant::now();
    for sequence in 0..count {
        header.sequence = sequence;
        head[8..].copy_from_slice(header.as_bytes());
        stream.write_all(&head)?;
        stream.write_all(msg.payload())?;
    }
    stream.flush()?;
    let elapsed = start.elapsed();
    stream.shutdown(std::net::Shutdown::Write)?;
    // Wait for the reader to close its end (it has read everything by then).
    let mut byte = [0u8; 1];
    let _ = stream.read(&mut byte);
    Ok(format!("elapsed_s={:.4}", elapsed.as_secs_f64()))
}

// ---------------------------------------------------------------------------------------
// Parent side.

/// A child process with a watchdog: if the guard is not dropped within the limit, the
/// watchdog kills the child and exits the bench.
struct ChildGuard {
    child: Arc<Mutex<Child>>,
    _cancel: mpsc::Sender<()>,
    name: String,
}

impl ChildGuard {
    fn spawn(role: &str, target: &str, count: u64) -> Result<Self> {
        let child = Command::new(std::env::current_exe()?)
            .env(ROLE, role)
            .env(TARGET, target)
            .env(COUNT, count.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()?;
        let child = Arc::new(Mutex::new(child));
        let (cancel, rx) = mpsc::channel::<()>();
        let name = format!("{role} publisher");
        let (watched, who) = (Arc::clone(&child), name.clone());
        std::thread::spawn(move || {
            if let Err(mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(VARIANT_LIMIT) {
                eprintln!("WATCHDOG: {who} still running after {VARIANT_LIMIT:?}; killing it and exiting");
                let mut c = watched.lock().unwrap_or_else(|e| e.into_inner());
                let _ = c.kill();
                let _ = c.wait();
                std::process::exit(2);
            }
        });
        Ok(Self { child, _cancel: cancel, name })
    }

    /// Whether the child has exited (it should not before the subscriber has everything).
    fn exited(&self) -> Option<std::process::ExitStatus> {
        self.child.lock().unwrap_or_else(|e| e.into_inner()).try_wait().ok().flatten()
    }

    /// Waits for a clean exit and returns the child's `PUB` line.
    fn finish(self) -> Result<String> {
        let start = Instant::now();
        let status = loop {
            if let Some(s) = self.exited() {
                break s;
            }
            if start.elapsed() > Duration::from_secs(30) {
                return Err(format!("{} did not exit", self.name).into());
            }
            std::thread::sleep(Duration::from_millis(2));
        };
        let mut out = String::new();
        if let Some(o) = self.child.lock().unwrap_or_else(|e| e.into_inner()).stdout.as_mut() {
            o.read_to_string(&mut out)?;
        }
        if !status.success() {
            return Err(format!("{} failed ({status}): {out}", self.name).into());
        }
        Ok(out.lines().find_map(|l| l.strip_prefix("PUB ")).unwrap_or("").to_owned())
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        let mut c = self.child.lock().unwrap_or_else(|e| e.into_inner());
        if c.try_wait().ok().flatten().is_none() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn unique_name(prefix: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("{prefix}{}x{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// What the subscriber does with each scene.
enum Work {
    /// Sum the anchor bits and compare with the prepared scene's sum.
    Checksum { expected: u32 },
    /// Score the scene.
    Score { scorer: Box<Scorer>, scores: Box<SceneScores> },
}

struct Consumer {
    work: Work,
    sink: u64,
    bad: u64,
}

impl Consumer {
    fn new(score: bool, msg: &OwnedMessage) -> Self {
        let view = decode(&msg.header, msg.payload()).expect("prepared scene decodes");
        let work = if score {
            let mut scorer = Scorer::new(GridShape::PAPER, CostModel::PAPER);
            let scores = scorer.score(&view).expect("prepared scene scores");
            Work::Score { scorer: Box::new(scorer), scores: Box::new(scores) }
        } else {
            Work::Checksum { expected: checksum(view.anchors) }
        };
        Self { work, sink: 0, bad: 0 }
    }

    fn consume(&mut self, view: &SceneView<'_>) {
        match &mut self.work {
            Work::Checksum { expected } => {
                let sum = checksum(black_box(view.anchors));
                self.bad += (sum != *expected) as u64;
                self.sink = self.sink.wrapping_add(sum as u64);
            }
            Work::Score { scorer, scores } => match scorer.score_into(black_box(view), scores) {
                Ok(()) => self.sink = self.sink.wrapping_add(scores.totals.det_entropy.to_bits()),
                Err(_) => self.bad += 1,
            },
        }
    }

    fn check(&self, scenes: u64) -> Result<()> {
        black_box(self.sink);
        if self.bad > 0 {
            Err(format!("{} of {scenes} scenes had wrong content", self.bad).into())
        } else {
            Ok(())
        }
    }
}

/// One variant's timed window.
struct Sample {
    secs: f64,
    note: String,
}

/// Counts consumed scenes and stamps the window's start and end.
struct Window {
    warmup: u64,
    total: u64,
    seen: u64,
    start: Option<Instant>,
    end: Option<Instant>,
}

impl Window {
    fn new(warmup: u64, n: u64) -> Self {
        Self { warmup, total: warmup + n, seen: 0, start: None, end: None }
    }

    /// After a scene was consumed; true once the last one was.
    fn tick(&mut self) -> bool {
        self.seen += 1;
        if self.seen == self.warmup {
            self.start = Some(Instant::now());
        }
        if self.seen == self.total {
            self.end = Some(Instant::now());
        }
        self.seen >= self.total
    }

    fn secs(&self) -> Result<f64> {
        match (self.start, self.end) {
            (Some(s), Some(e)) => Ok((e - s).as_secs_f64()),
            _ => Err(format!("only {} of {} scenes arrived", self.seen, self.total).into()),
        }
    }
}

fn run_iceoryx2(msg: &OwnedMessage, score: bool, warmup: u64, n: u64) -> Result<Sample> {
    let service = unique_name("tcb");
    let config = bench_config(&service);
    let mut sub = SceneSubscriber::open(&config, "channel-bench")?;
    let child = ChildGuard::spawn("iceoryx2", &service, warmup + n)?;
    let mut consumer = Consumer::new(score, msg);
    let mut window = Window::new(warmup, n);
    let mut failure: Option<String> = None;
    let deadline = Instant::now() + VARIANT_LIMIT;
    sub.run(|event| match event {
        SceneEvent::Scene(scene) => {
            consumer.consume(&scene.view());
            drop(scene);
            if window.tick() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        }
        SceneEvent::Rejected(e) => {
            failure = Some(format!("rejected: {e}"));
            ControlFlow::Break(())
        }
        SceneEvent::Sequence(e) => {
            failure = Some(format!("sequence: {e:?}"));
            ControlFlow::Break(())
        }
        SceneEvent::CommitRequested => ControlFlow::Continue(()),
        SceneEvent::Tick => {
            if let Some(status) = child.exited() {
                failure = Some(format!("publisher exited early ({status})"));
                ControlFlow::Break(())
            } else if Instant::now() > deadline {
                failure = Some("deadline passed".into());
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        }
    })?;
    let stats = sub.stats();
    drop(sub); // lets the publisher exit
    if let Some(f) = failure {
        return Err(f.into());
    }
    let secs = window.secs()?;
    consumer.check(window.seen)?;
    let line = child.finish()?;
    remove_leftovers(&config);
    Ok(Sample { secs, note: format!("{line} received={} gaps={}", stats.received, stats.gaps) })
}

/// Removes what iceoryx2 leaves in `/dev/shm` under this run's unique prefix once every
/// node is gone (its 16-byte `global_mgmt` file), so repeated runs do not accumulate files.
fn remove_leftovers(config: &TransportConfig) {
    let prefix = config.service_options().prefix;
    let Ok(dir) = std::fs::read_dir("/dev/shm") else { return };
    for entry in dir.flatten() {
        if entry.file_name().to_str().is_some_and(|n| n.starts_with(&prefix)) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

fn run_uds(msg: &OwnedMessage, score: bool, warmup: u64, n: u64) -> Result<Sample> {
    let path = std::env::temp_dir().join(format!("{}.sock", unique_name("tessera-channel-")));
    let listener = UnixListener::bind(&path)?;
    listener.set_nonblocking(true)?;
    let child = ChildGuard::spawn("uds", path.to_str().ok_or("socket path is not UTF-8")?, warmup + n)?;
    let deadline = Instant::now() + VARIANT_LIMIT;
    let accepted = loop {
        match listener.accept() {
            Ok((s, _)) => break Ok(s),
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                if let Some(status) = child.exited() {
                    break Err(format!("publisher exited before connecting ({status})"));
                }
                if Instant::now() > deadline {
                    break Err("publisher did not connect".into());
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => break Err(e.to_string()),
        }
    };
    let _ = std::fs::remove_file(&path);
    let mut stream = accepted?;
    stream.set_nonblocking(false)?;
    stream.set_read_timeout(Some(Duration::from_secs(30)))?;
    let mut consumer = Consumer::new(score, msg);
    let mut window = Window::new(warmup, n);
    let mut buf = OwnedMessage::zeroed(msg.payload().len());
    let mut head = [0u8; 8 + HEADER_SIZE];
    loop {
        stream.read_exact(&mut head)?;
        let len = u64::from_le_bytes(head[..8].try_into().expect("8 bytes")) as usize;
        if len > buf.payload().len() {
            buf = OwnedMessage::zeroed(len);
        }
        let header = PredictionHeader::from_bytes(head[8..].try_into().expect("192 bytes"));
        let payload = &mut buf.payload_mut()[..len];
        stream.read_exact(payload)?;
        let view = decode(&header, payload)?;
        consumer.consume(&view);
        if window.tick() {
            break;
        }
    }
    drop(stream); // the publisher waits for this before it exits
    let secs = window.secs()?;
    consumer.check(window.seen)?;
    let line = child.finish()?;
    Ok(Sample { secs, note: line })
}

fn run_in_process(msg: &OwnedMessage, score: bool, warmup: u64, n: u64) -> Result<Sample> {
    let mut consumer = Consumer::new(score, msg);
    let mut window = Window::new(warmup, n);
    loop {
        let view = decode(black_box(&msg.header), black_box(msg.payload()))?;
        consumer.consume(&view);
        if window.tick() {
            break;
        }
    }
    consumer.check(window.seen)?;
    Ok(Sample { secs: window.secs()?, note: String::new() })
}

/// A reference, not a transport: the publisher's copy and the subscriber's work serially
/// on one core (what the two processes split between two cores).
fn run_copy_in_process(msg: &OwnedMessage, score: bool, warmup: u64, n: u64) -> Result<Sample> {
    let mut consumer = Consumer::new(score, msg);
    let mut window = Window::new(warmup, n);
    let mut dst = OwnedMessage::zeroed(msg.payload().len());
    loop {
        dst.payload_mut().copy_from_slice(black_box(msg.payload()));
        let view = decode(&msg.header, black_box(dst.payload()))?;
        consumer.consume(&view);
        if window.tick() {
            break;
        }
    }
    consumer.check(window.seen)?;
    Ok(Sample { secs: window.secs()?, note: String::new() })
}

type Runner = fn(&OwnedMessage, bool, u64, u64) -> Result<Sample>;

struct Variant {
    name: &'static str,
    score: bool,
    run: Runner,
    samples: Vec<Sample>,
}

struct Stats {
    median: f64,
    min: f64,
    max: f64,
}

/// Scenes per second: median, slowest and fastest repetition.
fn stats(v: &Variant, n: u64) -> Option<Stats> {
    let mut rates: Vec<f64> = v.samples.iter().map(|s| n as f64 / s.secs).collect();
    if rates.is_empty() {
        return None;
    }
    rates.sort_by(f64::total_cmp);
    let m = rates.len() / 2;
    let median = if rates.len() % 2 == 1 { rates[m] } else { (rates[m - 1] + rates[m]) / 2.0 };
    Some(Stats { median, min: rates[0], max: rates[rates.len() - 1] })
}

fn main() {
    if let Ok(role) = std::env::var(ROLE) {
        if let Err(e) = child_main(&role) {
            eprintln!("channel bench child ({role}): {e}");
            std::process::exit(1);
        }
        return;
    }
    if let Err(e) = parent_main() {
        eprintln!("channel bench: {e}");
        std::process::exit(1);
    }
}

fn parent_main() -> Result<()> {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
    let n = env_or("TESSERA_CHANNEL_N", 2000).max(1);
    let warmup = env_or("TESSERA_CHANNEL_WARMUP", 200).max(1);
    let reps = env_or("TESSERA_CHANNEL_REPS", 5).max(1);
    let only = std::env::var("TESSERA_CHANNEL_ONLY").ok();
    let msg = prepared();
    let bytes = msg.payload().len();
    assert_eq!(bytes, 489_536);
    let all: [(&'static str, bool, Runner); 8] = [
        ("iceoryx2", false, run_iceoryx2),
        ("uds", false, run_uds),
        ("in-process", false, run_in_process),
        ("ref:copy+in-process", false, run_copy_in_process),
        ("iceoryx2+score", true, run_iceoryx2),
        ("uds+score", true, run_uds),
        ("in-process+score", true, run_in_process),
        ("ref:copy+in-process+score", true, run_copy_in_process),
    ];
    let wanted = |name: &str| only.as_deref().is_none_or(|o| o.split(',').any(|w| w.trim() == name));
    let mut variants: Vec<Variant> = all
        .into_iter()
        .filter(|(name, ..)| wanted(name))
        .map(|(name, score, run)| Variant { name, score, run, samples: Vec::new() })
        .collect();
    if variants.is_empty() {
        return Err("TESSERA_CHANNEL_ONLY selects no variant".into());
    }
    println!(
        "channel bench: standard scene, {bytes} payload bytes; N = {n} timed scenes after {warmup} \
         warm-up, {reps} repetitions (variants interleaved); kernel ISA {}",
        tessera_core::entropy::kernel_isa()
    );
    for rep in 0..reps {
        for v in &mut variants {
            let sample =
                (v.run)(&msg, v.score, warmup, n).map_err(|e| format!("{} (rep {rep}): {e}", v.name))?;
            let rate = n as f64 / sample.secs;
            println!(
                "  rep {rep} {:<26} {:>9.0} scenes/s {:>6.2} GB/s  {}",
                v.name,
                rate,
                rate * bytes as f64 / 1e9,
                sample.note
            );
            v.samples.push(sample);
        }
    }
    let by_name = |name: &str| variants.iter().find(|v| v.name == name).and_then(|v| stats(v, n));
    println!();
    println!("| transport | median scenes/s | GB/s (payload) | µs/scene | min–max scenes/s |");
    println!("|---|---:|---:|---:|---:|");
    for v in &variants {
        let Some(s) = stats(v, n) else { continue };
        println!(
            "| {} | {:.0} | {:.2} | {:.1} | {:.0}–{:.0} |",
            v.name,
            s.median,
            s.median * bytes as f64 / 1e9,
            1e6 / s.median,
            s.min,
            s.max
        );
    }
    println!();
    let ratio = |label: &str, a: &str, b: &str| {
        if let (Some(x), Some(y)) = (by_name(a), by_name(b)) {
            println!("- {label}: {:.2}× (median {a} / median {b})", x.median / y.median);
        }
    };
    ratio("iceoryx2 / UDS", "iceoryx2", "uds");
    if let (Some(x), Some(y)) = (by_name("iceoryx2"), by_name("uds")) {
        let r = x.median / y.median;
        let line = serde_json::json!({"target": "transport: iceoryx2 / Unix socket, per standard scene",
            "value": r, "goal": ">= 5", "ok": r >= 5.0});
        println!("RESULT {line}");
    }
    ratio("in-process / iceoryx2", "in-process", "iceoryx2");
    ratio("iceoryx2+score / UDS+score", "iceoryx2+score", "uds+score");
    ratio("in-process+score / iceoryx2+score", "in-process+score", "iceoryx2+score");
    ratio("in-process+score / UDS+score", "in-process+score", "uds+score");
    if let (Some(t), Some(f)) = (by_name("iceoryx2+score"), by_name("in-process+score")) {
        let added = 100.0 * (f.median / t.median - 1.0);
        let verdict = if added <= 20.0 { "within" } else { "over" };
        let line = serde_json::json!({"target": "transport: time added over in-process scoring, %",
            "value": added, "goal": "<= 20", "ok": added <= 20.0});
        println!("RESULT {line}");
        println!(
            "- iceoryx2 adds {added:.1}% per scored scene over in-process scoring ({verdict} the 20% target)"
        );
    }
    Ok(())
}
