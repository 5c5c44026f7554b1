"""A Python worker's publisher: the model writes numpy arrays straight into shared memory.

    pub = ScenePublisher(TransportConfig(), worker_id=2)
    loaned = pub.loan(meta, dims)           # a LoanedScene: numpy views over the sample
    loaned.anchors[:] = probs               # (C, R, W) float32, in shared memory
    loaned.set_detections(...)              # or write loaned.detections (structured dtype)
    report = loaned.finish().send()         # only a FilledScene can be sent

The protocol (services, options, handshake, resends) is specified in ``schemas/transport.md``.

Connection handshake: a subscriber connects to a new publisher only when it next updates its
connections, and scenes sent before that are lost if the worker exits first. So before the
first send (and whenever the subscriber count changes) the publisher waits for a subscriber's
confirmation on the ``<service>/predictions/connected`` event service, as the Rust publisher
does.

Bounded wait: the 0.10 Python binding has no backpressure handler, so the publisher uses
``DiscardData`` and resends until every subscriber took the scene or the publish timeout
passed (then ``SendTimeoutError``; no subscriber at all: ``NoSubscriberError``). A resend
loans a new sample and copies the undelivered one into it; an undelivered sample's chunk is
back in this publisher's pool untouched (only this publisher writes its data segment), and
usually the new loan *is* that chunk, so the copy is skipped. Keep one subscriber per
service (the default): a scene that reached one of two subscribers is resent to both.

Commit acknowledgements (``TransportConfig(acks=AckConfig(enabled=True))``, as the Rust
publisher; ``schemas/transport.md``, "Acknowledgements"): ``send()`` keeps a copy of every
scene (bounded by ``acks.unacked_bytes``; when full, it waits for acknowledgements), a send
that reaches no aggregator keeps the scene instead of raising, every send reads the
acknowledgements for this publisher, a new aggregator instance makes everything sent to an
earlier one go out again (under new sequence numbers), and ``wait_acked()`` returns once every
scene is durable or raises ``AckTimeoutError`` naming the rest.
"""

from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass
from typing import Optional

import iceoryx2 as iox2
import numpy as np

from . import config as _cfg
from .acks import _ack_bytes, _Unacked, decode_acks, open_ack_service
from .classes import ClassCountError, check_count, check_names
from .config import TransportConfig
from .layout import HEADER_SIZE, Layout, PredictionHeader, SceneDims, SceneMeta, detection_dtype, fill_header
from .layout import write_scene_key


class TransportError(RuntimeError):
    """A scene could not be delivered."""


class NoSubscriberError(TransportError):
    """No subscriber appeared within the publish timeout."""


class SendTimeoutError(TransportError):
    """A subscriber did not take the scene within the publish timeout (stalled or dead)."""


class SceneTooLargeError(ValueError):
    """The scene's payload exceeds ``max_slice_len``."""


class AckTimeoutError(TransportError):
    """Scenes stayed unacknowledged (or were refused by the aggregator); the message names them."""


class AckBufferFullError(TransportError):
    """The buffer of unacknowledged scenes stayed full for ``acks.timeout_ms``."""


@dataclass(frozen=True)
class SendReport:
    scene_id: int
    sequence: int
    delivered: int
    waited_s: float
    attempts: int


