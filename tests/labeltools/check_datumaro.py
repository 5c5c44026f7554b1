"""CVAT/Datumaro check (tests/integration/labeltools.rs): Tessera's export loads with the
`datumaro` package and says what the batch asks; then the oracle's answers are written into
it as CVAT would (actor cuboids), exported by Datumaro's own exporter to OUT.

Usage: check_datumaro.py EXPORT_DIR BATCH.jsonl ANSWERS.parquet OUT_DIR
"""

import math
import sys

import datumaro as dm
from datumaro.components.annotation import AnnotationType, Cuboid3d

from common import HEIGHTS, class_index, class_name, action_attributes, answer_rows, batch_rows


def main():
    export_dir, batch_jsonl, answers, out = sys.argv[1:5]
    batch = batch_rows(batch_jsonl)
    ds = dm.Dataset.import_from(export_dir, "datumaro")
    labels = ds.categories()[AnnotationType.label]
    names = [l.name for l in labels.items]
    assert names == ["vehicle", "pedestrian", "cyclist", "ignore"], names
    ignore = names.index("ignore")
    assert len(ds) == len(batch), f"{len(ds)} items for {len(batch)} scenes"
    for item in ds:
        scene = item.attributes["scene_id"]
        rows = batch[scene]
        assert item.id == f"scene-{scene}"
        assert item.attributes["scene_key"] == (rows[0].get("scene_key") or ""), item.attributes
        assert item.attributes["batch_id"] == rows[0]["batch_id"]
        want = sorted((r["region_row"], r["region_col"]) for r in rows)
        got = sorted(tuple(int(v) for v in p.split(",")) for p in item.attributes["regions"].split(";"))
        assert got == want, (scene, got, want)
        # The ignore cuboids cover exactly the extent minus the requested regions: disjoint from
        # every requested region, and their areas add up.
        cell = (rows[0]["x_max"] - rows[0]["x_min"]) * (rows[0]["y_max"] - rows[0]["y_min"])
        ign = [a for a in item.annotations if a.type == AnnotationType.cuboid_3d and a.label == ignore]
        for a in ign:
            (cx, cy, _), (sx, sy, _) = a.position, a.scale
            for r in rows:
                overlap_x = min(cx + sx / 2, r["x_max"]) - max(cx - sx / 2, r["x_min"])
                overlap_y = min(cy + sy / 2, r["y_max"]) - max(cy - sy / 2, r["y_min"])
                assert overlap_x <= 1e-3 or overlap_y <= 1e-3, ("ignore over a requested region", scene, r)
        grid_cells = rows[0]["grid_rows"] * rows[0]["grid_cols"] if "grid_rows" in rows[0] else None
        area = sum(a.scale[0] * a.scale[1] for a in ign)
        if grid_cells is not None:
            expected = (grid_cells - len(rows)) * cell
            assert math.isclose(area, expected, rel_tol=1e-4), (scene, area, expected)
    # The annotators' answer: every actor once per scene as a cuboid, pre-annotations replaced.
    actors = {}
    for r in answer_rows(answers):
        actors.setdefault(r["scene_id"], {})[r["track_id"]] = r
    answered = dm.Dataset(media_type=ds.media_type())
    answered.define_categories(ds.categories())
    for item in ds:
        anns = [a for a in item.annotations if a.label == ignore]
        for track, r in sorted(actors.get(item.attributes["scene_id"], {}).items()):
            h = HEIGHTS[class_name(r["class"])]
            anns.append(
                Cuboid3d(
                    position=[r["x"], r["y"], h / 2],
                    rotation=[0.0, 0.0, r["heading"]],
                    scale=[r["length"], r["width"], h],
                    label=class_index(r["class"]),
                    id=len(anns),
                    attributes={"track": f"track-{track}", **action_attributes(r)},
                )
            )
        answered.put(item.wrap(annotations=anns))
    answered.export(out, "datumaro", save_media=False)
    print(f"datumaro: {len(ds)} items checked; answers written to {out}")


if __name__ == "__main__":
    main()
