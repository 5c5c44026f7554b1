"""Tessera prediction logs (*.tpl) -> the Parquet a DuckDB or Polars user would start from.

The per-region aggregation peers (`aggregate_duckdb.py`, `aggregate_polars.py`) compute
Tessera's `regions` table from raw model outputs, as a user without Tessera would: this script
puts those raw outputs into Parquet once (not timed). Nothing Tessera computes is written:
no entropy, no cell of any anchor or box, no touched-cells list. Tables, one file each:

* `anchors_wide.parquet` (default layout): one row per (scene, anchor row, anchor column),
  the three class probabilities side by side:
  `scene_id u64, a_row u16, a_col u16, p_vehicle f32, p_pedestrian f32, p_cyclist f32`.
  A third of the rows of the long layout and one GROUP BY with three sums; the fastest of the
  two layouts in both engines (see README-aggregate.md for the measurements).
* `anchors_long.parquet` (`--layouts long` or `wide,long`): the textbook tidy layout, one row
  per anchor: `scene_id u64, class u8, a_row u16, a_col u16, p f32`.
* `detections.parquet`: one row per post-NMS detection, as the model emitted it:
  `scene_id u64, det_id u32, class u8, score f32, x f32, y f32, length f32, width f32,
  heading f32, predicted_loss f32, mixture_weights list<f32>` (K weights; H_P is computed by
  the peer).
* `scenes.parquet`: `scene_id u64, model_version utf8, extent_x_min/x_max/y_min/y_max f32,
  anchor_rows u16, anchor_cols u16` (what the peers need to place anchors and boxes).
* `manifest.json`: what was converted, the layouts, byte sizes, and the Tessera dataset the
  peers check against (`--tessera`, optional).

Anchor rows lie along y from `extent_y_min`, columns along x from `extent_x_min` (the message
layout). Files are written with pyarrow defaults a user would keep (snappy; `--compression`
to change), dictionary encoding only on the integer key columns (dictionary attempts on the
float probabilities only waste write time), 1 Mi-row row groups (the unit of parallel scans).

The second half of this module is what the two peers import from it: their command line and
the inputs it names (`peer_args`, `peer_inputs`, `anchor_shape`), the scene selection
(`--scenes N`: the N smallest scene ids), the check against Tessera's committed regions table
(tolerance `RTOL`, `ATOL`; `check_peer`), the fingerprint every timed run must reproduce, the
timing (`timed`, `timed_parts`) and the peers' JSON line (`peer_result`).

Usage: predictions_to_parquet.py --logs DIR --out DIR [--scenes N] [--layouts wide[,long]]
       [--tessera DATASET] [--compression snappy|zstd|none]
Prints one JSON line: {"converted": N, "files": {...bytes...}, "seconds": ...}.
"""

import argparse
import glob
import json
import os
import sys
import time

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

LOG_MAGIC = b"TSRALOG\0"
LOG_HEADER = 16
MSG_HEADER = 192
DET_FIXED = 36
ROW_GROUP = 1 << 20
CLASSES = ("vehicle", "pedestrian", "cyclist")


def records(log_dir, limit):
    """(header fields dict, payload bytes as uint8 array) per record, in file then record order."""
    n = 0
    for path in sorted(glob.glob(os.path.join(log_dir, "*.tpl"))):
        buf = np.fromfile(path, dtype=np.uint8)
        if bytes(buf[:8]) != LOG_MAGIC:
            sys.exit(f"{path}: not a Tessera prediction log")
        off = LOG_HEADER
        while off < len(buf) and n < limit:
            payload_len = int(buf[off : off + 8].view("<u8")[0])
            h = buf[off + 8 : off + 8 + MSG_HEADER]
            payload = buf[off + 8 + MSG_HEADER : off + 8 + MSG_HEADER + payload_len]
            u2 = lambda a: int(h[a : a + 2].view("<u2")[0])  # noqa: E731
            u4 = lambda a: int(h[a : a + 4].view("<u4")[0])  # noqa: E731
            u8 = lambda a: int(h[a : a + 8].view("<u8")[0])  # noqa: E731
            fields = {
                "classes": u2(12),
                "modes": u2(14),
                "scene_id": u8(24),
                "model_version": bytes(h[48:80]).rstrip(b"\0").decode(),
                "extent": [float(v) for v in h[80:96].view("<f4")],
                "anchor_rows": u2(96),
                "anchor_cols": u2(98),
                "num_detections": u4(100),
                "anchors": (u8(112), u8(120)),
                "detections": (u8(128), u8(136)),
            }
            yield fields, payload
            n += 1
            off += 8 + MSG_HEADER + payload_len + (-payload_len % 8)
        if n >= limit:
            return


