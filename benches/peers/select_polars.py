"""The Polars peer of `tessera select` (strategy fine): the same greedy, as a user would write it.

Reads the committed Parquet score tables (`DIR/{scenes,regions,detections}/model=<v>/date=<d>/`)
with Polars and reproduces Tessera's default fine-grained selection exactly: the configuration
and every rule are in `select_common.py` (and `benches/peers/README-select.md`). In Polars:

* M-chunks: done for all scenes at once, one *round* (one region per scene) per engine query,
  until every scene's chunk is complete.
* Walk: a Python loop over the engine's result (ranked scenes and chunk costs).
* Fill: Polars sorts the candidates that fit, Python walks them merged with a heap of the
  regions whose cost fell (a region is pushed again when its cost falls).

M = 0 (`--min-actors 0`) is the same region greedy over every scene (no chunks, no walk).
Every run's batch is checked against Tessera's (`--batch`) before its time is printed; exits
1 if it differs.

The command line, the walk, the fill's lazy greedy loop, that check, the timed runs and the
output are shared with the DuckDB peer (`select_common.py`); the Polars queries (scan, chunk
rounds, ranking, the fill's candidate tables) are here.

Usage: select_polars.py --data DIR --batch FILE [--budget 20000] [--min-actors 5]
                        [--runs 3] [--threads 2] [--model V] [--verbose]
Prints progress lines and a final JSON line:
  {"peer": "polars", "scenes": ..., "median_s": ..., "runs": [...], "identical": true, ...}
"""

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import select_common as common  # noqa: E402

ARGS = common.parse_args(__doc__, "engine threads (POLARS_MAX_THREADS)")
os.environ["POLARS_MAX_THREADS"] = str(ARGS.threads)  # read by Polars at import

import numpy as np  # noqa: E402
import polars as pl  # noqa: E402

SCORE = "pred_entropy"  # criterion `prediction`


def scan(data, table):
    return pl.scan_parquet(common.files(data, table, ARGS.model, "select_polars"), hive_partitioning=False)


def read_batch(path):
    """The (scene_id, region_row, region_col) set of Tessera's batch file."""
    if path.endswith(".jsonl"):
        df = pl.read_ndjson(path)
    else:
        df = pl.read_parquet(path)
    df = df.select("scene_id", "region_row", "region_col")
    return set(df.iter_rows())


def load(data):
    """Scenes with their score, the candidate regions, the detection-cell pairs.

    Scenes get a dense index `s` (by scene_id); a region is keyed `s * H*W + cell`, a
    detection by its row in the detections table, `d`: one integer key for every join, and
    the tables are sorted by it once, so that Polars joins and groups sorted data (merges).

    Candidates are the regions with a nonzero score or a detection (40M rows in, ~3M out):
    a zero adds nothing to a scene's score, and a chunk candidate needs a positive score or
    an uncounted detection. A region's initial marginal cost is its `est_actors` column (the
    detections touching it; the paper's cost model, nothing labeled before)."""
    scenes = (
        scan(data, "scenes")
        .select("scene_id", "grid_rows", "grid_cols")
        .collect()
        .sort("scene_id")
        .with_row_index("s")
    )
    grids = scenes.select("grid_rows", "grid_cols").unique()
    if grids.height != 1:
        sys.exit("select_polars: the pool's grid is not uniform")
    w = int(grids["grid_cols"][0])
    hw = int(grids["grid_rows"][0]) * w
    index = scenes.lazy().select("scene_id", "s")
    key = (pl.col("s").cast(pl.UInt64) * hw + pl.col("cell")).alias("key")
    cand = (
        scan(data, "regions")
        .select("scene_id", "region_row", "region_col", SCORE, "est_actors")
        .filter((pl.col(SCORE) != 0) | (pl.col("est_actors") > 0))
        .join(index, on="scene_id")
        .with_columns(cell=pl.col("region_row").cast(pl.UInt32) * w + pl.col("region_col"))
        .select(
            "s",
            key,
            pl.col(SCORE).cast(pl.Float64).alias("score"),
            pl.col("est_actors").cast(pl.Float64).alias("cost"),
        )
        .sort("key")
        .set_sorted("s")
    )
    pairs = (
        scan(data, "detections")
        .select("scene_id", "cells")
        .with_row_index("d")
        .explode("cells")
        .drop_nulls("cells")
        .join(index, on="scene_id")
        .rename({"cells": "cell"})
        .select("s", "d", key)
        .sort("key")
        .set_sorted("s")
    )
    cand, pairs = pl.collect_all([cand, pairs])
    sscore = cand.group_by("s", maintain_order=True).agg(pl.col("score").sum().alias("sscore"))
    scenes = (
        scenes.select("s", "scene_id")
        .join(sscore, on="s", how="left", maintain_order="left")
        .with_columns(pl.col("sscore").fill_null(0.0))
    )
    return scenes, cand, pairs, w, hw


