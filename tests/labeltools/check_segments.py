"""Segments.ai check (tests/integration/labeltools.rs): every exported sample and its
pre-label are the `segments-ai` SDK's own pydantic types (nothing we wrote dropped by them),
one per requested region with the region as its `bounds`; then a release with the oracle's
answers (per region sample, label status LABELED) is written to OUT.

Usage: check_segments.py SAMPLES.json BATCH.jsonl ANSWERS.parquet OUT.json
"""

import json
import math
import sys
from pathlib import Path

from segments.typing import PointcloudCuboidLabelAttributes, PointcloudSampleAttributes

from common import HEIGHTS, class_index, class_name, action_attributes, answer_rows, batch_rows


def same(ours, model):
    """Every field we wrote survives the SDK's model (it ignores unknown ones)."""
    dumped = model.model_dump(mode="json", exclude_none=True)
    for k, v in ours.items():
        assert k in dumped, f"field {k!r} is not in the SDK's {type(model).__name__}"
        if isinstance(v, dict):
            for kk in v:
                assert kk in dumped[k], f"field {k}.{kk} is not in the SDK's {type(model).__name__}"


def main():
    samples_path, batch_jsonl, answers, out = sys.argv[1:5]
    doc = json.loads(Path(samples_path).read_text())
    batch = batch_rows(batch_jsonl)
    want = {(s, r["region_row"], r["region_col"]): r for s, rows in batch.items() for r in rows}
    assert len(doc["samples"]) == len(want), (len(doc["samples"]), len(want))
    for s in doc["samples"]:
        attrs = PointcloudSampleAttributes.model_validate(s["attributes"])
        same(s["attributes"], attrs)
        label = PointcloudCuboidLabelAttributes.model_validate(s["label"])
        same({k: v for k, v in s["label"].items() if k != "annotations"}, label)
        m = s["metadata"]
        r = want.pop((m["scene_id"], m["region_row"], m["region_col"]))
        b = attrs.bounds
        for ours, theirs in [(b.min_x, r["x_min"]), (b.max_x, r["x_max"]), (b.min_y, r["y_min"]), (b.max_y, r["y_max"])]:
            assert math.isclose(ours, theirs, abs_tol=1e-3), (m, b, r)
        assert attrs.pcd.url == (r.get("scene_key") or ""), (attrs.pcd, r)
    assert not want, f"regions without a sample: {sorted(want)}"
    # The annotators' release: each region sample labels the actors the oracle returned through it.
    through = {}
    for r in answer_rows(answers):
        through.setdefault((r["scene_id"], r["region_row"], r["region_col"]), []).append(r)
    release = []
    for s in doc["samples"]:
        m = s["metadata"]
        anns = []
        for i, r in enumerate(through.get((m["scene_id"], m["region_row"], m["region_col"]), [])):
            h = HEIGHTS[class_name(r["class"])]
            anns.append(
                {
                    "id": i + 1,
                    "category_id": class_index(r["class"]) + 1,
                    "type": "cuboid",
                    "position": {"x": r["x"], "y": r["y"], "z": h / 2},
                    "dimensions": {"x": r["length"], "y": r["width"], "z": h},
                    "yaw": r["heading"],
                    "attributes": {"track": f"track-{r['track_id']}", **action_attributes(r)},
                }
            )
        label = {"format_version": "0.2", "annotations": anns}
        PointcloudCuboidLabelAttributes.model_validate(label)
        release.append(
            {
                "name": s["name"],
                "attributes": s["attributes"],
                "metadata": m,
                "labels": {"ground-truth": {"label_status": "LABELED", "attributes": label}},
            }
        )
    cats = [{"id": c["id"], "name": c["name"]} for c in doc["categories"]]
    Path(out).write_text(json.dumps({"dataset": {"task_attributes": {"categories": cats}, "samples": release}}))
    print(f"segments: {len(doc['samples'])} samples checked; release written to {out}")


if __name__ == "__main__":
    main()
