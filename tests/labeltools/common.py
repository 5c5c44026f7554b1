"""Shared by the labeling-tool checks: the batch's requested regions and the oracle's answers."""

import json
from pathlib import Path

import pyarrow.parquet as pq

# The default class vocabulary ([classes] names), the tests' datasets': the exports list the
# classes in this order (Datumaro label index, Segments category id - 1).
CLASSES = ["vehicle", "pedestrian", "cyclist"]
ACTION_NAMES = {0: "stationary", 1: "straight", 2: "left", 3: "right", 4: "u_turn"}
HEIGHTS = {"vehicle": 1.6, "pedestrian": 1.8, "cyclist": 1.7}


def batch_rows(jsonl):
    """The batch's rows (`tessera select`'s JSONL form) by scene: {scene: [row, …]}."""
    out = {}
    for line in Path(jsonl).read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            out.setdefault(r["scene_id"], []).append(r)
    return out


def answer_rows(parquet):
    """The oracle's rows: one per (actor, requested region it touches)."""
    return pq.read_table(parquet).to_pylist()


def class_name(value):
    """A labels row's class: a name (labels version 2), or a version-1 code."""
    return value if isinstance(value, str) else CLASSES[value]


def class_index(value):
    """A labels row's class as its position in the vocabulary."""
    return CLASSES.index(class_name(value))


def action_attributes(row):
    """The `action` attribute of an actor, when the oracle gave one."""
    return {} if row.get("action") is None else {"action": ACTION_NAMES[row["action"]]}
