//! The aggregator side: an event-driven receive loop that hands out validated scenes
//! without copying them.

use std::ops::ControlFlow;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_bb_posix::signal::{NonFatalFetchableSignal, SignalHandler};
use tessera_message::{DecodeError, MAGIC, PredictionHeader, SceneView, decode};

use crate::config::{TransportConfig, event_ids};
use crate::error::{OpenError, ReceiveError};
use crate::sequence::{SequenceEvent, SequenceTracker};
use crate::service::{Ipc, Opened, WireHeader, fail, open};

/// What the receive loop reports, in the order it happens.
#[derive(Debug)]
pub enum SceneEvent {
    /// A scene that passed validation, still in shared memory.
    Scene(ReceivedScene),
    /// A message that failed validation (already counted and logged; its sample is released).
    Rejected(DecodeError),
    /// A worker's sequence numbers jumped, repeated or restarted. Reported right before the
    /// scene that showed it, which follows even if the callback returns `Break` here.
    Sequence(SequenceEvent),
    /// The tick passed (dead nodes were cleaned up). Lets the caller check its own stop
    /// conditions while no scene arrives.
    Tick,
    /// A publisher waits for acknowledgements (`event_ids::COMMIT_REQUESTED`): commit what
    /// is pending now. Reported once per wake-up that saw one or more requests.
    CommitRequested,
}

/// How [`SceneSubscriber::run`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunOutcome {
    /// The callback returned `ControlFlow::Break`.
    Stopped,
    /// SIGINT.
    Interrupted,
    /// SIGTERM.
    Terminated,
}

/// Counters of a subscriber since it was opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SubscriberStats {
    /// Samples received.
    pub received: u64,
    /// Samples that failed validation.
    pub rejected: u64,
    /// Gap events (see [`SequenceEvent::Gap`]).
    pub gaps: u64,
    /// Scenes missing in those gaps.
    pub missing: u64,
    /// Repeated sequence numbers.
    pub duplicates: u64,
    /// Worker restarts.
    pub restarts: u64,
    /// Dead nodes whose resources this subscriber removed.
    pub dead_nodes_cleaned: u64,
    /// Publisher-died notifications seen.
    pub publishers_died: u64,
    /// Wake-ups by a publisher's notification.
    pub notifications: u64,
    /// Wake-ups by the tick.
    pub ticks: u64,
    /// Scenes received by the tick's drain rather than after a wake-up. Under load, scenes
    /// the tick happened to reach first; a growing share of all scenes while the workers
    /// wait means lost notifications (see `drain_listener`).
    pub received_on_tick: u64,
    /// Drains that ended because iceoryx2 refused to lend another sample
    /// (`ExceedsMaxBorrows`), retried on the next tick.
    pub drains_max_borrows: u64,
    /// Drains that ended because no in-flight slot was freed within a tick.
    pub drains_slot_timeout: u64,
    /// Wake-ups that carried a publisher's commit request.
    pub commit_requests: u64,
}

/// Listener passes per wake-up at most (see `State::drain_listener`); each pass that finds
/// events is real work, so the bound only stops a notifier storm from starving the receive.
const LISTENER_PASSES: usize = 8;

/// In-flight samples: at most `cap` (`subscriber_max_borrowed_samples`) at once.
#[derive(Debug)]
struct Slots {
    used: Mutex<usize>,
    freed: Condvar,
    cap: usize,
}

impl Slots {
    /// Takes a slot, waiting up to `patience` for one to be freed.
    fn take(&self, patience: Duration) -> bool {
        let used = self.used.lock().unwrap_or_else(|e| e.into_inner());
        let (mut used, _) = self
            .freed
            .wait_timeout_while(used, patience, |u| *u >= self.cap)
            .unwrap_or_else(|e| e.into_inner());
        let ok = *used < self.cap;
        if ok {
            *used += 1;
        }
        ok
    }

    fn give_back(&self) {
        *self.used.lock().unwrap_or_else(|e| e.into_inner()) -= 1;
        self.freed.notify_one();
    }
}

#[derive(Debug)]
struct SlotGuard(Arc<Slots>);

impl Drop for SlotGuard {
    fn drop(&mut self) {
        self.0.give_back();
    }
}

/// A validated scene, still in shared memory. `Send`: score it on any thread; dropping it
/// releases the sample (and an in-flight slot).
pub struct ReceivedScene {
    // Borrows `sample`'s shared memory (see `ReceivedScene::new`); declared first so it is
    // dropped before the sample.
    view: SceneView<'static>,
    sample: Sample<Ipc, [u8], WireHeader>,
    _slot: SlotGuard,
}

