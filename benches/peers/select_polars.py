"""The Polars peer of `tessera select` (strategy fine): the same greedy, as a user would write it.

Reads the committed Parquet score tables (`DIR/{scenes,regions,detections}/model=<v>/date=<d>/`)
with Polars and reproduces Tessera's default fine-grained selection exactly (see
`benches/peers/README-select.md`):

* strategy `fine`, criterion `prediction` (region column `pred_entropy`), M = `--min-actors`
  (default 5), ranking `score`, fill on; the paper's cost model (1 per actor, no overheads,
  `min_cost` 1); no ledger (nothing labeled before); one model version.
* M-chunk per scene: repeatedly the scene's region of highest marginal value
  `score / max(marginal cost, 1)` (marginal cost: detections touching the region not counted
  yet; ties by lower cell) until `min(M, U)` new actors are covered (`U`: the scene's
  detections touching some region); at least one region; candidates have a positive score
  or an uncounted detection. Done for all scenes at once, one *round* (one region per scene)
  per engine query, until every scene's chunk is complete.
* Walk: scenes by scene score (sum of all region scores) descending, then scene id; a chunk
  with score <= 0 or no region is skipped; a chunk that fits the remaining budget is taken,
  one that does not is skipped (skip-and-continue). A Python loop over the engine's result.
* Fill: the region-level lazy greedy (value desc, scene id, cell) over the opened scenes with
  what is left, marginal costs updated as regions are taken. A Python heap over the engine's
  candidate table (only candidates that fit are pushed; a region is pushed again when its
  cost falls).

M = 0 (`--min-actors 0`) is the same region greedy over every scene (no chunks, no walk).

Before any timing is printed, the batch of the first run is compared with the batch Tessera
wrote (`--batch`: the `<batch_id>.parquet` or `.jsonl` of `tessera select`, or the file the
`paper_scale` bench kept): the same set of (scene_id, region_row, region_col). Exits 1 if it
differs.

Usage: select_polars.py --data DIR --batch FILE [--budget 20000] [--min-actors 5]
                        [--runs 3] [--threads 2] [--model V] [--verbose]
Prints progress lines and a final JSON line:
  {"peer": "polars", "scenes": ..., "median_s": ..., "runs": [...], "identical": true, ...}
"""

import argparse
import glob
import heapq
import json
import os
import resource
import statistics
import sys
import time


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="dataset directory (scenes/, regions/, detections/)")
    ap.add_argument("--batch", required=True, help="Tessera's batch (.parquet or .jsonl) to compare with")
    ap.add_argument("--budget", type=float, default=20000.0)
    ap.add_argument("--min-actors", type=int, default=5, help="sparsity regularizer M (0: unconstrained)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--model", help="model version (default: the only one in the dataset)")
    ap.add_argument("--threads", type=int, default=2, help="engine threads (POLARS_MAX_THREADS)")
    ap.add_argument("--verbose", action="store_true", help="per-phase times of every run")
    return ap.parse_args()


ARGS = parse_args()
os.environ["POLARS_MAX_THREADS"] = str(ARGS.threads)  # read by Polars at import

import numpy as np  # noqa: E402
import polars as pl  # noqa: E402

SCORE = "pred_entropy"  # criterion `prediction`


def files(data, table, model=None):
    """The committed Parquet files of one table and model version (hidden names skipped)."""
    models = sorted(glob.glob(os.path.join(data, table, "model=*")))
    if model is not None:
        models = [m for m in models if os.path.basename(m) == f"model={model}"]
    if len(models) != 1:
        where = os.path.join(data, table)
        sys.exit(f"select_polars: need exactly one model partition under {where}, found {models}")
    out = sorted(
        f
        for f in glob.glob(os.path.join(models[0], "**", "*.parquet"), recursive=True)
        if not any(part.startswith((".", "_")) for part in os.path.relpath(f, models[0]).split(os.sep))
    )
    if not out:
        sys.exit(f"select_polars: no Parquet files under {models[0]}")
    return out


def scan(data, table):
    return pl.scan_parquet(files(data, table, ARGS.model), hive_partitioning=False)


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


def walk(ranked_cost, budget):
    """Skip-and-continue over (s, chunk cost) in rank order: the scenes taken, the spend."""
    spent, taken = 0.0, []
    for s, cost in ranked_cost:
        if spent + cost <= budget:
            spent += cost
            taken.append(s)
    return taken, spent


