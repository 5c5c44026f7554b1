"""Python peer of `tessera aggregate`: receive scenes over a Unix socket, score every region with
numpy, commit the scenes / regions / detections tables as zstd Parquet with pyarrow.

What a competent Python user would write for the same job, and what it computes is what Tessera
computes (crates/score, crates/core/src/geometry, crates/aggregate):

* Messages (`schemas/prediction-message.json`) arrive framed by `worker.py` (u64 length, 192-byte
  header, payload) and are received with `recv_into(..., MSG_WAITALL)` into one reused, 64-byte
  aligned numpy buffer; the header is read through a structured dtype built from the JSON schema,
  the sections are numpy views of the buffer (no copy).
* Checks, vectorised: magic, version, flags, reserved fields, model version, extent, dimensions,
  section lengths and bounds; every anchor probability in [0, 1] (min/max per class, NaN fails);
  every detection's id, class, score, box, predicted loss and mixture weights (in [0, 1], sum 1
  within 1e-3); embeddings finite. A scene that fails is refused and counted, as Tessera does.
* Detection entropy: binary entropy of every anchor in float32 (`np.log` into preallocated
  buffers, `0 log 0 = 0` exactly), summed over the anchors whose centre is in each cell of the
  grid (the anchor -> cell maps are computed once per geometry with the same half-open border rule
  as `Grid::anchor_cells`; reshape-sum when the anchors split evenly, `np.add.reduceat` otherwise),
  per class and over all classes.
* Detections: H_P = -sum pi log pi per detection (float32); the cells each rotated box touches by
  the exact any-part test of `Grid::cells_touched` (clipped bounding box -> candidate cells, the
  single-cell shortcut, then the separating-axis test on the box's two axes with the 1e-6 m touch
  epsilon, all in float64), vectorised over every (detection, candidate cell) pair of the scene;
  the centre cell by `Grid::cell_of`; per-region sums with `np.bincount`; estimated cost through
  the cost model (paper: 1 per actor; `--cost-model` takes Tessera's JSON).
* Scene totals (each detection once), then the rows of the three tables
  (`schemas/tables/{scenes,regions,detections}.json`: same columns, types, nullability, field and
  schema metadata, built from those JSON files), accumulated per hive partition
  `model=<escaped version>/date=<UTC date>` and committed every `--roll-scenes` scenes (and at
  the end): each file written under a hidden `.inprogress-*.tmp` name, fsync'ed, renamed into
  place, directory fsync'ed. Encoding as Tessera's: zstd level 1, dictionaries only for string
  columns, 256 Ki-row row groups.

Using the two cores (`--mode`):

* `fork` (default): a pre-forked process per worker connection, the classic forking server (each
  child `accept`s one connection, then receives, scores and commits its scenes on its own core;
  file names carry the child's index). No message crosses a process boundary twice, so this is
  the fastest layout measured (see README.md). It needs one connection per core to use them all.
* `pool`: the parent receives from every connection (`selectors`) and hands each message to a
  `multiprocessing.Pool` of `--processes` scorers (`apply_async`, at most 2 per scorer in flight);
  scored rows come back pickled and the parent commits them. Each message is pickled once more
  through a pipe.

Not done (Tessera does): a commit log and exactly-once across restarts (a scene id repeated in a
run is dropped per process in `fork` mode, across the run in `pool` mode), sequence-gap
detection, the 30 s age roll is checked only when a message arrives.

Usage: aggregator.py --socket PATH --out DIR [--workers 2] [--expect N] [--mode fork|pool]
                     [--processes 2] [--grid 20x20] [--roll-scenes 1024] [--roll-secs 30]
                     [--cost-model FILE]
Prints `aggregator: listening on PATH` once connections can be made, and at the end
`aggregator: stopped; N scenes committed in DIR (...)`. Exits 1 when --expect is not met or a
child failed.
"""

import argparse
import json
import multiprocessing as mp
import os
import queue
import selectors
import socket
import struct
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[3]
SCHEMAS = REPO / "schemas"
MSG_HEADER = 192
MAGIC = 0x41525354
SCHEMA_VERSIONS = (1, 2)  # version 2 adds the scene key
MAX_SCENE_KEY_LEN = 4096  # bytes of UTF-8 (schemas/prediction-message.json)
FLAG_DET_EMBEDDINGS = 1
CLASSES = 3
# The simulator's class vocabulary, in code order: the tables store class names (version 2).
CLASS_NAMES = ("vehicle", "pedestrian", "cyclist")
DET_FIXED_WORDS = 9  # 36-byte fixed part of a detection record, in 4-byte words
MIXTURE_SUM_TOLERANCE = 1e-3
TOUCH_EPSILON = 1e-6
CORNER_A = np.array([1.0, -1.0, -1.0, 1.0])[:, None]  # corner signs of the half length
CORNER_B = np.array([1.0, 1.0, -1.0, -1.0])[:, None]  # ... and of the half width
ROW_GROUP_ROWS = 256 * 1024
ZSTD_LEVEL = 1
IN_PROGRESS_PREFIX = ".inprogress-"
U64 = struct.Struct("<Q")


