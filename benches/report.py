"""Writes benches/RESULTS.md from one run of `benches/run`.

Usage: report.py RESULTS_DIR > benches/RESULTS.md

Reads, from RESULTS_DIR (target/bench-results): `steps` (each step's status and seconds) and
`<step>.log` (what the step printed); and criterion's estimates under target/criterion. A
step reports machine-readable results as lines `RESULT {json}` (a key "target" marks a
target: value, goal, ok) or, for the Python peers, as a final JSON line with a key "peer";
every markdown table a step printed is copied into its section as it is.
"""

import datetime
import json
import os
import platform
import subprocess
import sys
from importlib import metadata

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

STEPS = [
    ("criterion-entropy", "Anchor entropy kernel (criterion)"),
    ("criterion-scoring", "Region scoring per standard scene, with its floors (criterion)"),
    ("criterion-parquet", "Parquet encode and decode of the score tables (criterion)"),
    ("criterion-kcenter", "k-center greedy, 100,000 × 128, k = 1,000 (criterion)"),
    ("pipeline", "End to end vs scoring alone; numpy scoring per core"),
    ("transport", "Transport: iceoryx2 vs Unix socket vs in-process"),
    ("python-pipeline", "The whole pipeline in Python (numpy, Unix sockets, pyarrow) vs Tessera"),
    ("aggregate-duckdb", "Per-region aggregation in DuckDB"),
    ("aggregate-polars", "Per-region aggregation in Polars"),
    ("selection", "Selection at paper scale from Parquet"),
    ("select-peers", "The fine-grained greedy in Polars and DuckDB (identical batch)"),
    ("selection-growth", "Growth of the selection, 10K to 1M scenes"),
    ("kcenter-dump", "k-center greedy: Tessera's picks and timing for the numpy peer"),
    ("kcenter-numpy", "k-center greedy in numpy (identical picks)"),
    ("growth", "Growth of the aggregation, 10K to 1M scenes"),
]


