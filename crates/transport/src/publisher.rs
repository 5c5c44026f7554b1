//! The worker side: loan a sample sized for a scene, let the model write into it, send it.
//!
//! The states of a sample are types, as in iceoryx2 itself:
//! [`ScenePublisher::loan`] → [`LoanedScene`] (being written; it has no `send`) →
//! [`LoanedScene::finish`] → [`FilledScene`] (header written) → [`FilledScene::send`].
//!
//! ```no_run
//! # use tessera_transport::{ScenePublisher, TransportConfig};
//! # use tessera_message::{SceneDims, SceneMeta};
//! # fn model(_: &mut [f32]) {}
//! # fn f(meta: &SceneMeta) -> Result<(), Box<dyn std::error::Error>> {
//! let publisher = ScenePublisher::open(&TransportConfig::default(), 3)?;
//! let mut loaned = publisher.loan(meta, SceneDims::STANDARD)?;
//! model(loaned.encoder().anchors_mut()); // straight into shared memory
//! let report = loaned.finish().send()?;
//! # Ok(()) }
//! ```
//!
//! Sending a sample that was never finished does not compile:
//!
//! ```compile_fail,E0599
//! # use tessera_transport::{ScenePublisher, TransportConfig};
//! # use tessera_message::{SceneDims, SceneMeta};
//! # fn f(meta: &SceneMeta) -> Result<(), Box<dyn std::error::Error>> {
//! let publisher = ScenePublisher::open(&TransportConfig::default(), 3)?;
//! let loaned = publisher.loan(meta, SceneDims::STANDARD)?;
//! let report = loaned.send()?; // no method named `send` found for struct `LoanedScene`
//! # Ok(()) }
//! ```

use std::cell::{Cell, RefCell};
use std::mem::MaybeUninit;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use tessera_message::{
    DecodeError, Layout, PredictionHeader, SceneDims, SceneEncoder, SceneKey, SceneMeta, decode,
    header_with_key,
};

use crate::config::{TransportConfig, event_ids};
use crate::error::{LoanError, OpenError, SendError};
use crate::resend::Resend;
use crate::service::{Ipc, Opened, WireHeader, fail, open};

/// Retries of a blocked send before each further retry sleeps [`BACKPRESSURE_PAUSE`].
const QUICK_RETRIES: u64 = 8;
/// Sleep between retries of a send blocked by a full subscriber buffer.
const BACKPRESSURE_PAUSE: Duration = Duration::from_micros(50);

/// A loaned, not yet initialised sample.
pub(crate) type UninitSample = SampleMutUninit<Ipc, [MaybeUninit<u8>], WireHeader>;

/// A worker's publisher of scenes. Assigns the worker id and the sequence numbers 0, 1, 2,
/// ... in send order. `Send` (move it to the model's thread) but not `Sync`.
#[derive(Debug)]
pub struct ScenePublisher {
    publisher: Publisher<Ipc, [u8], WireHeader>,
    notifier: Notifier<Ipc>,
    /// Confirmations from subscribers that they connected (see `handshake`).
    connected: Listener<Ipc>,
    /// The subscriber count at the last confirmed handshake.
    handshake: Cell<Option<usize>>,
    opened: Opened,
    worker_id: u32,
    next_sequence: Cell<u64>,
    pub(crate) timeout: Duration,
    max_slice_len: usize,
    /// Commit acknowledgements, when enabled (see [`crate::acked`]).
    pub(crate) acks: Option<RefCell<crate::acked::AckState>>,
}

/// What a successful send did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SendReport {
    /// The scene.
    pub scene_id: u64,
    /// The sequence number the publisher gave it.
    pub sequence: u64,
    /// Subscribers it reached (all of them).
    pub delivered: usize,
    /// Time spent waiting for a subscriber or for buffer space, and sending.
    pub waited: Duration,
    /// Sends it took (more than 1 when a subscriber had not connected yet).
    pub attempts: u32,
    /// Whether the wake-up notification went out. The scene was delivered either way; a
    /// subscriber without a notification picks it up on its next tick.
    pub notified: bool,
    /// With acknowledgements on: no aggregator took the scene yet (none is running, or it
    /// stalled or died); it is kept in the publisher's buffer and sent when one appears.
    /// `sequence` is then meaningless and `delivered` 0.
    pub buffered: bool,
}