# --------------------------------------------------------------------------- schemas

_NP_TYPES = {
    "uint8": "u1", "uint16": "<u2", "uint32": "<u4", "uint64": "<u8",
    "int64": "<i8", "float32": "<f4", "float64": "<f8",
}


def header_dtype():
    """The 192-byte message header as a numpy structured dtype, from the JSON schema."""
    spec = json.loads((SCHEMAS / "prediction-message.json").read_text())["header"]
    names, formats, offsets = [], [], []
    for f in spec["fields"]:
        t = f["type"]
        if t.startswith("uint8["):
            fmt = f"V{int(t[6:-1])}"
        else:
            fmt = _NP_TYPES[t]
        names.append(f["name"])
        formats.append(fmt)
        offsets.append(f["offset"])
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": spec["size"]})


HEADER = header_dtype()

_PA_TYPES = {
    "uint8": pa.uint8(), "uint16": pa.uint16(), "uint32": pa.uint32(), "uint64": pa.uint64(),
    "int64": pa.int64(), "float32": pa.float32(), "float64": pa.float64(), "utf8": pa.string(),
    "timestamp[us,UTC]": pa.timestamp("us", tz="UTC"),
}


def _pa_type(t):
    if t.startswith("list<") and t.endswith(">"):
        return pa.list_(pa.field("item", _pa_type(t[5:-1]), nullable=False))
    return _PA_TYPES[t]


def table_schema(name):
    """The Arrow schema of a score table, from `schemas/tables/<name>.json`, with the field and
    schema metadata Tessera attaches (description, unit, enum; table name, version)."""
    spec = json.loads((SCHEMAS / "tables" / f"{name}.json").read_text())
    fields = []
    for f in spec["fields"]:
        meta = {"description": f["description"]}
        if f.get("unit") is not None:
            meta["unit"] = f["unit"]
        if f.get("enum"):
            meta["enum"] = ",".join(f["enum"])
        fields.append(pa.field(f["name"], _pa_type(f["type"]), nullable=f["nullable"], metadata=meta))
    return pa.schema(fields, metadata={"tessera.schema_version": str(spec["version"]), "tessera.table": name})


# --------------------------------------------------------------------------- scoring


class Refused(Exception):
    """A message that fails a check: refused and counted, like Tessera's decode/score errors."""


