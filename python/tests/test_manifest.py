"""The manifest reader against masks computed independently from region bounds and anchor
centres. With TESSERA_MANIFEST set (the Rust test does), also checks a Rust-written file."""

import json
import os
import pathlib
import sys
import tempfile
import unittest
from fractions import Fraction

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "python"))

import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from tessera_manifest import read_manifest  # noqa: E402

SPEC = json.loads((ROOT / "schemas" / "tables" / "manifest.json").read_text())


def independent_masks(row):
    """Region mask from the flat list; anchor mask by testing each anchor centre against the
    bounds of every labeled region (no use of anchor_row_cell / anchor_col_cell), exactly:
    the centre of anchor a of A lies at the fraction (2a + 1) / (2A) of the extent, the
    borders of region g of G at g / G and (g + 1) / G, and a centre on a border belongs to
    the higher region (the rule of tessera_core::geometry::anchor_cell)."""
    h, w = row["grid_rows"], row["grid_cols"]
    region = np.array(row["region_mask"], dtype=bool).reshape(h, w)
    ra, ca = row["anchor_rows"], row["anchor_cols"]

    def inside(a, anchors, g, cells):
        centre = Fraction(2 * a + 1, 2 * anchors)
        return Fraction(g, cells) <= centre < Fraction(g + 1, cells)

    anchor = np.zeros((ra, ca), dtype=bool)
    for gr, gc in zip(*np.nonzero(region)):
        in_x = np.array([inside(c, ca, gc, w) for c in range(ca)])
        in_y = np.array([inside(r, ra, gr, h) for r in range(ra)])
        anchor |= in_y[:, None] & in_x[None, :]
    return region, anchor


def arrow_schema():
    types = {"uint8": pa.uint8(), "uint16": pa.uint16(), "uint32": pa.uint32(), "uint64": pa.uint64(),
             "float32": pa.float32(), "utf8": pa.string()}

    def ty(t):
        if t.startswith("list<"):
            return pa.list_(pa.field("item", ty(t[5:-1]), nullable=False))
        return types[t]

    return pa.schema([pa.field(f["name"], ty(f["type"]), nullable=f["nullable"]) for f in SPEC["fields"]])


class Reader(unittest.TestCase):
    def check(self, path):
        table = pq.read_table(path)
        self.assertEqual(table.schema.names, [f["name"] for f in SPEC["fields"]])
        masks = read_manifest(path)
        self.assertEqual(len(masks), table.num_rows)
        for row in table.to_pylist():
            m = masks[row["scene_id"]]
            region, anchor = independent_masks(row)
            self.assertEqual(m.region_mask.dtype, np.bool_)
            self.assertEqual(m.anchor_mask.shape, (row["anchor_rows"], row["anchor_cols"]))
            np.testing.assert_array_equal(m.region_mask, region)
            np.testing.assert_array_equal(m.anchor_mask, anchor)
            self.assertEqual(int(m.region_mask.sum()), row["labeled_regions"])
            self.assertTrue(m.anchor_mask.any())
        return masks

    def test_python_written_manifest(self):
        h, w, ra, ca = 4, 5, 8, 15
        mask = np.zeros(h * w, dtype=np.uint8)
        mask[[0, 7, 19]] = 1
        row = {
            "scene_id": 42, "last_iteration": 3, "grid_rows": h, "grid_cols": w,
            "extent_x_min": -10.0, "extent_x_max": 30.0, "extent_y_min": 0.0, "extent_y_max": 20.0,
            "region_mask": mask.tolist(), "labeled_regions": 3, "anchor_rows": ra, "anchor_cols": ca,
            "anchor_row_cell": [((2 * r + 1) * h) // (2 * ra) for r in range(ra)],
            "anchor_col_cell": [((2 * c + 1) * w) // (2 * ca) for c in range(ca)],
            "track_ids": [5, 9], "batch_ids": ["b1"],
        }
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "manifest.parquet")
            pq.write_table(pa.Table.from_pylist([row], schema=arrow_schema()), path)
            masks = self.check(path)
        self.assertEqual(masks[42].track_ids.tolist(), [5, 9])
        self.assertEqual(masks[42].batch_ids, ["b1"])

    @unittest.skipUnless(os.environ.get("TESSERA_MANIFEST"), "TESSERA_MANIFEST not set")
    def test_rust_written_manifest(self):
        path = os.environ["TESSERA_MANIFEST"]
        masks = self.check(path)
        self.assertGreater(len(masks), 0)
        # Readable as is by the other engines the docs name, when installed.
        try:
            import duckdb
        except ImportError:
            duckdb = None
        if duckdb is not None:
            got = duckdb.sql(f"SELECT sum(list_sum(region_mask)) FROM read_parquet('{path}')").fetchall()[0][0]
            self.assertEqual(got, sum(int(m.region_mask.sum()) for m in masks.values()))
        try:
            import polars
        except ImportError:
            polars = None
        if polars is not None:
            self.assertEqual(polars.read_parquet(path).height, len(masks))


if __name__ == "__main__":
    unittest.main()
