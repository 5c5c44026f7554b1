"""The prediction message layout (schemas/prediction-message.json), for Python workers.

Mirrors ``crates/message``: the 192-byte ``repr(C)`` header as a ``ctypes.Structure`` (the
iceoryx2 user header, type name ``tessera::PredictionHeader``), the 64-byte-aligned payload
sections, and the detection record as a numpy structured dtype. ``python/tests`` checks
every offset, size and name against the spec file.

``__version__`` is the package's version and its major number is the message schema version
(``SCHEMA_VERSION``): ``tessera-worker 2.x`` writes version-2 messages. ``pyproject.toml``
reads the version from here, so this literal is the one place it is written.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import Tuple

import numpy as np

__version__ = "2.0.0"

MAGIC = 0x41525354  # b"TSRA" read as a little-endian u32
SCHEMA_VERSION = int(__version__.split(".")[0])
MAX_SCENE_KEY_LEN = 4096
FLAG_DET_EMBEDDINGS = 1
HEADER_SIZE = 192
HEADER_TYPE_NAME = "tessera::PredictionHeader"
MODEL_VERSION_LEN = 32
SECTION_ALIGN = 64
DETECTION_FIXED_SIZE = 36

_u8, _u16, _u32, _u64 = ctypes.c_uint8, ctypes.c_uint16, ctypes.c_uint32, ctypes.c_uint64
_i64, _f32 = ctypes.c_int64, ctypes.c_float


class PredictionHeader(ctypes.Structure):
    """The message header, field for field as the spec lists it (no padding)."""

    _fields_ = [
        ("magic", _u32),
        ("schema_version", _u16),
        ("flags", _u16),
        ("worker_id", _u32),
        ("anchor_classes", _u16),
        ("mixture_modes", _u16),
        ("sequence", _u64),
        ("scene_id", _u64),
        ("log_id", _u64),
        ("timestamp_us", _i64),
        ("model_version", _u8 * MODEL_VERSION_LEN),
        ("extent_x_min", _f32),
        ("extent_x_max", _f32),
        ("extent_y_min", _f32),
        ("extent_y_max", _f32),
        ("anchor_rows", _u16),
        ("anchor_cols", _u16),
        ("num_detections", _u32),
        ("det_embedding_dim", _u16),
        ("scene_embedding_dim", _u16),
        ("scene_key_len", _u32),
        ("anchors_offset", _u64),
        ("anchors_len", _u64),
        ("detections_offset", _u64),
        ("detections_len", _u64),
        ("det_embeddings_offset", _u64),
        ("det_embeddings_len", _u64),
        ("scene_embedding_offset", _u64),
        ("scene_embedding_len", _u64),
        ("payload_len", _u64),
        ("scene_key_offset", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name; equal to the Rust ``HEADER_TYPE_NAME``."""
        return HEADER_TYPE_NAME


assert ctypes.sizeof(PredictionHeader) == HEADER_SIZE
assert ctypes.alignment(PredictionHeader) == 8


def detection_dtype(k: int) -> np.dtype:
    """The detection record (36 + 4k bytes, little-endian) as a numpy structured dtype."""
    if k < 1:
        raise ValueError(f"mixture modes k = {k} must be >= 1")
    return np.dtype(
        [
            ("det_id", "<u4"),
            ("class", "<u4"),
            ("score", "<f4"),
            ("x", "<f4"),
            ("y", "<f4"),
            ("length", "<f4"),
            ("width", "<f4"),
            ("heading", "<f4"),
            ("predicted_loss", "<f4"),
            ("mixture_weights", "<f4", (k,)),
        ]
    )


@dataclass(frozen=True)
class SceneDims:
    """The sizes that determine a message's layout (``tessera_message::SceneDims``)."""

    anchor_classes: int
    anchor_rows: int
    anchor_cols: int
    mixture_modes: int
    num_detections: int
    det_embedding_dim: int = 0
    scene_embedding_dim: int = 0

    @property
    def anchor_count(self) -> int:
        return self.anchor_classes * self.anchor_rows * self.anchor_cols

    @property
    def detection_record_size(self) -> int:
        return DETECTION_FIXED_SIZE + 4 * self.mixture_modes


STANDARD = SceneDims(3, 200, 200, 6, 150, 0, 128)


@dataclass(frozen=True)
class Section:
    offset: int
    len: int

    @property
    def end(self) -> int:
        return self.offset + self.len


