"""The DuckDB peer of `tessera select` (strategy fine): the same greedy, as a user would write it.

Reads the committed Parquet score tables (`DIR/{scenes,regions,detections}/model=<v>/date=<d>/`)
with DuckDB SQL and reproduces Tessera's default fine-grained selection exactly: the
configuration and every rule are in `select_common.py` (and `benches/peers/README-select.md`).
In DuckDB:

* M-chunks: done for all scenes at once, one *round* (one region per scene) per group of SQL
  statements over temporary tables, until every scene's chunk is complete.
* Walk: a Python loop over the query's ranked (scene, chunk cost) rows.
* Fill: DuckDB sorts the candidates that fit, Python walks them merged with a heap of the
  regions whose cost fell.

M = 0 (`--min-actors 0`) is the same region greedy over every scene (no chunks, no walk).
Every run's batch is checked against Tessera's (`--batch`) before its time is printed; exits
1 if it differs.

The command line, the walk, the fill's lazy greedy loop, that check, the timed runs and the
output are shared with the Polars peer (`select_common.py`); the SQL (scan, chunk rounds,
ranking, the fill's candidate tables) is here.

Usage: select_duckdb.py --data DIR --batch FILE [--budget 20000] [--min-actors 5]
                        [--runs 3] [--threads 2] [--model V] [--verbose]
Prints progress lines and a final JSON line:
  {"peer": "duckdb", "scenes": ..., "median_s": ..., "runs": [...], "identical": true, ...}
"""

import bisect
import os
import sys
import time

import duckdb

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import select_common as common  # noqa: E402

SCORE = "pred_entropy"  # criterion `prediction`
MODEL = None  # --model


def parquet(data, table):
    """A `read_parquet([...])` table expression over one table's files."""
    quoted = ("'" + f.replace("'", "''") + "'" for f in common.files(data, table, MODEL, "select_duckdb"))
    return "read_parquet([" + ", ".join(quoted) + "])"


def read_batch(path):
    """The (scene_id, region_row, region_col) set of Tessera's batch file."""
    reader = "read_json_auto" if path.endswith(".jsonl") else "read_parquet"
    con = duckdb.connect()
    rows = con.execute(
        f"SELECT scene_id::UBIGINT, region_row::USMALLINT, region_col::USMALLINT FROM {reader}(?)", [path]
    ).fetchall()
    return set(rows)


def load(con, data):
    """Temporary tables: `scenes` (scene_id, dense index s, sscore); `cand0` (key, s, score,
    cost) with key = s * H*W + cell; `dets` (s, det_id, cells); `pairs` (s, d, key), a
    detection d keyed (s, det_id).

    Candidates are the regions with a nonzero score or a detection (40M rows in, ~3M out):
    a zero adds nothing to a scene's score, and a chunk candidate needs a positive score or
    an uncounted detection. A region's initial marginal cost is its `est_actors` column (the
    detections touching it; the paper's cost model, nothing labeled before)."""
    grids = con.execute(f"SELECT DISTINCT grid_rows, grid_cols FROM {parquet(data, 'scenes')}").fetchall()
    if len(grids) != 1:
        sys.exit("select_duckdb: the pool's grid is not uniform")
    h, w = grids[0]
    hw = h * w
    con.execute(
        f"""CREATE TEMP TABLE ids AS
            SELECT scene_id, (row_number() OVER (ORDER BY scene_id) - 1)::UINTEGER AS s
            FROM {parquet(data, 'scenes')}"""
    )
    con.execute(
        f"""CREATE TEMP TABLE cand0 AS
            SELECT i.s::UBIGINT * {hw} + r.region_row::UBIGINT * {w} + r.region_col AS key, i.s,
                   r.{SCORE}::DOUBLE AS score, r.est_actors::DOUBLE AS cost
            FROM {parquet(data, 'regions')} r JOIN ids i USING (scene_id)
            WHERE r.{SCORE} <> 0 OR r.est_actors > 0"""
    )
    con.execute(
        f"""CREATE TEMP TABLE dets AS
            SELECT i.s, x.det_id, x.cells FROM {parquet(data, 'detections')} x JOIN ids i USING (scene_id)"""
    )
    con.execute(
        f"""CREATE TEMP TABLE pairs AS
            SELECT s, (s::UBIGINT << 32) | det_id AS d, s::UBIGINT * {hw} + unnest(cells) AS key FROM dets"""
    )
    con.execute(
        """CREATE TEMP TABLE scenes AS
           SELECT i.s, i.scene_id, coalesce(t.sscore, 0.0) AS sscore
           FROM ids i LEFT JOIN (SELECT s, sum(score) AS sscore FROM cand0 GROUP BY s) t USING (s)"""
    )
    return w, hw