impl std::fmt::Debug for ReceivedScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let h = self.view.header;
        f.debug_struct("ReceivedScene")
            .field("scene_id", &h.scene_id)
            .field("worker_id", &h.worker_id)
            .field("sequence", &h.sequence)
            .field("payload_len", &h.payload_len)
            .finish_non_exhaustive()
    }
}

impl ReceivedScene {
    fn new(sample: Sample<Ipc, [u8], WireHeader>, slot: SlotGuard) -> Result<Self, DecodeError> {
        let view = decode(&sample.user_header().0, sample.payload())?;
        // SAFETY: the view borrows the user header and payload of `sample`, which live in the
        // shared-memory chunk the sample owns, not in the `Sample` value: moving the sample
        // does not move them, and the chunk stays mapped and unreleased until the sample is
        // dropped. The view is stored next to the sample, is dropped first, and is only ever
        // handed out with the lifetime of a borrow of `self`.
        let view = unsafe { std::mem::transmute::<SceneView<'_>, SceneView<'static>>(view) };
        Ok(Self { view, sample, _slot: slot })
    }

    /// The validated message, borrowing shared memory.
    pub fn view(&self) -> SceneView<'_> {
        self.view
    }

    /// The header.
    pub fn header(&self) -> &PredictionHeader {
        self.view.header
    }

    /// The raw payload bytes (the whole loaned slice).
    pub fn payload(&self) -> &[u8] {
        self.sample.payload()
    }

    /// The iceoryx2 id of the publisher that sent it.
    pub fn origin(&self) -> u128 {
        self.sample.origin().value()
    }
}

/// The ports, shared by the receive loop's callback.
#[derive(Debug)]
struct Ports {
    subscriber: Subscriber<Ipc, [u8], WireHeader>,
    listener: Listener<Ipc>,
    /// Confirms to publishers that this subscriber updated its connections.
    confirm: Notifier<Ipc>,
    opened: Opened,
}

/// The loop's mutable state.
#[derive(Debug)]
struct State {
    slots: Arc<Slots>,
    tracker: SequenceTracker,
    stats: SubscriberStats,
    tick: Duration,
    stop: bool,
    /// A commit request arrived and is not yet reported.
    commit_requested: bool,
}

/// The aggregator's subscriber: receives every worker's scenes.
#[derive(Debug)]
pub struct SceneSubscriber {
    ports: Ports,
    state: State,
}

impl SceneSubscriber {
    /// Opens the services of `config` and a subscriber; `name` names the iceoryx2 node.
    pub fn open(config: &TransportConfig, name: &str) -> Result<Self, OpenError> {
        let opened = open(config, name)?;
        let o = &opened.options;
        let subscriber = opened.pubsub.subscriber_builder().create().map_err(|e| match e {
            SubscriberCreateError::ExceedsMaxSupportedSubscribers => OpenError::SubscribersTaken {
                service: o.service_name.clone(),
                max_subscribers: o.max_subscribers,
            },
            e => fail(&o.service_name, "subscriber")(e),
        })?;
        let listener =
            opened.events.listener_builder().create().map_err(fail(&o.service_name, "listener"))?;
        let confirm = opened
            .connected
            .notifier_builder()
            .create()
            .map_err(fail(&o.service_name, "connected notifier"))?;
        let slots = Arc::new(Slots {
            used: Mutex::new(0),
            freed: Condvar::new(),
            cap: o.subscriber_max_borrowed_samples,
        });
        let state = State {
            slots,
            tracker: SequenceTracker::new(),
            stats: SubscriberStats::default(),
            tick: config.tick(),
            stop: false,
            commit_requested: false,
        };
        let mut this = Self { ports: Ports { subscriber, listener, confirm, opened }, state };
        this.state.cleanup(&this.ports);
        this.state.update_connections(&this.ports);
        Ok(this)
    }

    /// Counters so far.
    pub fn stats(&self) -> SubscriberStats {
        self.state.stats
    }