/// A loaned sample being written. Reach the sections through [`LoanedScene::encoder`];
/// then [`LoanedScene::finish`] it. Dropping it returns the sample unsent.
#[derive(Debug)]
pub struct LoanedScene<'a> {
    publisher: &'a ScenePublisher,
    sample: SampleMut<Ipc, [u8], WireHeader>,
    meta: &'a SceneMeta,
    dims: SceneDims,
    key: &'a SceneKey,
}

/// The key of a scene loaned without one.
static NO_KEY: SceneKey = SceneKey::none();

/// A loaned sample for an already-encoded message ([`ScenePublisher::loan_read`]): write
/// the bytes through [`LoanedBytes::payload_mut`], then [`LoanedBytes::finish`] validates
/// them. Dropping it returns the sample unsent.
#[derive(Debug)]
pub struct LoanedBytes<'a> {
    pub(crate) publisher: &'a ScenePublisher,
    pub(crate) sample: SampleMut<Ipc, [u8], WireHeader>,
}

impl<'a> LoanedBytes<'a> {
    /// The payload, `header.payload_len` bytes (as filled by [`ScenePublisher::loan_read`]).
    pub fn payload_mut(&mut self) -> &mut [u8] {
        self.sample.payload_mut()
    }

    /// Checks the message as the aggregator will ([`decode`]); a message that does not
    /// decode is refused (and its sample returned) instead of being sent.
    pub fn finish(self) -> Result<FilledScene<'a>, LoanError> {
        decode(&self.sample.user_header().0, self.sample.payload())?;
        Ok(FilledScene { publisher: self.publisher, sample: self.sample })
    }
}

/// A sample with its header written: ready to send.
#[derive(Debug)]
pub struct FilledScene<'a> {
    pub(crate) publisher: &'a ScenePublisher,
    pub(crate) sample: SampleMut<Ipc, [u8], WireHeader>,
}

