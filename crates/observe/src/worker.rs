//! A worker's numbers ([`WorkerMetrics`]): what the worker loop feeds, what `/metrics`,
//! `/healthz` and `/readyz` report.
//!
//! The worker loop owns the publisher (not `Sync`), so it pushes what it does into these
//! atomics and the endpoint's thread only reads them. Acknowledgement lag and unacknowledged
//! scenes are fed by the acknowledging publisher (issue 16 item 1) through
//! [`WorkerMetrics::set_unacked`] and [`WorkerMetrics::set_ack_lag`]; until a loop calls them
//! the two gauges are absent from `/metrics`, rather than a 0 that would read as "all acked".

use std::borrow::Cow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;

use crate::Probes;

/// The upper bounds of `tessera_worker_send_seconds`' buckets: 100 µs to ~6.6 s, ×2 apart
/// (a send waits for a subscriber and for buffer space up to the publish timeout).
pub const SEND_BUCKETS: [f64; 17] = {
    let mut b = [0.0001; 17];
    let mut i = 1;
    while i < b.len() {
        b[i] = b[i - 1] * 2.0;
        i += 1;
    }
    b
};

/// A worker's live numbers: cheap to clone (one set shared by the loop and the endpoint).
#[derive(Debug, Clone)]
pub struct WorkerMetrics {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    worker: u32,
    sent: Counter,
    send: Histogram,
    unacked: Gauge,
    ack_lag: Gauge<f64, AtomicU64>,
    acks_fed: AtomicBool,
    ready: AtomicBool,
}

impl WorkerMetrics {
    /// Fresh numbers for worker `worker` (every sample carries `worker="<id>"`), not ready.
    pub fn new(worker: u32) -> Self {
        let inner = Inner {
            worker,
            sent: Counter::default(),
            send: Histogram::new(SEND_BUCKETS),
            unacked: Gauge::default(),
            ack_lag: Gauge::default(),
            acks_fed: AtomicBool::new(false),
            ready: AtomicBool::new(false),
        };
        Self { inner: Arc::new(inner) }
    }

    /// The publisher is open (`/readyz` answers 200 from now on).
    pub fn set_ready(&self, ready: bool) {
        self.inner.ready.store(ready, Ordering::Release);
    }

    /// One scene was sent; `waited` is how long handing it to the transport took (waiting for
    /// a sample, a subscriber and buffer space, and sending).
    pub fn sent(&self, waited: Duration) {
        self.inner.sent.inc();
        self.inner.send.observe(waited.as_secs_f64());
    }

    /// `n` scenes were sent whose send times were not measured (they count in
    /// `tessera_worker_scenes_sent_total`, not in the histogram).
    pub fn sent_unmeasured(&self, n: u64) {
        self.inner.sent.inc_by(n);
    }

    /// Scenes sent and not yet acknowledged as committed (the acknowledging publisher's
    /// buffer).
    pub fn set_unacked(&self, scenes: u64) {
        self.inner.unacked.set(i64::try_from(scenes).unwrap_or(i64::MAX));
        self.inner.acks_fed.store(true, Ordering::Release);
    }

    /// How long the oldest unacknowledged scene has waited for its acknowledgement (0 when
    /// none waits). NaN and infinities are stored as they are: the caller measures a
    /// `Duration`, which has neither.
    pub fn set_ack_lag(&self, lag: Duration) {
        self.inner.ack_lag.set(lag.as_secs_f64());
        self.inner.acks_fed.store(true, Ordering::Release);
    }

    /// Scenes sent so far.
    pub fn scenes_sent(&self) -> u64 {
        self.inner.sent.get()
    }