@dataclass(frozen=True)
class Layout:
    """Where each section lives: in order, each at the next multiple of 64; absent = (0, 0)."""

    anchors: Section
    detections: Section
    det_embeddings: Section
    scene_embedding: Section
    payload_len: int
    scene_key: Section = Section(0, 0)

    @staticmethod
    def of(d: SceneDims, scene_key_len: int = 0) -> "Layout":
        """The layout of a scene of ``d`` whose scene key is ``scene_key_len`` bytes (the
        last section)."""
        end = 0
        placed = []
        for n in (
            4 * d.anchor_count,
            d.num_detections * d.detection_record_size,
            4 * d.num_detections * d.det_embedding_dim,
            4 * d.scene_embedding_dim,
            scene_key_len,
        ):
            if n == 0:
                placed.append(Section(0, 0))
                continue
            off = -(-end // SECTION_ALIGN) * SECTION_ALIGN
            placed.append(Section(off, n))
            end = off + n
        return Layout(*placed[:4], payload_len=end, scene_key=placed[4])


class SceneKeyError(ValueError):
    """A scene key longer than ``MAX_SCENE_KEY_LEN`` bytes of UTF-8, or containing NUL
    (``tessera_message::SceneKeyError``)."""


def scene_key_bytes(key: str) -> bytes:
    """The scene key as the message carries it (UTF-8), validated; ``""`` is no key."""
    if not isinstance(key, str):
        raise SceneKeyError(f"scene key must be a str, not {type(key).__name__}")
    b = key.encode("utf-8")
    if len(b) > MAX_SCENE_KEY_LEN:
        raise SceneKeyError(f"scene key of {len(b)} bytes is longer than the limit of {MAX_SCENE_KEY_LEN} bytes")
    nul = b.find(0)
    if nul >= 0:
        raise SceneKeyError(f"scene key contains a NUL byte at byte {nul}")
    return b


def write_scene_key(payload: np.ndarray, lay: Layout, meta: "SceneMeta") -> None:
    """Writes ``meta.scene_key`` into its section of ``payload`` (a uint8 view of at least
    ``lay.payload_len`` bytes) — after anything that zeroes the payload."""
    b = scene_key_bytes(meta.scene_key)
    if len(b) != lay.scene_key.len:
        raise SceneKeyError(f"layout has room for {lay.scene_key.len} key bytes, the key has {len(b)}")
    payload[lay.scene_key.offset : lay.scene_key.end] = np.frombuffer(b, dtype=np.uint8)


@dataclass(frozen=True)
class SceneMeta:
    """Who a scene is and where (``tessera_message::SceneMeta`` without worker and sequence,
    which the publisher assigns)."""

    scene_id: int
    log_id: int
    timestamp_us: int
    model_version: str
    extent: Tuple[float, float, float, float]  # x_min, x_max, y_min, y_max (m)
    scene_key: str = ""  # a URI back to the scene's sensor data; "" = none


def fill_header(h: PredictionHeader, meta: SceneMeta, dims: SceneDims, worker_id: int) -> Layout:
    """Writes every header field except ``sequence`` (the publisher sets it when sending).
    The returned layout includes the scene key's section; the caller writes the key there
    with ``write_scene_key``."""
    mv = meta.model_version.encode("utf-8")
    if not 1 <= len(mv) <= MODEL_VERSION_LEN or b"\0" in mv:
        raise ValueError(f"model version {meta.model_version!r} must be 1 to 32 bytes of UTF-8 without NUL")
    lay = Layout.of(dims, len(scene_key_bytes(meta.scene_key)))
    ctypes.memset(ctypes.addressof(h), 0, HEADER_SIZE)
    h.magic, h.schema_version = MAGIC, SCHEMA_VERSION
    h.flags = FLAG_DET_EMBEDDINGS if dims.det_embedding_dim > 0 else 0
    h.worker_id = worker_id
    h.anchor_classes, h.mixture_modes = dims.anchor_classes, dims.mixture_modes
    h.scene_id, h.log_id, h.timestamp_us = meta.scene_id, meta.log_id, meta.timestamp_us
    ctypes.memmove(h.model_version, mv, len(mv))
    h.extent_x_min, h.extent_x_max, h.extent_y_min, h.extent_y_max = meta.extent
    h.anchor_rows, h.anchor_cols = dims.anchor_rows, dims.anchor_cols
    h.num_detections = dims.num_detections
    h.det_embedding_dim, h.scene_embedding_dim = dims.det_embedding_dim, dims.scene_embedding_dim
    h.anchors_offset, h.anchors_len = lay.anchors.offset, lay.anchors.len
    h.detections_offset, h.detections_len = lay.detections.offset, lay.detections.len
    h.det_embeddings_offset, h.det_embeddings_len = lay.det_embeddings.offset, lay.det_embeddings.len
    h.scene_embedding_offset, h.scene_embedding_len = lay.scene_embedding.offset, lay.scene_embedding.len
    h.scene_key_offset, h.scene_key_len = lay.scene_key.offset, lay.scene_key.len
    h.payload_len = lay.payload_len
    return lay