impl ScenePublisher {
    /// Opens the services of `config` and a publisher for worker `worker_id` (unique among
    /// the workers of the pipeline).
    pub fn open(config: &TransportConfig, worker_id: u32) -> Result<Self, OpenError> {
        let opened = open(config, &format!("tessera-worker-{worker_id}"))?;
        let o = &opened.options;
        let timeout = config.publish_timeout();
        // Listen for connection confirmations before registering, so none is missed.
        let connected = opened
            .connected
            .listener_builder()
            .create()
            .map_err(fail(&o.service_name, "connected listener"))?;
        let publisher = opened
            .pubsub
            .publisher_builder()
            .initial_max_slice_len(o.max_slice_len)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(o.max_loaned_samples)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &BackpressureInfo| {
                if info.elapsed_time >= timeout {
                    return BackpressureAction::DiscardDataAndFail;
                }
                // iceoryx2 retries after a `sched_yield`, 10,000 times before it sleeps: on
                // a machine whose cores all score, those yields take the aggregator's CPU.
                // Sleep instead once a few quick retries failed; the subscriber's buffer
                // holds milliseconds of work, so a ~100 µs wake-up never starves it.
                if info.retries >= QUICK_RETRIES {
                    std::thread::sleep(BACKPRESSURE_PAUSE);
                }
                BackpressureAction::Retry
            })
            .create()
            .map_err(fail(&o.service_name, "publisher"))?;
        // Confirmations so far predate this publisher; the notifier's creation event makes
        // the subscribers connect and confirm afresh.
        drain(&connected);
        let notifier =
            opened.events.notifier_builder().create().map_err(fail(&o.service_name, "notifier"))?;
        let acks = match config.acks.enabled {
            true => {
                Some(RefCell::new(crate::acked::AckState::open(&opened, config, publisher.id().value())?))
            }
            false => None,
        };
        Ok(Self {
            acks,
            publisher,
            notifier,
            connected,
            handshake: Cell::new(None),
            worker_id,
            next_sequence: Cell::new(0),
            timeout,
            max_slice_len: o.max_slice_len,
            opened,
        })
    }

    /// The worker id written into every header.
    pub fn worker_id(&self) -> u32 {
        self.worker_id
    }

    /// The sequence number the next send will use.
    pub fn next_sequence(&self) -> u64 {
        self.next_sequence.get()
    }

    /// Subscribers the service has now (dead ones count until cleaned up).
    pub fn subscribers(&self) -> usize {
        self.opened.pubsub.dynamic_config().number_of_subscribers()
    }

    /// Publishers the service has now, this one included (dead ones count until cleaned up).
    pub fn publishers(&self) -> usize {
        self.opened.pubsub.dynamic_config().number_of_publishers()
    }

    /// Removes the resources of dead processes; returns how many nodes were cleaned up.
    pub fn cleanup_dead_nodes(&self) -> usize {
        self.opened.node.try_cleanup_dead_nodes().cleanups as usize
    }

    /// Loans a sample sized for a scene of `dims`. The publisher writes its own worker id
    /// and sequence number into the header: `meta.worker_id` and `meta.sequence` are
    /// ignored. The payload starts zeroed, so the padding between sections is defined.
    pub fn loan<'a>(&'a self, meta: &'a SceneMeta, dims: SceneDims) -> Result<LoanedScene<'a>, LoanError> {
        self.loan_with_key(meta, dims, &NO_KEY)
    }

    /// [`Self::loan`] for a scene carrying `key` (a URI back to its sensor data, written
    /// into the message's last section: `Layout::with_key`).
    pub fn loan_with_key<'a>(
        &'a self,
        meta: &'a SceneMeta,
        dims: SceneDims,
        key: &'a SceneKey,
    ) -> Result<LoanedScene<'a>, LoanError> {
        let scene_id = meta.scene_id.0;
        let need = Layout::with_key(&dims, key.len()).payload_len;
        self.check_size(scene_id, need)?;
        header_with_key(meta, &dims, key).map_err(|source| LoanError::Encode { scene_id, source })?;
        let sample = self.loan_zeroed(scene_id, need)?;
        let mut loaned = LoanedScene { publisher: self, sample, meta, dims, key };
        // The encoder checks size and alignment once here, so `encoder()` cannot fail later.
        SceneEncoder::with_key(loaned.sample.payload_mut(), meta, dims, key)
            .map_err(|source| LoanError::Encode { scene_id, source })?;
        Ok(loaned)
    }

    /// Writes an already-encoded message's header into its sample, with this publisher's
    /// worker id (the sequence number is assigned by `send`).
    pub(crate) fn stamp(&self, sample: &mut SampleMut<Ipc, [u8], WireHeader>, header: &PredictionHeader) {
        let mut header = *header;
        header.worker_id = self.worker_id;
        *sample.user_header_mut() = WireHeader(header);
    }

    /// The payload bytes an already-encoded message's header announces (saturated, so that
    /// an absurd length is refused by [`Self::check_size`]).
    pub(crate) fn announced_len(header: &PredictionHeader) -> usize {
        usize::try_from(header.payload_len).unwrap_or(usize::MAX)
    }

    /// `TooLarge` unless `need` payload bytes fit `max_slice_len`.
    pub(crate) fn check_size(&self, scene_id: u64, need: usize) -> Result<(), LoanError> {
        if need > self.max_slice_len {
            return Err(LoanError::TooLarge { scene_id, need, max_slice_len: self.max_slice_len });
        }
        Ok(())
    }

    /// An uninitialised loan of `len` payload bytes, iceoryx2's errors mapped.
    pub(crate) fn loan_uninit(&self, scene_id: u64, len: usize) -> Result<UninitSample, LoanError> {
        self.publisher.loan_slice_uninit(len).map_err(|e| match e {
            iceoryx2::port::LoanError::ExceedsMaxLoans => LoanError::ExceedsMaxLoans { scene_id },
            e => LoanError::SharedMemory { scene_id, source: Box::new(e) },
        })
    }

    /// A loan of `len` payload bytes, zeroed (so the padding between sections is defined).
    pub(crate) fn loan_zeroed(
        &self,
        scene_id: u64,
        len: usize,
    ) -> Result<SampleMut<Ipc, [u8], WireHeader>, LoanError> {
        let mut sample = self.loan_uninit(scene_id, len)?;
        let bytes = sample.payload_mut();
        // SAFETY: `bytes` is the loaned slice of `len` elements; writing zero bytes over it
        // makes every element initialised, which is what `assume_init` requires.
        Ok(unsafe {
            std::ptr::write_bytes(bytes.as_mut_ptr(), 0, bytes.len());
            sample.assume_init()
        })
    }

    /// Waits (until `start + timeout`) for a subscriber that is connected to this
    /// publisher; returns the number of subscribers, 0 if none connected in time.
    ///
    /// A subscriber connects to a new publisher only when it next updates its connections;
    /// scenes sent before that are lost if this publisher exits first (iceoryx2 #39), and
    /// iceoryx2 drops them once the subscriber's buffer is full. So before the first send,
    /// and whenever the number of subscribers changes, the publisher waits for a
    /// subscriber's `CONNECTED` confirmation, which it notifies right after updating its
    /// connections (on a new publisher, at its start, and on every tick).
    ///
    /// Never waits on the listener with a zero timeout: iceoryx2 takes that as "no timeout"
    /// and blocks until an event arrives, which a subscriber that never confirms (or a
    /// killed one not yet cleaned up) never sends.
    fn wait_for_subscriber(&self, start: Instant) -> usize {
        let mut pause = Duration::from_micros(200);
        loop {
            let n = self.subscribers();
            let left = self.timeout.saturating_sub(start.elapsed());
            if n > 0 && self.handshake.get() == Some(n) {
                return n;
            }
            if left.is_zero() {
                return 0;
            }
            if n > 0 {
                if self.handshake.get().is_some() {
                    drain(&self.connected); // the count changed: wait for a fresh confirmation
                }
                let mut confirmed = false;
                let waited = self.connected.timed_wait(
                    |e| confirmed |= e.id.as_value() == event_ids::CONNECTED,
                    left.min(Duration::from_millis(100)),
                );
                if let Err(e) = waited {
                    tracing::warn!(
                        worker = self.worker_id,
                        "waiting for a connection confirmation failed: {e}"
                    );
                }
                if confirmed {
                    self.handshake.set(Some(n));
                    continue;
                }
            } else {
                std::thread::sleep(pause.min(left));
                pause = (pause * 2).min(Duration::from_millis(20));
            }
        }
    }
}