    /// Every metric in the Prometheus text format 0.0.4.
    pub fn render(&self) -> String {
        let i = &self.inner;
        let label = std::iter::once((Cow::Borrowed("worker"), Cow::Owned(i.worker.to_string())));
        let mut r = Registry::with_prefix_and_labels("tessera_worker", label);
        r.register("scenes_sent", "Scenes this worker sent (each reached every subscriber)", i.sent.clone());
        r.register(
            "send_seconds",
            "How long each send took: waiting for a sample, a subscriber and buffer space, and sending",
            i.send.clone(),
        );
        if i.acks_fed.load(Ordering::Acquire) {
            r.register(
                "unacked_scenes",
                "Scenes sent and not yet acknowledged as committed",
                i.unacked.clone(),
            );
            r.register(
                "ack_lag_seconds",
                "How long the oldest unacknowledged scene has waited for its acknowledgement",
                i.ack_lag.clone(),
            );
        }
        let ready = Gauge::<i64>::default();
        ready.set(i64::from(i.ready.load(Ordering::Acquire)));
        r.register("ready", "1 while /readyz answers 200: the publisher is open", ready);
        let mut out = String::new();
        prometheus_client::encoding::prometheus_text::encode(&mut out, &r)
            .expect("writing to a String does not fail");
        out
    }
}

impl Probes for WorkerMetrics {
    fn metrics(&self) -> String {
        self.render()
    }

    /// The endpoint's thread answers while the process lives; a worker blocked in a send is
    /// waiting (its send times say so), not wedged: the send gives up at the publish timeout.
    fn health(&self) -> Result<(), String> {
        Ok(())
    }

    fn ready(&self) -> Result<(), String> {
        if self.inner.ready.load(Ordering::Acquire) {
            Ok(())
        } else {
            Err("not ready: the publisher is not open".into())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `name{labels} value` lines of `text`, comments left out.
    fn samples(text: &str) -> Vec<&str> {
        text.lines().filter(|l| !l.starts_with('#')).collect()
    }

    #[test]
    fn buckets_double_from_100_microseconds() {
        assert_eq!(SEND_BUCKETS[0], 0.0001);
        for w in SEND_BUCKETS.windows(2) {
            assert_eq!(w[1], w[0] * 2.0);
        }
        assert!((SEND_BUCKETS[16] - 6.5536).abs() < 1e-12);
    }

    #[test]
    fn counts_sends_and_shows_ack_gauges_once_fed() {
        let m = WorkerMetrics::new(7);
        assert_eq!(m.ready(), Err("not ready: the publisher is not open".into()));
        m.set_ready(true);
        assert_eq!(m.ready(), Ok(()));
        m.sent(Duration::from_micros(50)); // first bucket
        m.sent(Duration::from_millis(3)); // 0.0032 bucket
        m.sent_unmeasured(5);
        assert_eq!(m.scenes_sent(), 7);
        let text = m.render();
        let s = samples(&text);
        assert!(s.contains(&"tessera_worker_scenes_sent_total{worker=\"7\"} 7"), "{text}");
        assert!(s.contains(&"tessera_worker_send_seconds_count{worker=\"7\"} 2"), "{text}");
        assert!(s.contains(&"tessera_worker_send_seconds_bucket{worker=\"7\",le=\"0.0001\"} 1"), "{text}");
        assert!(s.contains(&"tessera_worker_send_seconds_bucket{worker=\"7\",le=\"0.0016\"} 1"), "{text}");
        assert!(s.contains(&"tessera_worker_send_seconds_bucket{worker=\"7\",le=\"0.0032\"} 2"), "{text}");
        assert!(s.contains(&"tessera_worker_ready{worker=\"7\"} 1"), "{text}");
        assert!(!text.contains("unacked") && !text.contains("ack_lag"), "absent until fed: {text}");
        m.set_unacked(12);
        m.set_ack_lag(Duration::from_millis(1500));
        let text = m.render();
        let s = samples(&text);
        assert!(s.contains(&"tessera_worker_unacked_scenes{worker=\"7\"} 12"), "{text}");
        assert!(s.contains(&"tessera_worker_ack_lag_seconds{worker=\"7\"} 1.5"), "{text}");
    }
}