class Geometry:
    """What depends only on the extent, grid and anchor dims (cached like Tessera's AnchorMap)."""

    def __init__(self, extent, rows, cols, anchor_rows, anchor_cols):
        self.x_min, self.x_max, self.y_min, self.y_max = extent
        self.rows, self.cols = rows, cols
        self.width, self.height = self.x_max - self.x_min, self.y_max - self.y_min
        # Cell borders exactly as Grid::col_border / row_border (index == n gives the far edge).
        self.cb = np.append(self.x_min + np.arange(cols, dtype=np.float64) * (self.width / cols), self.x_max)
        self.rb = np.append(self.y_min + np.arange(rows, dtype=np.float64) * (self.height / rows), self.y_max)
        # For slot_of's correction step: the lower border of slot i (-inf for slot 0) and the
        # lower border of slot i + 1 (+inf for the last slot).
        inf = np.array([np.inf])
        self.x_lower, self.x_upper = np.concatenate([-inf, self.cb[1:-1]]), np.concatenate([self.cb[1:-1], inf])
        self.y_lower, self.y_upper = np.concatenate([-inf, self.rb[1:-1]]), np.concatenate([self.rb[1:-1], inf])
        # Anchor centre -> cell by Tessera's exact integer rule (tessera_core::geometry::anchor_cell):
        # floor((2a + 1) * cells / (2 * anchors)); a centre on a border goes to the higher cell.
        row_cells = ((2 * np.arange(anchor_rows) + 1) * rows) // (2 * anchor_rows)
        col_cells = ((2 * np.arange(anchor_cols) + 1) * cols) // (2 * anchor_cols)
        self.ar, self.ac = anchor_rows, anchor_cols
        self.even = (
            anchor_rows % rows == 0
            and anchor_cols % cols == 0
            and np.array_equal(row_cells, np.arange(anchor_rows) // (anchor_rows // rows))
            and np.array_equal(col_cells, np.arange(anchor_cols) // (anchor_cols // cols))
        )
        # General case: runs of consecutive anchor rows / columns sharing a cell.
        self.row_starts = np.flatnonzero(np.diff(row_cells, prepend=-1))
        self.col_starts = np.flatnonzero(np.diff(col_cells, prepend=-1))
        self.row_run_cells = row_cells[self.row_starts]
        self.col_run_cells = col_cells[self.col_starts]

    @staticmethod
    def _slot(v, lo, length, n, lower, upper):
        """`slot_of`: the half-open slot of v (inside [lo, lo + length]), made consistent with the
        borders. The arithmetic estimate is off by at most one slot, so one step down and one up
        (Rust's correction loops) suffice."""
        i = np.floor(((v - lo) / length) * n).astype(np.int64)
        np.minimum(np.maximum(i, 0, out=i), n - 1, out=i)
        i -= v < lower[i]
        i += v >= upper[i]
        return i

    def col_of(self, x):
        return self._slot(x, self.x_min, self.width, self.cols, self.x_lower, self.x_upper)

    def row_of(self, y):
        return self._slot(y, self.y_min, self.height, self.rows, self.y_lower, self.y_upper)

    def region_sums(self, h):
        """Sums of a [anchor_rows, anchor_cols] map per cell -> [rows, cols]."""
        if self.even:
            s = h.reshape(self.rows, self.ar // self.rows, self.ac).sum(axis=1)
            return s.reshape(self.rows, self.cols, self.ac // self.cols).sum(axis=2)
        s = np.add.reduceat(np.add.reduceat(h, self.row_starts, axis=0), self.col_starts, axis=1)
        out = np.zeros((self.rows, self.cols), np.float32)
        out[np.ix_(self.row_run_cells, self.col_run_cells)] = s
        return out


class Scored:
    """One scored scene: its scene row, region columns and detection columns (all copies)."""

    __slots__ = (
        "scene_id", "model", "scene_key", "log_id", "timestamp_us", "worker_id", "sequence", "extent",
        "anchor_rows", "anchor_cols", "num_detections", "totals", "embedding",
        "by_class", "det_entropy", "pred_entropy", "est_actors", "est_cost", "predicted_loss",
        "det_ids", "det_class", "det_f32", "det_h", "det_loss", "centre", "centre_ok", "cells", "cell_counts",
    )


class Scorer:
    """Scores messages held in a numpy byte buffer, reusing its buffers between scenes."""

    def __init__(self, rows=20, cols=20, class_costs=(1.0, 1.0, 1.0)):
        self.rows, self.cols = rows, cols
        self.class_costs = np.asarray(class_costs, np.float64)
        self.geo_key, self.geo = None, None
        self.shape, self.bufs = None, None

    def _geometry(self, extent, ar, ac):
        key = (extent, ar, ac)
        if key != self.geo_key:
            self.geo_key, self.geo = key, Geometry(extent, self.rows, self.cols, ar, ac)
        return self.geo

    def _entropy_buffers(self, shape):
        if shape != self.shape:
            self.shape = shape
            self.bufs = tuple(np.empty(shape, np.float32) for _ in range(3))
        return self.bufs

    def score(self, buf, length):
        """Scores the message in buf[:length] (header + payload)."""
        if length < MSG_HEADER:
            raise Refused(f"message of {length} bytes is shorter than its header")
        h = buf[:MSG_HEADER].view(HEADER)[0]
        payload = buf[MSG_HEADER:length]
        scene_id = int(h["scene_id"])

        def refuse(why):
            return Refused(f"scene {scene_id} from worker {int(h['worker_id'])} (sequence {int(h['sequence'])}): {why}")

        if int(h["magic"]) != MAGIC:
            raise refuse(f"bad magic 0x{int(h['magic']):08x}")
        if int(h["schema_version"]) not in SCHEMA_VERSIONS:
            raise refuse(f"unsupported schema version {int(h['schema_version'])}")
        flags = int(h["flags"])
        if flags & ~FLAG_DET_EMBEDDINGS:
            raise refuse("undefined flags")
        key_len = int(h["scene_key_len"])
        if int(h["schema_version"]) == 1 and (key_len or int(h["scene_key_offset"])):
            raise refuse("a version-1 header with a scene key")
        if key_len > MAX_SCENE_KEY_LEN:
            raise refuse(f"scene key of {key_len} bytes (at most {MAX_SCENE_KEY_LEN})")
        raw = bytes(h["model_version"])
        model_b = raw.rstrip(b"\0")
        if not model_b or b"\0" in model_b:
            raise refuse("model version is not 1 to 32 bytes of NUL-padded UTF-8")
        try:
            model = model_b.decode("utf-8")
        except UnicodeDecodeError:
            raise refuse("model version is not UTF-8") from None
        ext32 = (h["extent_x_min"], h["extent_x_max"], h["extent_y_min"], h["extent_y_max"])
        extent = tuple(float(v) for v in ext32)
        if not all(np.isfinite(extent)) or extent[1] <= extent[0] or extent[3] <= extent[2]:
            raise refuse(f"invalid extent {extent}")
        C, R, W = int(h["anchor_classes"]), int(h["anchor_rows"]), int(h["anchor_cols"])
        K, n = int(h["mixture_modes"]), int(h["num_detections"])
        d_det, d_scene = int(h["det_embedding_dim"]), int(h["scene_embedding_dim"])
        if C != CLASSES or R == 0 or W == 0 or K == 0 or (d_det > 0) != bool(flags & FLAG_DET_EMBEDDINGS):
            raise refuse("invalid dimensions")
        plen = int(h["payload_len"])
        if plen > len(payload):
            raise refuse(f"payload_len {plen} exceeds the {len(payload)} bytes received")
        sections = (
            ("anchors", 4 * C * R * W),
            ("detections", n * (4 * DET_FIXED_WORDS + 4 * K)),
            ("det_embeddings", 4 * n * d_det),
            ("scene_embedding", 4 * d_scene),
            ("scene_key", key_len),  # placed like the others (Tessera's decoder: one rule)
        )
        end = 0
        where = {}
        for name, expected in sections:
            off, ln = int(h[name + "_offset"]), int(h[name + "_len"])
            if ln != expected:
                raise refuse(f"section {name} is {ln} bytes, the dimensions need {expected}")
            if ln == 0:
                if off:
                    raise refuse(f"section {name} is empty but has a non-zero offset")
                where[name] = (0, 0)
                continue
            if off % 64 or off < end or off + ln > plen:
                raise refuse(f"section {name} at {off} (+{ln}) is misplaced")
            where[name] = (off, ln)
            end = off + ln

        def section(name, dtype):
            off, ln = where[name]
            return payload[off : off + ln].view(dtype)

        key = bytes(section("scene_key", np.uint8)) if key_len else b""
        if b"\0" in key:
            raise refuse("the scene key holds a NUL byte")
        try:
            scene_key = key.decode("utf-8") or None
        except UnicodeDecodeError:
            raise refuse("the scene key is not UTF-8") from None
        geo = self._geometry(extent, R, W)
        s = Scored()
        s.scene_key = scene_key
        s.scene_id, s.model = scene_id, model
        s.log_id, s.timestamp_us = int(h["log_id"]), int(h["timestamp_us"])
        s.worker_id, s.sequence = int(h["worker_id"]), int(h["sequence"])
        s.extent = ext32
        s.anchor_rows, s.anchor_cols, s.num_detections = R, W, n

        # ---- detection entropy H_D per region, per class
        anchors = section("anchors", "<f4").reshape(C, R, W)
        a, b, q = self._entropy_buffers((R, W))
        by_class = np.empty((C, self.rows * self.cols), np.float32)
        for c in range(C):
            p = anchors[c]
            lo, hi = p.min(), p.max()
            if not (lo >= 0 and hi <= 1):  # NaN fails too
                raise refuse(f"anchor class {c}: probability outside [0, 1] or not finite")
            np.subtract(1, p, out=q)
            if lo > 0:
                np.log(p, out=a)
            else:  # 0 log 0 = 0
                a.fill(0)
                np.log(p, out=a, where=p > 0)
            if hi < 1:
                np.log(q, out=b)
            else:
                b.fill(0)
                np.log(q, out=b, where=q > 0)
            np.multiply(p, a, out=a)
            np.multiply(q, b, out=b)
            np.add(a, b, out=a)
            by_class[c] = geo.region_sums(a).ravel()
        np.negative(by_class, out=by_class)
        s.by_class = by_class
        s.det_entropy = by_class.sum(axis=0)
        total_hd = float(by_class.astype(np.float64).sum())

        # ---- detections
        G = self.rows * self.cols
        rec = section("detections", "<f4").reshape(n, DET_FIXED_WORDS + K)
        words = rec[:, :2].view("<u4")
        det_ids, det_class = words[:, 0], words[:, 1]
        score, length_, width_, loss = rec[:, 2], rec[:, 5], rec[:, 6], rec[:, 8]
        weights = rec[:, DET_FIXED_WORDS:]
        if n:
            with np.errstate(invalid="ignore"):
                bad = (
                    (det_ids != np.arange(n, dtype=np.uint32)).any()
                    or (det_class >= CLASSES).any()
                    or not ((score >= 0) & (score <= 1)).all()
                    or not np.isfinite(rec[:, 3:8]).all()
                    or not ((length_ > 0) & (width_ > 0)).all()
                    or not ((loss >= 0) & np.isfinite(loss)).all()
                    or not ((weights >= 0) & (weights <= 1)).all()
                    or (np.abs(weights.sum(axis=1, dtype=np.float64) - 1.0) > MIXTURE_SUM_TOLERANCE).any()
                )
            if bad:
                raise refuse("a detection record is invalid")
        det_emb = section("det_embeddings", "<f4")
        scene_emb = section("scene_embedding", "<f4")
        if not (np.isfinite(det_emb).all() and np.isfinite(scene_emb).all()):
            raise refuse("an embedding value is not finite")
        s.embedding = scene_emb.copy()

        # H_P per detection, float32, 0 log 0 = 0
        lw = np.zeros(weights.shape, np.float32)
        np.log(weights, out=lw, where=weights > 0)
        det_h = -(weights * lw).sum(axis=1)
        cost = self.class_costs[det_class]

        det_of, cell_of, centre, centre_ok = self._touched(geo, rec[:, 3:8].astype(np.float64))
        counts = np.bincount(det_of, minlength=n)
        s.pred_entropy = np.bincount(cell_of, weights=det_h[det_of], minlength=G).astype(np.float32)
        s.est_actors = np.bincount(cell_of, minlength=G).astype(np.uint32)
        s.est_cost = np.bincount(cell_of, weights=cost[det_of], minlength=G).astype(np.float32)
        s.predicted_loss = np.bincount(cell_of, weights=loss[det_of], minlength=G).astype(np.float32)

        s.totals = (total_hd, float(det_h.astype(np.float64).sum()),
                    float(loss.astype(np.float64).sum()), float(cost.sum()))
        s.det_ids = det_ids.copy()
        s.det_class = det_class.astype(np.uint8)
        s.det_f32 = rec[:, 2:8].copy()  # score, x, y, length, width, heading
        s.det_h = det_h
        s.det_loss = loss.copy()
        s.centre, s.centre_ok = centre, centre_ok
        s.cells = cell_of.astype(np.uint32)
        s.cell_counts = counts
        return s

    def _touched(self, geo, box):
        """For boxes [n, (x, y, length, width, heading)] in float64: (detection index, row-major
        cell) of every cell each box touches, ordered by detection then cell (Grid::cells_touched
        vectorised over the scene's detections), and the centre cells (Grid::cell_of: rows and
        columns [2, n] uint16, valid where the centre lies in the closed extent)."""
        n = len(box)
        cx, cy, hd = box[:, 0], box[:, 1], box[:, 4]
        hl, hw = box[:, 2] / 2.0, box[:, 3] / 2.0
        sn, cs = np.sin(hd), np.cos(hd)
        nsn = -sn
        # RotatedBox::corners: (cx + a*u0 + b*v0, cy + a*u1 + b*v1), u = (c, s), v = (-s, c),
        # (a, b) = (hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw): same operations, same order.
        a = CORNER_A * hl
        b = CORNER_B * hw
        ax = cx + a * cs + b * nsn
        ay = cy + a * sn + b * cs
        ax0, ax1 = ax.min(axis=0), ax.max(axis=0)
        ay0, ay1 = ay.min(axis=0), ay.max(axis=0)
        lo_x, hi_x = np.maximum(ax0, geo.x_min), np.minimum(ax1, geo.x_max)
        lo_y, hi_y = np.maximum(ay0, geo.y_min), np.minimum(ay1, geo.y_max)
        ok = (hi_x - lo_x > TOUCH_EPSILON) & (hi_y - lo_y > TOUCH_EPSILON)
        c0, c1, ccol = np.split(geo.col_of(np.concatenate([lo_x, hi_x, cx])), 3)
        r0, r1, crow = np.split(geo.row_of(np.concatenate([lo_y, hi_y, cy])), 3)
        centre_ok = (cx >= geo.x_min) & (cx <= geo.x_max) & (cy >= geo.y_min) & (cy <= geo.y_max)
        centre = np.where(centre_ok, np.stack([crow, ccol]), 0).astype(np.uint16)
        inside = (ax0 >= geo.x_min) & (ax1 <= geo.x_max) & (ay0 >= geo.y_min) & (ay1 <= geo.y_max)
        single = ok & (c0 == c1) & (r0 == r1) & inside
        multi = np.flatnonzero(ok & ~single)
        cols = geo.cols
        det_single = np.flatnonzero(single)
        cell_single = r0[det_single] * cols + c0[det_single]
        if len(multi) == 0:
            return det_single, cell_single, centre, centre_ok
        # Expand every other box into its candidate cells, row-major.
        nc = c1[multi] - c0[multi] + 1
        cnt = (r1[multi] - r0[multi] + 1) * nc
        d = np.repeat(multi, cnt)
        k = np.arange(len(d)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        ncd = np.repeat(nc, cnt)
        row = r0[d] + k // ncd
        col = c0[d] + k % ncd
        y0, y1 = geo.rb[row], geo.rb[row + 1]
        x0, x1 = geo.cb[col], geo.cb[col + 1]
        keep = (np.minimum(y1, ay1[d]) - np.maximum(y0, ay0[d]) > TOUCH_EPSILON) & (
            np.minimum(x1, ax1[d]) - np.maximum(x0, ax0[d]) > TOUCH_EPSILON
        )
        # Separating axes: the box's length axis u and width axis v; cell corners relative to
        # the box centre, projected as (x - cx) * axis0 + (y - cy) * axis1.
        px = np.stack([x0, x1, x1, x0]) - cx[d]
        py = np.stack([y0, y0, y1, y1]) - cy[d]
        for a0, a1, half in ((cs[d], sn[d], hl[d]), (nsn[d], cs[d], hw[d])):
            p = px * a0 + py * a1
            keep &= np.minimum(p.max(axis=0), half) - np.maximum(p.min(axis=0), -half) > TOUCH_EPSILON
        det = np.concatenate([det_single, d[keep]])
        cell = np.concatenate([cell_single, (row * cols + col)[keep]])
        order = np.argsort(det, kind="stable")
        return det[order], cell[order], centre, centre_ok


# --------------------------------------------------------------------------- tables


def escape(value):
    """Hive-style partition value escaping, as Tessera's `partition::escape`."""
    out = []
    for byte in value.encode("utf-8"):
        c = chr(byte)
        out.append(c if (c.isascii() and c.isalnum()) or c in "._-" else f"%{byte:02X}")
    return "".join(out)


def utc_date(timestamp_us):
    return time.strftime("%Y-%m-%d", time.gmtime(timestamp_us // 86_400_000_000 * 86_400))


SCHEMAS_PA = {t: table_schema(t) for t in ("scenes", "regions", "detections")}


def build_tables(scenes, rows, cols):
    """The rows of the three tables for a list of Scored scenes of one partition."""
    m = len(scenes)
    G = rows * cols
    model = scenes[0].model
    sid = np.fromiter((s.scene_id for s in scenes), np.uint64, m)

    def col(attr, dtype):
        return np.fromiter((getattr(s, attr) for s in scenes), dtype, m)

    ext = np.array([s.extent for s in scenes], np.float32).reshape(m, 4)
    tot = np.array([s.totals for s in scenes], np.float64).reshape(m, 4)
    emb_counts = np.fromiter((len(s.embedding) for s in scenes), np.int64, m)
    emb_off = np.zeros(m + 1, np.int32)
    np.cumsum(emb_counts, out=emb_off[1:])
    sch = SCHEMAS_PA["scenes"]
    scenes_t = pa.Table.from_arrays(
        [
            pa.array(sid),
            pa.repeat(pa.scalar(model, pa.string()), m),
            pa.array(col("log_id", np.uint64)),
            pa.array(col("timestamp_us", np.int64)).cast(pa.timestamp("us", tz="UTC")),
            pa.array(col("worker_id", np.uint32)),
            pa.array(col("sequence", np.uint64)),
            pa.array(np.full(m, rows, np.uint16)),
            pa.array(np.full(m, cols, np.uint16)),
            *(pa.array(ext[:, i]) for i in range(4)),
            pa.array(col("anchor_rows", np.uint16)),
            pa.array(col("anchor_cols", np.uint16)),
            pa.array(col("num_detections", np.uint32)),
            *(pa.array(tot[:, i]) for i in range(4)),
            pa.ListArray.from_arrays(
                pa.array(emb_off), pa.array(np.concatenate([s.embedding for s in scenes])),
                type=sch.field("embedding").type,
            ),
            pa.array([s.scene_key for s in scenes], pa.string()),  # null: the message had none
            pa.array(np.zeros(m, np.uint64)),  # content_hash 0: not recorded (no XXH3 here)
        ],
        schema=sch,
    )

    by_class = np.stack([s.by_class for s in scenes])  # [m, C, G]
    cat = lambda attr: np.concatenate([getattr(s, attr) for s in scenes])  # noqa: E731
    grid_r = np.repeat(np.arange(rows, dtype=np.uint16), cols)
    grid_c = np.tile(np.arange(cols, dtype=np.uint16), rows)
    regions_t = pa.Table.from_arrays(
        [
            pa.array(np.repeat(sid, G)),
            pa.repeat(pa.scalar(model, pa.string()), m * G),
            pa.array(np.tile(grid_r, m)),
            pa.array(np.tile(grid_c, m)),
            pa.array(cat("det_entropy")),
            # det_entropy_by_class: one list per region, in vocabulary order.
            pa.ListArray.from_arrays(
                pa.array(np.arange(0, m * G * CLASSES + 1, CLASSES, dtype=np.int32)),
                pa.array(np.ascontiguousarray(by_class.transpose(0, 2, 1)).ravel()),
                type=SCHEMAS_PA["regions"].field("det_entropy_by_class").type,
            ),
            pa.array(cat("pred_entropy")),
            pa.array(cat("est_actors")),
            pa.array(cat("est_cost")),
            pa.array(cat("predicted_loss")),
        ],
        schema=SCHEMAS_PA["regions"],
    )

    ndet = np.fromiter((s.num_detections for s in scenes), np.int64, m)
    nd = int(ndet.sum())
    f32 = np.concatenate([s.det_f32 for s in scenes]).reshape(nd, 6)
    centre = np.concatenate([s.centre for s in scenes], axis=1).reshape(2, nd)
    valid = cat("centre_ok")
    cell_counts = cat("cell_counts")
    cell_off = np.zeros(nd + 1, np.int32)
    np.cumsum(cell_counts, out=cell_off[1:])
    dsch = SCHEMAS_PA["detections"]
    detections_t = pa.Table.from_arrays(
        [
            pa.array(np.repeat(sid, ndet)),
            pa.repeat(pa.scalar(model, pa.string()), nd),
            pa.array(cat("det_ids")),
            pa.array(np.asarray(CLASS_NAMES, dtype=object)[cat("det_class")], type=pa.string()),
            *(pa.array(f32[:, i]) for i in range(6)),
            pa.array(cat("det_h")),
            pa.array(cat("det_loss")),
            pa.array(centre[0], mask=~valid),
            pa.array(centre[1], mask=~valid),
            pa.ListArray.from_arrays(pa.array(cell_off), pa.array(cat("cells")), type=dsch.field("cells").type),
        ],
        schema=dsch,
    )
    return {"scenes": scenes_t, "regions": regions_t, "detections": detections_t}


def _fsync_dir(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class Committer:
    """Rolling, hive-partitioned Parquet files of the three tables."""

    def __init__(self, root, tag, rows, cols, roll_scenes, roll_secs):
        self.root, self.tag = Path(root), tag
        self.rows, self.cols = rows, cols
        self.roll_scenes, self.roll_secs = roll_scenes, roll_secs
        self.pending = {}  # (model dir, date) -> [since, [Scored]]
        self.seen = set()
        self.commits = self.committed = self.duplicates = 0
        self.bytes = 0

    def add(self, s):
        key = (s.scene_id, s.model)
        if key in self.seen:
            self.duplicates += 1
            return
        self.seen.add(key)
        part = (f"model={escape(s.model)}", f"date={utc_date(s.timestamp_us)}")
        p = self.pending.get(part)
        if p is None:
            p = self.pending[part] = [time.monotonic(), []]
        p[1].append(s)
        if len(p[1]) >= self.roll_scenes:
            self.commit(part)

    def commit_due(self):
        now = time.monotonic()
        for part in [k for k, p in self.pending.items() if now - p[0] >= self.roll_secs]:
            self.commit(part)

    def commit_all(self):
        for part in list(self.pending):
            self.commit(part)

    def commit(self, part):
        _, scenes = self.pending.pop(part)
        tables = build_tables(scenes, self.rows, self.cols)
        staged = []
        name = f"part-{self.tag}-{self.commits:08}.parquet"
        for table, t in tables.items():
            d = self.root / table / part[0] / part[1]
            d.mkdir(parents=True, exist_ok=True)
            temp = d / f"{IN_PROGRESS_PREFIX}{self.tag}-{self.commits:08}.parquet.tmp"
            with open(temp, "wb") as f:
                pq.write_table(
                    t, f, compression="zstd", compression_level=ZSTD_LEVEL,
                    use_dictionary=["model_version"], row_group_size=ROW_GROUP_ROWS,
                    use_compliant_nested_type=False,  # list items named "item", as Tessera's files
                )
                f.flush()
                os.fsync(f.fileno())
                self.bytes += f.tell()
            staged.append((temp, d / name))
        for temp, dest in staged:
            os.replace(temp, dest)
            _fsync_dir(dest.parent)
        self.commits += 1
        self.committed += len(scenes)


# --------------------------------------------------------------------------- receiving


class Receiver:
    """Reads framed messages from one connection into a reused, 64-byte aligned buffer."""

    def __init__(self, conn, capacity=1 << 20):
        self.conn = conn
        self.len_buf = bytearray(8)
        self._alloc(capacity)

    def _alloc(self, capacity):
        raw = np.empty(capacity + 64, np.uint8)
        start = -raw.ctypes.data % 64
        self.buf = raw[start : start + capacity]
        self.view = memoryview(self.buf)

    def _fill(self, view):
        got, n = 0, len(view)
        while got < n:
            k = self.conn.recv_into(view[got:], n - got, socket.MSG_WAITALL)
            if k == 0:
                return got
            got += k
        return got

    def next(self):
        """Length of the next message (now in self.buf), or None at a clean end of stream."""
        got = self._fill(memoryview(self.len_buf))
        if got == 0:
            return None
        if got < 8:
            raise EOFError("connection closed inside a length prefix")
        (length,) = U64.unpack(self.len_buf)
        if length > 1 << 30:
            raise ValueError(f"implausible message length {length}")
        if length > len(self.buf):
            self._alloc(int(length * 1.25))
        if self._fill(self.view[:length]) < length:
            raise EOFError("connection closed inside a message")
        return length


# --------------------------------------------------------------------------- modes


def load_class_costs(path):
    """Per-class actor cost from Tessera's cost-model JSON (per_actor x class weight)."""
    if not path:
        return (1.0, 1.0, 1.0)
    m = json.loads(Path(path).read_text())
    w = m.get("class_weights", {})
    per = m.get("per_actor", 1.0)
    return tuple(per * w.get(k, 1.0) for k in ("vehicle", "pedestrian", "cyclist"))


def serve_connection(listener, index, args, report):
    """fork mode: one child per connection; accept, receive, score, commit."""
    try:
        conn, _ = listener.accept()
        listener.close()
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        scorer = Scorer(args.rows, args.cols, args.class_costs)
        committer = Committer(args.out, f"p{index}", args.rows, args.cols, args.roll_scenes, args.roll_secs)
        rx = Receiver(conn)
        rejected = 0
        while (length := rx.next()) is not None:
            try:
                committer.add(scorer.score(rx.buf, length))
            except Refused as e:
                rejected += 1
                print(f"aggregator: {e}; refused", file=sys.stderr)
            committer.commit_due()
        conn.close()
        committer.commit_all()
        report.send((committer.committed, committer.commits, rejected, committer.duplicates, committer.bytes, None))
    except BaseException as e:  # noqa: BLE001 - reported to the parent
        report.send((0, 0, 0, 0, 0, f"{type(e).__name__}: {e}"))
        raise


def run_fork(listener, args):
    ctx = mp.get_context("fork")
    children = []
    for i in range(args.workers):
        parent_end, child_end = ctx.Pipe(duplex=False)
        p = ctx.Process(target=serve_connection, args=(listener, i, args, child_end), daemon=False)
        p.start()
        child_end.close()
        children.append((p, parent_end))
    listener.close()
    print(f"aggregator: listening on {args.socket}", file=sys.stderr, flush=True)
    totals = [0, 0, 0, 0, 0]
    errors = []
    for p, conn in children:
        try:
            committed, commits, rejected, dups, nbytes, err = conn.recv()
        except EOFError:
            committed = commits = rejected = dups = nbytes = 0
            err = "child died without a report"
        p.join()
        if err or p.exitcode:
            errors.append(err or f"exit code {p.exitcode}")
        for i, v in enumerate((committed, commits, rejected, dups, nbytes)):
            totals[i] += v
    return totals, errors


_POOL_SCORER = None


def _pool_init(rows, cols, class_costs):
    global _POOL_SCORER
    _POOL_SCORER = Scorer(rows, cols, class_costs)


def _pool_score(message):
    buf = np.frombuffer(message, np.uint8)
    try:
        return _POOL_SCORER.score(buf, len(buf))
    except Refused as e:
        return str(e)


def run_pool(listener, args):
    print(f"aggregator: listening on {args.socket}", file=sys.stderr, flush=True)
    sel = selectors.DefaultSelector()
    for _ in range(args.workers):
        conn, _ = listener.accept()
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        sel.register(conn, selectors.EVENT_READ)
    listener.close()
    committer = Committer(args.out, "p0", args.rows, args.cols, args.roll_scenes, args.roll_secs)
    results = queue.SimpleQueue()
    rejected, inflight, limit = 0, 0, 2 * args.processes
    with mp.get_context("fork").Pool(args.processes, _pool_init, (args.rows, args.cols, args.class_costs)) as pool:

        def handle(r):
            nonlocal rejected
            if isinstance(r, str):
                rejected += 1
                print(f"aggregator: {r}; refused", file=sys.stderr)
            else:
                committer.add(r)

        while sel.get_map() or inflight:
            while inflight < limit and sel.get_map():
                ready = sel.select(timeout=0 if inflight else None)
                if not ready:
                    break
                for key, _ in ready:
                    conn = key.fileobj
                    len_buf = conn.recv(8, socket.MSG_WAITALL)
                    if not len_buf:
                        sel.unregister(conn)
                        conn.close()
                        continue
                    (length,) = U64.unpack(len_buf)
                    message = bytearray(length)
                    view, got = memoryview(message), 0
                    while got < length:
                        k = conn.recv_into(view[got:], length - got, socket.MSG_WAITALL)
                        if k == 0:
                            raise EOFError("connection closed inside a message")
                        got += k
                    pool.apply_async(_pool_score, (message,), callback=results.put,
                                     error_callback=lambda e: results.put(e))
                    inflight += 1
            if inflight:
                r = results.get()
                inflight -= 1
                if isinstance(r, BaseException):
                    raise r
                handle(r)
                while True:  # drain what else is ready
                    try:
                        r = results.get_nowait()
                    except queue.Empty:
                        break
                    inflight -= 1
                    if isinstance(r, BaseException):
                        raise r
                    handle(r)
            committer.commit_due()
    committer.commit_all()
    return [committer.committed, committer.commits, rejected, committer.duplicates, committer.bytes], []


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--socket", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--workers", type=int, default=2, help="worker connections to accept")
    ap.add_argument("--expect", type=int, default=None, help="scenes that must be committed")
    ap.add_argument("--mode", choices=("fork", "pool"), default="fork")
    ap.add_argument("--processes", type=int, default=os.cpu_count() or 2, help="pool mode: scorers")
    ap.add_argument("--grid", default="20x20")
    ap.add_argument("--roll-scenes", type=int, default=1024)
    ap.add_argument("--roll-secs", type=float, default=30.0)
    ap.add_argument("--cost-model", default=None)
    args = ap.parse_args()
    args.rows, args.cols = (int(v) for v in args.grid.lower().split("x"))
    args.class_costs = load_class_costs(args.cost_model)
    args.roll_scenes = max(1, args.roll_scenes)
    if os.path.exists(args.socket):
        os.unlink(args.socket)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(args.socket)
    listener.listen(max(8, args.workers))
    try:
        run = run_fork if args.mode == "fork" else run_pool
        (committed, commits, rejected, dups, nbytes), errors = run(listener, args)
    finally:
        try:
            os.unlink(args.socket)
        except FileNotFoundError:
            pass
    print(
        f"aggregator: stopped; {committed} scenes committed in {args.out} ({commits} commits,"
        f" {nbytes / 1e6:.1f} MB, {rejected} refused, {dups} duplicates, mode {args.mode})",
        file=sys.stderr,
    )
    for e in errors:
        print(f"aggregator: child failed: {e}", file=sys.stderr)
    if errors or (args.expect is not None and committed != args.expect):
        sys.exit(1)


if __name__ == "__main__":
    main()