class AnchorWriter:
    """Buffers scenes until a row group is full, then writes it."""

    def __init__(self, path, layout, compression):
        self.layout = layout
        if layout == "wide":
            fields = [("scene_id", pa.uint64()), ("a_row", pa.uint16()), ("a_col", pa.uint16())]
            fields += [(f"p_{c}", pa.float32()) for c in CLASSES]
            dictionary = ["scene_id", "a_row", "a_col"]
        else:
            fields = [
                ("scene_id", pa.uint64()),
                ("class", pa.uint8()),
                ("a_row", pa.uint16()),
                ("a_col", pa.uint16()),
                ("p", pa.float32()),
            ]
            dictionary = ["scene_id", "class", "a_row", "a_col"]
        self.schema = pa.schema([pa.field(n, t, nullable=False) for n, t in fields])
        self.writer = pq.ParquetWriter(
            path, self.schema, compression=compression, use_dictionary=dictionary
        )
        self.pending, self.rows = [], 0

    def add(self, scene_id, p):
        c, r, w = p.shape
        if self.layout == "wide":
            if c != len(CLASSES):
                sys.exit(f"scene {scene_id}: {c} anchor classes, the wide layout expects 3")
            rr, cc = np.meshgrid(np.arange(r, dtype=np.uint16), np.arange(w, dtype=np.uint16), indexing="ij")
            cols = [np.full(r * w, scene_id, np.uint64), rr.ravel(), cc.ravel()]
            cols += [p[k].ravel() for k in range(c)]
        else:
            kk, rr, cc = np.meshgrid(
                np.arange(c, dtype=np.uint8),
                np.arange(r, dtype=np.uint16),
                np.arange(w, dtype=np.uint16),
                indexing="ij",
            )
            cols = [np.full(c * r * w, scene_id, np.uint64), kk.ravel(), rr.ravel(), cc.ravel(), p.ravel()]
        self.pending.append(cols)
        self.rows += len(cols[0])
        if self.rows >= ROW_GROUP:
            self.flush(whole_groups=True)

    def flush(self, whole_groups=False):
        """Writes the buffered rows; with `whole_groups`, only full row groups (rest kept)."""
        if not self.pending:
            return
        cols = [np.concatenate([s[i] for s in self.pending]) for i in range(len(self.schema))]
        n = len(cols[0]) // ROW_GROUP * ROW_GROUP if whole_groups else len(cols[0])
        arrays = [pa.array(c[:n]) for c in cols]
        self.writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema), row_group_size=ROW_GROUP)
        self.pending = [[c[n:] for c in cols]] if n < len(cols[0]) else []
        self.rows = len(cols[0]) - n

    def close(self):
        self.flush()
        self.writer.close()


# ---------------------------------------------------------------------------------------------
# The data contract shared by the aggregation peers: their command line, where the converted
# tables are, which scenes a run covers, the check against Tessera's committed regions table,
# the timing summary and the JSON line. (Kept here, beside the writer of the tables, so that
# both peers read the same contract, apply the same check and report the same keys.) Only
# numpy and pyarrow are imported: the Polars peer parses its arguments with `peer_args`
# before it imports Polars.

