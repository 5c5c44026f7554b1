"""The Python pipeline beside Tessera's, end to end on the same logs and cores, checked and timed.

One command gives both numbers of issue 8's pipeline target ("whole pipeline on both cores:
>= 5x the same pipeline written in Python"):

1. Prediction logs: `tessera sim --scenes N --predictions` into a temporary directory (or
   `--logs DIR`), split between the workers by hard links (file i to worker i mod W), exactly
   as `benches/pipeline.rs` does.
2. R runs, each timing both pipelines back to back (their order alternates run by run):
   * Tessera, as `benches/pipeline.rs` times it: `tessera aggregate --expect N` is started; once
     it prints its first status line the clock starts and the W `tessera worker replay`
     processes are spawned; the clock stops when the aggregator exits (everything committed).
   * Python: `aggregator.py --expect N` is started; once it prints that it is listening the
     clock starts and the W `worker.py` processes are spawned; the clock stops when the
     aggregator exits (its last Parquet file written, renamed and fsync'ed).
3. Check: the Python tables of the first run against Tessera's (first run's, or
   `--tessera-data DIR`): the same scenes, every region (float columns within
   |a - b| <= atol + rtol |b|, rtol = atol = 1e-5 by default; counts exactly), every scene's
   totals (same tolerance) and other columns (exactly), every detection (pred_entropy within the
   tolerance; box, centre cell and touched cells exactly) and the column names, types and
   nullability of the three schemas. Exit 1 on any mismatch.
4. Medians, spread (min..max), the ratio Python time / Tessera time, and a final JSON line
   `{"peer":"python-pipeline","scenes":N,"median_s":...,"scenes_per_s":...,"runs":[...],
   "checked":true, ...}` (with Tessera's median and the ratio as extra keys).

Usage: run.py [--scenes 2000] [--logs DIR] [--tessera-data DIR] [--runs 3] [--workers 2]
              [--mode fork|pool] [--roll-scenes 1024] [--tmp DIR] [--no-tessera] [--keep]
Environment: TESSERA (binary; default <repo>/target/release/tessera).
"""

import argparse
import glob
import json
import os
import shutil
import signal
import statistics
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
PY_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

REGION_KEYS = ["scene_id", "region_row", "region_col"]
# det_entropy_by_class is a list per region: compared value by value (same lengths required).
REGION_FLOATS = ["det_entropy", "det_entropy_by_class", "pred_entropy", "est_cost", "predicted_loss"]
REGION_EXACT = ["model_version", "est_actors"]
SCENE_FLOATS = ["det_entropy", "pred_entropy", "predicted_loss", "est_cost"]
SCENE_EXACT = ["model_version", "log_id", "timestamp", "worker_id", "sequence", "grid_rows", "grid_cols",
               "extent_x_min", "extent_x_max", "extent_y_min", "extent_y_max", "anchor_rows", "anchor_cols",
               "num_detections", "embedding", "scene_key"]
DET_KEYS = ["scene_id", "det_id"]
DET_FLOATS = ["pred_entropy"]
DET_EXACT = ["model_version", "class", "score", "x", "y", "length", "width", "heading", "predicted_loss",
             "centre_row", "centre_col", "cells"]


def log(msg):
    print(msg, flush=True)


# --------------------------------------------------------------------------- data


def tpl_files(d):
    return sorted(glob.glob(os.path.join(d, "*.tpl")))


def count_records(path):
    """Complete records of one prediction log (framing only)."""
    n, size = 0, os.path.getsize(path)
    with open(path, "rb") as f:
        off = 16
        while off + 8 <= size:
            f.seek(off)
            (plen,) = struct.unpack("<Q", f.read(8))
            end = off + 8 + 192 + plen
            if end > size:
                break
            n += 1
            off = end + (-plen % 8)
    return n


def split_logs(files, root, workers):
    """Hard links (symlinks across file systems): file i goes to worker i mod W."""
    dirs = [root / f"half-{w}" for w in range(workers)]
    for d in dirs:
        d.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(files):
        dest = dirs[i % workers] / os.path.basename(f)
        try:
            os.link(f, dest)
        except OSError:
            os.symlink(os.path.abspath(f), dest)
    return dirs


# --------------------------------------------------------------------------- runs


