"""Wrap a PyTorch model as a Tessera inference worker.

    pip install ./python torch                       # the package, and PyTorch
    tessera aggregate --out dataset &                # the aggregator, on service "tessera"
    python python/examples/torch_worker.py --scenes 20 --scene-key-prefix s3://fleet/bev/

``TinyPnP`` stands in for your perception-and-prediction network: a small convolutional net
over a bird's-eye-view raster that outputs what Tessera needs of one scene — an anchor
probability map (C, R, W), post-NMS detections with K mixture weights and a predicted loss,
and a scene embedding. Its weights are random and its inputs are synthetic rasters: it shows
the wiring, not a trained model. Replace ``TinyPnP`` and ``bev_raster`` with your model and
your data; ``publish_scene`` stays as it is.

The anchor map is written by ``torch.sigmoid(..., out=...)`` straight into the loaned
shared-memory sample (``torch.from_numpy`` shares the numpy view's memory), so the largest
output is never copied on its way to the aggregator. Each scene carries its scene key — a
URI back to its sensor data — which Tessera copies into the scenes table, the batches and the
label requests so that annotators find the scene.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

import numpy as np
import torch

from tessera_worker import SceneDims, SceneMeta, ScenePublisher, TransportConfig, TransportError

CLASSES = 3  # vehicle, pedestrian, cyclist: the message's anchor classes
EXTENT = (-50.0, 50.0, -50.0, 50.0)  # x_min, x_max, y_min, y_max (m), ego frame
BOX_SIZE = torch.tensor([[4.5, 1.9], [0.8, 0.8], [1.8, 0.7]])  # length, width (m) per class


@dataclass
class Outputs:
    """One scene's outputs, as tensors."""

    anchor_logits: torch.Tensor  # (C, R, W)
    classes: torch.Tensor  # (N,) int
    scores: torch.Tensor  # (N,) in [0, 1]
    boxes: torch.Tensor  # (N, 5) x, y, length, width, heading
    predicted_loss: torch.Tensor  # (N,) >= 0
    mixture_weights: torch.Tensor  # (N, K), rows sum to 1
    embedding: torch.Tensor  # (D,)


class TinyPnP(torch.nn.Module):
    """A stand-in P&P network (random weights): anchor logits from a conv net, detections at
    the most confident anchors, K-mode weights (softmax), a LearnLoss-style loss head
    (softplus) and a pooled embedding."""

    def __init__(self, rows: int, cols: int, modes: int, detections: int, embedding: int, channels: int = 8):
        super().__init__()
        self.rows, self.cols, self.detections = rows, cols, detections
        self.backbone = torch.nn.Sequential(
            torch.nn.Conv2d(1, channels, 3, padding=1), torch.nn.ReLU(),
            torch.nn.Conv2d(channels, channels, 3, padding=1), torch.nn.ReLU(),
        )
        self.anchor_head = torch.nn.Conv2d(channels, CLASSES, 1)
        self.mode_head = torch.nn.Linear(channels, modes)
        self.loss_head = torch.nn.Linear(channels, 1)
        self.embed_head = torch.nn.Linear(channels, embedding)

    def forward(self, bev: torch.Tensor) -> Outputs:
        f = self.backbone(bev[None, None])[0]  # (channels, R, W)
        logits = self.anchor_head(f[None])[0]  # (C, R, W)
        best, cls = torch.sigmoid(logits).max(dim=0)  # (R, W)
        scores, flat = best.flatten().topk(self.detections)
        r, c = flat // self.cols, flat % self.cols
        x0, x1, y0, y1 = EXTENT
        x = x0 + (c.float() + 0.5) * (x1 - x0) / self.cols
        y = y0 + (r.float() + 0.5) * (y1 - y0) / self.rows
        classes = cls.flatten()[flat]
        size = BOX_SIZE[classes]
        heading = torch.zeros_like(x)
        feats = f[:, r, c].T  # (N, channels)
        return Outputs(
            anchor_logits=logits,
            classes=classes,
            scores=scores,
            boxes=torch.stack([x, y, size[:, 0], size[:, 1], heading], dim=1),
            predicted_loss=torch.nn.functional.softplus(self.loss_head(feats))[:, 0],
            mixture_weights=torch.softmax(self.mode_head(feats), dim=1),
            embedding=self.embed_head(f.mean(dim=(1, 2))),
        )


def bev_raster(rows: int, cols: int, seed: int) -> torch.Tensor:
    """A synthetic BEV occupancy raster (stand-in for a scene's sensor data)."""
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(rows, cols, generator=g) > 0.97).float()


def publish_scene(publisher: ScenePublisher, model: TinyPnP, bev: torch.Tensor, meta: SceneMeta, dims: SceneDims):
    """Runs the model on one scene and publishes its outputs; returns the ``SendReport``."""
    with torch.no_grad():
        out = model(bev)
    loaned = publisher.loan(meta, dims)  # zeroed shared memory, sized for the scene and its key
    torch.sigmoid(out.anchor_logits, out=torch.from_numpy(loaned.anchors))  # straight into shm
    loaned.set_detections(
        out.classes.numpy().astype(np.uint32),
        out.scores.numpy(),
        out.boxes.numpy(),
        out.predicted_loss.numpy(),
        out.mixture_weights.numpy(),
    )
    loaned.scene_embedding[:] = out.embedding.numpy()
    return loaned.finish().send()  # bounded wait; raises when the aggregator does not take it


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--service", default="tessera", help="pipeline name (as tessera aggregate --service)")
    ap.add_argument("--worker-id", type=int, default=200, help="unique among the pipeline's workers")
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--first", type=int, default=0, help="id of the first scene")
    ap.add_argument("--model-version", default="tinypnp-torch-v1")
    ap.add_argument("--anchor-rows", type=int, default=50)
    ap.add_argument("--anchor-cols", type=int, default=50)
    ap.add_argument("--detections", type=int, default=20)
    ap.add_argument("--modes", type=int, default=6)
    ap.add_argument("--scene-key-prefix", default="file:///data/bev/",
                    help="scene key of scene i: <prefix>scene-<i>.npy#frame=<i>")
    a = ap.parse_args()
    torch.manual_seed(a.worker_id)
    dims = SceneDims(CLASSES, a.anchor_rows, a.anchor_cols, a.modes, a.detections, 0, 16)
    model = TinyPnP(a.anchor_rows, a.anchor_cols, a.modes, a.detections, dims.scene_embedding_dim).eval()
    publisher = ScenePublisher(TransportConfig(service=a.service), worker_id=a.worker_id)
    for scene_id in range(a.first, a.first + a.scenes):
        meta = SceneMeta(
            scene_id=scene_id, log_id=scene_id // 25, timestamp_us=int(time.time() * 1e6),
            model_version=a.model_version, extent=EXTENT,
            scene_key=f"{a.scene_key_prefix}scene-{scene_id}.npy#frame={scene_id}",
        )
        try:
            report = publish_scene(publisher, model, bev_raster(a.anchor_rows, a.anchor_cols, scene_id), meta, dims)
        except TransportError as e:
            print(f"scene {scene_id}: {e}", file=sys.stderr)
            return 1
        print(f"scene {scene_id}: sequence {report.sequence}, key {meta.scene_key}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