#: The regions table's score columns compared with Tessera's (schemas/tables/regions.json).
SCORE_COLUMNS = (
    "det_entropy",
    "det_entropy_vehicle",
    "det_entropy_pedestrian",
    "det_entropy_cyclist",
    "pred_entropy",
    "est_actors",
    "est_cost",
    "predicted_loss",
)
#: Key columns: one row per (scene, region).
KEY_COLUMNS = ("scene_id", "region_row", "region_col")
#: A peer's value v matches Tessera's t when |v - t| <= RTOL * |t| + ATOL. Tessera sums f32
#: entropies from a vectorised ln; the peers sum f64 (DuckDB) or f32 (Polars) entropies from
#: their own ln, in another order: f32 sums of ~100 terms differ by up to ~1e-5 relative.
#: Observed on 2,000 scenes: 3.5e-7 (DuckDB), 2.0e-6 (Polars). Counts (est_actors) must
#: match exactly; any box-vs-cell disagreement also moves pred_entropy by a whole H_P.
RTOL = 5e-5
ATOL = 1e-5
#: Denominator floor of the reported max relative error (values below it are near zero).
REL_FLOOR = 1e-3


def load_manifest(data_dir):
    path = os.path.join(data_dir, "manifest.json")
    if not os.path.exists(path):
        sys.exit(f"{path} missing: run predictions_to_parquet.py --out {data_dir} first")
    with open(path) as fh:
        return json.load(fh)


def scene_bound(data_dir, n):
    """(number of scenes, largest scene id) of the first `n` scenes by id (all when n is None).

    Scene ids are unique, so `scene_id <= bound` selects exactly the n smallest ids: a plain
    range predicate that every engine pushes down to Parquet row-group statistics."""
    table = pq.read_table(os.path.join(data_dir, "scenes.parquet"), columns=["scene_id"])
    ids = np.sort(table["scene_id"].to_numpy())
    if n is not None:
        if n > len(ids):
            sys.exit(f"--scenes {n}: only {len(ids)} scenes converted in {data_dir}")
        ids = ids[:n]
    return len(ids), int(ids[-1])


def scanned_bytes(path, bound):
    """Compressed bytes of the row groups of `path` that may hold scene ids <= bound."""
    meta = pq.ParquetFile(path).metadata
    key = meta.schema.to_arrow_schema().get_field_index("scene_id")
    total = 0
    for g in range(meta.num_row_groups):
        rg = meta.row_group(g)
        stats = rg.column(key).statistics
        if stats is None or not stats.has_min_max or stats.min <= bound:
            total += sum(rg.column(c).total_compressed_size for c in range(rg.num_columns))
    return total


def tessera_regions(dataset, bound, data_dir):
    """Tessera's committed regions rows of scenes <= bound and of the model versions of the
    converted scenes (hive partitions, read with pyarrow)."""
    import pyarrow.compute as pc
    import pyarrow.dataset as pads

    root = os.path.join(dataset, "regions")
    if not os.path.isdir(root):
        sys.exit(f"{root}: no Tessera regions table (pass --tessera DATASET)")
    d = pads.dataset(root, format="parquet", partitioning="hive")
    models = pq.read_table(os.path.join(data_dir, "scenes.parquet"), columns=["model_version"])
    models = sorted(set(models["model_version"].to_pylist()))
    keep = (pc.field("scene_id") <= bound) & pc.field("model_version").isin(models)
    if "det_entropy_by_class" not in d.schema.names:  # a version-1 table: per-class columns
        return d.to_table(columns=list(KEY_COLUMNS) + ["model_version"] + list(SCORE_COLUMNS), filter=keep)
    # Version 2: one list per region in the dataset's class vocabulary (_tessera/classes.json;
    # a dataset without it has the default three), expanded into the peers' named columns.
    names = ["vehicle", "pedestrian", "cyclist"]
    vocab = os.path.join(dataset, "_tessera", "classes.json")
    if os.path.exists(vocab):
        with open(vocab) as fh:
            names = json.load(fh)
    per_class = [c for c in SCORE_COLUMNS if c.startswith("det_entropy_")]
    if [f"det_entropy_{n}" for n in names] != per_class:
        sys.exit(f"{vocab}: classes {names}, the peers compute {per_class}")
    plain = [c for c in SCORE_COLUMNS if c not in per_class]
    t = d.to_table(columns=list(KEY_COLUMNS) + ["model_version", "det_entropy_by_class"] + plain, filter=keep)
    lists = t["det_entropy_by_class"]
    for i, c in enumerate(per_class):
        t = t.append_column(c, pc.list_element(lists, i))
    return t.drop_columns(["det_entropy_by_class"]).select(list(KEY_COLUMNS) + ["model_version"] + list(SCORE_COLUMNS))


