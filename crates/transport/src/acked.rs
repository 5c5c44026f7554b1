//! The publisher's side of commit acknowledgements: keep, resend, wait.
//!
//! With [`crate::AckConfig::enabled`], [`crate::FilledScene::send_with`] keeps each scene in the
//! publisher's buffer of unacknowledged scenes before sending it — a copy, or a reference to
//! produce it again ([`crate::resend`]) —, and every send reads the acknowledgements that
//! arrived (non-blocking) and resends what is due:
//!
//! * everything delivered to an earlier aggregator instance, as soon as a heartbeat of a new
//!   one arrives (a killed aggregator's uncommitted scenes are gone; its committed ones come
//!   back as duplicates, acknowledged at once);
//! * everything never delivered (no aggregator was there), as soon as a subscriber is;
//! * anything unacknowledged for [`crate::AckConfig::resend_ms`] (a lost acknowledgement).
//!
//! A send that finds no aggregator keeps the scene and returns [`crate::SendReport::buffered`];
//! later sends do not wait for one while none is there, so the worker keeps producing until
//! its buffer is full, then waits (bounded by [`crate::AckConfig::timeout_ms`]). Past half of
//! its buffer, and while it waits for room, the publisher asks the aggregator to commit early
//! (`event_ids::COMMIT_REQUESTED`), so the buffer drains at the pace of commits, not of rolls;
//! [`ScenePublisher::wait_acked`] asks once the oldest unacknowledged scene has waited 1 s (5 s
//! while other publishers are on the service), then at most every 500 ms: the aggregator
//! usually commits soon anyway, and each commit costs files and fsyncs.

use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;

use crate::ack::{AckService, decode, open_service, subscribe};
use crate::config::{AckConfig, TransportConfig, event_ids};
use crate::error::{AckError, OpenError, SendError};
use crate::publisher::{FilledScene, ScenePublisher, SendReport};
use crate::resend::{ReproduceError, Resend};
use crate::service::{Ipc, Opened, WireHeader};
use crate::unacked::{AckCounts, Unacked};

/// Commit requests while sending past half of the buffer, at most one per this.
const REQUEST_WHILE_SENDING: Duration = Duration::from_millis(200);
/// Commit requests while a send waits for room in a full buffer, at most one per this.
const REQUEST_WHILE_WAITING: Duration = Duration::from_millis(100);
/// `wait_acked` asks for a commit once the oldest unacknowledged scene has waited this long
/// (while this is the pipeline's only publisher), and then at most every
/// [`IDLE_REQUEST_EVERY`]. Not at once: a commit is a set of files and fsyncs, and the
/// aggregator usually commits soon anyway; a worker that asked every 100 ms once it had sent
/// everything, while the other worker still sent, made the aggregator commit every 100 ms
/// (measured: 3–5 extra commits in a 4,000-scene pipeline bench run).
const IDLE_REQUEST_AGE: Duration = Duration::from_secs(1);
/// [`IDLE_REQUEST_AGE`] while other publishers are on the service: their scenes fill the
/// aggregator's rolls (or they end and ask), so this worker's wait is short without a commit
/// of its own, which would cut every partition the others are filling.
const IDLE_REQUEST_AGE_SHARED: Duration = Duration::from_secs(5);
/// Commit requests of `wait_acked`, at most one per this.
const IDLE_REQUEST_EVERY: Duration = Duration::from_millis(500);
/// Sleep between polls of the acknowledgement service while waiting.
const POLL: Duration = Duration::from_millis(2);
/// Dead-node cleanups while waiting, at most one per this.
const CLEANUP_EVERY: Duration = Duration::from_secs(1);
/// Scenes named in an error.
const NAMED: usize = 10;

/// The publisher's acknowledgement state.
#[derive(Debug)]
pub(crate) struct AckState {
    subscriber: Subscriber<Ipc, [u8], ()>,
    _service: AckService,
    unacked: Unacked,
    config: AckConfig,
    /// This publisher's iceoryx2 id: acknowledgements name it.
    origin: u128,
    /// The aggregator instance of the last message read (0: none yet).
    instance: u64,
    /// The last delivery reached no aggregator: do not wait for one on the next send.
    link_down: bool,
    last_request: Option<Instant>,
    last_cleanup: Instant,
    resent: u64,
    instances: u64,
}

/// What [`ScenePublisher::wait_acked`] found: every scene sent is durable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AckReport {
    /// Acknowledgement outcomes since the publisher opened.
    pub counts: AckCounts,
    /// Deliveries that were resends (after an aggregator restart, or a lost acknowledgement).
    pub resent: u64,
    /// Aggregator instances seen.
    pub instances: u64,
    /// How long `wait_acked` waited.
    pub waited: Duration,
}

