"""Runs every recipe of docs/analytics.md in a demo's output directory and checks each result
against a second computation (pyarrow, row by row) and against the demo's comparison.json.

    python tests/readers/run_recipes.py docs/analytics.md DEMO_OUT

Exits non-zero naming the first recipe that fails or disagrees. The recipes run as written:
SQL blocks through DuckDB, Python blocks with `exec` (their answer in `result`), the working
directory being DEMO_OUT.
"""

from __future__ import annotations

import glob
import json
import math
import os
import re
import sys
from collections import Counter, defaultdict

import duckdb
import pyarrow.parquet as pq

BLOCK = re.compile(r"```(sql|python) recipe=(\w+)\n(.*?)```", re.S)
EXPECTED = ["top_regions", "top_scenes", "score_distribution", "spend_by_class", "action_share", "estimated_vs_true"]


def rows(result) -> list[dict]:
    """Any recipe's answer (DuckDB relation, Polars or pandas frame, Arrow table) as rows."""
    if hasattr(result, "arrow"):  # a DuckDB relation
        result = result.arrow()
    if hasattr(result, "to_arrow"):  # Polars
        result = result.to_arrow()
    if hasattr(result, "read_all"):  # a RecordBatchReader
        result = result.read_all()
    return result.to_pylist()


def run(kind: str, code: str):
    if kind == "sql":
        return rows(duckdb.sql(code))
    scope: dict = {}
    exec(compile(code, "<recipe>", "exec"), scope)
    assert "result" in scope, "a Python recipe must leave its answer in `result`"
    return rows(scope["result"])


def table(pattern: str, columns=None) -> list[dict]:
    """The reference reader: every file of the glob, one by one, with pyarrow.parquet."""
    files = sorted(glob.glob(pattern))
    assert files, f"no files match {pattern}"
    out = []
    for f in files:
        t = pq.read_table(f, columns=columns)
        for r in t.to_pylist():
            parts = dict(p.split("=", 1) for p in f.split(os.sep) if "=" in p)
            r.update({"_" + k: v for k, v in parts.items()})
            r["_file"] = f
            out.append(r)
    return out


def close(a: float, b: float, what: str) -> None:
    assert math.isclose(a, b, rel_tol=1e-5, abs_tol=1e-6), f"{what}: {a} != {b}"


def value(score: float, cost: float) -> float:
    return score / max(cost, 1.0)


def check_top_regions(got):
    ref = table("dataset/regions/*/*/*.parquet", ["scene_id", "region_row", "region_col", "pred_entropy", "est_cost"])
    ref.sort(key=lambda r: (-value(r["pred_entropy"], r["est_cost"]), r["scene_id"], r["region_row"], r["region_col"]))
    assert len(got) == 10
    for g, r in zip(got, ref[:10]):
        assert (g["scene_id"], g["region_row"], g["region_col"]) == (r["scene_id"], r["region_row"], r["region_col"]), (g, r)
        close(g["value"], value(r["pred_entropy"], r["est_cost"]), "region value")


def check_top_scenes(got):
    ref = table("dataset/scenes/*/*/*.parquet", ["scene_id", "pred_entropy", "est_cost"])
    ref.sort(key=lambda r: (-value(r["pred_entropy"], r["est_cost"]), r["scene_id"]))
    assert [g["scene_id"] for g in got] == [r["scene_id"] for r in ref[:10]]
    for g, r in zip(got, ref):
        close(g["value"], value(r["pred_entropy"], r["est_cost"]), "scene value")
        assert g["model"] == r["_model"] and str(g["date"]) == r["_date"], (g, r)


def check_score_distribution(got):
    by = defaultdict(list)
    for r in table("dataset/regions/*/*/*.parquet", ["pred_entropy"]):
        by[(r["_model"], r["_date"])].append(r["pred_entropy"])
    assert {(g["model"], str(g["date"])) for g in got} == set(by), (got, list(by))
    for g in got:
        xs = sorted(by[(g["model"], str(g["date"]))])
        assert g["regions"] == len(xs)
        close(g["mean"], sum(xs) / len(xs), "mean")
        close(g["max"], xs[-1], "max")
        for q in (0.5, 0.9, 0.99):  # linear interpolation, as quantile_cont
            h = (len(xs) - 1) * q
            lo, hi = math.floor(h), math.ceil(h)
            close(g[f"p{round(q * 100)}"], xs[lo] + (h - lo) * (xs[hi] - xs[lo]), f"p{q}")


def comparison() -> dict:
    with open("comparison.json") as f:
        return {r["strategy"]: r for r in json.load(f)}


def check_spend_by_class(got):
    per_batch = Counter()
    per_strategy = Counter()
    for g in got:
        assert g["class"] in ("vehicle", "pedestrian", "cyclist"), g
        per_batch[g["batch_id"]] += g["actors"]
        per_strategy[g["strategy"]] += g["actors"]
    true = Counter()
    for r in table("*/ledger/*.parquet", ["batch_id", "true_cost"]):
        true[r["batch_id"]] += r["true_cost"]
    # With the paper's cost model every actor costs one unit: a batch paid for what it bought.
    for batch, cost in true.items():
        close(per_batch.get(batch, 0), cost, f"batch {batch} actors vs true cost")
    for strategy, r in comparison().items():
        assert per_strategy[strategy] == r["actors"], (strategy, per_strategy[strategy], r["actors"])


def check_action_share(got):
    shares = defaultdict(float)
    for g in got:
        shares[g["strategy"]] += g["share"]
    for strategy, r in comparison().items():
        close(shares[strategy], 1.0, f"{strategy} shares sum")
        stationary = sum(g["share"] for g in got if g["strategy"] == strategy and g["action"] == "stationary")
        close(1.0 - stationary, r["moving_share"], f"{strategy} moving share")
        actors = sum(g["actors"] for g in got if g["strategy"] == strategy)
        assert actors == r["actors"], (strategy, actors, r["actors"])


def check_estimated_vs_true(got):
    c = comparison()
    total = Counter()
    estimated = Counter()
    for g in got:
        total[g["strategy"]] += g["true"]
        estimated[(g["strategy"], g["iteration"])] += g["estimated"]
        close(g["ratio"], g["true"] / max(g["estimated"], 1.0), "ratio")
    for strategy, r in c.items():
        close(total[strategy], r["cost"], f"{strategy} true cost")
        for it in r["iterations"]:
            close(estimated[(strategy, it["iteration"])], it["estimated"], f"{strategy} it{it['iteration']} estimate")


def main() -> int:
    doc, out = sys.argv[1], sys.argv[2]
    with open(doc) as f:
        blocks = BLOCK.findall(f.read())
    names = [name for _, name, _ in blocks]
    assert names == EXPECTED, f"recipes in {doc}: {names}, expected {EXPECTED}"
    os.chdir(out)
    for kind, name, code in blocks:
        try:
            got = run(kind, code)
            assert got, "an empty answer"
            globals()[f"check_{name}"](got)
        except Exception as e:  # noqa: BLE001 - report which recipe, then fail
            print(f"recipe {name} ({kind}): {type(e).__name__}: {e}", file=sys.stderr)
            return 1
        print(f"recipe {name}: {len(got)} rows, checked")
    return 0


if __name__ == "__main__":
    sys.exit(main())
