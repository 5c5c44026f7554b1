"""Transport options: the Python mirror of ``tessera_transport::TransportConfig``.

iceoryx2 lets the first process to open a service decide its options and makes every later
process require them, so the Python worker must pass exactly what the Rust processes pass.
The defaults and the derivation below mirror ``crates/transport/src/config.rs``; the Rust
test suite runs ``python -m tessera_worker.config`` and compares its JSON with the Rust side.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Dict

from .layout import HEADER_SIZE, HEADER_TYPE_NAME, SECTION_ALIGN

# Event ids of the event service (crates/transport/src/config.rs, `event_ids`).
EVENT_SENT = 1
EVENT_PUBLISHER_CREATED = 2
EVENT_PUBLISHER_DROPPED = 3
EVENT_PUBLISHER_DEAD = 4
# On the "connected" event service: a subscriber has just updated its connections.
EVENT_CONNECTED = 1
# A publisher waits for acknowledgements: the aggregator commits what it holds now.
EVENT_COMMIT_REQUESTED = 5
# Before exit, a publisher asks for a commit only once its oldest unacknowledged scene has
# waited this long (s; the second while other publishers are on the service, whose scenes fill
# the aggregator's rolls), then at most every IDLE_REQUEST_EVERY_S: each commit is files and
# fsyncs (crates/transport/src/acked.rs, schemas/transport.md section 8, rule 4).
IDLE_REQUEST_AGE_S = 1.0
IDLE_REQUEST_AGE_SHARED_S = 5.0
IDLE_REQUEST_EVERY_S = 0.5

# The acknowledgement wire format (crates/transport/src/ack.rs, schemas/transport.md).
ACK_MAX_ENTRIES = 1024
ACK_HEADER_LEN = 32
ACK_ENTRY_LEN = 40


@dataclass(frozen=True)
class AckConfig:
    """Commit acknowledgements (``tessera_transport::AckConfig``)."""

    enabled: bool = False
    unacked_bytes: int = 512 << 20
    resend_ms: int = 60_000
    timeout_ms: int = 120_000
    buffer: int = 16

    @staticmethod
    def from_dict(d: Dict[str, Any]) -> "AckConfig":
        _refuse_unknown(AckConfig, d, "acks")
        return AckConfig(**d)


def _refuse_unknown(cls, d: Dict[str, Any], what: str) -> None:
    """Like serde with ``deny_unknown_fields``: unknown keys are refused."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"unknown {what} config field(s) {unknown}; known: {sorted(known)}")


OVERFLOW_CHOICES = ("backpressure", "drop_oldest")


@dataclass(frozen=True)
class TransportConfig:
    """How every Tessera process opens the prediction transport (see the Rust docs)."""

    service: str = "tessera"
    max_publishers: int = 16
    max_subscribers: int = 1
    subscriber_buffer: int = 8
    max_in_flight: int = 8
    max_slice_len: int = 1 << 20
    overflow: str = "backpressure"
    publish_timeout_ms: int = 30_000
    tick_ms: int = 500
    acks: AckConfig = field(default_factory=AckConfig)

    @staticmethod
    def from_dict(d: Dict[str, Any]) -> "TransportConfig":
        """Like serde with ``deny_unknown_fields``: unknown keys are refused."""
        _refuse_unknown(TransportConfig, d, "transport")
        d = dict(d)
        if isinstance(d.get("acks"), dict):
            d["acks"] = AckConfig.from_dict(d["acks"])
        cfg = TransportConfig(**d)
        cfg.validate()
        return cfg

    @staticmethod
    def from_json(text: str) -> "TransportConfig":
        return TransportConfig.from_dict(json.loads(text))

    def validate(self) -> None:
        s = self.service
        if not (1 <= len(s) <= 48 and all(c.isascii() and (c.isalnum() or c in "_-") for c in s)):
            raise ValueError(f"service {s!r} must be 1 to 48 characters of [A-Za-z0-9_-]")
        for name in ("max_publishers", "max_subscribers", "subscriber_buffer", "max_in_flight",
                     "publish_timeout_ms", "tick_ms"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive")
        for name in ("resend_ms", "timeout_ms", "buffer"):
            if getattr(self.acks, name) <= 0:
                raise ValueError(f"acks.{name} must be positive")
        if self.max_slice_len < SECTION_ALIGN:
            raise ValueError(f"max_slice_len {self.max_slice_len} is smaller than one 64-byte section")
        if self.overflow not in OVERFLOW_CHOICES:
            raise ValueError(f"overflow {self.overflow!r} must be one of {OVERFLOW_CHOICES}")
        need = self.max_slice_len + HEADER_SIZE
        if self.acks.unacked_bytes < need:
            raise ValueError(
                f"acks.unacked_bytes {self.acks.unacked_bytes} cannot hold one largest scene ({need} bytes: "
                "max_slice_len + header)"
            )

    def service_options(self) -> Dict[str, Any]:
        """The exact iceoryx2 options (``TransportConfig::service_options`` in Rust)."""
        return {
            "prefix": f"{self.service}_",
            "service_name": f"{self.service}/predictions",
            "connected_service_name": f"{self.service}/predictions/connected",
            "header_type_name": HEADER_TYPE_NAME,
            "payload_alignment": SECTION_ALIGN,
            "max_publishers": self.max_publishers,
            "max_subscribers": self.max_subscribers,
            "subscriber_max_buffer_size": self.subscriber_buffer,
            "subscriber_max_borrowed_samples": self.max_in_flight,
            "history_size": 0,
            "enable_safe_overflow": self.overflow == "drop_oldest",
            "max_nodes": self.max_publishers + self.max_subscribers + 2,
            "max_notifiers": self.max_publishers,
            "max_listeners": self.max_subscribers,
            "event_ids": [EVENT_SENT, EVENT_PUBLISHER_CREATED, EVENT_PUBLISHER_DROPPED, EVENT_PUBLISHER_DEAD],
            "max_slice_len": self.max_slice_len,
            "max_loaned_samples": 2,
            "ack_service_name": f"{self.service}/predictions/acks",
            "ack_max_publishers": self.max_subscribers,
            "ack_max_subscribers": self.max_publishers,
            "ack_subscriber_max_buffer_size": self.acks.buffer,
            "ack_subscriber_max_borrowed_samples": 2,
            "ack_history_size": 0,
            "ack_enable_safe_overflow": True,
            "ack_max_slice_len": ACK_HEADER_LEN + ACK_MAX_ENTRIES * ACK_ENTRY_LEN,
        }


def _main() -> None:
    cfg = TransportConfig()
    print(json.dumps({"config": asdict(cfg), "options": cfg.service_options()}, sort_keys=True))


if __name__ == "__main__":
    _main()
