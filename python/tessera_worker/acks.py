"""Commit acknowledgements, the Python side: the wire format and the buffer of unacknowledged scenes.

The aggregator publishes acknowledgements on ``<service>/predictions/acks`` (``schemas/transport.md``
section 8; constants under ``transport.acks`` in ``schemas/prediction-message.json``); the
publisher (``publisher.py``) keeps every scene here until one names it.
"""

from __future__ import annotations

import ctypes
import struct
import time
from collections import OrderedDict
from typing import Dict, List, Tuple

import iceoryx2 as iox2

from . import config as _cfg
from .layout import HEADER_SIZE

__all__ = ["ACK_COMMITTED", "ACK_DUPLICATE", "ACK_MAGIC", "ACK_REFUSED", "decode_acks", "open_ack_service"]

ACK_MAGIC = int.from_bytes(b"TACK", "little")
ACK_COMMITTED, ACK_DUPLICATE, ACK_REFUSED = 1, 2, 3
_ACK_HEADER = struct.Struct("<IHHII QQ")
_ACK_ENTRY = struct.Struct("<QQQII B7x")


def decode_acks(data: bytes) -> Tuple[int, List[Tuple[int, int, int, int, int]]]:
    """(instance, [(origin, first_sequence, worker_id, count, status)]) of one ack message."""
    if len(data) < _cfg.ACK_HEADER_LEN:
        raise ValueError(f"acknowledgement message of {len(data)} bytes is too short")
    magic, version, _flags, count, _res, instance, _number = _ACK_HEADER.unpack_from(data, 0)
    if magic != ACK_MAGIC or version != 1:
        raise ValueError(f"not an acknowledgement message (magic {magic:#x}, version {version})")
    need = _cfg.ACK_HEADER_LEN + count * _cfg.ACK_ENTRY_LEN
    if len(data) < need:
        raise ValueError(f"acknowledgement message of {len(data)} bytes, {need} announced")
    entries = []
    for i in range(count):
        lo, hi, first, worker, n, status = _ACK_ENTRY.unpack_from(data, _cfg.ACK_HEADER_LEN + i * _cfg.ACK_ENTRY_LEN)
        entries.append(((hi << 64) | lo, first, worker, n, status))
    return instance, entries


class _Unacked:
    """Scenes sent (or kept) and not acknowledged: header bytes, payload copy, sequences."""

    def __init__(self, limit: int):
        self.limit, self.bytes = limit, 0
        self.entries: "OrderedDict[int, dict]" = OrderedDict()
        self.by_seq: Dict[int, int] = {}
        self.next_id = 0
        self.committed = self.duplicates = self.refused = 0
        self.refused_scenes: List[str] = []

    def fits(self, n: int) -> bool:
        return not self.entries or self.bytes + n + HEADER_SIZE <= self.limit

    def insert(self, header: bytes, scene_id: int, payload: bytes) -> int:
        i = self.next_id
        self.next_id += 1
        self.entries[i] = {"header": header, "scene": scene_id, "payload": payload, "seqs": [], "sent": None,
                           "instance": 0, "kept": time.monotonic()}
        self.bytes += len(payload) + HEADER_SIZE
        return i

    def sent(self, i: int, seq: int, instance: int) -> None:
        e = self.entries.get(i)
        if e is not None:
            e["seqs"].append(seq)
            e["sent"], e["instance"] = time.monotonic(), instance
            self.by_seq[seq] = i

    def ack(self, first: int, count: int, status: int) -> None:
        for s in range(first, first + count):
            i = self.by_seq.pop(s, None)
            e = self.entries.pop(i, None) if i is not None else None
            if e is None:
                continue
            for o in e["seqs"]:
                self.by_seq.pop(o, None)
            self.bytes -= len(e["payload"]) + HEADER_SIZE
            if status == ACK_REFUSED:
                self.refused += 1
                if len(self.refused_scenes) < 64:
                    self.refused_scenes.append(_name(e))
            elif status == ACK_DUPLICATE:
                self.duplicates += 1
            else:
                self.committed += 1

    def new_instance(self, instance: int) -> int:
        n = 0
        for e in self.entries.values():
            if e["sent"] is not None and e["instance"] != instance:
                e["sent"], n = None, n + 1
        return n

    def due(self, resend_s: float) -> List[int]:
        now = time.monotonic()
        return [i for i, e in self.entries.items() if e["sent"] is None or now - e["sent"] >= resend_s]

    def oldest_wait(self, now: float) -> float:
        """Seconds the oldest unsettled scene has been kept (0 when none is)."""
        for e in self.entries.values():
            return max(0.0, now - e["kept"])
        return 0.0

    def first(self, n: int) -> List[str]:
        return [_name(e) for _, e in zip(range(n), self.entries.values())]


def _ack_bytes(sample) -> bytes:
    """An ack sample's payload bytes (the header's entry count bounds what is read)."""
    ptr = sample.payload_ptr() if callable(getattr(sample, "payload_ptr", None)) else sample.payload().as_ptr()
    head = ctypes.string_at(ptr, _cfg.ACK_HEADER_LEN)
    count = struct.unpack_from("<I", head, 8)[0]
    return ctypes.string_at(ptr, _cfg.ACK_HEADER_LEN + min(count, _cfg.ACK_MAX_ENTRIES) * _cfg.ACK_ENTRY_LEN)


def _name(e: dict) -> str:
    seqs = e["seqs"]
    if not seqs:
        return f"scene {e['scene']} (never delivered)"
    return f"scene {e['scene']} (sequence {seqs[0]})" if len(seqs) == 1 else f"scene {e['scene']} (sequences {seqs})"


def open_ack_service(node, o):
    """The acknowledgement service (``<service>/predictions/acks``) with exactly the Rust options."""
    return (
        node.service_builder(iox2.ServiceName.new(o["ack_service_name"]))
        .publish_subscribe(iox2.Slice[ctypes.c_uint8])
        .max_publishers(o["ack_max_publishers"])
        .max_subscribers(o["ack_max_subscribers"])
        .subscriber_max_buffer_size(o["ack_subscriber_max_buffer_size"])
        .subscriber_max_borrowed_samples(o["ack_subscriber_max_borrowed_samples"])
        .history_size(o["ack_history_size"])
        .enable_safe_overflow(o["ack_enable_safe_overflow"])
        .max_nodes(o["max_nodes"])
        .open_or_create()
    )