def chunks(cand, pairs, m):
    """Every scene's M-chunk, as rows (s, key, cost, score, round): one region per scene and
    round, every scene at once, until every chunk is complete. Every table stays sorted by
    key (or detection), so the joins are merges."""
    by_d = pairs.select("d", "key").sort("d")
    target = pairs.group_by("s", maintain_order=True).agg(
        pl.col("d").n_unique().clip(upper_bound=m).cast(pl.UInt32).alias("target")
    )
    state = (
        cand.select("s")
        .unique(maintain_order=True)
        .join(target, on="s", how="left", maintain_order="left")
        .with_columns(pl.col("target").fill_null(0), pl.lit(0, pl.UInt32).alias("new"))
    )
    counted = None
    picked = []
    rounds = 0
    while state.height:
        rounds += 1
        c = cand.filter((pl.col("score") > 0) | (pl.col("cost") > 0)).with_columns(
            (pl.col("score") / pl.max_horizontal("cost", pl.lit(1.0))).alias("value")
        )
        # Per scene, the first (lowest key) of the regions of highest value.
        pick = (
            c.filter(pl.col("value") == pl.col("value").max().over("s"))
            .unique("s", keep="first", maintain_order=True)
            .select("s", "key", "cost", "score")
        )
        picked.append(pick.with_columns(pl.lit(rounds, pl.UInt32).alias("round")))
        newly = pick.select("key").join(pairs, on="key", how="inner", maintain_order="left")
        if counted is not None:
            newly = newly.join(counted, on="d", how="anti", maintain_order="left")
        newly_d = newly.select("d").sort("d")
        counted = newly_d if counted is None else pl.concat([counted, newly_d])
        gained = newly.group_by("s").agg(pl.len().cast(pl.UInt32).alias("gained"))
        dec = (
            newly_d.join(by_d, on="d", how="inner")
            .group_by("key")
            .agg(pl.len().cast(pl.Float64).alias("dec"))
            .sort("key")
        )
        state = (
            state.join(pick.select("s"), on="s", how="semi", maintain_order="left")
            .join(gained, on="s", how="left", maintain_order="left")
            .with_columns((pl.col("new") + pl.col("gained").fill_null(0)).alias("new"))
            .drop("gained")
            .filter(pl.col("new") < pl.col("target"))
        )
        cand = (
            cand.filter(pl.col("s").is_in(state["s"].implode()))
            .join(pick.select("key"), on="key", how="anti", maintain_order="left")
            .join(dec, on="key", how="left", maintain_order="left")
            .with_columns(pl.col("cost") - pl.col("dec").fill_null(0.0))
            .drop("dec")
            .set_sorted("s")
        )
    return pl.concat(picked), rounds


class Slices:
    """The rows of one scene (keys `s * H*W ..< (s + 1) * H*W`) of a table, sorted by key."""

    def __init__(self, df, columns, hw):
        df = df.sort("key")
        self.key = df["key"].to_numpy()
        self.cols = [df[c] for c in columns]
        self.hw = hw

    def of(self, s):
        lo, hi = self.key.searchsorted(np.array([s * self.hw, (s + 1) * self.hw], dtype=self.key.dtype))
        return [c[int(lo) : int(hi)].to_list() for c in self.cols]