class SceneState:
    """Uncounted detections and candidate scores of one scene, for the fill's cost updates."""

    def __init__(self, dets, det_keys, keys, scores):
        self.keys_of = {}
        self.dets_of = {}
        for d, k in zip(dets, det_keys):
            self.keys_of.setdefault(d, []).append(k)
            self.dets_of.setdefault(k, []).append(d)
        self.counted = set()
        self.score = dict(zip(keys, scores))

    def marginal(self, key):
        return float(sum(1 for d in self.dets_of.get(key, ()) if d not in self.counted))

    def take(self, key):
        """Counts the detections of region `key`; returns the regions whose cost fell."""
        affected = set()
        for d in self.dets_of.get(key, ()):
            if d not in self.counted:
                self.counted.add(d)
                affected.update(self.keys_of[d])
        return affected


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
    """The lazy region greedy (value desc, then key = scene index, cell; a region that does not
    fit is dropped until its cost falls). `cand`: (key, score, cost) of every selectable
    positive-score region in scope with its current marginal cost; `up`: the uncounted
    (s, d, key) pairs of the scope. Returns the picked keys and the spend.

    The engine sorts the candidates that fit by value; Python walks that list, merged with a
    heap of the regions whose cost fell since (pushed again with their new value; the older
    entry is then stale and skipped). A scene's costs only change when one of its regions with
    uncounted detections is taken: only then is its state built (from the engine's tables)."""
    fits = (
        cand.filter(pl.col("cost") + spent <= budget)
        .with_columns((pl.col("score") / pl.max_horizontal("cost", pl.lit(1.0))).alias("value"))
        .sort(["value", "key"], descending=[True, False])
    )
    keys, vals, scores, costs = (fits[c].to_list() for c in ("key", "value", "score", "cost"))
    n, i = len(keys), 0
    heap = []
    up_rows = cand_rows = None
    states = {}
    taken = set()
    while True:
        if heap and (i == n or heap[0][:2] < (-vals[i], keys[i])):
            negv, k, sc, m = heapq.heappop(heap)
        elif i < n:
            negv, k, sc, m = -vals[i], keys[i], scores[i], costs[i]
            i += 1
        else:
            break
        if k in taken:
            continue
        s = k // hw
        st = states.get(s)
        if st is not None:
            m = st.marginal(k)
            if sc / max(m, 1.0) > -negv:
                continue  # stale: a newer entry carries the current value
        if spent + m > budget:
            continue
        spent += m
        taken.add(k)
        if m == 0:
            continue  # nothing newly counted: no cost changes
        if st is None:
            if up_rows is None:
                up_rows = Slices(up, ["d", "key"], hw)
                cand_rows = Slices(cand, ["key", "score"], hw)
            st = states[s] = SceneState(*up_rows.of(s), *cand_rows.of(s))
        for k2 in st.take(k):
            sc2 = st.score.get(k2)
            if sc2 is None or k2 in taken:
                continue  # score <= 0, selected in a chunk, or taken
            m2 = st.marginal(k2)
            if spent + m2 <= budget:
                heapq.heappush(heap, (-(sc2 / max(m2, 1.0)), k2, sc2, m2))
    return taken, spent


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
    taken, spent = walk(zip(ranked["s"].to_list(), ranked["ccost"].to_list()), budget)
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
    runs = []
    identical = None
    for k in range(ARGS.runs):
        timings = {}
        t = time.perf_counter()
        got, spent, info = select(ARGS.data, ARGS.budget, ARGS.min_actors, timings)
        runs.append(time.perf_counter() - t)
        same = got == expected
        if identical is None:
            print(
                f"polars: {len(got)} regions, spend {spent:.2f}, {info}; Tessera: {len(expected)} regions; "
                f"identical: {same}",
                flush=True,
            )
        identical = same if identical is None else identical and same
        if not same:
            print(
                f"polars: run {k + 1}: DIFFERENT batch: {len(got - expected)} regions only here, "
                f"{len(expected - got)} only in Tessera's; e.g. {sorted(got ^ expected)[:5]}",
                file=sys.stderr,
            )
            sys.exit(1)
        if ARGS.verbose:
            phases = json.dumps({p: round(v, 3) for p, v in timings.items()})
            print(f"polars: run {k + 1}: {runs[-1]:.3f} s {phases}")
    result = {
        "peer": "polars",
        "version": pl.__version__,
        "scenes": n_scenes,
        "budget": ARGS.budget,
        "min_actors": ARGS.min_actors,
        "threads": ARGS.threads,
        "regions": len(expected),
        "median_s": round(statistics.median(runs), 4),
        "min_s": round(min(runs), 4),
        "max_s": round(max(runs), 4),
        "runs": [round(r, 4) for r in runs],
        "identical": identical,
        "peak_rss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