def _sorted_numpy(table):
    """The columns as numpy arrays, rows sorted by (scene_id, region_row, region_col)."""
    keys = [table[k].to_numpy().astype(np.int64) for k in KEY_COLUMNS]
    order = np.lexsort(keys[::-1])
    out = {}
    for c in table.column_names:
        col = table[c]
        values = np.asarray(col.to_pylist(), dtype=object) if c == "model_version" else col.to_numpy()
        out[c] = values[order]
    return out


def check_regions(got, want):
    """Compares a peer's regions table with Tessera's. Returns a dict with `ok`, the worst
    errors and, on failure, what differs."""
    out = {"rows": got.num_rows, "tessera_rows": want.num_rows}
    missing = [c for c in KEY_COLUMNS + ("model_version",) + SCORE_COLUMNS if c not in got.column_names]
    if missing:
        return {**out, "ok": False, "problem": f"missing columns {missing}"}
    if got.num_rows != want.num_rows:
        return {**out, "ok": False, "problem": "row counts differ"}
    g = _sorted_numpy(got.select(list(KEY_COLUMNS) + ["model_version"] + list(SCORE_COLUMNS)))
    w = _sorted_numpy(want)
    for k in KEY_COLUMNS:
        if not np.array_equal(g[k].astype(np.int64), w[k].astype(np.int64)):
            return {**out, "ok": False, "problem": f"keys differ ({k})"}
    if not np.array_equal(g["model_version"], w["model_version"]):
        return {**out, "ok": False, "problem": "model_version differs"}
    worst_rel, worst_abs, bad = 0.0, 0.0, []
    for c in SCORE_COLUMNS:
        a, b = g[c].astype(np.float64), w[c].astype(np.float64)
        diff = np.abs(a - b)
        if c == "est_actors":
            fail = diff != 0
        else:
            fail = ~(diff <= RTOL * np.abs(b) + ATOL)
            worst_abs = max(worst_abs, float(diff.max(initial=0)))
            worst_rel = max(worst_rel, float((diff / np.maximum(np.abs(b), REL_FLOOR)).max(initial=0)))
        if fail.any():
            i = int(np.flatnonzero(fail)[0])
            bad.append(
                f"{c}: {int(fail.sum())} rows, e.g. scene {g['scene_id'][i]} region"
                f" ({g['region_row'][i]}, {g['region_col'][i]}): peer {float(a[i])!r}, Tessera {float(b[i])!r}"
            )
    out.update(ok=not bad, max_rel_err=worst_rel, max_abs_err=worst_abs)
    if bad:
        out["problem"] = "; ".join(bad)
    return out


def fingerprint(table):
    """A cheap summary of a result, to prove every timed run produced the checked table."""
    return (
        table.num_rows,
        int(np.sum(table["est_actors"].to_numpy(), dtype=np.int64)),
        float(np.sum(table["det_entropy"].to_numpy(), dtype=np.float64)),
        float(np.sum(table["pred_entropy"].to_numpy(), dtype=np.float64)),
    )


def same_fingerprint(a, b):
    return a[:2] == b[:2] and all(abs(x - y) <= 1e-9 * max(abs(y), 1.0) for x, y in zip(a[2:], b[2:]))