    /// Received scenes not yet dropped.
    pub fn in_flight(&self) -> usize {
        *self.state.slots.used.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Publishers the service has now.
    pub fn publishers(&self) -> usize {
        self.ports.opened.pubsub.dynamic_config().number_of_publishers()
    }

    /// Waits for scenes and reports every [`SceneEvent`] to `on_event` until it returns
    /// `ControlFlow::Break` or a signal arrives. Sleeps in the kernel between events (a
    /// WaitSet on the listener plus an interval tick); never spins. Holds at most
    /// `max_in_flight` scenes out at once: when all are out, it waits for one to be
    /// dropped (on any thread) and meanwhile leaves the rest in the buffer, which
    /// back-pressures the publishers. Can be called again after it returns.
    pub fn run<F>(&mut self, mut on_event: F) -> Result<RunOutcome, ReceiveError>
    where
        F: FnMut(SceneEvent) -> ControlFlow<()>,
    {
        let Self { ports, state } = self;
        let service = &ports.opened.options.service_name;
        let ws_err = |e: &dyn std::fmt::Display| ReceiveError::WaitSet {
            service: service.clone(),
            source: e.to_string().into(),
        };
        let waitset = WaitSetBuilder::new().create::<Ipc>().map_err(|e| ws_err(&e))?;
        let data = waitset.attach_notification(&ports.listener).map_err(|e| ws_err(&e))?;
        let tick = waitset.attach_interval(state.tick).map_err(|e| ws_err(&e))?;
        state.stop = false;
        loop {
            let mut failure = None;
            let result = waitset.wait_and_process(|id| {
                let step = if id.has_event_from(&data) {
                    state.on_notification(ports, &mut on_event)
                } else if id.has_event_from(&tick) {
                    state.on_tick(ports, &mut on_event)
                } else {
                    Ok(())
                };
                if let Err(e) = step {
                    failure = Some(e);
                    state.stop = true;
                }
                if state.stop { CallbackProgression::Stop } else { CallbackProgression::Continue }
            });
            if let Some(e) = failure {
                return Err(e);
            }
            return match result.map_err(|e| ws_err(&e))? {
                // The WaitSet reports any interrupted wait (EINTR) as `Interrupt`: a debugger
                // attaching, SIGCONT, SIGCHLD… Only SIGINT and SIGTERM stop the loop.
                WaitSetRunResult::Interrupt => match SignalHandler::last_signal() {
                    Some(NonFatalFetchableSignal::Interrupt) => Ok(RunOutcome::Interrupted),
                    Some(NonFatalFetchableSignal::Terminate) => Ok(RunOutcome::Terminated),
                    _ => continue,
                },
                WaitSetRunResult::TerminationRequest => Ok(RunOutcome::Terminated),
                WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => Ok(RunOutcome::Stopped),
            };
        }
    }
}

type Callback<'f> = &'f mut dyn FnMut(SceneEvent) -> ControlFlow<()>;

impl State {
    fn emit(&mut self, on_event: Callback<'_>, event: SceneEvent) {
        if on_event(event).is_break() {
            self.stop = true;
        }
    }

    fn cleanup(&mut self, ports: &Ports) {
        let cleaned = ports.opened.node.try_cleanup_dead_nodes().cleanups;
        if cleaned > 0 {
            tracing::info!(cleaned, "removed the resources of dead nodes");
        }
        self.stats.dead_nodes_cleaned += cleaned;
    }

    fn on_notification(&mut self, ports: &Ports, on_event: Callback<'_>) -> Result<(), ReceiveError> {
        self.stats.notifications += 1;
        self.drain_listener(ports);
        self.report_commit_request(on_event);
        self.drain(ports, on_event).map(drop)
    }

    fn on_tick(&mut self, ports: &Ports, on_event: Callback<'_>) -> Result<(), ReceiveError> {
        self.stats.ticks += 1;
        tracing::debug!(stats = ?self.stats, "tick");
        self.cleanup(ports);
        self.update_connections(ports);
        // Re-arms the listener if iceoryx2's race left it deaf (see `drain_listener`).
        self.drain_listener(ports);
        self.report_commit_request(on_event);
        let received = self.drain(ports, on_event)?;
        if received > 0 {
            // Reached by the tick before a wake-up did; see `SubscriberStats::received_on_tick`.
            self.stats.received_on_tick += received;
            tracing::debug!(received, "scenes found by the tick");
        }
        if !self.stop {
            self.emit(on_event, SceneEvent::Tick);
        }
        Ok(())
    }