impl<'a> LoanedScene<'a> {
    /// The scene's dimensions.
    pub fn dims(&self) -> SceneDims {
        self.dims
    }

    /// The message encoder over the sample's shared memory: `anchors_mut()`,
    /// `set_detection()`, `detections_bytes_mut()`, `det_embeddings_mut()`,
    /// `scene_embedding_mut()`. Call it as often as convenient; it allocates nothing.
    pub fn encoder(&mut self) -> SceneEncoder<'_> {
        SceneEncoder::with_key(self.sample.payload_mut(), self.meta, self.dims, self.key)
            .expect("size, alignment, model version and key were checked by ScenePublisher::loan")
    }

    /// Writes the header; the scene can now be sent.
    pub fn finish(mut self) -> FilledScene<'a> {
        let mut header = self.encoder().finish();
        header.worker_id = self.publisher.worker_id;
        *self.sample.user_header_mut() = WireHeader(header);
        FilledScene { publisher: self.publisher, sample: self.sample }
    }

    /// Like [`Self::finish`], but first validates the written message as the aggregator
    /// will (every detection, embedding and anchor probability): a bad model output is
    /// refused at its source. Costs one pass over the anchors.
    pub fn finish_checked(self) -> Result<FilledScene<'a>, DecodeError> {
        let filled = self.finish();
        let view = decode(filled.header(), filled.payload())?;
        view.check_anchors().map_err(|e| DecodeError {
            scene_id: view.header.scene_id,
            worker_id: view.header.worker_id,
            sequence: view.header.sequence,
            kind: e.into(),
        })?;
        Ok(filled)
    }
}