def open_services(config: TransportConfig, node_name: str):
    """Node, publish-subscribe and event service with exactly the Rust options."""
    config.validate()
    o = config.service_options()
    cfg = iox2.config.default()
    cfg.global_cfg.prefix = iox2.FileName.new(o["prefix"])
    node = iox2.NodeBuilder.new().name(iox2.NodeName.new(node_name)).config(cfg).create(iox2.ServiceType.Ipc)
    name = iox2.ServiceName.new(o["service_name"])
    service = (
        node.service_builder(name)
        .publish_subscribe(iox2.Slice[ctypes.c_uint8])
        .user_header(PredictionHeader)
        .payload_alignment(iox2.Alignment.new(o["payload_alignment"]))
        .max_publishers(o["max_publishers"])
        .max_subscribers(o["max_subscribers"])
        .subscriber_max_buffer_size(o["subscriber_max_buffer_size"])
        .subscriber_max_borrowed_samples(o["subscriber_max_borrowed_samples"])
        .history_size(o["history_size"])
        .enable_safe_overflow(o["enable_safe_overflow"])
        .max_nodes(o["max_nodes"])
        .open_or_create()
    )
    _, created, dropped, dead = o["event_ids"]
    events = (
        node.service_builder(name)
        .event()
        .max_notifiers(o["max_notifiers"])
        .max_listeners(o["max_listeners"])
        .max_nodes(o["max_nodes"])
        .notifier_created_event(iox2.EventId.new(created))
        .notifier_dropped_event(iox2.EventId.new(dropped))
        .notifier_dead_event(iox2.EventId.new(dead))
        .open_or_create()
    )
    connected = (
        node.service_builder(iox2.ServiceName.new(o["connected_service_name"]))
        .event()
        .max_notifiers(o["max_listeners"])
        .max_listeners(o["max_notifiers"])
        .max_nodes(o["max_nodes"])
        .open_or_create()
    )
    return node, service, events, connected


def _event_value(activation) -> int:
    v = activation.id.as_value
    return v() if callable(v) else v


