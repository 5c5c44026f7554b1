"""A minimal Tessera publisher written from schemas/ alone (transport.md, prediction-message.json).

It uses only the iceoryx2 Python package (==0.10.0) and the standard library, not
tessera_worker. It publishes SCENES small valid scenes (scene ids FIRST to FIRST + SCENES - 1)
and exits 0 once every one reached the aggregator, or exits 1 naming the scene it could not
deliver within 30 s. The test suite runs it against a real `tessera aggregate`.

    python minimal_publisher.py SERVICE SCENES [WORKER_ID] [FIRST]
"""

import ctypes
import struct
import sys
import time

import iceoryx2 as iox2

SERVICE, SCENES = sys.argv[1], int(sys.argv[2])
WORKER = int(sys.argv[3]) if len(sys.argv) > 3 else 1
FIRST = int(sys.argv[4]) if len(sys.argv) > 4 else 0
TIMEOUT_S = 30.0

# transport.md, "Services" (the defaults; every process must pass exactly these).
MAX_PUBLISHERS, MAX_SUBSCRIBERS, BUFFER, BORROWED = 16, 1, 8, 8
MAX_NODES = MAX_PUBLISHERS + MAX_SUBSCRIBERS + 2
SENT, CREATED, DROPPED, DEAD = 1, 2, 3, 4  # event ids on <service>/predictions
CONNECTED = 1  # event id on <service>/predictions/connected


class Header(ctypes.Structure):
    """The 192-byte user header (size 192, alignment 8); its bytes are packed with struct."""

    _fields_ = [("words", ctypes.c_uint64 * 24)]

    @staticmethod
    def type_name():
        return "tessera::PredictionHeader"


# prediction-message.json "header", field by field: 192 bytes, little-endian, no padding.
HEADER = struct.Struct("<IHHIHHQQQq32sffffHHIHHI10Q")
R = W = 20  # anchor rows and columns
N, K = 2, 2  # detections, mixture modes
ANCHORS_LEN, DETECTIONS_LEN = 4 * 3 * R * W, N * (36 + 4 * K)
DETECTIONS_OFFSET = -(-ANCHORS_LEN // 64) * 64  # the next multiple of 64
PAYLOAD_LEN = DETECTIONS_OFFSET + DETECTIONS_LEN


def message(scene_id, sequence):
    """One scene: header bytes and payload bytes (no embeddings: their offsets are 0)."""
    header = HEADER.pack(
        0x41525354, 1, 0, WORKER, 3, K,  # magic "TSRA", schema version, flags, worker, C = 3, K
        sequence, scene_id, 1, 1_700_000_000_000_000 + scene_id,  # log id, timestamp_us
        b"minimal-v1", -50.0, 50.0, -50.0, 50.0, R, W, N, 0, 0, 0,  # model, extent, dims, reserved0
        0, ANCHORS_LEN, DETECTIONS_OFFSET, DETECTIONS_LEN, 0, 0, 0, 0, PAYLOAD_LEN, 0,
    )
    payload = bytearray(PAYLOAD_LEN)
    struct.pack_into(f"<{3 * R * W}f", payload, 0, *[(i % 11) / 10 for i in range(3 * R * W)])
    for i in range(N):  # det_id = index, class, score, x, y, length, width, heading, loss, weights
        record = (i, i % 3, 0.9, -20.0 + 30 * i, 5.0, 4.5, 1.9, 0.3, 0.1, 0.7, 0.3)
        struct.pack_into("<II9f", payload, DETECTIONS_OFFSET + i * (36 + 4 * K), *record)
    return header, bytes(payload)


def main():
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(SERVICE + "_")
    node = iox2.NodeBuilder.new().config(config).create(iox2.ServiceType.Ipc)
    name = iox2.ServiceName.new(SERVICE + "/predictions")
    service = (
        node.service_builder(name).publish_subscribe(iox2.Slice[ctypes.c_uint8]).user_header(Header)
        .payload_alignment(iox2.Alignment.new(64)).max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS).subscriber_max_buffer_size(BUFFER)
        .subscriber_max_borrowed_samples(BORROWED).history_size(0).enable_safe_overflow(False)
        .max_nodes(MAX_NODES).open_or_create()
    )
    events = (
        node.service_builder(name).event().max_notifiers(MAX_PUBLISHERS).max_listeners(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES).notifier_created_event(iox2.EventId.new(CREATED))
        .notifier_dropped_event(iox2.EventId.new(DROPPED)).notifier_dead_event(iox2.EventId.new(DEAD))
        .open_or_create()
    )
    connected = (
        node.service_builder(iox2.ServiceName.new(SERVICE + "/predictions/connected")).event()
        .max_notifiers(MAX_SUBSCRIBERS).max_listeners(MAX_PUBLISHERS).max_nodes(MAX_NODES).open_or_create()
    )
    # Handshake (transport.md): listen, create the publisher, forget older confirmations,
    # then create the notifier, whose creation event makes the aggregator connect and confirm.
    confirmations = connected.listener_builder().create()
    publisher = (
        service.publisher_builder().initial_max_slice_len(1 << 20)
        .allocation_strategy(iox2.AllocationStrategy.Static).max_loaned_samples(2)
        .backpressure_strategy(iox2.BackpressureStrategy.DiscardData).create()
    )
    confirmations.try_wait()
    notifier = events.notifier_builder().create()
    confirmed = 0  # the subscriber count at the last confirmation

    def subscribers_confirmed(deadline):
        nonlocal confirmed
        while time.monotonic() < deadline:
            n = service.dynamic_config.number_of_subscribers
            if n > 0 and n == confirmed:
                return n
            if n == 0:
                time.sleep(0.01)
                continue
            if any(e.id.as_value == CONNECTED for e in confirmations.timed_wait(iox2.Duration.from_millis(100))):
                confirmed = n
        return 0

    for sequence, scene_id in enumerate(range(FIRST, FIRST + SCENES)):
        header, payload = message(scene_id, sequence)
        deadline = time.monotonic() + TIMEOUT_S
        while True:
            n = subscribers_confirmed(deadline)
            if n == 0:
                sys.exit(f"scene {scene_id}: no aggregator confirmed its connection within {TIMEOUT_S} s")
            sample = publisher.loan_slice_uninit(PAYLOAD_LEN)
            ctypes.memmove(sample.payload().as_ptr(), payload, PAYLOAD_LEN)  # never the memoryview (#1533)
            ctypes.memmove(ctypes.addressof(sample.user_header().contents), header, HEADER.size)
            delivered = sample.assume_init().send()
            notifier.notify_with_custom_event_id(iox2.EventId.new(SENT))
            if delivered >= n:
                break
            if time.monotonic() >= deadline:  # 0 delivered: the buffer is full, or the scene is lost
                sys.exit(f"scene {scene_id}: delivered to {delivered} of {n} subscribers within {TIMEOUT_S} s")
            time.sleep(0.001)  # the aggregator's buffer is full: send the scene again
    print(f"sent {SCENES} scenes")
    # Close the ports and the node before exiting, so they are not left behind as a dead node.
    del notifier, publisher, confirmations, connected, events, service, node


if __name__ == "__main__":
    main()
