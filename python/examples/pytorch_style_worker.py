"""A model loop as a PyTorch worker would run it, with numpy stand-ins for the model.

    PYTHONPATH=python .venv/bin/python python/examples/pytorch_style_worker.py --service tessera --scenes 20

Like ``tessera worker``, it exits 0 only once the aggregator acknowledged every scene as
committed (``--no-acks`` turns that off), and after ``--ack-timeout`` seconds exits 1 naming
the scenes still unacknowledged. ``--worker`` is a deprecated alias of ``--worker-id``.

The "model" returns what a P&P network produces per scene: a sigmoid anchor map (C, R, W),
post-NMS detections with K mixture weights (softmax) and a predicted loss, and a scene
embedding. With torch, write into the loaned views instead of numpy temporaries, e.g.
``torch.sigmoid(logits, out=torch.from_numpy(loaned.anchors))``, and the outputs land in
shared memory without an extra copy.
"""

import argparse
import sys
import time

import numpy as np

import iceoryx2 as iox2
from tessera_worker import STANDARD, AckConfig, SceneMeta, ScenePublisher, TransportConfig, TransportError


class StandInModel:
    """Shapes and value ranges of a P&P model's outputs; not a model."""

    def __init__(self, seed: int, k: int):
        self.rng = np.random.default_rng(seed)
        self.k = k

    def __call__(self, n_det: int):
        logits = self.rng.standard_normal((3, STANDARD.anchor_rows, STANDARD.anchor_cols), dtype=np.float32)
        anchors = 1.0 / (1.0 + np.exp(-logits))
        mode_logits = self.rng.standard_normal((n_det, self.k), dtype=np.float32)
        weights = np.exp(mode_logits)
        weights /= weights.sum(axis=1, keepdims=True)
        boxes = np.column_stack([
            self.rng.uniform(-50, 50, n_det), self.rng.uniform(-40, 40, n_det),
            self.rng.uniform(3.5, 5.5, n_det), self.rng.uniform(1.6, 2.2, n_det),
            self.rng.uniform(-np.pi, np.pi, n_det),
        ]).astype(np.float32)
        return {
            "anchors": anchors,
            "classes": self.rng.integers(0, 3, n_det, dtype=np.uint32),
            "scores": self.rng.uniform(0.3, 1.0, n_det).astype(np.float32),
            "boxes": boxes,
            "predicted_loss": self.rng.exponential(1.0, n_det).astype(np.float32),
            "mixture_weights": weights.astype(np.float32),
            "embedding": self.rng.standard_normal(STANDARD.scene_embedding_dim, dtype=np.float32),
        }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--service", default="tessera")
    ap.add_argument("--worker-id", "--worker", dest="worker_id", type=int, default=100,
                    help="this worker's id (--worker is a deprecated alias)")
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--first", type=int, default=0, help="first scene index")
    ap.add_argument("--no-acks", action="store_true", help="do not wait for commit acknowledgements")
    ap.add_argument("--ack-timeout", type=float, default=120.0, help="seconds to wait for the last acknowledgements")
    ap.add_argument("--publish-timeout", type=float, default=30.0, help="seconds one delivery waits")
    ap.add_argument("--quiet", action="store_true", help="no line per scene")
    a = ap.parse_args()
    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)

    acks = AckConfig(enabled=not a.no_acks, timeout_ms=max(1, int(a.ack_timeout * 1000)))
    config = TransportConfig(service=a.service, acks=acks, publish_timeout_ms=max(1, int(a.publish_timeout * 1000)))
    publisher = ScenePublisher(config, worker_id=a.worker_id)
    model = StandInModel(seed=a.worker_id, k=STANDARD.mixture_modes)
    for i in range(a.first, a.first + a.scenes):
        out = model(STANDARD.num_detections)
        meta = SceneMeta(scene_id=(a.worker_id << 40) | i, log_id=1, timestamp_us=int(time.time() * 1e6),
                         model_version="pnp-standin-v1", extent=(-50.0, 50.0, -40.0, 40.0))
        loaned = publisher.loan(meta, STANDARD)            # zeroed shared memory, sized for the scene
        loaned.anchors[:] = out["anchors"]                 # (3, 200, 200) float32, straight into shm
        loaned.set_detections(out["classes"], out["scores"], out["boxes"],
                              out["predicted_loss"], out["mixture_weights"])
        loaned.scene_embedding[:] = out["embedding"]
        try:
            report = loaned.finish().send()                # bounded wait; raises on loss
        except TransportError as e:
            print(f"scene {i}: {e}", file=sys.stderr)
            return 1
        if not a.quiet:
            print(f"scene {i}: sequence {report.sequence}, waited {report.waited_s * 1e3:.2f} ms")
    if not a.no_acks:
        try:
            counts = publisher.wait_acked(a.ack_timeout)
        except TransportError as e:
            print(f"worker {a.worker_id}: {e}", file=sys.stderr)
            return 1
        print(f"worker {a.worker_id}: every scene acknowledged: {counts}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