def region_greedy(cand, up, spent, budget, hw):
    """The fill's lazy region greedy (`select_common.lazy_greedy`) over a scope. `cand`:
    (key, score, cost) of every selectable positive-score region in scope with its current
    marginal cost; `up`: the uncounted (s, d, key) pairs of the scope. Returns the picked keys
    and the spend.

    The engine sorts the candidates that fit by value; Python walks that list, merged with a
    heap of the regions whose cost fell. A scene's state is built (from the engine's tables,
    sorted by key once, when the first scene needs it) only when one of its regions with
    uncounted detections is taken."""
    fits = (
        cand.filter(pl.col("cost") + spent <= budget)
        .with_columns((pl.col("score") / pl.max_horizontal("cost", pl.lit(1.0))).alias("value"))
        .sort(["value", "key"], descending=[True, False])
    )
    fits = zip(*(fits[c].to_list() for c in ("key", "value", "score", "cost")))
    up_rows = cand_rows = None

    def scene_state(s):
        nonlocal up_rows, cand_rows
        if up_rows is None:
            up_rows = Slices(up, ["key", "d"], hw)
            cand_rows = Slices(cand, ["key", "score"], hw)
        return common.SceneState(zip(*up_rows.of(s)), zip(*cand_rows.of(s)))

    return common.lazy_greedy(fits, spent, budget, hw, scene_state)


def with_cost(cand, up):
    """`cand` with the current marginal cost of every region: its uncounted detections."""
    cost = up.group_by("key").agg(pl.len().cast(pl.Float64).alias("cost"))
    return cand.join(cost, on="key", how="left").with_columns(pl.col("cost").fill_null(0.0))


def select(data, budget, m, timings):
    """Tessera's fine selection: the set of (scene_id, region_row, region_col), the spend, info."""
    t0 = time.perf_counter()
    scenes, cand, pairs, w, hw = load(data)
    positive = cand.filter(pl.col("score") > 0)
    ids = scenes["scene_id"].to_list()

    def region(k):
        return (ids[k // hw], k % hw // w, k % w)

    timings["load"] = time.perf_counter() - t0
    if m == 0:
        keys, spent = region_greedy(positive, pairs, 0.0, budget, hw)
        timings["greedy"] = time.perf_counter() - t0 - timings["load"]
        return {region(k) for k in keys}, spent, {"picks": len(keys)}
    t1 = time.perf_counter()
    ch, rounds = chunks(cand, pairs, m)
    timings["chunks"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    stats = ch.group_by("s").agg(pl.col("cost").sum().alias("ccost"), pl.col("score").sum().alias("cscore"))
    ranked = (
        scenes.join(stats, on="s", how="inner")
        .filter(pl.col("cscore") > 0)
        .sort(["sscore", "scene_id"], descending=[True, False])
    )
    taken, spent = common.walk(zip(ranked["s"].to_list(), ranked["ccost"].to_list()), budget)
    timings["walk"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    opened = pl.DataFrame({"s": taken}, schema={"s": pl.UInt32})
    chosen = ch.join(opened, on="s", how="semi").select("key")
    op_pairs = pairs.join(opened, on="s", how="semi")
    counted = op_pairs.join(chosen, on="key", how="semi").select("d")
    up = op_pairs.join(counted, on="d", how="anti")
    cand = with_cost(positive.join(opened, on="s", how="semi", maintain_order="left").drop("cost"), up)
    cand = cand.join(chosen, on="key", how="anti")
    fill, spent = region_greedy(cand, up, spent, budget, hw)
    timings["fill"] = time.perf_counter() - t1
    out = {region(k) for k in chosen["key"].to_list()}
    out.update(region(k) for k in fill)
    info = {"rounds": rounds, "scenes": len(taken), "chunk_regions": chosen.height, "fill_regions": len(fill)}
    return out, spent, info


def main():
    expected = read_batch(ARGS.batch)
    n_scenes = scan(ARGS.data, "scenes").select(pl.len()).collect().item()

    def run(timings):
        return select(ARGS.data, ARGS.budget, ARGS.min_actors, timings)

    common.run_peer("polars", pl.__version__, ARGS, expected, n_scenes, run)


if __name__ == "__main__":
    main()