def chunks(con, m):
    """Every scene's M-chunk into table `chunk` (s, key, cost, score, round): one region per
    scene and round, every scene at once, until every chunk is complete. Returns the rounds."""
    con.execute("CREATE TEMP TABLE cand AS SELECT * FROM cand0")
    con.execute(
        f"""CREATE TEMP TABLE state AS
            SELECT c.s, least(coalesce(t.u, 0), {m})::UINTEGER AS target, 0::UINTEGER AS new
            FROM (SELECT DISTINCT s FROM cand) c
            LEFT JOIN (SELECT s, count(*) AS u FROM dets WHERE len(cells) > 0 GROUP BY s) t USING (s)"""
    )
    con.execute("CREATE TEMP TABLE counted (d UBIGINT)")
    con.execute("CREATE TEMP TABLE chunk (s UINTEGER, key UBIGINT, cost DOUBLE, score DOUBLE, round INTEGER)")
    rounds = 0
    while True:
        rounds += 1
        # Per scene, the region of highest value, then lowest key.
        con.execute(
            """CREATE OR REPLACE TEMP TABLE pick AS
               SELECT s, p.key, p.cost, p.score FROM (
                 SELECT s, arg_min({'key': key, 'cost': cost, 'score': score},
                                   (-(score / greatest(cost, 1.0)), key)) AS p
                 FROM cand WHERE score > 0 OR cost > 0 GROUP BY s)"""
        )
        if con.execute("SELECT count(*) FROM pick").fetchall()[0][0] == 0:
            break
        con.execute(f"INSERT INTO chunk SELECT *, {rounds} FROM pick")
        con.execute(
            """CREATE OR REPLACE TEMP TABLE newly AS
               SELECT p.s, x.d FROM pick p JOIN pairs x USING (key) ANTI JOIN counted USING (d)"""
        )
        con.execute("INSERT INTO counted SELECT d FROM newly")
        con.execute(
            """CREATE OR REPLACE TEMP TABLE dec AS
               SELECT x.key, count(*)::DOUBLE AS dec FROM newly n JOIN pairs x USING (d) GROUP BY x.key"""
        )
        con.execute(
            """UPDATE state SET new = state.new + g.n
               FROM (SELECT s, count(*)::UINTEGER AS n FROM newly GROUP BY s) g WHERE state.s = g.s"""
        )
        # Done: no candidate left, or M reached.
        con.execute(
            """CREATE OR REPLACE TEMP TABLE done AS
               SELECT s FROM state ANTI JOIN pick USING (s)
               UNION ALL SELECT s FROM state SEMI JOIN pick USING (s) WHERE new >= target"""
        )
        con.execute("DELETE FROM state WHERE s IN (SELECT s FROM done)")
        con.execute("UPDATE cand SET cost = cand.cost - dec.dec FROM dec WHERE cand.key = dec.key")
        con.execute("DELETE FROM cand WHERE key IN (SELECT key FROM pick) OR s IN (SELECT s FROM done)")
    return rounds - 1


class Slices:
    """The rows of one scene (keys `s * H*W ..< (s + 1) * H*W`) of rows sorted by key."""

    def __init__(self, rows, hw):
        self.rows = rows
        self.keys = [r[0] for r in rows]
        self.hw = hw

    def of(self, s):
        lo = bisect.bisect_left(self.keys, s * self.hw)
        hi = bisect.bisect_left(self.keys, (s + 1) * self.hw)
        return self.rows[lo:hi]