class Proc:
    """A child whose stderr lines are collected by a thread."""

    def __init__(self, cmd, env=None, stderr_file=None):
        self.lines = []
        self.event = threading.Condition()
        full_env = dict(os.environ, **(env or {}))
        if stderr_file is None:
            # Its own process group, so that a kill also reaches the aggregator's children.
            self.p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, env=full_env, text=True, start_new_session=True)
            self.t = threading.Thread(target=self._read, daemon=True)
            self.t.start()
        else:
            self.p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                      stderr=stderr_file, env=full_env)
            self.t = None

    def _read(self):
        for line in self.p.stderr:
            with self.event:
                self.lines.append(line.rstrip("\n"))
                self.event.notify_all()
        with self.event:
            self.event.notify_all()

    def wait_line(self, prefix, deadline):
        with self.event:
            while True:
                if any(l.startswith(prefix) for l in self.lines):
                    return True
                if self.p.poll() is not None or time.monotonic() > deadline:
                    return False
                self.event.wait(0.01)

    def kill(self):
        """Kills this child (and, for the aggregator, its process group) and reaps it."""
        try:
            if self.t is not None:
                os.killpg(self.p.pid, signal.SIGKILL)
            elif self.p.poll() is None:
                self.p.kill()
        except ProcessLookupError:
            pass
        self.p.wait()


def reap(popen, grace=None):
    """Waits for a child with wait4; returns its CPU seconds (user + system, including its own
    reaped children) and records its exit code in the Popen. With `grace`, a child still running
    after that many seconds is killed."""
    until = None if grace is None else time.monotonic() + grace
    while True:
        pid, status, ru = os.wait4(popen.pid, 0 if until is None else os.WNOHANG)
        if pid:
            break
        if time.monotonic() > until:
            popen.kill()
            until = None
        else:
            time.sleep(0.005)
    popen.returncode = os.waitstatus_to_exitcode(status)
    return ru.ru_utime + ru.ru_stime