    /// Takes every pending event off the listener, passes after pass, until a pass finds none.
    ///
    /// One pass is not enough (iceoryx2 0.10, `iceoryx2-cal` `event/common.rs`): a listener
    /// pass resets the shared notification state, *then* empties the socket, then takes the
    /// event bits. A notifier that sends its datagram inside that window, and marks the state
    /// "notified" after the reset, leaves the state "notified" with an empty socket; every
    /// later notifier sees "notified" and skips the socket, so the WaitSet, which watches
    /// only the socket, sleeps until the tick — with the publishers blocked on a full buffer
    /// (the 1M-scene stall of issue 5). Such a notifier set its event bit before sending, so
    /// the pass that ate its datagram also drained a bit: a further pass resets the state
    /// again, and a pass that drains nothing leaves no such notifier behind. The tick calls
    /// this too, which re-arms the listener if a pathological interleaving still got through.
    fn drain_listener(&mut self, ports: &Ports) {
        let (mut created, mut died) = (false, 0u64);
        for _ in 0..LISTENER_PASSES {
            let drained = ports.listener.try_wait(|e| match e.id.as_value() {
                event_ids::PUBLISHER_CREATED => created = true,
                event_ids::PUBLISHER_DEAD => died += e.count,
                event_ids::COMMIT_REQUESTED => self.commit_requested = true,
                _ => {}
            });
            match drained {
                Ok(0) => break,
                Ok(_) => {}
                Err(e) => {
                    tracing::warn!("draining the listener failed: {e}");
                    break;
                }
            }
        }
        if died > 0 {
            tracing::warn!(died, "a publisher died");
            self.stats.publishers_died += died;
        }
        if created {
            // Connect to the new publisher before it can fill our buffer unconnected.
            self.update_connections(ports);
        }
    }

    fn report_commit_request(&mut self, on_event: Callback<'_>) {
        if std::mem::take(&mut self.commit_requested) && !self.stop {
            self.stats.commit_requests += 1;
            self.emit(on_event, SceneEvent::CommitRequested);
        }
    }

    /// Connects to new publishers, then confirms that to them (see
    /// `ScenePublisher::wait_for_subscriber`).
    fn update_connections(&self, ports: &Ports) {
        use iceoryx2::port::update_connections::UpdateConnections;
        if let Err(e) = ports.subscriber.update_connections() {
            tracing::warn!("updating connections failed: {e}");
            return;
        }
        if let Err(e) = ports.confirm.notify_with_custom_event_id(EventId::new(event_ids::CONNECTED)) {
            tracing::warn!("confirming connections failed: {e}");
        }
    }

    /// Receives until the buffer is empty, the callback stops, or no slot frees up within
    /// a tick (the tick retries). Returns how many samples it received.
    fn drain(&mut self, ports: &Ports, on_event: Callback<'_>) -> Result<u64, ReceiveError> {
        let first = self.stats.received;
        while !self.stop {
            if !self.slots.take(self.tick) {
                self.stats.drains_slot_timeout += 1;
                break;
            }
            let slot = SlotGuard(Arc::clone(&self.slots));
            let sample = match ports.subscriber.receive() {
                Ok(Some(sample)) => sample,
                Ok(None) => break,
                Err(iceoryx2::port::ReceiveError::ExceedsMaxBorrows) => {
                    self.stats.drains_max_borrows += 1;
                    tracing::debug!("iceoryx2 lends no further sample (ExceedsMaxBorrows)");
                    break;
                }
                Err(e) => {
                    let service = ports.opened.options.service_name.clone();
                    return Err(ReceiveError::Receive { service, source: Box::new(e) });
                }
            };
            self.stats.received += 1;
            let header = sample.user_header().0;
            if header.magic == MAGIC {
                let seq = self.tracker.observe(header.worker_id, sample.origin().value(), header.sequence);
                if let Some(event) = seq {
                    self.record(event);
                    self.emit(on_event, SceneEvent::Sequence(event));
                }
            } else {
                // Not even the magic is right: the header's worker and sequence are garbage.
                // The message still took its publisher's next number (no gap follows it).
                self.tracker.observe_unreadable(sample.origin().value());
            }
            let event = match ReceivedScene::new(sample, slot) {
                Ok(scene) => SceneEvent::Scene(scene),
                Err(e) => {
                    self.stats.rejected += 1;
                    tracing::warn!("{e}");
                    SceneEvent::Rejected(e)
                }
            };
            self.emit(on_event, event);
        }
        Ok(self.stats.received - first)
    }

    fn record(&mut self, event: SequenceEvent) {
        let c = self.tracker.counts();
        (self.stats.gaps, self.stats.missing) = (c.gaps, c.missing);
        (self.stats.duplicates, self.stats.restarts) = (c.duplicates, c.restarts);
        match event {
            SequenceEvent::Restart { .. } | SequenceEvent::Joined { .. } => tracing::info!(?event),
            _ => tracing::warn!(?event, "scenes lost or repeated"),
        }
    }
}

#[cfg(test)]
#[path = "subscriber_tests.rs"]
mod tests;