impl AckState {
    pub(crate) fn open(opened: &Opened, config: &TransportConfig, origin: u128) -> Result<Self, OpenError> {
        let o = &opened.options;
        let service = open_service(&opened.node, o)?;
        let subscriber = subscribe(&service, o)?;
        Ok(Self {
            subscriber,
            _service: service,
            unacked: Unacked::new(config.acks.unacked_bytes),
            config: config.acks.clone(),
            origin,
            instance: 0,
            link_down: false,
            last_request: None,
            last_cleanup: Instant::now(),
            resent: 0,
            instances: 0,
        })
    }

    /// Reads every acknowledgement message waiting; returns how many scenes they settled.
    fn read(&mut self) -> usize {
        let mut settled = 0;
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("reading acknowledgements failed: {e}");
                    break;
                }
            };
            let message = match decode(sample.payload()) {
                Ok(m) => m,
                Err(e) => {
                    tracing::warn!("an unreadable acknowledgement message was dropped: {e}");
                    continue;
                }
            };
            if message.instance != self.instance {
                self.instances += 1;
                if self.instance != 0 {
                    let due = self.unacked.new_instance(message.instance);
                    tracing::info!(
                        instance = format_args!("{:016x}", message.instance),
                        "a new aggregator: resending the {due} unacknowledged scenes sent to the last one"
                    );
                }
                self.instance = message.instance;
                self.link_down = false;
            }
            for e in message.entries.iter().filter(|e| e.origin == self.origin) {
                settled += self.unacked.ack(e);
            }
        }
        settled
    }
}

impl ScenePublisher {
    fn ack_state(&self) -> std::cell::RefMut<'_, AckState> {
        self.acks.as_ref().expect("acknowledgements are enabled").borrow_mut()
    }

    /// Scenes sent (or buffered) and not yet acknowledged, and their bytes; `None` with
    /// acknowledgements off.
    pub fn unacked(&self) -> Option<(usize, usize)> {
        let st = self.acks.as_ref()?.borrow();
        Some((st.unacked.len(), st.unacked.bytes()))
    }

    /// How long the oldest unacknowledged scene has waited for its acknowledgement since it
    /// was sent (zero when none waits); `None` with acknowledgements off. Acknowledgements
    /// are read only by sends and [`Self::wait_acked`].
    pub fn ack_lag(&self) -> Option<Duration> {
        Some(self.acks.as_ref()?.borrow().unacked.oldest_wait(Instant::now()))
    }

    /// Waits until every scene this publisher sent is acknowledged as durable, reading
    /// acknowledgements, resending what is due and asking the aggregator to commit early.
    /// Fails after `timeout` naming the unacknowledged scenes, or, once all are settled,
    /// if the aggregator refused some (a conflict, the scorer), naming them.
    pub fn wait_acked(&self, timeout: Duration) -> Result<AckReport, AckError> {
        if self.acks.is_none() {
            return Err(AckError::Disabled);
        }
        let start = Instant::now();
        loop {
            let mut st = self.ack_state();
            self.pump(&mut st).map_err(|(scene_id, source)| AckError::Reproduce { scene_id, source })?;
            if st.unacked.is_empty() || start.elapsed() >= timeout {
                break;
            }
            self.request_when_idle(&mut st);
            self.wait_a_little(&mut st);
        }
        let st = self.ack_state();
        let counts = st.unacked.counts();
        let waited = start.elapsed();
        if !st.unacked.is_empty() || counts.refused > 0 {
            return Err(AckError::Incomplete {
                unacked: st.unacked.len(),
                first_unacked: st.unacked.first(NAMED),
                refused: counts.refused,
                first_refused: st.unacked.refused().iter().take(NAMED).cloned().collect(),
                waited,
            });
        }
        Ok(AckReport { counts, resent: st.resent, instances: st.instances, waited })
    }

    /// `wait_acked`'s commit requests: once the oldest unacknowledged scene has waited
    /// [`IDLE_REQUEST_AGE`] ([`IDLE_REQUEST_AGE_SHARED`] while other publishers are on the
    /// service), at most every [`IDLE_REQUEST_EVERY`].
    fn request_when_idle(&self, st: &mut AckState) {
        let age = match self.publishers() {
            0 | 1 => IDLE_REQUEST_AGE,
            _ => IDLE_REQUEST_AGE_SHARED,
        };
        if st.unacked.oldest_wait(Instant::now()) >= age {
            self.request_commit(st, IDLE_REQUEST_EVERY);
        }
    }

    /// One step of waiting: clean up dead nodes now and then, sleep a poll interval.
    fn wait_a_little(&self, st: &mut AckState) {
        if st.last_cleanup.elapsed() >= CLEANUP_EVERY {
            self.cleanup_dead_nodes();
            st.last_cleanup = Instant::now();
        }
        std::thread::sleep(POLL);
    }

    fn request_commit(&self, st: &mut AckState, every: Duration) {
        if st.last_request.is_none_or(|t| t.elapsed() >= every) {
            self.notify_event(event_ids::COMMIT_REQUESTED);
            st.last_request = Some(Instant::now());
        }
    }

    /// Reads acknowledgements and resends what is due (see the module docs). Fails only if a
    /// scene kept by reference cannot be produced again (its scene id and why); other
    /// failures are logged and the scenes stay due.
    fn pump(&self, st: &mut AckState) -> Result<(), (u64, ReproduceError)> {
        st.read();
        let now = Instant::now();
        let resend = st.config.resend_interval();
        if !st.unacked.any_due(now, resend) || st.link_down && self.subscribers() == 0 {
            return Ok(()); // (checked first: listing what is due costs a pass over it)
        }
        for id in st.unacked.due(now, resend) {
            if st.link_down && self.subscribers() == 0 {
                return Ok(());
            }
            match self.resend(st, id) {
                Ok(true) => st.resent += 1,
                Ok(false) => return Ok(()), // no aggregator took it: try again later
                Err(Resent::Send(e)) => {
                    tracing::warn!(worker = self.worker_id(), "{e}");
                    return Ok(());
                }
                Err(Resent::Reproduce(scene_id, e)) => return Err((scene_id, e)),
            }
            st.read();
        }
        Ok(())
    }

    /// Sends buffered entry `id` again under a new sequence number, its payload produced
    /// again as it was kept; false if no aggregator took it (it stays due).
    fn resend(&self, st: &mut AckState, id: u64) -> Result<bool, Resent> {
        let Some((header, held)) = st.unacked.get(id) else { return Ok(true) };
        let mut header = *header;
        header.worker_id = self.worker_id();
        let len = held.payload_len(&header);
        let mut sample = self.loan_zeroed(header.scene_id, len).map_err(|e| Resent::Send(e.into()))?;
        held.fill(sample.payload_mut()).map_err(|e| Resent::Reproduce(header.scene_id, e))?;
        *sample.user_header_mut() = WireHeader(header);
        let filled = FilledScene { publisher: self, sample };
        self.delivered(st, id, filled.deliver(true)).map_err(Resent::Send)
    }

    /// Records the outcome of delivering entry `id`: `Ok(true)` delivered, `Ok(false)` no
    /// aggregator took it (kept for later), `Err` any other failure (kept too).
    fn delivered(
        &self,
        st: &mut AckState,
        id: u64,
        result: Result<SendReport, SendError>,
    ) -> Result<bool, SendError> {
        match result {
            Ok(r) => {
                st.unacked.sent(id, r.sequence, Instant::now(), st.instance);
                st.link_down = false;
                Ok(true)
            }
            Err(SendError::NoSubscriber { .. } | SendError::Timeout { .. }) => {
                st.link_down = true;
                Ok(false)
            }
            Err(e) => Err(e),
        }
    }
}

