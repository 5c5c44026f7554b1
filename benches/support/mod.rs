//! What the bench binaries share: temporary directories, environment knobs, medians, and
//! one end-to-end run of `tessera aggregate` fed by worker processes (with a watchdog, so a
//! stuck pipeline fails the run instead of hanging it).

#![allow(dead_code)] // Each bench binary uses a part.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The `tessera` binary built with the benches.
pub const TESSERA: &str = env!("CARGO_BIN_EXE_tessera");
/// The repository root.
pub const REPO: &str = env!("CARGO_MANIFEST_DIR");

/// Errors of a bench run.
pub type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

/// An environment variable parsed, or the default.
pub fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// The median (upper median for an even count).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Kills and reaps every child still running.
pub fn kill_all(children: &mut [Child]) {
    for c in children.iter_mut() {
        let _ = c.kill();
        let _ = c.wait();
    }
}

/// The Python interpreter of the peers: `TESSERA_PYTHON`, else the repository's `.venv`.
pub fn python() -> String {
    std::env::var("TESSERA_PYTHON").unwrap_or_else(|_| format!("{REPO}/.venv/bin/python"))
}

/// What one end-to-end run measured.
#[derive(Debug, Clone, Copy)]
pub struct E2e {
    /// Seconds from the workers' start to the aggregator's exit (everything committed).
    pub secs: f64,
    /// Seconds from the workers' start until every scene is committed *and* every worker
    /// knows it could exit: the aggregator's exit without acknowledgements; the last
    /// worker's exit with them (a worker exits only once all its scenes are acknowledged;
    /// the aggregator then lingers a moment for the last acknowledgements to be read).
    pub durable_secs: f64,
    /// The aggregator's peak resident memory (`VmHWM`), bytes.
    pub peak_rss: u64,
    /// Bytes of the committed dataset.
    pub dataset_bytes: u64,
    /// CPU seconds (user + system) the aggregator used, start-up and final commit included.
    pub aggregator_cpu: f64,
    /// CPU seconds the workers used together.
    pub workers_cpu: f64,
}

/// CPU seconds (user + system) of this process's reaped children so far.
pub fn children_cpu() -> f64 {
    rusage(libc::RUSAGE_CHILDREN)
}

/// CPU seconds (user + system) of this process so far, every thread.
pub fn self_cpu() -> f64 {
    rusage(libc::RUSAGE_SELF)
}

fn rusage(who: libc::c_int) -> f64 {
    // SAFETY: `getrusage` fills the zeroed struct it is given and reads nothing else.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        if libc::getrusage(who, &mut usage) != 0 {
            return f64::NAN;
        }
        usage
    };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    secs(usage.ru_utime) + secs(usage.ru_stime)
}

fn vm_hwm(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse::<u64>().ok().map(|kib| kib * 1024)
}

/// Bytes of every file under `dir`.
pub fn dir_bytes(dir: &Path) -> u64 {
    let mut total = 0;
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        total += if p.is_dir() { dir_bytes(&p) } else { e.metadata().map(|m| m.len()).unwrap_or(0) };
    }
    total
}

/// One run: `tessera aggregate --expect n` into `out` on pipeline `service`; once it prints
/// its first status line (its subscriber is up) the clock starts and `workers` (`tessera
/// worker …` argument lists, `--service` added) are spawned; the clock stops when the
/// aggregator exits with every scene committed.
pub fn e2e(
    out: &Path,
    service: &str,
    n: u64,
    workers: &[Vec<String>],
    timeout: Duration,
    acks: bool,
) -> Result<E2e> {
    let no_acks: &[&str] = if acks { &[] } else { &["--no-acks"] };
    let mut agg = Command::new(TESSERA)
        .args(["aggregate", "--out"])
        .arg(out)
        .args(["--service", service, "--expect", &n.to_string(), "--roll-scenes", "1024"])
        .args(no_acks)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?;
    let stderr = agg.stderr.take().expect("piped");
    let (tx, rx) = mpsc::channel::<String>();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(std::result::Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut lines = Vec::new();
    let deadline = Instant::now() + timeout;
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(l) => {
                let status = l.starts_with("aggregate:");
                lines.push(l);
                if status {
                    break;
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) if Instant::now() < deadline => {}
            Err(_) => {
                kill_all(std::slice::from_mut(&mut agg));
                return Err(format!("aggregator never became ready: {lines:?}").into());
            }
        }
    }
    let agg_pid = agg.id();
    let t0 = Instant::now();
    let mut children = vec![agg];
    for (w, args) in workers.iter().enumerate() {
        let log = File::create(out.with_extension(format!("worker-{w}.log")))?;
        children.push(
            Command::new(TESSERA)
                .args(["worker", "--service", service, "--worker-id", &w.to_string()])
                .args(no_acks)
                .args(args)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(log)
                .spawn()?,
        );
    }
    // Watchdog: poll the aggregator (and its peak memory) until it exits or time is up.
    // Children's CPU is counted as they are reaped: the aggregator first, then the workers.
    let cpu_before = children_cpu();
    let mut peak_rss = 0;
    let mut workers_done = vec![None; workers.len()];
    let status = loop {
        if let Some(hwm) = vm_hwm(agg_pid) {
            peak_rss = peak_rss.max(hwm);
        }
        note_workers(&mut workers_done, &mut children[1..], t0)?;
        if let Some(s) = children[0].try_wait()? {
            break s;
        }
        if Instant::now() >= deadline {
            kill_all(&mut children);
            return Err(format!("timed out after {timeout:?}; killed the children").into());
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let secs = t0.elapsed().as_secs_f64();
    let cpu_aggregated = children_cpu();
    reader.join().expect("stderr reader");
    lines.extend(rx.try_iter());
    // The workers are done once the aggregator has everything; reap them (bounded).
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        note_workers(&mut workers_done, &mut children[1..], t0)?;
        if workers_done.iter().all(Option::is_some) || Instant::now() >= until {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    for c in children[1..].iter_mut() {
        let _ = c.kill();
        let _ = c.wait();
    }
    let workers_secs = workers_done.iter().map(|d| d.unwrap_or(f64::INFINITY)).fold(0.0, f64::max);
    let durable_secs = if acks { workers_secs } else { secs };
    let cpu_after = children_cpu();
    let last = lines.last().cloned().unwrap_or_default();
    if !status.success() || !last.contains(&format!("; {n} scenes committed")) {
        return Err(format!("aggregator {status}, last line {last:?}").into());
    }
    Ok(E2e {
        secs,
        durable_secs,
        peak_rss,
        dataset_bytes: dir_bytes(out),
        aggregator_cpu: cpu_aggregated - cpu_before,
        workers_cpu: cpu_after - cpu_aggregated,
    })
}

/// Records when each of `children` exited (seconds since `t0`).
fn note_workers(done: &mut [Option<f64>], children: &mut [std::process::Child], t0: Instant) -> Result<()> {
    for (done, c) in done.iter_mut().zip(children.iter_mut()) {
        if done.is_none() && c.try_wait()?.is_some() {
            *done = Some(t0.elapsed().as_secs_f64());
        }
    }
    Ok(())
}

/// Prints a machine-readable result line for `benches/report.py`: `RESULT {json}`.
pub fn result(json: serde_json::Value) {
    println!("RESULT {json}");
}