class ScenePublisher:
    """Publishes one worker's scenes; assigns the worker id and sequence numbers 0, 1, 2, ..."""

    def __init__(self, config: TransportConfig, worker_id: int, classes=None):
        """``classes``: the class names (``classes.load_names()``); when given, every scene
        loaned must have that many anchor classes and detection classes below it."""
        self.config = config
        self.worker_id = worker_id
        self.classes = None if classes is None else check_names(classes)
        self.next_sequence = 0
        self._timeout = config.publish_timeout_ms / 1000.0
        o = config.service_options()
        self._max_slice_len = o["max_slice_len"]
        self._node, self._service, events, connected = open_services(config, f"tessera-pyworker-{worker_id}")
        # Listen for connection confirmations before registering, so none is missed.
        self._connected = connected.listener_builder().create()
        self._handshake = None  # subscriber count at the last confirmed handshake
        self._publisher = (
            self._service.publisher_builder()
            .initial_max_slice_len(o["max_slice_len"])
            .allocation_strategy(iox2.AllocationStrategy.Static)
            .max_loaned_samples(o["max_loaned_samples"])
            .backpressure_strategy(iox2.BackpressureStrategy.DiscardData)
            .create()
        )
        self._connected.try_wait()  # confirmations so far predate this publisher
        self._notifier = events.notifier_builder().create()
        self._sent_event = iox2.EventId.new(_cfg.EVENT_SENT)
        self._acks: Optional[_Unacked] = None
        if config.acks.enabled:
            self._ack_service = open_ack_service(self._node, o)
            self._ack_sub = self._ack_service.subscriber_builder().create()
            pid = self._publisher.id
            self._origin = (pid() if callable(pid) else pid).value
            self._acks = _Unacked(config.acks.unacked_bytes)
            self._instance, self._link_down, self._last_request = 0, False, 0.0
            self.resent = self.instances = 0

    # ---- commit acknowledgements ----
    def _read_acks(self) -> None:
        while True:
            sample = self._ack_sub.receive()
            if sample is None:
                return
            data = _ack_bytes(sample)
            sample.delete()
            try:
                instance, entries = decode_acks(data)
            except ValueError:
                continue
            if instance != self._instance:
                self.instances += 1
                if self._instance != 0:
                    self._acks.new_instance(instance)
                self._instance, self._link_down = instance, False
            for origin, first, _worker, count, status in entries:
                if origin == self._origin:
                    self._acks.ack(first, count, status)

    def _request_commit(self, every_s: float) -> None:
        now = time.monotonic()
        if now - self._last_request >= every_s:
            self._notifier.notify_with_custom_event_id(iox2.EventId.new(_cfg.EVENT_COMMIT_REQUESTED))
            self._last_request = now

    def _request_when_idle(self, now: float) -> None:
        """``wait_acked``'s commit requests, as the Rust publisher's (``request_when_idle``)."""
        shared = self._service.dynamic_config.number_of_publishers > 1
        age = _cfg.IDLE_REQUEST_AGE_SHARED_S if shared else _cfg.IDLE_REQUEST_AGE_S
        if self._acks.oldest_wait(now) >= age:
            self._request_commit(_cfg.IDLE_REQUEST_EVERY_S)

    def _pump(self) -> None:
        self._read_acks()
        for i in self._acks.due(self.config.acks.resend_ms / 1000.0):
            if self._link_down and self.subscribers == 0:
                return
            e = self._acks.entries.get(i)
            if e is None:
                continue
            sample = self._publisher.loan_slice_uninit(len(e["payload"]))
            ptr = sample.payload().as_ptr()
            ctypes.memmove(ptr, e["payload"], len(e["payload"]))
            header = PredictionHeader.from_buffer_copy(e["header"])
            if not self._deliver_kept(i, FilledScene(self, sample, header, ptr, len(e["payload"]))):
                return
            self.resent += 1
            self._read_acks()

    def _deliver_kept(self, i: int, filled: "FilledScene") -> bool:
        try:
            report = filled._deliver(rollback=True)
        except (NoSubscriberError, SendTimeoutError):
            self._link_down = True
            return False
        self._acks.sent(i, report.sequence, self._instance)
        self._link_down = False
        return True

    def unacked(self) -> int:
        """Scenes sent (or kept) and not yet acknowledged."""
        return len(self._acks.entries) if self._acks is not None else 0

    def wait_acked(self, timeout_s: Optional[float] = None) -> dict:
        """Waits until every scene sent is acknowledged as durable; raises ``AckTimeoutError``
        naming the unacknowledged (or refused) scenes otherwise. Returns the counts."""
        if self._acks is None:
            raise RuntimeError("acknowledgements are off for this publisher (acks.enabled = False)")
        timeout_s = self.config.acks.timeout_ms / 1000.0 if timeout_s is None else timeout_s
        start = last_cleanup = time.monotonic()
        while True:
            self._pump()
            now = time.monotonic()
            if not self._acks.entries or now - start >= timeout_s:
                break
            self._request_when_idle(now)
            if now - last_cleanup > 1.0:
                self.cleanup_dead_nodes()
                last_cleanup = now
            time.sleep(0.002)
        a = self._acks
        if a.entries or a.refused:
            msg = f"{len(a.entries)} scene(s) unacknowledged after {time.monotonic() - start:.3f}s"
            if a.entries:
                msg += ", first: " + ", ".join(a.first(10))
            if a.refused:
                msg += f"; {a.refused} refused by the aggregator (a conflict or the scorer), first: "
                msg += ", ".join(a.refused_scenes[:10])
            raise AckTimeoutError(msg)
        return {"committed": a.committed, "duplicates": a.duplicates, "resent": self.resent,
                "instances": self.instances}

    @property
    def subscribers(self) -> int:
        return self._service.dynamic_config.number_of_subscribers

    def _connected_subscribers(self, deadline: float) -> int:
        """Subscribers confirmed connected to this publisher (waits until ``deadline``)."""
        while True:
            n = self.subscribers
            if n > 0 and self._handshake == n:
                return n
            left = deadline - time.monotonic()
            if left <= 0:
                return 0
            if n == 0:
                time.sleep(min(0.005, left))
                continue
            if self._handshake is not None:
                self._connected.try_wait()  # the count changed: wait for a fresh confirmation
            wait = iox2.Duration.from_millis(max(1, int(min(left, 0.1) * 1000)))
            if any(_event_value(e) == _cfg.EVENT_CONNECTED for e in self._connected.timed_wait(wait)):
                self._handshake = n

    def cleanup_dead_nodes(self) -> int:
        return self._node.try_cleanup_dead_nodes().cleanups

    def loan(self, meta: SceneMeta, dims: SceneDims) -> "LoanedScene":
        """A zeroed sample sized for the scene, with numpy views over its sections."""
        if self.classes is not None:
            check_count(dims.anchor_classes, self.classes, meta.scene_id)
        header = PredictionHeader()
        layout = fill_header(header, meta, dims, self.worker_id)
        if layout.payload_len > self._max_slice_len:
            raise SceneTooLargeError(
                f"scene {meta.scene_id} needs {layout.payload_len} payload bytes, "
                f"more than max_slice_len = {self._max_slice_len}"
            )
        sample = self._publisher.loan_slice_uninit(layout.payload_len)
        scene = LoanedScene(self, sample, header, layout, dims)
        raw = (ctypes.c_uint8 * layout.payload_len).from_address(scene._ptr)
        write_scene_key(np.frombuffer(raw, dtype=np.uint8), layout, meta)  # after the zeroing
        return scene


