"""Read the partial-supervision manifest into numpy masks for a trainer.

The manifest (``manifest.parquet``, written by ``tessera-labels``; spec
``schemas/tables/manifest.json``) has one row per labeled scene:

* ``region_mask``: ``H*W`` uint8 values, row-major (index ``row * W + col``; rows along
  ``y`` from ``y_min``, columns along ``x`` from ``x_min``), 1 = the region is labeled.
* ``anchor_row_cell`` (R values) / ``anchor_col_cell`` (C values): the grid row / column
  holding each anchor row's / column's centre, decided once by the Rust core, so that
  ``anchor_mask[r, c] = region_mask[anchor_row_cell[r], anchor_col_cell[c]]``.
* ``track_ids``: the actors returned for the scene (their labels are in the ledger's
  ``_labels/batch-<batch_id>.parquet`` files listed in ``batch_ids``).
* ``scene_key`` (version 2; null or absent when unknown): where the scene's sensor data is —
  the URI its inference worker sent.

Using the masks (paper eq. 6: losses only inside labeled regions, reduced by **sum**)::

    masks = read_manifest("manifest.parquet")[scene_id]
    anchor_mask = torch.from_numpy(masks.anchor_mask)          # (R, C) bool
    # Detection (classification) loss per anchor, positives AND background:
    det_loss = (bce(logits, targets) * anchor_mask).sum()       # background outside
    # labeled regions is *unknown*, not negative: masking it out keeps unlabeled actors
    # from being taught as background.
    # Regression / prediction losses: only for anchors matched to labels of
    # masks.track_ids, and only where anchor_mask is True; again summed.
    # Sum, don't average: a scene with few labeled regions contributes proportionally
    # less, as in the paper; normalise by a constant (e.g. the batch size) if needed.

Only numpy is needed to expand masks (:func:`masks_from_row`, :func:`expand_anchor_mask`);
:func:`read_manifest` imports pyarrow to read the Parquet file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np


@dataclass(frozen=True)
class SceneMasks:
    """The masks of one labeled scene."""

    scene_id: int
    region_mask: np.ndarray  # (H, W) bool
    anchor_mask: np.ndarray  # (R, C) bool
    track_ids: np.ndarray  # uint64, ascending
    batch_ids: list[str]
    last_iteration: int
    scene_key: str | None = None  # where the scene's sensor data is (manifest version 2)


def expand_anchor_mask(region_mask: np.ndarray, anchor_row_cell: np.ndarray, anchor_col_cell: np.ndarray) -> np.ndarray:
    """(R, C) bool: whether each anchor's centre lies in a labeled region."""
    rows = np.asarray(anchor_row_cell, dtype=np.intp)
    cols = np.asarray(anchor_col_cell, dtype=np.intp)
    return np.ascontiguousarray(region_mask[rows[:, None], cols[None, :]])


def masks_from_row(row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``(region_mask (H, W) bool, anchor_mask (R, C) bool)`` of one manifest row (a dict
    of the row's columns, e.g. from ``pyarrow.Table.to_pylist()``). Validates lengths."""
    h, w = int(row["grid_rows"]), int(row["grid_cols"])
    flat = np.asarray(row["region_mask"], dtype=np.uint8)
    if flat.shape != (h * w,):
        raise ValueError(f"scene {row['scene_id']}: region_mask has {flat.size} values, expected {h}x{w}")
    if not np.isin(flat, (0, 1)).all():
        raise ValueError(f"scene {row['scene_id']}: region_mask values must be 0 or 1")
    region_mask = flat.reshape(h, w).astype(bool)
    ar, ac = np.asarray(row["anchor_row_cell"]), np.asarray(row["anchor_col_cell"])
    if ar.shape != (int(row["anchor_rows"]),) or ac.shape != (int(row["anchor_cols"]),):
        raise ValueError(f"scene {row['scene_id']}: anchor cell lists do not match anchor_rows/anchor_cols")
    if (ar.size and ar.max() >= h) or (ac.size and ac.max() >= w):
        raise ValueError(f"scene {row['scene_id']}: anchor cell outside the {h}x{w} grid")
    return region_mask, expand_anchor_mask(region_mask, ar, ac)


def read_manifest(path: str) -> dict[int, SceneMasks]:
    """Every scene of a manifest file, by scene id."""
    import pyarrow.parquet as pq

    out: dict[int, SceneMasks] = {}
    for row in pq.read_table(path).to_pylist():
        region_mask, anchor_mask = masks_from_row(row)
        out[int(row["scene_id"])] = SceneMasks(
            scene_id=int(row["scene_id"]),
            region_mask=region_mask,
            anchor_mask=anchor_mask,
            track_ids=np.asarray(row["track_ids"], dtype=np.uint64),
            batch_ids=list(row["batch_ids"]),
            last_iteration=int(row["last_iteration"]),
            scene_key=row.get("scene_key"),  # absent in version-1 manifests
        )
    return out
