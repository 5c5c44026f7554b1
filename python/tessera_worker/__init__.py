"""Tessera's Python inference worker: publishes per-scene P&P predictions to the aggregator
over iceoryx2 shared memory (``iceoryx2==0.10.0`` + numpy, no build step).

The model writes its outputs straight into a loaned shared-memory sample through numpy
views; see ``publisher`` for the typestate (``loan`` -> ``finish`` -> ``send``) and the
bounded wait, ``layout`` for the message layout, ``config`` for the service options that
must match the Rust processes.
"""

from .config import AckConfig, TransportConfig
from .layout import (
    HEADER_SIZE,
    HEADER_TYPE_NAME,
    MAGIC,
    SCHEMA_VERSION,
    STANDARD,
    Layout,
    PredictionHeader,
    SceneDims,
    SceneMeta,
    detection_dtype,
)
from .publisher import (
    AckBufferFullError,
    AckTimeoutError,
    FilledScene,
    LoanedScene,
    NoSubscriberError,
    SceneTooLargeError,
    ScenePublisher,
    SendReport,
    SendTimeoutError,
    TransportError,
)

__all__ = [
    "AckBufferFullError", "AckConfig", "AckTimeoutError",
    "HEADER_SIZE", "HEADER_TYPE_NAME", "MAGIC", "SCHEMA_VERSION", "STANDARD",
    "FilledScene", "Layout", "LoanedScene", "NoSubscriberError", "PredictionHeader", "SceneDims",
    "SceneMeta", "SceneTooLargeError", "ScenePublisher", "SendReport", "SendTimeoutError",
    "TransportConfig", "TransportError", "detection_dtype",
]
