"""The DuckDB peer of `tessera aggregate`'s per-region scoring: Tessera's `regions` table
computed in SQL from raw model outputs in Parquet, checked against Tessera's committed table,
then timed.

What the query computes, per (scene, region) of the H x W grid — everything Tessera's scorer
does for the regions table, from the same raw inputs (`predictions_to_parquet.py`):

* detection entropy: binary entropy H(p) = -(p ln p + (1-p) ln(1-p)) (0 at p = 0 and 1) of
  every anchor probability, summed over the anchors whose centre lies in the region, per
  class and in total. The anchor -> region map is computed from the scene geometry:
  region_row = floor((a_row + 1/2) H / anchor_rows) (exact in integers).
* prediction entropy: H_P = -sum_k w_k ln w_k of each detection's K mixture weights, summed
  over the detections whose rotated box touches the region (any part) — the box-vs-cell test
  is done in SQL, exactly as Tessera does it (core/src/geometry/rotated.rs): the box's
  axis-aligned bounds clipped to the extent give candidate cells; a candidate is touched when
  the box and the cell overlap by more than 1e-6 m on the x and y axes and on both box axes
  (separating axes).
* estimated actors (count of touching detections), estimated cost (per-actor cost times class
  weight, summed), predicted loss (summed).
* every region of every scene appears (the anchors cover them all); model_version from the
  scenes table.

The anchor-map size must be the same for all scenes (checked once before the runs, a query on
the small scenes table; Tessera likewise caches its anchor -> region map per geometry); boxes
use each scene's own extent, joined in the query.

Check: the full result is compared with Tessera's regions rows (pyarrow) before timing:
|peer - Tessera| <= 5e-5 |Tessera| + 1e-5 on every score, est_actors exactly; exit 1 on any
mismatch. Every timed run produces the whole table again (materialised as Arrow) and its
fingerprint (rows, sum of est_actors, sums of entropies) must equal the checked one.

Timed variants: `parquet` (read_parquet over the files, warm page cache) and `memory` (the
same query over DuckDB tables loaded beforehand). Also, from Parquet: the anchor part and the
detection part alone, and the engine's scan floor (every column of the anchor file read and
summed, no scoring).

Shared with the Polars peer (the contract section of `predictions_to_parquet.py`): the command
line, the inputs it names, the anchor-shape check, the check against Tessera and its output,
the timing and the keys of the JSON line. The SQL is here.

Usage: aggregate_duckdb.py --data DIR [--tessera DATASET] [--scenes N] [--runs 5]
       [--threads 2] [--layout wide|long] [--grid 20x20] [--memory-runs 3] [--part-runs 3]
Last line: one JSON object (`"peer": "duckdb"`).
"""

import json
import os
import sys
import time

import duckdb

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import predictions_to_parquet as contract  # noqa: E402

CLASSES = ("vehicle", "pedestrian", "cyclist")
EPS = 1e-6  # TOUCH_EPSILON of tessera-core


def anchor_sql(src, layout, g_rows, g_cols, a_rows, a_cols, bound):
    region = (
        f"((2 * a_row::INTEGER + 1) * {g_rows}) // {2 * a_rows} AS region_row, "
        f"((2 * a_col::INTEGER + 1) * {g_cols}) // {2 * a_cols} AS region_col"
    )
    if layout == "wide":
        sums = ", ".join(f"sum(h_bin(p_{c})) AS det_entropy_{c}" for c in CLASSES)
    else:
        sums = ", ".join(f"sum(h_bin(p)) FILTER (WHERE class = {i}) AS det_entropy_{c}" for i, c in enumerate(CLASSES))
    return f"""
        SELECT scene_id, {region}, {sums}
        FROM {src} WHERE scene_id <= {bound}
        GROUP BY ALL"""