def sh(*cmd):
    try:
        return subprocess.run(cmd, capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        return "?"


def machine():
    model, cores = "?", os.cpu_count()
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            model = line.split(":", 1)[1].strip()
            break
    mem = "?"
    for line in open("/proc/meminfo"):
        if line.startswith("MemTotal"):
            mem = f"{int(line.split()[1]) / 2**20:.1f} GiB"
    flags = open("/proc/cpuinfo").read()
    isa = "avx512f" if "avx512f" in flags else "avx2" if "avx2" in flags else "baseline"
    return model, cores, mem, isa


def versions():
    out = {"rustc": sh("rustc", "--version"), "python": platform.python_version()}
    for pkg in ("numpy", "pyarrow", "duckdb", "polars", "iceoryx2"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    lock = open(os.path.join(ROOT, "Cargo.lock")).read().split("[[package]]")
    for crate in ("iceoryx2", "arrow-array", "parquet", "rayon", "crossbeam-channel"):
        for block in lock:
            if f'\nname = "{crate}"\n' in block:
                out[crate] = block.split('version = "', 1)[1].split('"', 1)[0]
                break
    return out


def criterion_rows():
    """(id, median ns, low, high, throughput) for every criterion benchmark of this run."""
    base = os.path.join(ROOT, "target", "criterion")
    rows = []
    for d, _, files in os.walk(base):
        if os.path.basename(d) != "new" or "estimates.json" not in files:
            continue
        est = json.load(open(os.path.join(d, "estimates.json")))["median"]
        bench = json.load(open(os.path.join(d, "benchmark.json")))
        tp = bench.get("throughput") or {}
        rows.append((
            bench["full_id"],
            est["point_estimate"],
            est["confidence_interval"]["lower_bound"],
            est["confidence_interval"]["upper_bound"],
            tp,
        ))
    return sorted(rows)


def fmt_ns(ns):
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("µs", 1e3)):
        if ns >= scale:
            return f"{ns / scale:.3g} {unit}"
    return f"{ns:.3g} ns"


def fmt_tp(ns, tp):
    if "Elements" in tp:
        return f"{tp['Elements'] / ns * 1e9:,.0f} elem/s"
    if "Bytes" in tp:
        return f"{tp['Bytes'] / ns:.2f} GB/s"
    return ""


def results(log):
    """RESULT lines, JSON lines (the selection bench) and peer JSON lines of a log."""
    out = []
    for line in log.splitlines():
        line = line.strip()
        for prefix in ("RESULT {", "JSON {"):
            if line.startswith(prefix):
                try:
                    out.append(json.loads(line[len(prefix) - 1:]))
                except json.JSONDecodeError:
                    pass
        if line.startswith("{") and '"peer"' in line:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                pass
    return out


def tables(log):
    """The markdown tables (and the headings or bullet lines right before them) of a log."""
    out, block = [], []
    for line in log.splitlines():
        if line.startswith("|"):
            block.append(line)
        else:
            if block:
                out.append("\n".join(block))
                block = []
    if block:
        out.append("\n".join(block))
    return out


def criterion_targets(rows):
    by_id = {r[0]: r for r in rows}
    kernel = [r for k, r in by_id.items() if k.startswith("standard_scene/floor/entropy_kernel")]
    full = by_id.get("standard_scene/score/one_core")
    out = []
    if kernel and full:
        ratio = full[1] / kernel[0][1]
        out.append({"target": "region scoring / bare entropy kernel, one core", "value": ratio,
                    "goal": "<= 1.3", "ok": ratio <= 1.3})
    return out


def target(name, value, goal, ok):
    return {"target": name, "value": value, "goal": goal, "ok": ok}


def derived_targets(logs):
    """Targets computed from the steps' JSON (peers beside Tessera)."""
    out = []
    alone = [r for r in results(logs["pipeline"]) if r.get("what") == "scoring_alone_scenes_per_s"]
    for r in results(logs["python-pipeline"]):
        if r.get("peer") == "python-pipeline" and "ratio" in r:
            out.append(target("whole pipeline: Tessera / Python (numpy, Unix sockets, pyarrow)", r["ratio"],
                              ">= 5", r["ratio"] >= 5 and r.get("checked", False)))
    for step in ("aggregate-duckdb", "aggregate-polars"):
        for r in results(logs[step]):
            if r.get("peer") in ("duckdb", "polars") and r.get("ok") and alone and "scenes_per_s" in r:
                v = alone[0]["median"] / r["scenes_per_s"]
                out.append(target(f"per-region aggregation: Tessera scoring / {r['peer']} (same cores)", v,
                                  "ahead (> 1)", v > 1))
    for r in results(logs["select-peers"]):
        for name, p in (r.get("peers") or {}).items():
            goal = 3 if name == "polars" else 5
            out.append(target(f"fine selection at paper scale: {name} / Tessera (identical batch)", p["ratio"],
                              f">= {goal}", p["ratio"] >= goal and bool(p.get("identical"))))
    for r in results(logs["selection"]):
        if r.get("strategy") == "fine" and r.get("scenes") == 100000:
            out.append(target("fine selection at paper scale from Parquet, seconds", r["median_s"], "< 2",
                              r["median_s"] < 2))
    growth = {}
    for r in results(logs["selection-growth"]):
        if r.get("bench") == "paper_scale" and "us_per_scene" in r:
            growth.setdefault(r["strategy"], {})[r["scenes"]] = r["us_per_scene"]
    for strategy, by_n in growth.items():
        if len(by_n) > 1:
            sizes = sorted(by_n)
            worst = max(by_n[n] / by_n[sizes[0]] for n in sizes)
            # The growth target is the fine selection's; the others are reported.
            if strategy == "fine":
                out.append(target(f"{strategy} selection growth: time per scene, worst / smallest size", worst,
                                  "<= 1.25", worst <= 1.25))
            else:
                out.append(target(f"{strategy} selection growth: time per scene, worst / smallest size", worst,
                                  "reported (no target)", None))
    for r in results(logs["kcenter-numpy"]):
        t = r.get("tessera_select_s_in_dump")
        if isinstance(t, list) and t:
            t = sorted(t)[len(t) // 2]
        if r.get("peer") == "numpy-kcenter" and t:
            v = r["median_s"] / t
            out.append(target("k-center greedy: numpy / Tessera (identical picks)", v, ">= 20",
                              v >= 20 and bool(r.get("identical"))))
    return out


def main():
    res_dir = sys.argv[1]
    steps = {}
    for line in open(os.path.join(res_dir, "steps")):
        name, status, secs = line.split()
        steps[name] = (status, int(secs))
    logs = {}
    for name, _ in STEPS:
        path = os.path.join(res_dir, f"{name}.log")
        logs[name] = open(path, errors="replace").read() if os.path.exists(path) else ""
    model, cores, mem, isa = machine()
    ver = versions()
    crit = criterion_rows()
    commit_file = os.path.join(res_dir, "commit")
    commit = open(commit_file).read().strip() if os.path.exists(commit_file) else "?"
    rerun_file = os.path.join(res_dir, "rerun")
    reruns = [line.split() for line in open(rerun_file)] if os.path.exists(rerun_file) else []
    # A step re-run more than once: its latest run is the one whose log the report reads.
    latest = {name: commit for name, commit in reruns}
    reruns = [(name, latest[name]) for name in dict.fromkeys(name for name, _ in reruns)]
    w = sys.stdout.write
    w("# Benchmark results\n\n")
    w(f"Written by `benches/run` on {datetime.date.today().isoformat()} at commit `{commit}`; every number "
      "below comes from that one run (medians, with spreads where a step repeats). Machine: "
      f"{model}, {cores} vCPU, {mem}, SIMD path `{isa}`; kernel {platform.release()}. The machine is "
      "shared and noisy: treat differences under ~30 % as noise, and compare ratios measured side "
      "by side rather than absolute rates across runs.\n\n")
    w("Versions: " + ", ".join(f"{k} {v}" for k, v in ver.items()) + ".\n\n")
    if reruns:
        w("Re-run after the full run (`benches/run --only …`), at a later commit: "
          + ", ".join(f"`{name}` at `{c}`" for name, c in reruns)
          + ". Their ratios are still side by side within the step.\n\n")

    w("## Targets\n\n| target | measured | goal | met |\n|---|---:|---|---|\n")
    targets = criterion_targets(crit)
    for name, _ in STEPS:
        targets += [r for r in results(logs[name]) if "target" in r]
    targets += derived_targets(logs)
    for t in targets:
        met = "—" if t["ok"] is None else "yes" if t["ok"] else "**no**"
        w(f"| {t['target']} | {t['value']:.3g} | {t['goal']} | {met} |\n")
    w("\n")
    notes = os.path.join(ROOT, "benches", "notes.md")
    if os.path.exists(notes):
        w(open(notes).read().rstrip() + "\n\n")

    w("## Steps\n\n| step | status | seconds |\n|---|---|---:|\n")
    for name, _ in STEPS:
        status, secs = steps.get(name, ("not run", 0))
        w(f"| {name} | {status} | {secs} |\n")
    w("\n")

    if crit:
        w("## Criterion benchmarks (median, 95 % interval of the median)\n\n")
        w("| benchmark | median | interval | throughput |\n|---|---:|---|---:|\n")
        for bid, med, lo, hi, tp in crit:
            w(f"| {bid} | {fmt_ns(med)} | {fmt_ns(lo)} – {fmt_ns(hi)} | {fmt_tp(med, tp)} |\n")
        w("\n")

    for name, title in STEPS:
        if name.startswith("criterion-"):
            continue
        w(f"## {title}\n\n`{name}`: {steps.get(name, ('not run', 0))[0]}.\n\n")
        for t in tables(logs[name]):
            w(t + "\n\n")
        peers = [r for r in results(logs[name]) if "peer" in r]
        for p in peers:
            w("- `" + json.dumps(p) + "`\n")
        if peers:
            w("\n")


if __name__ == "__main__":
    main()
