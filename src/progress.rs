//! A small progress bar on stderr (the binary's display; `tessera_select::Progress` is the
//! library's callback type that feeds it): a bar redrawn in place on a terminal, a line every
//! ten percent otherwise (logs, CI), and under `--log-format json` an event every ten percent
//! with the same numbers as fields (`what`, `done`, `total`, `percent`, `per_s`).

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// Progress of a job counted in items.
#[derive(Debug)]
pub struct ProgressBar {
    what: &'static str,
    total: u64,
    started: Instant,
    last_draw: Option<Instant>,
    last_decile: u64,
    tty: bool,
    json: bool,
}

impl ProgressBar {
    /// A display for `total` items called `what` ("scenes").
    pub fn new(what: &'static str, total: u64) -> Self {
        Self {
            what,
            total,
            started: Instant::now(),
            last_draw: None,
            last_decile: 0,
            tty: std::io::stderr().is_terminal(),
            json: crate::cli::json_logs(),
        }
    }

    /// The fraction done and the rate so far.
    fn numbers(&self, done: u64) -> (f64, f64) {
        let secs = self.started.elapsed().as_secs_f64().max(1e-9);
        let frac = if self.total == 0 { 1.0 } else { done as f64 / self.total as f64 };
        (frac, done as f64 / secs)
    }

    fn line(&self, done: u64) -> String {
        let (frac, rate) = self.numbers(done);
        let width = 30;
        let filled = ((frac * width as f64) as usize).min(width);
        format!(
            "[{}{}] {:5.1}% {done}/{} {} {:.0}/s",
            "#".repeat(filled),
            "-".repeat(width - filled),
            frac * 100.0,
            self.total,
            self.what,
            rate
        )
    }

    /// Reports `done` items so far (cheap to call often; draws at most 10 times a second).
    pub fn update(&mut self, done: u64) {
        let mut err = std::io::stderr().lock();
        if self.tty && !self.json {
            if self.last_draw.is_none_or(|t| t.elapsed() >= Duration::from_millis(100)) || done == self.total
            {
                let _ = write!(err, "\r{}", self.line(done));
                self.last_draw = Some(Instant::now());
            }
        } else {
            let decile = (done * 10).checked_div(self.total).unwrap_or(10);
            if decile > self.last_decile || self.last_draw.is_none() {
                if self.json {
                    // (stderr's lock is reentrant: the event's writer takes it on this thread.)
                    let (frac, rate) = self.numbers(done);
                    let percent = (frac * 1000.0).round() / 10.0;
                    let per_s = rate.round();
                    tracing::info!(target: "tessera::progress", what = self.what, done, total = self.total,
                        percent, per_s, "progress");
                } else {
                    let _ = writeln!(err, "{}", self.line(done));
                }
                self.last_decile = decile;
                self.last_draw = Some(Instant::now());
            }
        }
    }

    /// Ends the display (newline on a terminal) and returns the elapsed time.
    pub fn finish(self) -> Duration {
        if self.tty && !self.json {
            let _ = writeln!(std::io::stderr());
        }
        self.started.elapsed()
    }
}