impl FilledScene<'_> {
    /// The header as it will be sent (the sequence number is assigned by [`Self::send`]).
    pub fn header(&self) -> &PredictionHeader {
        &self.sample.user_header().0
    }

    /// The payload bytes as written.
    pub fn payload(&self) -> &[u8] {
        self.sample.payload()
    }

    /// Assigns the next sequence number and sends. Waits up to the publish timeout for a
    /// first subscriber and for space in a full subscriber buffer; a scene that does not
    /// reach every subscriber is an error, never a silent loss. On an error the publisher
    /// cleans up dead nodes, so a killed subscriber cannot block it twice.
    ///
    /// A subscriber that has not yet connected to this publisher (it connects on its next
    /// receive) cannot take a scene once its buffer is full; iceoryx2 then drops the scene
    /// instead of waiting. `send` resends it until the publish timeout, from a new loan
    /// holding the same bytes (see `ScenePublisher::reloan`).
    ///
    /// With acknowledgements on ([`crate::AckConfig::enabled`]) the scene is first copied
    /// into the publisher's buffer of unacknowledged scenes (waiting, up to
    /// [`crate::AckConfig::timeout_ms`], for room: back-pressure, never loss), and a send that
    /// reaches no aggregator is not an error: the scene stays buffered
    /// ([`SendReport::buffered`]) and goes out when one appears. See
    /// [`ScenePublisher::wait_acked`].
    pub fn send(self) -> Result<SendReport, SendError> {
        self.send_with(Resend::Copy)
    }

    /// [`Self::send`], telling the buffer of unacknowledged scenes how to produce this scene
    /// again if it must be resent: a copy ([`Resend::Copy`], what `send` does), or a
    /// reference — the log record it was read from, a deterministic source and its key —
    /// that costs no copy of the payload ([`crate::resend`]). With acknowledgements off,
    /// `how` is not used.
    pub fn send_with(self, how: Resend) -> Result<SendReport, SendError> {
        if self.publisher.acks.is_some() {
            return self.send_acked(how);
        }
        self.deliver(false)
    }

    /// The send itself. With `rollback`, a send that reached no subscriber gives its
    /// sequence number back (the next send takes it: no gap at the aggregator).
    pub(crate) fn deliver(mut self, rollback: bool) -> Result<SendReport, SendError> {
        let p = self.publisher;
        let sequence = p.next_sequence.get();
        p.next_sequence.set(sequence + 1);
        self.sample.user_header_mut().0.sequence = sequence;
        let header = *self.header();
        let scene_id = header.scene_id;
        let (src, len) = (self.sample.payload().as_ptr(), self.sample.payload().len());
        let start = Instant::now();
        let mut sample = self.sample;
        let mut pause = Duration::from_micros(100);
        let mut last_cleanup = start;
        let mut attempts = 0;
        let error = loop {
            let subscribers = p.wait_for_subscriber(start);
            if subscribers == 0 {
                break SendError::NoSubscriber { scene_id, sequence, waited: start.elapsed() };
            }
            let result = sample.send();
            attempts += 1;
            let waited = start.elapsed();
            match result {
                Ok(delivered) if delivered >= subscribers => {
                    let notified = p.notify();
                    let buffered = false;
                    return Ok(SendReport {
                        scene_id,
                        sequence,
                        delivered,
                        waited,
                        attempts,
                        notified,
                        buffered,
                    });
                }
                Ok(0) if waited < p.timeout => {
                    p.notify(); // wakes the subscriber, which connects when it receives
                    if last_cleanup.elapsed() > Duration::from_secs(1) {
                        p.cleanup_dead_nodes();
                        last_cleanup = Instant::now();
                    }
                    std::thread::sleep(pause);
                    pause = (pause * 2).min(Duration::from_millis(10));
                    // SAFETY: `src` is the payload of the sample just sent, which reached no
                    // subscriber (`Ok(0)`); see `reloan`.
                    sample = unsafe { p.reloan(src, len, &header) }.map_err(|e| SendError::Iceoryx {
                        scene_id,
                        sequence,
                        source: Box::new(e),
                    })?;
                }
                Ok(delivered) => {
                    p.notify();
                    break SendError::NotDelivered { scene_id, sequence, delivered, subscribers };
                }
                Err(iceoryx2::port::SendError::UnableToDeliver) => {
                    break SendError::Timeout { scene_id, sequence, waited };
                }
                Err(e) => break SendError::Iceoryx { scene_id, sequence, source: Box::new(e) },
            }
        };
        let cleaned = p.cleanup_dead_nodes();
        if rollback && matches!(error, SendError::NoSubscriber { .. } | SendError::Timeout { .. }) {
            p.next_sequence.set(sequence);
        }
        tracing::warn!(worker = p.worker_id, cleaned, "{error}");
        Err(error)
    }
}