def region_greedy(con, cand, up, spent, budget, hw):
    """The fill's lazy region greedy (`select_common.lazy_greedy`) over a scope. `cand`: a
    table (key, score, cost) of every selectable positive-score region in scope with its
    current marginal cost; `up`: a table of the uncounted (key, d) pairs of the scope.
    Returns the picked keys and the spend.

    DuckDB sorts the candidates that fit by value; Python walks that list, merged with a heap
    of the regions whose cost fell. A scene's state is built (from the engine's tables, read
    sorted by key once, when the first scene needs it) only when one of its regions with
    uncounted detections is taken."""
    fits = con.execute(
        f"""SELECT key, score / greatest(cost, 1.0) AS value, score, cost FROM {cand}
            WHERE cost + ? <= ? ORDER BY value DESC, key""",
        [spent, budget],
    ).fetchall()
    up_rows = cand_rows = None

    def scene_state(s):
        nonlocal up_rows, cand_rows
        if up_rows is None:
            up_rows = Slices(con.execute(f"SELECT key, d FROM {up} ORDER BY key").fetchall(), hw)
            cand_rows = Slices(con.execute(f"SELECT key, score FROM {cand} ORDER BY key").fetchall(), hw)
        return common.SceneState(up_rows.of(s), cand_rows.of(s))

    return common.lazy_greedy(fits, spent, budget, hw, scene_state)


def select(data, budget, m, threads, timings):
    """Tessera's fine selection: the set of (scene_id, region_row, region_col), the spend, info."""
    t0 = time.perf_counter()
    con = duckdb.connect()
    con.execute(f"SET threads = {threads}")
    w, hw = load(con, data)
    ids = [r[0] for r in con.execute("SELECT scene_id FROM scenes ORDER BY s").fetchall()]

    def region(k):
        return (ids[k // hw], k % hw // w, k % w)

    timings["load"] = time.perf_counter() - t0
    if m == 0:
        con.execute("CREATE TEMP VIEW positive AS SELECT key, score, cost FROM cand0 WHERE score > 0")
        keys, spent = region_greedy(con, "positive", "pairs", 0.0, budget, hw)
        timings["greedy"] = time.perf_counter() - t0 - timings["load"]
        return {region(k) for k in keys}, spent, {"picks": len(keys)}
    t1 = time.perf_counter()
    rounds = chunks(con, m)
    timings["chunks"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    ranked = con.execute(
        """SELECT s, t.ccost FROM scenes
           JOIN (SELECT s, sum(cost) AS ccost, sum(score) AS cscore FROM chunk GROUP BY s) t USING (s)
           WHERE t.cscore > 0 ORDER BY sscore DESC, scene_id"""
    ).fetchall()
    taken, spent = common.walk(ranked, budget)
    timings["walk"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    con.execute("CREATE TEMP TABLE opened AS SELECT unnest(?::UINTEGER[]) AS s", [taken])
    con.execute("CREATE TEMP TABLE chosen AS SELECT key FROM chunk SEMI JOIN opened USING (s)")
    con.execute(
        """CREATE TEMP TABLE up AS
           WITH op AS (SELECT * FROM pairs SEMI JOIN opened USING (s))
           SELECT key, d FROM op ANTI JOIN (SELECT d FROM op SEMI JOIN chosen USING (key)) USING (d)"""
    )
    con.execute(
        """CREATE TEMP TABLE fcand AS
           SELECT c.key, c.score, coalesce(u.cost, 0.0) AS cost
           FROM cand0 c SEMI JOIN opened USING (s) ANTI JOIN chosen USING (key)
           LEFT JOIN (SELECT key, count(*)::DOUBLE AS cost FROM up GROUP BY key) u USING (key)
           WHERE c.score > 0"""
    )
    fill, spent = region_greedy(con, "fcand", "up", spent, budget, hw)
    timings["fill"] = time.perf_counter() - t1
    chosen = [r[0] for r in con.execute("SELECT key FROM chosen").fetchall()]
    out = {region(k) for k in chosen}
    out.update(region(k) for k in fill)
    con.close()
    info = {"rounds": rounds, "scenes": len(taken), "chunk_regions": len(chosen), "fill_regions": len(fill)}
    return out, spent, info


def main():
    global MODEL
    args = common.parse_args(__doc__, "engine threads (SET threads)")
    MODEL = args.model
    expected = read_batch(args.batch)
    n_scenes = duckdb.connect().execute(f"SELECT count(*) FROM {parquet(args.data, 'scenes')}").fetchall()
    n_scenes = n_scenes[0][0]

    def run(timings):
        return select(args.data, args.budget, args.min_actors, args.threads, timings)

    common.run_peer("duckdb", duckdb.__version__, args, expected, n_scenes, run)


if __name__ == "__main__":
    main()