def summary(times, cpus, scenes):
    """Wall-clock median, runs and spread ((max - min) / median), and the process CPU time of
    the same runs (all threads; less sensitive than wall time to other load on the machine)."""
    med = float(np.median(times))
    return {
        "median_s": med,
        "runs": [round(t, 4) for t in times],
        "spread": (max(times) - min(times)) / med if med else 0.0,
        "scenes_per_s": scenes / med if med else None,
        "cpu_median_s": float(np.median(cpus)),
        "cpu_runs": [round(t, 4) for t in cpus],
        "scenes_per_cpu_s": scenes / float(np.median(cpus)) if np.median(cpus) else None,
    }


def timed(label, run, runs, scenes, verify=None):
    """Runs `run()` -> (wall s, cpu s, result) `runs` times; `verify(result)` must hold for
    every run (the result is dropped before the next run)."""
    times, cpus = [], []
    for _ in range(runs):
        secs, cpu, result = run()
        if verify is not None and not verify(result):
            sys.exit(f"{label}: a timed run produced another table than the checked one")
        times.append(secs)
        cpus.append(cpu)
        del result
    s = summary(times, cpus, scenes)
    print(
        f"{label}: median {s['median_s']:.3f} s ({s['scenes_per_s']:.0f} scenes/s), spread {s['spread']:.0%},"
        f" cpu {s['cpu_median_s']:.3f} s ({s['scenes_per_cpu_s']:.0f} scenes/cpu-s), runs {s['runs']}",
        flush=True,
    )
    return s


def peer_args(doc, engine):
    """The aggregation peers' command line. `doc`: the peer's docstring (its first line is the
    description); `engine`: the engine's name, for the help of --threads."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--data", required=True, help="output directory of predictions_to_parquet.py")
    ap.add_argument("--tessera", help="Tessera dataset to check against (default: the manifest's)")
    ap.add_argument("--scenes", type=int, help="the first N scenes by id (default: all converted)")
    ap.add_argument("--runs", type=int, default=5, help="timed runs per variant (default 5)")
    ap.add_argument("--threads", type=int, default=2, help=f"{engine} threads (default 2)")
    ap.add_argument("--layout", choices=("wide", "long"), default="wide", help="anchor layout (default wide)")
    ap.add_argument("--grid", default="20x20", help="region grid HxW (default 20x20)")
    ap.add_argument("--per-actor", type=float, default=1.0, help="cost model: cost per actor")
    ap.add_argument("--class-weights", default="1,1,1", help="cost model: vehicle,pedestrian,cyclist")
    ap.add_argument("--memory-runs", type=int, default=3, help="runs of the in-memory variant (0: skip)")
    ap.add_argument("--part-runs", type=int, default=3, help="runs of the anchor and detection parts alone (0: skip)")
    return ap.parse_args()


def peer_inputs(args):
    """What a peer's arguments name: (g_rows, g_cols, class weights, the Tessera dataset to
    check against, number of scenes, scene bound (`scene_bound`), the Parquet files
    {"anchors", "detections", "scenes"} of the layout). Exits when there is no Tessera dataset
    or the layout was not converted."""
    g_rows, g_cols = (int(x) for x in args.grid.lower().split("x"))
    weights = [float(x) for x in args.class_weights.split(",")]
    manifest = load_manifest(args.data)
    tessera = args.tessera or manifest.get("tessera")
    if not tessera:
        sys.exit("no Tessera dataset to check against: pass --tessera")
    if args.layout not in manifest["layouts"]:
        sys.exit(f"layout {args.layout} not converted in {args.data} (have {manifest['layouts']})")
    n, bound = scene_bound(args.data, args.scenes)
    path = lambda name: os.path.join(args.data, name)  # noqa: E731
    files = {
        "anchors": path(f"anchors_{args.layout}.parquet"),
        "detections": path("detections.parquet"),
        "scenes": path("scenes.parquet"),
    }
    return g_rows, g_cols, weights, tessera, n, bound, files


def anchor_shape(shapes, g_rows, g_cols):
    """The one anchor-map shape (a_rows, a_cols) of the distinct `shapes` of the scenes; exits
    when there are several, or when some region of the g_rows x g_cols grid holds no anchor."""
    if len(shapes) != 1:
        sys.exit(f"the scenes have {len(shapes)} anchor-map shapes; this peer needs one")
    a_rows, a_cols = shapes[0]
    if a_rows < g_rows or a_cols < g_cols:
        sys.exit(f"{a_rows}x{a_cols} anchors on a {g_rows}x{g_cols} grid: some regions hold no anchor")
    return a_rows, a_cols


def check_peer(peer, got, tessera, bound, data_dir, scenes, layout):
    """Checks a peer's full result (an Arrow table) against Tessera's regions rows
    (`check_regions`) and prints the outcome; on a mismatch prints the peer's JSON line
    (`"ok": false`) and exits 1. Returns the check and the fingerprint of `got`."""
    want = tessera_regions(tessera, bound, data_dir)
    check = check_regions(got, want)
    print(f"{peer} check ({scenes} scenes, {got.num_rows} regions, layout {layout}): {json.dumps(check)}")
    if not check["ok"]:
        print(json.dumps({"peer": peer, "ok": False, "check": check}))
        sys.exit(1)
    return check, fingerprint(got)


def peer_result(peer, version, threads, layout, scenes, check, par, scan_bytes):
    """The peer's JSON object: what ran, the checked result, the timing from Parquet (`par`,
    a `summary`), the bytes it scanned and the check's errors and tolerance."""
    return {
        "peer": peer,
        "ok": True,
        "version": version,
        "threads": threads,
        "layout": layout,
        "scenes": scenes,
        "regions": check["rows"],
        **par,
        "parquet_bytes": scan_bytes,
        "parquet_bytes_per_s": scan_bytes / par["median_s"],
        "max_rel_err": check["max_rel_err"],
        "max_abs_err": check["max_abs_err"],
        "tolerance": {"rtol": RTOL, "atol": ATOL, "est_actors": "exact"},
    }