def _views(ptr: int, layout: Layout, dims: SceneDims):
    # Exactly payload_len bytes from the sample's address (never the binding's memoryview,
    # whose length is wrong for non-byte slices: iceoryx2 #1533).
    raw = np.frombuffer((ctypes.c_uint8 * layout.payload_len).from_address(ptr), dtype=np.uint8)
    raw[:] = 0

    def sec(s, dtype, shape):
        return raw[s.offset : s.end].view(dtype).reshape(shape)

    d = dims
    return (
        sec(layout.anchors, np.float32, (d.anchor_classes, d.anchor_rows, d.anchor_cols)),
        sec(layout.detections, detection_dtype(d.mixture_modes), (d.num_detections,)),
        sec(layout.det_embeddings, np.float32, (d.num_detections, d.det_embedding_dim)),
        sec(layout.scene_embedding, np.float32, (d.scene_embedding_dim,)),
    )


class LoanedScene:
    """A loaned sample being written. Write into ``anchors``, ``detections``,
    ``det_embeddings`` and ``scene_embedding`` (numpy views over shared memory), then call
    ``finish()``. Do not keep the views after ``finish()``: the memory goes to the aggregator."""

    def __init__(self, pub: ScenePublisher, sample, header: PredictionHeader, layout: Layout, dims: SceneDims):
        self._pub, self._sample, self._header, self.layout, self.dims = pub, sample, header, layout, dims
        self._ptr = sample.payload().as_ptr()
        self.anchors, self.detections, self.det_embeddings, self.scene_embedding = _views(self._ptr, layout, dims)
        self.detections["det_id"] = np.arange(dims.num_detections, dtype=np.uint32)

    def set_detections(self, classes, scores, boxes, predicted_loss, mixture_weights) -> None:
        """Writes all detections at once: ``boxes`` is (N, 5) x, y, length, width, heading;
        ``mixture_weights`` is (N, K). ``det_id`` is already the index."""
        d = self.detections
        classes = np.asarray(classes, dtype=np.uint32)
        if classes.size and int(classes.max()) >= self.dims.anchor_classes:
            raise ClassCountError(
                f"detection class {int(classes.max())} is not below anchor_classes = {self.dims.anchor_classes}"
            )
        d["class"], d["score"], d["predicted_loss"] = classes, scores, predicted_loss
        boxes = np.asarray(boxes, dtype=np.float32)
        for i, name in enumerate(("x", "y", "length", "width", "heading")):
            d[name] = boxes[:, i]
        d["mixture_weights"] = mixture_weights

    def finish(self) -> "FilledScene":
        """Writes the header; returns the sendable scene and invalidates this object."""
        if self._sample is None:
            raise RuntimeError("LoanedScene.finish() called twice")
        ctypes.memmove(ctypes.addressof(self._sample.user_header().contents), ctypes.addressof(self._header), HEADER_SIZE)
        filled = FilledScene(self._pub, self._sample, self._header, self._ptr, self.layout.payload_len)
        self._sample = None
        self.anchors = self.detections = self.det_embeddings = self.scene_embedding = None
        return filled


