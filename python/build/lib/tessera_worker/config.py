"""Transport options: the Python mirror of ``tessera_transport::TransportConfig``.

iceoryx2 lets the first process to open a service decide its options and makes every later
process require them, so the Python worker must pass exactly what the Rust processes pass.
The defaults and the derivation below mirror ``crates/transport/src/config.rs``; the Rust
test suite runs ``python -m tessera_worker.config`` and compares its JSON with the Rust side.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from typing import Any, Dict

from .layout import HEADER_TYPE_NAME, SECTION_ALIGN

# Event ids of the event service (crates/transport/src/config.rs, `event_ids`).
EVENT_SENT = 1
EVENT_PUBLISHER_CREATED = 2
EVENT_PUBLISHER_DROPPED = 3
EVENT_PUBLISHER_DEAD = 4
# On the "connected" event service: a subscriber has just updated its connections.
EVENT_CONNECTED = 1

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

    @staticmethod
    def from_dict(d: Dict[str, Any]) -> "TransportConfig":
        """Like serde with ``deny_unknown_fields``: unknown keys are refused."""
        known = {f.name for f in fields(TransportConfig)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown transport config field(s) {unknown}; known: {sorted(known)}")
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
        if self.max_slice_len < SECTION_ALIGN:
            raise ValueError(f"max_slice_len {self.max_slice_len} is smaller than one 64-byte section")
        if self.overflow not in OVERFLOW_CHOICES:
            raise ValueError(f"overflow {self.overflow!r} must be one of {OVERFLOW_CHOICES}")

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
        }


def _main() -> None:
    cfg = TransportConfig()
    print(json.dumps({"config": asdict(cfg), "options": cfg.service_options()}, sort_keys=True))


if __name__ == "__main__":
    _main()