def timed_parts(peer, scan, anchors, detections, runs, scenes, anchor_file, bound):
    """The engine's scan floor (`scan`: every column of the anchor file read and summed) and
    the anchor and detection parts of the query alone, each `run` -> (wall s, cpu s, result)
    timed `runs` times. Returns the JSON entries `scan_floor` (with the anchor bytes scanned)
    and `parts`."""
    anchor_bytes = scanned_bytes(anchor_file, bound)
    floor = timed(f"{peer}, scan floor: sum every anchor column", scan, runs, scenes)
    scan_floor = {
        **floor,
        "parquet_bytes": anchor_bytes,
        "parquet_bytes_per_s": anchor_bytes / floor["median_s"],
    }
    parts = {
        "anchors": timed(f"{peer}, anchor part alone, from parquet", anchors, runs, scenes),
        "detections": timed(f"{peer}, detection part alone, from parquet", detections, runs, scenes),
    }
    return scan_floor, parts


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--logs", required=True, help="directory of Tessera prediction logs (*.tpl)")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--scenes", type=int, default=1 << 62, help="convert at most N scenes (default all)")
    ap.add_argument("--layouts", default="wide", help="comma-separated anchor layouts: wide, long")
    ap.add_argument("--tessera", help="Tessera dataset (the peers' check reads its regions/)")
    ap.add_argument("--compression", default="snappy", help="Parquet codec (pyarrow's default: snappy)")
    args = ap.parse_args()
    layouts = [x.strip() for x in args.layouts.split(",") if x.strip()]
    if not layouts or any(x not in ("wide", "long") for x in layouts):
        sys.exit("--layouts: wide and/or long")
    compression = None if args.compression == "none" else args.compression
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()

    anchors = {
        lay: AnchorWriter(os.path.join(args.out, f"anchors_{lay}.parquet"), lay, compression) for lay in layouts
    }
    scenes = {k: [] for k in ("scene_id", "model_version", "x0", "x1", "y0", "y1", "anchor_rows", "anchor_cols")}
    dets = {k: [] for k in ("scene_id", "raw")}
    modes = None
    for f, payload in records(args.logs, args.scenes):
        c, r, w = f["classes"], f["anchor_rows"], f["anchor_cols"]
        a_off, a_len = f["anchors"]
        if a_len != 4 * c * r * w:
            sys.exit(f"scene {f['scene_id']}: anchors section of {a_len} bytes for {c}x{r}x{w}")
        p = payload[a_off : a_off + a_len].view("<f4").reshape(c, r, w)
        for writer in anchors.values():
            writer.add(f["scene_id"], p)
        for k, v in zip(("x0", "x1", "y0", "y1"), f["extent"]):
            scenes[k].append(v)
        scenes["scene_id"].append(f["scene_id"])
        scenes["model_version"].append(f["model_version"])
        scenes["anchor_rows"].append(r)
        scenes["anchor_cols"].append(w)
        k = f["modes"]
        if modes is None:
            modes = k
        elif k != modes:
            sys.exit(f"scene {f['scene_id']}: K = {k}, earlier scenes K = {modes}")
        d_off, d_len = f["detections"]
        n = f["num_detections"]
        if d_len != n * (DET_FIXED + 4 * k):
            sys.exit(f"scene {f['scene_id']}: detections section of {d_len} bytes for {n} records")
        dets["raw"].append(payload[d_off : d_off + d_len].view("<u4").reshape(n, 9 + k))
        dets["scene_id"].append(np.full(n, f["scene_id"], np.uint64))
    for writer in anchors.values():
        writer.close()
    count = len(scenes["scene_id"])
    if count == 0:
        sys.exit(f"no records in {args.logs}")

    raw = np.concatenate(dets["raw"])
    f32 = raw.view("<f4")
    weights = pa.FixedSizeListArray.from_arrays(pa.array(f32[:, 9:].ravel()), modes)
    det_cols = {
        "scene_id": pa.array(np.concatenate(dets["scene_id"])),
        "det_id": pa.array(raw[:, 0]),
        "class": pa.array(raw[:, 1].astype(np.uint8)),
        "score": pa.array(f32[:, 2]),
        "x": pa.array(f32[:, 3]),
        "y": pa.array(f32[:, 4]),
        "length": pa.array(f32[:, 5]),
        "width": pa.array(f32[:, 6]),
        "heading": pa.array(f32[:, 7]),
        "predicted_loss": pa.array(f32[:, 8]),
        # A plain list (what pyarrow, DuckDB and Polars all read natively).
        "mixture_weights": weights.cast(pa.list_(pa.float32())),
    }
    pq.write_table(
        pa.table(det_cols),
        os.path.join(args.out, "detections.parquet"),
        compression=compression,
        row_group_size=ROW_GROUP,
    )
    scene_table = pa.table(
        {
            "scene_id": pa.array(scenes["scene_id"], pa.uint64()),
            "model_version": pa.array(scenes["model_version"], pa.string()),
            "extent_x_min": pa.array(scenes["x0"], pa.float32()),
            "extent_x_max": pa.array(scenes["x1"], pa.float32()),
            "extent_y_min": pa.array(scenes["y0"], pa.float32()),
            "extent_y_max": pa.array(scenes["y1"], pa.float32()),
            "anchor_rows": pa.array(scenes["anchor_rows"], pa.uint16()),
            "anchor_cols": pa.array(scenes["anchor_cols"], pa.uint16()),
        }
    )
    pq.write_table(scene_table, os.path.join(args.out, "scenes.parquet"), compression=compression)

    files = {}
    for name in sorted(os.listdir(args.out)):
        if name.endswith(".parquet"):
            files[name] = os.path.getsize(os.path.join(args.out, name))
    manifest = {
        "scenes": count,
        "detections": int(raw.shape[0]),
        "mixture_modes": modes,
        "layouts": layouts,
        "compression": args.compression,
        "logs": os.path.abspath(args.logs),
        "tessera": os.path.abspath(args.tessera) if args.tessera else None,
        "files": files,
    }
    with open(os.path.join(args.out, "manifest.json"), "w") as fh:
        json.dump(manifest, fh, indent=2)
    print(json.dumps({"converted": count, "files": files, "seconds": round(time.perf_counter() - t0, 2)}))


if __name__ == "__main__":
    main()