def detection_sql(dets, scenes, g_rows, g_cols, per_actor, weights, bound):
    w = ", ".join(repr(float(x)) for x in weights)
    return f"""
        WITH d AS (
            SELECT d.scene_id, d.predicted_loss,
                   {per_actor!r} * [{w}][d.class + 1] AS cost,
                   list_sum(list_transform(d.mixture_weights,
                       lambda w: CASE WHEN w > 0 THEN -w::DOUBLE * ln(w::DOUBLE) ELSE 0 END)) AS hp,
                   d.x::DOUBLE AS cx, d.y::DOUBLE AS cy,
                   d.length::DOUBLE / 2 AS hl, d.width::DOUBLE / 2 AS hw,
                   cos(d.heading::DOUBLE) AS uc, sin(d.heading::DOUBLE) AS us,
                   s.extent_x_min::DOUBLE AS x0, s.extent_x_max::DOUBLE AS x1,
                   s.extent_y_min::DOUBLE AS y0, s.extent_y_max::DOUBLE AS y1
            FROM {dets} d JOIN {scenes} s USING (scene_id)
            WHERE d.scene_id <= {bound}
        ), b AS (  -- the box's axis-aligned bounds, clipped to the extent
            SELECT *,
                   cx - (abs(uc) * hl + abs(us) * hw) AS ax0, cx + (abs(uc) * hl + abs(us) * hw) AS ax1,
                   cy - (abs(us) * hl + abs(uc) * hw) AS ay0, cy + (abs(us) * hl + abs(uc) * hw) AS ay1,
                   (x1 - x0) / {g_cols} AS cw, (y1 - y0) / {g_rows} AS ch
            FROM d
        ), c AS (
            SELECT *, greatest(ax0, x0) AS lo_x, least(ax1, x1) AS hi_x,
                      greatest(ay0, y0) AS lo_y, least(ay1, y1) AS hi_y
            FROM b
        ), cols AS (  -- candidate columns, then candidate cells
            SELECT *, unnest(range(
                least(greatest(floor((lo_x - x0) / cw), 0), {g_cols - 1})::INTEGER,
                least(greatest(floor((hi_x - x0) / cw), 0), {g_cols - 1})::INTEGER + 1)) AS region_col
            FROM c WHERE hi_x - lo_x > {EPS} AND hi_y - lo_y > {EPS}
        ), cells AS (
            SELECT *, unnest(range(
                least(greatest(floor((lo_y - y0) / ch), 0), {g_rows - 1})::INTEGER,
                least(greatest(floor((hi_y - y0) / ch), 0), {g_rows - 1})::INTEGER + 1)) AS region_row
            FROM cols
        ), borders AS (
            SELECT *,
                   x0 + region_col * cw AS bx0,
                   CASE WHEN region_col = {g_cols - 1} THEN x1 ELSE x0 + (region_col + 1) * cw END AS bx1,
                   y0 + region_row * ch AS by0,
                   CASE WHEN region_row = {g_rows - 1} THEN y1 ELSE y0 + (region_row + 1) * ch END AS by1
            FROM cells
        ), proj AS (  -- the cell projected on the box's axes u = (c, s), v = (-s, c)
            SELECT *,
                   least((bx0 - cx) * uc, (bx1 - cx) * uc) + least((by0 - cy) * us, (by1 - cy) * us) AS u_lo,
                   greatest((bx0 - cx) * uc, (bx1 - cx) * uc) + greatest((by0 - cy) * us, (by1 - cy) * us) AS u_hi,
                   least((bx0 - cx) * -us, (bx1 - cx) * -us) + least((by0 - cy) * uc, (by1 - cy) * uc) AS v_lo,
                   greatest((bx0 - cx) * -us, (bx1 - cx) * -us) + greatest((by0 - cy) * uc, (by1 - cy) * uc) AS v_hi
            FROM borders
            WHERE least(bx1, ax1) - greatest(bx0, ax0) > {EPS} AND least(by1, ay1) - greatest(by0, ay0) > {EPS}
        )
        SELECT scene_id, region_row, region_col,
               sum(hp) AS pred_entropy, count(*) AS est_actors, sum(cost) AS est_cost,
               sum(predicted_loss) AS predicted_loss
        FROM proj
        WHERE least(u_hi, hl) - greatest(u_lo, -hl) > {EPS} AND least(v_hi, hw) - greatest(v_lo, -hw) > {EPS}
        GROUP BY ALL"""


