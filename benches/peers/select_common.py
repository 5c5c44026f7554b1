"""What the two peers of `tessera select` (`select_polars.py`, `select_duckdb.py`) share, and
the selection both reproduce.

Both read the committed Parquet score tables (`DIR/{scenes,regions,detections}/model=<v>/date=<d>/`)
and reproduce Tessera's default fine-grained selection exactly (see
`benches/peers/README-select.md`):

* strategy `fine`, criterion `prediction` (region column `pred_entropy`), M = `--min-actors`
  (default 5), ranking `score`, fill on; the paper's cost model (1 per actor, no overheads,
  `min_cost` 1); no ledger (nothing labeled before); one model version.
* M-chunk per scene: repeatedly the scene's region of highest marginal value
  `score / max(marginal cost, 1)` (marginal cost: detections touching the region not counted
  yet; ties by lower cell) until `min(M, U)` new actors are covered (`U`: the scene's
  detections touching some region); at least one region; candidates have a positive score
  or an uncounted detection.
* Walk: scenes by scene score (sum of all region scores) descending, then scene id; a chunk
  with score <= 0 or no region is skipped; a chunk that fits the remaining budget is taken,
  one that does not is skipped (skip-and-continue).
* Fill: the region-level lazy greedy (value desc, scene id, cell) over the opened scenes with
  what is left, marginal costs updated as regions are taken.

M = 0 (`--min-actors 0`) is the same region greedy over every scene (no chunks, no walk).

Every run's batch is compared with the batch Tessera wrote (`--batch`: the `<batch_id>.parquet`
or `.jsonl` of `tessera select`, or the file the `paper_scale` bench kept) before its time is
printed: the same set of (scene_id, region_row, region_col). Exits 1 if it differs.

Shared here, plain Python that imports no engine (the Polars peer parses its arguments before
Polars is imported, to set POLARS_MAX_THREADS):

* the command line (`parse_args`) and the committed Parquet files of a table (`files`);
* the walk over the ranked chunks (`walk`);
* the fill's lazy greedy (`lazy_greedy`): the engine's sorted list of the candidates that
  fit, merged with a heap of the regions whose cost fell, with the per-scene state of
  uncounted detections (`SceneState`) built from the engine's tables when first needed;
* the timed runs, the check of every run's batch, the progress lines and the final JSON line
  (`run_peer`).

The engine's part (the scan, the chunk rounds, the ranking, the candidate tables, reading
Tessera's batch) is in each peer.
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


def parse_args(doc, threads_help):
    """The peers' command line; `doc`: the peer's docstring (its first line is the description)."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--data", required=True, help="dataset directory (scenes/, regions/, detections/)")
    ap.add_argument("--batch", required=True, help="Tessera's batch (.parquet or .jsonl) to compare with")
    ap.add_argument("--budget", type=float, default=20000.0)
    ap.add_argument("--min-actors", type=int, default=5, help="sparsity regularizer M (0: unconstrained)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--model", help="model version (default: the only one in the dataset)")
    ap.add_argument("--threads", type=int, default=2, help=threads_help)
    ap.add_argument("--verbose", action="store_true", help="per-phase times of every run")
    return ap.parse_args()


def files(data, table, model, who):
    """The committed Parquet files of one table and model version (hidden names skipped);
    `who` names the peer in error messages."""
    models = sorted(glob.glob(os.path.join(data, table, "model=*")))
    if model is not None:
        models = [m for m in models if os.path.basename(m) == f"model={model}"]
    if len(models) != 1:
        where = os.path.join(data, table)
        sys.exit(f"{who}: need exactly one model partition under {where}, found {models}")
    out = sorted(
        f
        for f in glob.glob(os.path.join(models[0], "**", "*.parquet"), recursive=True)
        if not any(part.startswith((".", "_")) for part in os.path.relpath(f, models[0]).split(os.sep))
    )
    if not out:
        sys.exit(f"{who}: no Parquet files under {models[0]}")
    return out


