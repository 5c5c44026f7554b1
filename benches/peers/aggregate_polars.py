"""The Polars peer of `tessera aggregate`'s per-region scoring: Tessera's `regions` table
computed with lazy Polars expressions from raw model outputs in Parquet, checked against
Tessera's committed table, then timed.

It computes what `aggregate_duckdb.py` computes (see its docstring): per (scene, region), the
binary entropy of every anchor summed over the anchors whose centre lies in the region (per
class and in total), H_P of each detection's mixture weights summed over the detections whose
rotated box touches the region (the any-part test done in Polars expressions: candidate
cells from the clipped axis-aligned bounds via `int_ranges` + `explode`, then the x/y and the
two box-axis overlap tests with Tessera's 1e-6 m epsilon), the count of touching detections,
their cost and their predicted loss; every region of every scene; model_version joined from
the scenes table.

Entropies are computed in f32 (the input type, and Tessera's), `ln(1 - p)` as `log1p(-p)`,
0 at p = 0 and 1 (`when/then`); sums are Polars' f32 sums.

Check, fingerprints of timed runs and tolerance: as in the DuckDB peer; the command line, the
check, the timing and the JSON line are shared with it (the contract section of
predictions_to_parquet.py). Timed variants: `parquet` (`scan_parquet`, warm page cache) and
`memory` (the same lazy query over DataFrames read beforehand); also, from Parquet, the anchor
part and the detection part alone, and the engine's scan floor (every anchor column summed).
Threads: POLARS_MAX_THREADS is set from --threads before Polars is imported.

Usage: aggregate_polars.py --data DIR [--tessera DATASET] [--scenes N] [--runs 5]
       [--threads 2] [--layout wide|long] [--grid 20x20] [--memory-runs 3] [--part-runs 3]
Last line: one JSON object (`"peer": "polars"`).
"""

import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import predictions_to_parquet as contract  # noqa: E402

ARGS = contract.peer_args(__doc__, "Polars") if __name__ == "__main__" else None
if ARGS is not None:
    os.environ["POLARS_MAX_THREADS"] = str(ARGS.threads)

import polars as pl  # noqa: E402

CLASSES = ("vehicle", "pedestrian", "cyclist")
EPS = 1e-6  # TOUCH_EPSILON of tessera-core


def h_bin(p):
    """Binary entropy (nats) of a probability expression; 0 at 0 and 1."""
    return pl.when((p > 0) & (p < 1)).then(-(p * p.log() + (1 - p) * (-p).log1p())).otherwise(0.0)