class FilledScene:
    """A scene with its header written: ``send()`` it."""

    def __init__(self, pub: ScenePublisher, sample, header: PredictionHeader, ptr: int, nbytes: int):
        self._pub, self._sample, self._header, self._ptr, self._nbytes = pub, sample, header, ptr, nbytes

    def send(self) -> SendReport:
        """Sends (see the module docs); with acknowledgements on, keeps a copy first."""
        p = self._pub
        if p._acks is None:
            return self._deliver(rollback=False)
        if self._sample is None:
            raise RuntimeError("FilledScene.send() called twice")
        start = time.monotonic()
        while True:
            p._pump()
            if p._acks.fits(self._nbytes):
                break
            if time.monotonic() - start >= p.config.acks.timeout_ms / 1000.0:
                raise AckBufferFullError(
                    f"scene {self._header.scene_id}: {len(p._acks.entries)} scenes ({p._acks.bytes} bytes) stayed "
                    f"unacknowledged for {time.monotonic() - start:.3f}s; first: {', '.join(p._acks.first(10))}")
            p._request_commit(0.1)
            time.sleep(0.002)
        payload = ctypes.string_at(self._ptr, self._nbytes)
        i = p._acks.insert(bytes(self._header), self._header.scene_id, payload)
        if p._link_down and p.subscribers == 0:
            if hasattr(self._sample, "delete"):
                self._sample.delete()  # returned unsent; kept in the buffer
            self._sample = None
            return SendReport(self._header.scene_id, p.next_sequence, 0, time.monotonic() - start, 0)
        delivered = p._deliver_kept(i, self)
        if p._acks.bytes * 2 > p._acks.limit:
            p._request_commit(0.2)
        p._pump()
        seq = p._acks.entries[i]["seqs"][-1] if delivered and i in p._acks.entries else p.next_sequence - 1
        return SendReport(self._header.scene_id, seq, 1 if delivered else 0, time.monotonic() - start, 1)

    def _deliver(self, rollback: bool) -> SendReport:
        p, sample = self._pub, self._sample
        if sample is None:
            raise RuntimeError("FilledScene.send() called twice")
        self._sample = None
        h = self._header
        h.sequence = p.next_sequence
        p.next_sequence += 1
        hdr_addr = ctypes.addressof(sample.user_header().contents)
        ctypes.memmove(hdr_addr, ctypes.addressof(h), HEADER_SIZE)
        start = time.monotonic()
        deadline = start + p._timeout
        pause, attempts, last_cleanup = 0.0002, 0, start
        ptr: Optional[int] = self._ptr
        while True:
            want = p._connected_subscribers(min(deadline, time.monotonic() + 0.05))
            if want > 0:
                if sample is None:  # resend: a new loan holding the same bytes
                    sample = p._publisher.loan_slice_uninit(self._nbytes)
                    new_ptr = sample.payload().as_ptr()
                    if new_ptr != ptr:
                        ctypes.memmove(new_ptr, ptr, self._nbytes)
                        ptr = new_ptr
                    ctypes.memmove(ctypes.addressof(sample.user_header().contents), ctypes.addressof(h), HEADER_SIZE)
                got = sample.assume_init().send()
                sample = None
                attempts += 1
                p._notifier.notify_with_custom_event_id(p._sent_event)
                if got >= want:
                    return SendReport(h.scene_id, h.sequence, got, time.monotonic() - start, attempts)
            now = time.monotonic()
            if now - last_cleanup > 1.0:
                p.cleanup_dead_nodes()
                last_cleanup = now
            if now >= deadline:
                p.cleanup_dead_nodes()
                if rollback:
                    p.next_sequence = h.sequence  # nothing was delivered: no gap at the aggregator
                what = f"scene {h.scene_id} (sequence {h.sequence})"
                if want == 0:
                    raise NoSubscriberError(f"{what}: no subscriber connected within {p._timeout:.3f}s")
                raise SendTimeoutError(
                    f"{what}: subscriber buffer full for {now - start:.3f}s, scene not delivered "
                    f"({attempts} attempt(s))"
                )
            time.sleep(min(pause, max(deadline - now, 0.0)))
            pause = min(pause * 2, 0.02)