def regions_sql(anchors, dets, scenes):
    return f"""
        WITH a AS ({anchors}), d AS ({dets})
        SELECT a.scene_id, s.model_version,
               a.region_row::USMALLINT AS region_row, a.region_col::USMALLINT AS region_col,
               (a.det_entropy_vehicle + a.det_entropy_pedestrian + a.det_entropy_cyclist)::FLOAT AS det_entropy,
               a.det_entropy_vehicle::FLOAT AS det_entropy_vehicle,
               a.det_entropy_pedestrian::FLOAT AS det_entropy_pedestrian,
               a.det_entropy_cyclist::FLOAT AS det_entropy_cyclist,
               coalesce(d.pred_entropy, 0)::FLOAT AS pred_entropy,
               coalesce(d.est_actors, 0)::UINTEGER AS est_actors,
               coalesce(d.est_cost, 0)::FLOAT AS est_cost,
               coalesce(d.predicted_loss, 0)::FLOAT AS predicted_loss
        FROM a JOIN {scenes} s USING (scene_id)
        LEFT JOIN d USING (scene_id, region_row, region_col)"""


def run_query(con, sql):
    """(wall seconds, CPU seconds of the process, the result as an Arrow table)."""
    c, t = time.process_time(), time.perf_counter()
    table = con.sql(sql).to_arrow_table()
    return time.perf_counter() - t, time.process_time() - c, table


def main():
    args = contract.peer_args(__doc__, "DuckDB")
    g_rows, g_cols, weights, tessera, n, bound, files = contract.peer_inputs(args)

    con = duckdb.connect(config={"threads": args.threads})
    con.sql("SET preserve_insertion_order = false")  # the result is a set of rows; no order promised
    con.sql("CREATE MACRO h_bin(p) AS CASE WHEN p > 0 AND p < 1 THEN -(p * ln(p) + (1 - p) * ln(1 - p)) ELSE 0 END")
    src = {k: f"read_parquet('{v}')" for k, v in files.items()}
    geometry = con.sql(
        f"SELECT DISTINCT anchor_rows, anchor_cols FROM {src['scenes']} WHERE scene_id <= {bound}"
    ).fetchall()
    a_rows, a_cols = contract.anchor_shape(geometry, g_rows, g_cols)

    def queries(s):
        a = anchor_sql(s["anchors"], args.layout, g_rows, g_cols, a_rows, a_cols, bound)
        d = detection_sql(s["detections"], s["scenes"], g_rows, g_cols, args.per_actor, weights, bound)
        return a, d, regions_sql(a, d, s["scenes"])

    anchors_q, dets_q, full_q = queries(src)

    # Check first: the very query that is timed.
    _, _, result = run_query(con, full_q)
    check, fp = contract.check_peer("duckdb", result, tessera, bound, args.data, n, args.layout)
    del result

    same = lambda table: contract.same_fingerprint(contract.fingerprint(table), fp)  # noqa: E731
    scan_bytes = sum(contract.scanned_bytes(p, bound) for p in files.values())
    par = contract.timed("duckdb, from parquet", lambda: run_query(con, full_q), args.runs, n, same)
    threads = int(con.sql("SELECT current_setting('threads')").fetchall()[0][0])
    out = contract.peer_result("duckdb", duckdb.__version__, threads, args.layout, n, check, par, scan_bytes)
    if args.part_runs > 0:
        # The engine's own Parquet-scan floor: every column of the anchor file read and summed.
        cols = ", ".join(f"sum({c})" for c in con.sql(f"SELECT * FROM {src['anchors']} LIMIT 0").columns)
        scan_q = f"SELECT count(*), {cols} FROM {src['anchors']} WHERE scene_id <= {bound}"
        out["scan_floor"], out["parts"] = contract.timed_parts(
            "duckdb",
            lambda: run_query(con, scan_q),
            lambda: run_query(con, anchors_q),
            lambda: run_query(con, dets_q),
            args.part_runs,
            n,
            files["anchors"],
            bound,
        )
    if args.memory_runs > 0:
        t = time.perf_counter()
        for k, v in src.items():
            con.sql(f"CREATE TABLE mem_{k} AS SELECT * FROM {v} WHERE scene_id <= {bound}")
        load_s = time.perf_counter() - t
        _, _, mem_q = queries({k: f"mem_{k}" for k in src})
        label = "duckdb, in memory (DuckDB tables)"
        mem = contract.timed(label, lambda: run_query(con, mem_q), args.memory_runs, n, same)
        out["memory"] = {**mem, "load_s": load_s}
    out["loadavg_1m"] = os.getloadavg()[0]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