def anchor_frame(anchors, layout, g_rows, g_cols, a_rows, a_cols, bound):
    region = [
        ((2 * pl.col("a_row").cast(pl.Int32) + 1) * g_rows // (2 * a_rows)).alias("region_row"),
        ((2 * pl.col("a_col").cast(pl.Int32) + 1) * g_cols // (2 * a_cols)).alias("region_col"),
    ]
    a = anchors.filter(pl.col("scene_id") <= bound)
    if layout == "wide":
        sums = [h_bin(pl.col(f"p_{c}")).sum().alias(f"det_entropy_{c}") for c in CLASSES]
    else:
        h = h_bin(pl.col("p"))
        sums = [h.filter(pl.col("class") == i).sum().alias(f"det_entropy_{c}") for i, c in enumerate(CLASSES)]
    return a.group_by(pl.col("scene_id"), *region).agg(sums)


def detection_frame(dets, scenes, g_rows, g_cols, per_actor, weights, bound):
    w = pl.element()
    classes = list(range(len(weights)))
    cost = pl.lit(per_actor) * pl.col("class").replace_strict(classes, weights, return_dtype=pl.Float64)
    cx, cy = pl.col("x").cast(pl.Float64), pl.col("y").cast(pl.Float64)
    hl, hw = pl.col("length").cast(pl.Float64) / 2, pl.col("width").cast(pl.Float64) / 2
    uc, us = pl.col("uc"), pl.col("us")
    ex = uc.abs() * pl.col("hl") + us.abs() * pl.col("hw")
    ey = us.abs() * pl.col("hl") + uc.abs() * pl.col("hw")
    extent = ("extent_x_min", "extent_x_max", "extent_y_min", "extent_y_max")
    x0, x1, y0, y1 = (pl.col(c).cast(pl.Float64) for c in extent)
    h_p = pl.col("mixture_weights").list.eval(pl.when(w > 0).then(-w * w.log()).otherwise(0.0)).list.sum()

    def slot(v, lo, size, n):
        return ((v - lo) / size).floor().clip(0, n - 1).cast(pl.Int32)

    def lo_hi(p0, p1):
        return pl.min_horizontal(p0, p1), pl.max_horizontal(p0, p1)

    d = (
        dets.filter(pl.col("scene_id") <= bound)
        .join(
            scenes.select("scene_id", x0.alias("x0"), x1.alias("x1"), y0.alias("y0"), y1.alias("y1")),
            on="scene_id",
        )
        .select(
            "scene_id",
            "predicted_loss",
            cost.alias("cost"),
            h_p.alias("hp"),
            cx.alias("cx"),
            cy.alias("cy"),
            hl.alias("hl"),
            hw.alias("hw"),
            pl.col("heading").cast(pl.Float64).cos().alias("uc"),
            pl.col("heading").cast(pl.Float64).sin().alias("us"),
            "x0",
            "x1",
            "y0",
            "y1",
        )
        # The box's axis-aligned bounds, and those clipped to the extent.
        .with_columns(
            (pl.col("cx") - ex).alias("ax0"),
            (pl.col("cx") + ex).alias("ax1"),
            (pl.col("cy") - ey).alias("ay0"),
            (pl.col("cy") + ey).alias("ay1"),
            ((pl.col("x1") - pl.col("x0")) / g_cols).alias("cw"),
            ((pl.col("y1") - pl.col("y0")) / g_rows).alias("ch"),
        )
        .with_columns(
            pl.max_horizontal("ax0", "x0").alias("lo_x"),
            pl.min_horizontal("ax1", "x1").alias("hi_x"),
            pl.max_horizontal("ay0", "y0").alias("lo_y"),
            pl.min_horizontal("ay1", "y1").alias("hi_y"),
        )
        .filter((pl.col("hi_x") - pl.col("lo_x") > EPS) & (pl.col("hi_y") - pl.col("lo_y") > EPS))
        # Candidate cells.
        .with_columns(
            pl.int_ranges(
                slot(pl.col("lo_x"), pl.col("x0"), pl.col("cw"), g_cols),
                slot(pl.col("hi_x"), pl.col("x0"), pl.col("cw"), g_cols) + 1,
                dtype=pl.Int32,
            ).alias("region_col"),
            pl.int_ranges(
                slot(pl.col("lo_y"), pl.col("y0"), pl.col("ch"), g_rows),
                slot(pl.col("hi_y"), pl.col("y0"), pl.col("ch"), g_rows) + 1,
                dtype=pl.Int32,
            ).alias("region_row"),
        )
        .explode("region_col")
        .explode("region_row")
        .with_columns(
            (pl.col("x0") + pl.col("region_col") * pl.col("cw")).alias("bx0"),
            pl.when(pl.col("region_col") == g_cols - 1)
            .then(pl.col("x1"))
            .otherwise(pl.col("x0") + (pl.col("region_col") + 1) * pl.col("cw"))
            .alias("bx1"),
            (pl.col("y0") + pl.col("region_row") * pl.col("ch")).alias("by0"),
            pl.when(pl.col("region_row") == g_rows - 1)
            .then(pl.col("y1"))
            .otherwise(pl.col("y0") + (pl.col("region_row") + 1) * pl.col("ch"))
            .alias("by1"),
        )
        .filter(
            (pl.min_horizontal("bx1", "ax1") - pl.max_horizontal("bx0", "ax0") > EPS)
            & (pl.min_horizontal("by1", "ay1") - pl.max_horizontal("by0", "ay0") > EPS)
        )
    )
    # The cell projected on the box's axes u = (c, s) and v = (-s, c), relative to the centre.
    rx0, rx1 = pl.col("bx0") - pl.col("cx"), pl.col("bx1") - pl.col("cx")
    ry0, ry1 = pl.col("by0") - pl.col("cy"), pl.col("by1") - pl.col("cy")
    ux_lo, ux_hi = lo_hi(rx0 * uc, rx1 * uc)
    uy_lo, uy_hi = lo_hi(ry0 * us, ry1 * us)
    vx_lo, vx_hi = lo_hi(rx0 * -us, rx1 * -us)
    vy_lo, vy_hi = lo_hi(ry0 * uc, ry1 * uc)
    hl_, hw_ = pl.col("hl"), pl.col("hw")
    touch_u = pl.min_horizontal(ux_hi + uy_hi, hl_) - pl.max_horizontal(ux_lo + uy_lo, -hl_) > EPS
    touch_v = pl.min_horizontal(vx_hi + vy_hi, hw_) - pl.max_horizontal(vx_lo + vy_lo, -hw_) > EPS
    return (
        d.filter(touch_u & touch_v)
        .group_by("scene_id", "region_row", "region_col")
        .agg(
            pl.col("hp").sum().alias("pred_entropy"),
            pl.len().alias("est_actors"),
            pl.col("cost").sum().alias("est_cost"),
            pl.col("predicted_loss").sum().alias("predicted_loss"),
        )
    )


def regions_frame(a, d, scenes):
    keys = ["scene_id", "region_row", "region_col"]
    return (
        a.join(scenes.select("scene_id", "model_version"), on="scene_id")
        .join(d, on=keys, how="left")
        .select(
            "scene_id",
            "model_version",
            pl.col("region_row").cast(pl.UInt16),
            pl.col("region_col").cast(pl.UInt16),
            pl.sum_horizontal(*(f"det_entropy_{c}" for c in CLASSES)).cast(pl.Float32).alias("det_entropy"),
            *(pl.col(f"det_entropy_{c}").cast(pl.Float32) for c in CLASSES),
            pl.col("pred_entropy").fill_null(0).cast(pl.Float32),
            pl.col("est_actors").fill_null(0).cast(pl.UInt32),
            pl.col("est_cost").fill_null(0).cast(pl.Float32),
            pl.col("predicted_loss").fill_null(0).cast(pl.Float32),
        )
    )


def run(frame):
    """(wall seconds, CPU seconds of the process, the collected DataFrame)."""
    c, t = time.process_time(), time.perf_counter()
    df = frame.collect()
    return time.perf_counter() - t, time.process_time() - c, df


def main(args):
    g_rows, g_cols, weights, tessera, n, bound, files = contract.peer_inputs(args)
    scans = {k: pl.scan_parquet(v) for k, v in files.items()}
    geometry = (
        scans["scenes"].filter(pl.col("scene_id") <= bound).select("anchor_rows", "anchor_cols").unique().collect()
    )
    a_rows, a_cols = contract.anchor_shape(geometry.rows(), g_rows, g_cols)

    def frames(s):
        a = anchor_frame(s["anchors"], args.layout, g_rows, g_cols, a_rows, a_cols, bound)
        d = detection_frame(s["detections"], s["scenes"], g_rows, g_cols, args.per_actor, weights, bound)
        return a, d, regions_frame(a, d, s["scenes"])

    anchors_q, dets_q, full_q = frames(scans)

    _, _, result = run(full_q)
    got = result.to_arrow()
    check, fp = contract.check_peer("polars", got, tessera, bound, args.data, n, args.layout)
    del result, got

    same = lambda df: contract.same_fingerprint(contract.fingerprint(df.to_arrow()), fp)  # noqa: E731
    scan_bytes = sum(contract.scanned_bytes(p, bound) for p in files.values())
    par = contract.timed("polars, from parquet", lambda: run(full_q), args.runs, n, same)
    out = contract.peer_result("polars", pl.__version__, pl.thread_pool_size(), args.layout, n, check, par, scan_bytes)
    if args.part_runs > 0:
        # The engine's own Parquet-scan floor: every column of the anchor file read and summed.
        scan_q = scans["anchors"].filter(pl.col("scene_id") <= bound).select(pl.len(), pl.all().sum())
        out["scan_floor"], out["parts"] = contract.timed_parts(
            "polars",
            lambda: run(scan_q),
            lambda: run(anchors_q),
            lambda: run(dets_q),
            args.part_runs,
            n,
            files["anchors"],
            bound,
        )
    if args.memory_runs > 0:
        t = time.perf_counter()
        mem = {k: v.filter(pl.col("scene_id") <= bound).collect().rechunk().lazy() for k, v in scans.items()}
        load_s = time.perf_counter() - t
        _, _, mem_q = frames(mem)
        label = "polars, in memory (DataFrames)"
        m = contract.timed(label, lambda: run(mem_q), args.memory_runs, n, same)
        out["memory"] = {**m, "load_s": load_s}
    out["loadavg_1m"] = os.getloadavg()[0]
    print(json.dumps(out))


if __name__ == "__main__":
    main(ARGS)