def walk(ranked_cost, budget):
    """Skip-and-continue over (s, chunk cost) in rank order: the scenes taken, the spend."""
    spent, taken = 0.0, []
    for s, cost in ranked_cost:
        if spent + cost <= budget:
            spent += cost
            taken.append(s)
    return taken, spent


class SceneState:
    """Uncounted detections and candidate scores of one scene, for the fill's cost updates:
    from its uncounted (key, d) pairs and its candidates' (key, score) pairs."""

    def __init__(self, det_rows, cand_rows):
        self.keys_of = {}
        self.dets_of = {}
        for k, d in det_rows:
            self.keys_of.setdefault(d, []).append(k)
            self.dets_of.setdefault(k, []).append(d)
        self.counted = set()
        self.score = dict(cand_rows)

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


def lazy_greedy(fits, spent, budget, hw, scene_state):
    """The lazy region greedy (value desc, then key = scene index * H*W + cell; a region that
    does not fit is dropped until its cost falls). Returns the picked keys and the spend.

    `fits`: the selectable positive-score regions in scope whose current marginal cost fits
    (cost + spent <= budget), as (key, value, score, cost) rows sorted by value desc, then key
    (the engine sorts them; any iterable). They are walked merged with a heap of the regions
    whose cost fell since (pushed again with their new value; the older entry is then stale
    and skipped). A scene's costs only change when one of its regions with uncounted
    detections is taken: only then is its state built, `scene_state(s)` -> `SceneState`."""
    fits = iter(fits)
    nxt = next(fits, None)
    heap = []
    states = {}
    taken = set()
    while True:
        if heap and (nxt is None or heap[0][:2] < (-nxt[1], nxt[0])):
            negv, k, sc, m = heapq.heappop(heap)
        elif nxt is not None:
            k, v, sc, m = nxt
            negv = -v
            nxt = next(fits, None)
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
            st = states[s] = scene_state(s)
        for k2 in st.take(k):
            sc2 = st.score.get(k2)
            if sc2 is None or k2 in taken:
                continue  # score <= 0, selected in a chunk, or taken
            m2 = st.marginal(k2)
            if spent + m2 <= budget:
                heapq.heappush(heap, (-(sc2 / max(m2, 1.0)), k2, sc2, m2))
    return taken, spent


def run_peer(peer, version, args, expected, n_scenes, select):
    """`args.runs` timed runs of `select(timings)` -> (set of (scene_id, region_row,
    region_col), spend, info), each filling `timings` with its phases. The first run's batch
    is printed beside Tessera's (`expected`); a run whose batch differs exits 1 (before any
    timing is printed). Last, the JSON line of the peer (`peer`, its engine `version`)."""
    runs = []
    identical = None
    for k in range(args.runs):
        timings = {}
        t = time.perf_counter()
        got, spent, info = select(timings)
        runs.append(time.perf_counter() - t)
        same = got == expected
        if identical is None:
            print(
                f"{peer}: {len(got)} regions, spend {spent:.2f}, {info}; Tessera: {len(expected)} regions; "
                f"identical: {same}",
                flush=True,
            )
        identical = same if identical is None else identical and same
        if not same:
            print(
                f"{peer}: run {k + 1}: DIFFERENT batch: {len(got - expected)} regions only here, "
                f"{len(expected - got)} only in Tessera's; e.g. {sorted(got ^ expected)[:5]}",
                file=sys.stderr,
            )
            sys.exit(1)
        if args.verbose:
            phases = json.dumps({p: round(v, 3) for p, v in timings.items()})
            print(f"{peer}: run {k + 1}: {runs[-1]:.3f} s {phases}")
    result = {
        "peer": peer,
        "version": version,
        "scenes": n_scenes,
        "budget": args.budget,
        "min_actors": args.min_actors,
        "threads": args.threads,
        "regions": len(expected),
        "median_s": round(statistics.median(runs), 4),
        "min_s": round(min(runs), 4),
        "max_s": round(max(runs), 4),
        "runs": [round(r, 4) for r in runs],
        "identical": identical,
        "peak_rss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
    }
    print(json.dumps(result))