impl ScenePublisher {
    /// A new loan holding the `len` bytes at `src` and `header`, for a resend.
    ///
    /// # Safety
    ///
    /// `src` must be the payload (of `len` bytes) of a sample of this publisher that was
    /// sent and reached no subscriber. Its chunk went back to this publisher's pool with its
    /// bytes intact: iceoryx2's pool allocator keeps its free list outside the chunks, only
    /// this publisher writes its data segment, and it has not loaned since (a
    /// `ScenePublisher` is not `Sync`, and the send that released the chunk is still
    /// running). Usually the new loan is that very chunk and nothing is copied.
    unsafe fn reloan(
        &self,
        src: *const u8,
        len: usize,
        header: &PredictionHeader,
    ) -> Result<SampleMut<Ipc, [u8], WireHeader>, iceoryx2::port::LoanError> {
        let mut sample = self.publisher.loan_slice_uninit(len)?;
        let dst = sample.payload_mut().as_mut_ptr() as *mut u8;
        if !std::ptr::eq(dst, src) {
            // SAFETY: both are `len`-byte payloads of distinct chunks of the same segment
            // (chunks are equal-sized, so they are disjoint); `src` is intact (see above).
            unsafe { std::ptr::copy_nonoverlapping(src, dst, len) };
        }
        // SAFETY: all `len` bytes now hold the message (copied, or the same chunk).
        let mut sample = unsafe { sample.assume_init() };
        *sample.user_header_mut() = WireHeader(*header);
        Ok(sample)
    }

    fn notify(&self) -> bool {
        self.notify_event(event_ids::SENT)
    }

    /// Notifies event `id` on the prediction event service; false (logged) if it failed.
    pub(crate) fn notify_event(&self, id: usize) -> bool {
        match self.notifier.notify_with_custom_event_id(EventId::new(id)) {
            Ok(_) => true,
            Err(e) => {
                tracing::warn!(worker = self.worker_id, "wake-up notification failed: {e}");
                false
            }
        }
    }
}

/// Discards pending events.
fn drain(listener: &Listener<Ipc>) {
    if let Err(e) = listener.try_wait(|_| {}) {
        tracing::warn!("draining a listener failed: {e}");
    }
}

// The payload is zeroed through a raw pointer; keep the element type a byte.
const _: () = assert!(size_of::<MaybeUninit<u8>>() == 1);
