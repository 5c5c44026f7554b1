//! The aggregator's `/metrics` body: every number read from the [`Counters`] at scrape time
//! by a `prometheus-client` collector, in the Prometheus text format 0.0.4 (counters get
//! their `_total` suffix from the encoder). Each metric is described in `docs/metrics.md`.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::Registry;

use super::{REJECT_REASONS, WorkerProgress};
use crate::status::Status;
use crate::writer::Counters;

/// The text of every metric; `queued` and `ready` are computed by the caller.
pub(super) fn render(counters: &Arc<Counters>, queued: u64, ready: bool) -> String {
    let mut registry = Registry::default();
    registry.register_collector(Box::new(Collect { counters: Arc::clone(counters), queued, ready }));
    let mut out = String::new();
    prometheus_client::encoding::prometheus_text::encode(&mut out, &registry)
        .expect("writing to a String does not fail");
    out
}

#[derive(Debug)]
struct Collect {
    counters: Arc<Counters>,
    queued: u64,
    ready: bool,
}

fn counter(e: &mut DescriptorEncoder, name: &str, help: &str, value: u64) -> std::fmt::Result {
    let c = ConstCounter::new(value);
    c.encode(e.encode_descriptor(name, help, None, c.metric_type())?)
}

fn gauge(e: &mut DescriptorEncoder, name: &str, help: &str, value: u64) -> std::fmt::Result {
    let g = ConstGauge::new(i64::try_from(value).unwrap_or(i64::MAX));
    g.encode(e.encode_descriptor(name, help, None, g.metric_type())?)
}

type Pick = fn(&WorkerProgress) -> Option<u64>;

impl Collector for Collect {
    fn encode(&self, mut e: DescriptorEncoder) -> std::fmt::Result {
        let c = &self.counters;
        let o = &c.observe;
        let mut s = Status::default();
        c.fill(&mut s);
        let load = |a: &AtomicU64| a.load(Ordering::Acquire);
        let rejected = o.rejected();
        let received = load(&c.admitted) + load(&o.copies) + rejected.values().sum::<u64>();
        counter(
            &mut e,
            "tessera_messages_received",
            "Messages the subscriber delivered: each ends accepted, a duplicate, a conflict or rejected",
            received,
        )?;
        counter(&mut e, "tessera_scenes_accepted", "New scenes accepted in this run", s.accepted)?;
        {
            let mut m = e.encode_descriptor(
                "tessera_messages_rejected",
                "Messages refused, by reason (the decoder's checks; score: refused by the scorer)",
                None,
                MetricType::Counter,
            )?;
            for reason in REJECT_REASONS {
                let n = match reason {
                    "score" => load(&c.refused),
                    r => rejected.get(r).copied().unwrap_or(0),
                };
                ConstCounter::new(n).encode(m.encode_family(&[("reason", reason)])?)?;
            }
        }
        counter(
            &mut e,
            "tessera_scenes_duplicate",
            "Copies of an accepted scene with the same content, dropped",
            s.duplicates,
        )?;
        counter(
            &mut e,
            "tessera_scenes_conflict",
            "Copies of an accepted scene with other content, refused (the first copy is kept)",
            s.conflicts,
        )?;
        counter(&mut e, "tessera_sequence_gaps", "Jumps in a worker's sequence numbers", s.gaps)?;
        counter(
            &mut e,
            "tessera_sequence_missing",
            "Sequence numbers skipped by those jumps (scenes a worker sent that never arrived)",
            load(&o.missing),
        )?;
        let committed_now = s.committed.saturating_sub(load(&c.committed_at_open));
        counter(&mut e, "tessera_scenes_committed", "Scenes committed in this run", committed_now)?;
        counter(
            &mut e,
            "tessera_bytes_written",
            "Bytes of the files committed in this run",
            load(&o.bytes_written),
        )?;
        counter(
            &mut e,
            "tessera_disk_full_waits",
            "Times a write started waiting for disk space",
            tessera_store::space::space_waits(),
        )?;
        let h = &o.commit_times;
        h.encode(e.encode_descriptor(
            "tessera_commit_duration_seconds",
            "How long each commit took: the last batch, staging and syncing the files, the commit record, publishing",
            None,
            h.metric_type(),
        )?)?;
        gauge(
            &mut e,
            "tessera_dataset_scenes",
            "Scenes committed in the dataset, earlier runs included",
            s.committed,
        )?;
        gauge(
            &mut e,
            "tessera_scenes_pending",
            "Scenes accepted and scored, not committed: queued for the writer, in open files or in a commit under way",
            s.pending,
        )?;
        let age = ConstGauge::new(o.oldest_pending_age().as_secs_f64());
        age.encode(e.encode_descriptor(
            "tessera_oldest_pending_seconds",
            "Age of the oldest partition with uncommitted scenes: how long accepted scenes have waited for their commit, at most (0: none pending)",
            None,
            age.metric_type(),
        )?)?;
        gauge(&mut e, "tessera_scenes_scoring", "Scenes accepted and being scored", s.scoring)?;
        gauge(&mut e, "tessera_writer_backlog", "Messages queued for the writer thread", self.queued)?;
        gauge(
            &mut e,
            "tessera_waiting_for_space",
            "1 while a write waits for disk space",
            u64::from(s.waiting_for_space),
        )?;
        gauge(&mut e, "tessera_ready", "1 while /readyz answers 200", u64::from(self.ready))?;
        let workers = o.workers();
        let picks: [(&str, &str, Pick); 2] = [
            (
                "tessera_last_accepted_sequence",
                "Per worker, the highest sequence number of its scenes accepted in this run",
                |w| w.accepted,
            ),
            (
                "tessera_last_committed_sequence",
                "Per worker, the highest sequence number of its scenes committed in this run",
                |w| w.committed,
            ),
        ];
        for (name, help, pick) in picks {
            let mut m = e.encode_descriptor(name, help, None, MetricType::Gauge)?;
            for (worker, progress) in &workers {
                if let Some(seq) = pick(progress) {
                    let g = ConstGauge::new(i64::try_from(seq).unwrap_or(i64::MAX));
                    g.encode(m.encode_family(&[("worker", *worker)])?)?;
                }
            }
        }
        Ok(())
    }
}
