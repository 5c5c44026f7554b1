"""Deterministic synthetic scenes, bit-identical to ``tessera_transport::synthetic`` (Rust).

Every value is an integer hash of (seed, scene id, stream, index) turned into float32 with
exact steps, so the Rust receiver can check each field of a scene a Python worker sent.

``python -m tessera_worker.synthetic --config-json '{"service": "x"}' --worker-id 2 --seed 7
--first 0 --count 10 --preset small`` publishes such scenes (used by the Rust tests) and
prints ``SUMMARY sent=<n> waited_ms=<t> max_wait_ms=<m> resends=<r>``.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from .layout import STANDARD, SceneDims, SceneMeta

M64 = (1 << 64) - 1
MODEL_VERSION = "synthetic-v1"
EXTENT = (-64.0, 64.0, -48.0, 48.0)


def mix(x: int) -> int:
    """SplitMix64's finaliser on a Python int."""
    z = (x + 0x9E3779B97F4A7C15) & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


def mix_np(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser on a uint64 array (numpy wraps on overflow)."""
    z = x.astype(np.uint64) + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def u24(h: np.ndarray) -> np.ndarray:
    return (h >> np.uint64(40)).astype(np.float32) / np.float32(16777216.0)


def u16(h: np.ndarray) -> np.ndarray:
    return (h >> np.uint64(48)).astype(np.float32) / np.float32(65536.0)


def scene_id(worker: int, index: int) -> int:
    return (worker << 40) | (index & ((1 << 40) - 1))


def dims(preset: str, index: int) -> SceneDims:
    base = {"small": SceneDims(3, 32, 48, 6, 24, 8, 16), "standard": STANDARD}[preset]
    return SceneDims(
        base.anchor_classes, base.anchor_rows, base.anchor_cols, base.mixture_modes,
        base.num_detections - index % 4, base.det_embedding_dim, base.scene_embedding_dim,
    )


def meta(seed: int, worker: int, index: int) -> SceneMeta:
    return SceneMeta(
        scene_id=scene_id(worker, index),
        log_id=mix(seed) % 1000,
        timestamp_us=1_700_000_000_000_000 + index * 100_000,
        model_version=MODEL_VERSION,
        extent=EXTENT,
    )


def _hashes(base: int, stream: int, idx: np.ndarray) -> np.ndarray:
    return mix_np(np.uint64(base ^ (stream << 56)) ^ idx.astype(np.uint64))


def fill(loaned, seed: int, sid: int) -> None:
    """Writes every section of a ``LoanedScene`` (K <= 8) as the Rust ``synthetic::fill``."""
    base = mix(mix(seed) ^ sid)
    d = loaned.dims
    loaned.anchors.reshape(-1)[:] = u24(_hashes(base, 1, np.arange(d.anchor_count)))
    n, k = d.num_detections, d.mixture_modes
    idx = np.arange(n, dtype=np.uint64)[:, None] * np.uint64(16) + np.arange(16, dtype=np.uint64)[None, :]
    h = _hashes(base, 2, idx)
    boxes = np.stack(
        [
            (u16(h[:, 2]) - np.float32(0.5)) * np.float32(64.0),
            (u16(h[:, 3]) - np.float32(0.5)) * np.float32(64.0),
            np.float32(1.0) + u16(h[:, 4]) * np.float32(4.0),
            np.float32(0.5) + u16(h[:, 5]) * np.float32(2.0),
            (u16(h[:, 6]) - np.float32(0.5)) * np.float32(6.0),
        ],
        axis=1,
    )
    counts = np.empty((n, k), dtype=np.uint64)
    counts[:, : k - 1] = np.uint64(1) + h[:, 8 : 8 + k - 1] % np.uint64(32)
    counts[:, k - 1] = np.uint64(256) - counts[:, : k - 1].sum(axis=1, dtype=np.uint64)
    loaned.set_detections(
        classes=(h[:, 0] % np.uint64(d.anchor_classes)).astype(np.uint32),
        scores=u24(h[:, 1]),
        boxes=boxes,
        predicted_loss=u16(h[:, 7]) * np.float32(8.0),
        mixture_weights=counts.astype(np.float32) / np.float32(256.0),
    )
    for stream, arr in ((3, loaned.det_embeddings), (4, loaned.scene_embedding)):
        arr.reshape(-1)[:] = u24(_hashes(base, stream, np.arange(arr.size))) * np.float32(2.0) - np.float32(1.0)


def _main(argv=None) -> int:
    from .config import TransportConfig
    from .publisher import ScenePublisher, TransportError

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config-json", default="{}")
    ap.add_argument("--worker-id", "--worker", dest="worker", type=int, required=True,
                    help="this worker's id (--worker is a deprecated alias)")
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--preset", choices=("small", "standard"), default="small")
    ap.add_argument("--pace-ms", type=float, default=0.0)
    a = ap.parse_args(argv)
    import iceoryx2 as iox2

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    pub = ScenePublisher(TransportConfig.from_json(a.config_json), a.worker)
    sent, waited, max_wait, resends = 0, 0.0, 0.0, 0
    try:
        for index in range(a.first, a.first + a.count):
            loaned = pub.loan(meta(a.seed, a.worker, index), dims(a.preset, index))
            fill(loaned, a.seed, scene_id(a.worker, index))
            report = loaned.finish().send()
            sent += 1
            waited += report.waited_s
            max_wait = max(max_wait, report.waited_s)
            resends += report.attempts - 1
            if a.pace_ms:
                time.sleep(a.pace_ms / 1000.0)
    except TransportError as e:
        print(f"tessera_worker.synthetic: {e}", file=sys.stderr)
        return 1
    print(f"SUMMARY sent={sent} waited_ms={waited * 1e3:.1f} max_wait_ms={max_wait * 1e3:.1f} resends={resends}")
    return 0


if __name__ == "__main__":
    sys.exit(_main())