/// Why a resend failed.
enum Resent {
    /// The delivery (or its loan) failed: the scene stays due.
    Send(SendError),
    /// The scene (this id) could not be produced again.
    Reproduce(u64, ReproduceError),
}

impl FilledScene<'_> {
    /// [`FilledScene::send_with`] with acknowledgements on.
    pub(crate) fn send_acked(self, how: Resend) -> Result<SendReport, SendError> {
        let p = self.publisher;
        let header = *self.header();
        let start = Instant::now();
        let mut st = p.ack_state();
        let copied = match how {
            Resend::Copy => self.payload().len(),
            Resend::Log(_) | Resend::Source { .. } => 0,
        };
        let reproduce = |(scene_id, source)| SendError::Reproduce { scene_id, source };
        loop {
            p.pump(&mut st).map_err(reproduce)?;
            if st.unacked.fits(copied) {
                break;
            }
            if start.elapsed() >= st.config.timeout() {
                return Err(SendError::BufferFull {
                    scene_id: header.scene_id,
                    unacked: st.unacked.len(),
                    bytes: st.unacked.bytes(),
                    limit: st.unacked.limit(),
                    waited: start.elapsed(),
                    first: st
                        .unacked
                        .first(NAMED)
                        .iter()
                        .map(|s| s.to_string())
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            }
            p.request_commit(&mut st, REQUEST_WHILE_WAITING);
            p.wait_a_little(&mut st);
        }
        let id = st.unacked.insert(&header, self.payload(), how);
        let buffered = SendReport {
            scene_id: header.scene_id,
            sequence: p.next_sequence(),
            delivered: 0,
            waited: start.elapsed(),
            attempts: 0,
            notified: false,
            buffered: true,
        };
        if st.link_down && p.subscribers() == 0 {
            return Ok(buffered); // `self` is dropped: its sample goes back unsent
        }
        let result = self.deliver(true);
        let report = result.as_ref().ok().copied();
        let outcome = p.delivered(&mut st, id, result)?;
        if st.unacked.bytes() * 2 > st.unacked.limit() {
            p.request_commit(&mut st, REQUEST_WHILE_SENDING);
        }
        p.pump(&mut st).map_err(reproduce)?;
        Ok(match (outcome, report) {
            (true, Some(mut r)) => {
                r.waited = start.elapsed();
                r
            }
            _ => SendReport { waited: start.elapsed(), ..buffered },
        })
    }
}