def timed_pipeline(agg_cmd, ready_prefix, worker_cmds, env, expect_text, log_dir, tag, timeout):
    """Starts the aggregator, waits until it is ready, clocks workers start -> aggregator exit.
    Returns (wall seconds, {"aggregator": CPU s, "workers": CPU s}); CPU times are user + system
    of each process and of its reaped children (the aggregator's scorers), start-up included."""
    deadline = time.monotonic() + timeout
    agg = Proc(agg_cmd, env)
    if not agg.wait_line(ready_prefix, deadline):
        agg.kill()
        raise RuntimeError(f"{tag}: aggregator never became ready: {agg.lines[-5:]}")
    t0 = time.perf_counter()
    workers = []
    for w, cmd in enumerate(worker_cmds):
        f = open(log_dir / f"{tag}-worker-{w}.log", "wb")
        workers.append((Proc(cmd, env, stderr_file=f), f))
    # Block in wait4 (exact end time, no polling on the measured cores, the process's own CPU
    # time); a watchdog thread kills the aggregator's process group at the deadline.
    timed_out = threading.Event()

    def watchdog():
        timed_out.set()
        try:
            os.killpg(agg.p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    timer = threading.Timer(max(0.0, deadline - time.monotonic()), watchdog)
    timer.start()
    agg_cpu = reap(agg.p)
    secs = time.perf_counter() - t0
    timer.cancel()
    if timed_out.is_set():
        for p, f in workers:
            p.kill()
            f.close()
        raise RuntimeError(f"{tag}: timed out after {timeout} s; killed the children")
    agg.t.join(5)
    worker_cpu = 0.0
    for p, f in workers:
        worker_cpu += reap(p.p, grace=10.0)
        f.close()
    cpu = {"aggregator": agg_cpu, "workers": worker_cpu}
    last = agg.lines[-1] if agg.lines else ""
    if agg.p.returncode != 0 or expect_text not in last:
        raise RuntimeError(f"{tag}: aggregator exit {agg.p.returncode}, last lines {agg.lines[-5:]}")
    return secs, cpu


def tessera_run(tessera, root, halves, n, run, roll, timeout):
    out = root / f"tessera-{run}"
    service = f"pyb{os.getpid()}r{run}"
    agg = [tessera, "aggregate", "--out", str(out), "--service", service, "--expect", str(n),
           "--roll-scenes", str(roll)]
    workers = [[tessera, "worker", "--service", service, "--worker-id", str(w), "replay", "--data", str(d)]
               for w, d in enumerate(halves)]
    secs, cpu = timed_pipeline(agg, "aggregate:", workers, {}, f"; {n} scenes committed", root,
                               f"tessera-{run}", timeout)
    return secs, cpu, out


def python_run(root, halves, n, run, roll, mode, timeout):
    out = root / f"python-{run}"
    sock = root / f"agg-{run}.sock"
    py = sys.executable
    agg = [py, str(HERE / "aggregator.py"), "--socket", str(sock), "--out", str(out), "--workers",
           str(len(halves)), "--expect", str(n), "--mode", mode, "--roll-scenes", str(roll)]
    workers = [[py, str(HERE / "worker.py"), "--socket", str(sock), "--worker-id", str(w), str(d)]
               for w, d in enumerate(halves)]
    secs, cpu = timed_pipeline(agg, "aggregator: listening", workers, PY_ENV, f"; {n} scenes committed", root,
                               f"python-{run}", timeout)
    return secs, cpu, out


def python_scoring_one_core(files, limit, rows_cols=(20, 20)):
    """Diagnostics: the Python scorer alone on this process's core over in-memory messages
    (like benches/pipeline.rs's per-core figure): scenes/s of `Scorer.score` and of
    `build_tables` (rows only, no Parquet)."""
    sys.dont_write_bytecode = True
    sys.path.insert(0, str(HERE))
    import aggregator  # noqa: PLC0415

    msgs = []
    for path in files:
        buf = np.fromfile(path, np.uint8)
        off = 16
        while off + 8 <= len(buf) and len(msgs) < limit:
            plen = int(buf[off : off + 8].view("<u8")[0])
            raw = np.empty(192 + plen + 64, np.uint8)
            start = -raw.ctypes.data % 64
            m = raw[start : start + 192 + plen]
            m[:] = buf[off + 8 : off + 8 + 192 + plen]
            msgs.append(m)
            off += 8 + 192 + plen + (-plen % 8)
        if len(msgs) >= limit:
            break
    scorer = aggregator.Scorer(*rows_cols)
    for m in msgs[:20]:
        scorer.score(m, len(m))
    t = time.perf_counter()
    scored = [scorer.score(m, len(m)) for m in msgs]
    score_s = time.perf_counter() - t
    t = time.perf_counter()
    aggregator.build_tables(scored, *rows_cols)
    build_s = time.perf_counter() - t
    return len(msgs), len(msgs) / score_s, len(msgs) / build_s


# --------------------------------------------------------------------------- check


def read_table(root, table):
    files = sorted(
        p for p in glob.glob(os.path.join(root, table, "**", "*.parquet"), recursive=True)
        if not os.path.basename(p).startswith(".")
    )
    if not files:
        raise RuntimeError(f"{root}: no {table} files")
    tables = [pq.read_table(f) for f in files]
    return pa.concat_tables(tables), len(files)


def schema_shape(schema):
    return [(f.name, str(f.type), f.nullable) for f in schema]


def compare(py_root, ts_root, rtol, atol):
    """Returns (ok, lines of findings)."""
    ok, out = True, []

    def fail(msg):
        nonlocal ok
        ok = False
        out.append("MISMATCH " + msg)

    for table, keys, floats, exact in (
        ("scenes", ["scene_id"], SCENE_FLOATS, SCENE_EXACT),
        ("regions", REGION_KEYS, REGION_FLOATS, REGION_EXACT),
        ("detections", DET_KEYS, DET_FLOATS, DET_EXACT),
    ):
        a, fa = read_table(py_root, table)
        b, fb = read_table(ts_root, table)
        if schema_shape(a.schema) != schema_shape(b.schema):
            fail(f"{table}: schemas differ:\n  python  {schema_shape(a.schema)}\n  tessera {schema_shape(b.schema)}")
            continue
        meta_same = a.schema.equals(b.schema, check_metadata=True)
        if a.num_rows != b.num_rows:
            fail(f"{table}: {a.num_rows} rows (python) vs {b.num_rows} (tessera)")
            continue
        sort = [(k, "ascending") for k in keys]
        a, b = a.sort_by(sort), b.sort_by(sort)
        for k in keys:
            if not a[k].equals(b[k]):
                fail(f"{table}: key column {k} differs (different scenes or rows)")
        worst = []
        for c in floats:
            x, y = a[c], b[c]
            row_of = None  # flat value index -> row, for list columns
            if pa.types.is_list(x.type):
                lengths = pc.list_value_length(x)
                if not lengths.equals(pc.list_value_length(y)):
                    fail(f"{table}.{c}: list lengths differ")
                    continue
                row_of = np.repeat(np.arange(len(lengths)), lengths.to_numpy(zero_copy_only=False))
                x, y = pc.list_flatten(x), pc.list_flatten(y)
            x = x.to_numpy().astype(np.float64)
            y = y.to_numpy().astype(np.float64)
            err = np.abs(x - y)
            bad = err > atol + rtol * np.abs(y)
            rel = float((err / np.maximum(np.abs(y), 1e-12)).max()) if len(y) else 0.0
            worst.append(f"{c} max abs {float(err.max()) if len(err) else 0:.1e} rel {rel:.1e}")
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                r = i if row_of is None else int(row_of[i])
                fail(f"{table}.{c}: {int(bad.sum())} values beyond tolerance, e.g. row {r} "
                     f"(keys {[a[k][r].as_py() for k in keys]}): python {x[i]!r} tessera {y[i]!r}")
        for c in exact:
            if not a[c].equals(b[c]):
                neq = pc.invert(pc.fill_null(pc.equal(a[c], b[c]), False)) if not pa.types.is_list(a[c].type) else None
                where = ""
                if neq is not None:
                    idx = np.flatnonzero(neq.to_numpy(zero_copy_only=False))
                    if len(idx):
                        i = int(idx[0])
                        where = f", e.g. keys {[a[k][i].as_py() for k in keys]}: {a[c][i]} vs {b[c][i]}"
                fail(f"{table}.{c} differs{where}")
        out.append(f"{table}: {a.num_rows} rows ({fa} python files, {fb} tessera files), schema "
                   f"{'identical incl. metadata' if meta_same else 'same columns/types, metadata differs'}; "
                   + "; ".join(worst))
    return ok, out


# --------------------------------------------------------------------------- main


def summary(label, secs, cpu, n):
    med = statistics.median(secs)
    agg = statistics.median(c["aggregator"] for c in cpu)
    wrk = statistics.median(c["workers"] for c in cpu)
    return (f"{label:8s} median {med:6.2f} s = {n / med:7.0f} scenes/s  (runs "
            + ", ".join(f"{s:.2f}" for s in secs) + f"; spread {min(secs):.2f}..{max(secs):.2f} s);"
            + f" median CPU: aggregator {agg / n * 1e3:.2f} ms/scene, workers {wrk / n * 1e3:.2f} ms/scene")


def total_cpu(cpu):
    return statistics.median(c["aggregator"] + c["workers"] for c in cpu)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=2000, help="scenes to simulate (without --logs)")
    ap.add_argument("--logs", help="existing prediction logs (tessera sim --predictions --out D: D/predictions)")
    ap.add_argument("--tessera-data", help="Tessera's committed tables for the same scenes (skips nothing: "
                    "Tessera is still timed unless --no-tessera)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mode", choices=("fork", "pool"), default="fork")
    ap.add_argument("--roll-scenes", type=int, default=1024)
    ap.add_argument("--rtol", type=float, default=1e-5)
    ap.add_argument("--atol", type=float, default=1e-5)
    ap.add_argument("--tmp", default=os.environ.get("TMPDIR", "/tmp"))
    ap.add_argument("--timeout", type=float, default=300.0, help="watchdog per pipeline run (s)")
    ap.add_argument("--no-tessera", action="store_true", help="do not time Tessera (needs --tessera-data)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory")
    args = ap.parse_args()
    tessera = os.environ.get("TESSERA", str(REPO / "target" / "release" / "tessera"))
    if not os.access(tessera, os.X_OK):
        sys.exit(f"{tessera} not found: build it first (cargo build --release) or set TESSERA")
    if args.no_tessera and not args.tessera_data:
        sys.exit("--no-tessera needs --tessera-data to check against")

    root = Path(args.tmp) / f"tessera-pypipe-{os.getpid()}"
    root.mkdir(parents=True)
    try:
        t = time.perf_counter()
        if args.logs:
            files = tpl_files(args.logs)
            if len(files) < args.workers:
                sys.exit(f"{args.logs} holds {len(files)} *.tpl logs, fewer than the {args.workers} workers")
            halves = split_logs(files, root, args.workers)
        else:
            # Scenes 0..N of the seeded pool, a contiguous share per worker (--first), so that
            # every worker has logs whatever N is; for N a multiple of 2000 this is exactly the
            # split of benches/pipeline.rs (1000-scene logs, file i to worker i mod 2).
            halves, first = [], 0
            for w in range(args.workers):
                share = args.scenes // args.workers + (w < args.scenes % args.workers)
                out = root / f"sim-{w}"
                subprocess.run([tessera, "sim", "--scenes", str(share), "--first", str(first), "--predictions",
                                "--out", str(out)], check=True, stderr=subprocess.DEVNULL)
                halves.append(out / "predictions")
                first += share
            files = [f for d in halves for f in tpl_files(d)]
        n = sum(count_records(f) for f in files)
        per = [sum(count_records(f) for f in tpl_files(d)) for d in halves]
        size = sum(os.path.getsize(f) for f in files)
        log(f"setup: {n} scenes in {len(files)} logs ({size / n / 1e3:.0f} KB per scene), split {per} between "
            f"{args.workers} workers, {time.perf_counter() - t:.1f} s; {os.cpu_count()} CPUs; "
            f"python {sys.version.split()[0]}, numpy {np.__version__}, pyarrow {pa.__version__}; mode {args.mode}")

        ts_secs, py_secs, ts_cpu, py_cpu = [], [], [], []
        reference = Path(args.tessera_data) if args.tessera_data else None
        py_first = None
        for run in range(args.runs):
            order = ["tessera", "python"] if run % 2 == 0 else ["python", "tessera"]
            if args.no_tessera:
                order = ["python"]
            line = [f"run {run}:"]
            for which in order:
                if which == "tessera":
                    s, cpu, out = tessera_run(tessera, root, halves, n, run, args.roll_scenes, args.timeout)
                    ts_secs.append(s)
                    ts_cpu.append(cpu)
                    if reference is None:
                        reference = out
                    elif out != reference:
                        shutil.rmtree(out, ignore_errors=True)
                else:
                    s, cpu, out = python_run(root, halves, n, run, args.roll_scenes, args.mode, args.timeout)
                    py_secs.append(s)
                    py_cpu.append(cpu)
                    if py_first is None:
                        py_first = out
                    else:
                        shutil.rmtree(out, ignore_errors=True)
                line.append(f"{which} {s:.2f} s ({n / s:.0f} scenes/s; CPU s: aggregator {cpu['aggregator']:.2f},"
                            f" workers {cpu['workers']:.2f})")
            log("  ".join(line))

        t = time.perf_counter()
        ok, findings = compare(py_first, reference, args.rtol, args.atol)
        log(f"check: python run 0 against {'--tessera-data' if args.tessera_data else 'tessera run 0'} "
            f"(tolerance |a-b| <= {args.atol:g} + {args.rtol:g}|b|), {time.perf_counter() - t:.1f} s:")
        for f in findings:
            log("  " + f)
        log("  " + ("all tables match" if ok else "TABLES DIFFER"))

        m, score_rate, build_rate = python_scoring_one_core(files, 500)
        log(f"diagnostics: python scorer alone, one core, {m} scenes in memory: {score_rate:.0f} scenes/s "
            f"(Scorer.score), rows of the three tables {build_rate:.0f} scenes/s (build_tables)")
        log(summary("python", py_secs, py_cpu, n))
        result = {"peer": "python-pipeline", "scenes": n, "median_s": round(statistics.median(py_secs), 4),
                  "scenes_per_s": round(n / statistics.median(py_secs), 1),
                  "runs": [round(s, 4) for s in py_secs], "checked": ok, "mode": args.mode,
                  "cpu_s": round(total_cpu(py_cpu), 3), "scorer_one_core_scenes_per_s": round(score_rate, 1),
                  "workers": args.workers}
        if ts_secs:
            log(summary("tessera", ts_secs, ts_cpu, n))
            ratio = statistics.median(py_secs) / statistics.median(ts_secs)
            cpu_ratio = total_cpu(py_cpu) / total_cpu(ts_cpu)
            log(f"ratio: Tessera is {ratio:.2f}x the Python pipeline (median wall time python / tessera; "
                f"issue 8 target >= 5x: {'met' if ratio >= 5 else 'missed'}); CPU time {cpu_ratio:.2f}x")
            result.update({"tessera_median_s": round(statistics.median(ts_secs), 4),
                           "tessera_runs": [round(s, 4) for s in ts_secs],
                           "tessera_scenes_per_s": round(n / statistics.median(ts_secs), 1),
                           "tessera_cpu_s": round(total_cpu(ts_cpu), 3),
                           "ratio": round(ratio, 3), "cpu_ratio": round(cpu_ratio, 3)})
        print(json.dumps(result), flush=True)
        if not ok:
            sys.exit(1)
    finally:
        if args.keep:
            log(f"kept {root}")
        else:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
