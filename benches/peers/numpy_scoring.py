"""The numpy peer of Tessera's region scoring: what a Python user would write.

Reads the anchor maps of Tessera prediction logs (*.tpl, `schemas/prediction-message.json`,
`log_file`) with numpy, computes the per-region detection entropy (binary entropy of every
anchor probability, summed over the anchors of each region of a 20 x 20 grid, per class and over
all classes), checks it against Tessera's sums (a reference file written by
`benches/pipeline.rs`) and times it per map on one core.

Only the anchor part of region scoring is done here (H_D, which dominates: ~80 % of Tessera's
time on the standard scene); the prediction entropy of detections per region by the any-part
rule (rotated boxes against cells) is not.

Usage: numpy_scoring.py --logs DIR --reference FILE [--maps N] [--grid 20x20]
Prints one line per variant and a final line `numpy: maps_per_s=... max_rel_err=...` (the best
variant that passed the check). Exits 1 if no variant matches Tessera within 1e-3 relative.
"""

import argparse
import glob
import os
import sys
import time

import numpy as np

LOG_HEADER = 16
MSG_HEADER = 192
REL_TOL = 1e-3


def read_maps(log_dir, limit):
    """(scene_id, anchors f32[C, R, W]) per record, in file-name then record order."""
    out = []
    for path in sorted(glob.glob(os.path.join(log_dir, "*.tpl"))):
        buf = np.fromfile(path, dtype=np.uint8)
        assert bytes(buf[:8]) == b"TSRALOG\0", path
        off = LOG_HEADER
        while off < len(buf) and len(out) < limit:
            payload_len = int(buf[off : off + 8].view("<u8")[0])
            h = buf[off + 8 : off + 8 + MSG_HEADER]
            classes = int(h[12:14].view("<u2")[0])
            rows, cols = (int(x) for x in h[96:100].view("<u2"))
            scene_id = int(h[24:32].view("<u8")[0])
            a_off, a_len = (int(x) for x in h[112:128].view("<u8"))
            assert a_len == 4 * classes * rows * cols
            start = off + 8 + MSG_HEADER + a_off
            p = buf[start : start + a_len].view("<f4").reshape(classes, rows, cols)
            out.append((scene_id, p))
            off += 8 + MSG_HEADER + payload_len + (-payload_len % 8)
        if len(out) >= limit:
            break
    return out


def read_reference(path):
    """scene_id -> f32[C + 1, rows * cols] (per class, then total)."""
    raw = open(path, "rb").read()
    ref, off = {}, 0
    while off < len(raw):
        scene_id = int(np.frombuffer(raw, "<u8", 1, off)[0])
        rows, cols = (int(x) for x in np.frombuffer(raw, "<u4", 2, off + 8))
        off += 16
        n = 4 * rows * cols  # 3 classes + total
        ref[scene_id] = np.frombuffer(raw, "<f4", n, off).reshape(4, rows * cols)
        off += 4 * n
    return ref


def regions_nan_fix(p, gr, gc):
    """The textbook formula; 0 log 0 (NaN at p = 0 and p = 1) set to 0 afterwards."""
    c, r, w = p.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -(p * np.log(p) + (1 - p) * np.log1p(-p))
    h[np.isnan(h)] = 0
    per_class = h.reshape(c, gr, r // gr, gc, w // gc).sum(axis=(2, 4))
    return per_class, per_class.sum(axis=0)


def make_regions_buffers(shape):
    """The same with preallocated temporaries (out=) and `where=` for 0 log 0."""
    a = np.empty(shape, np.float32)
    b = np.empty(shape, np.float32)
    q = np.empty(shape, np.float32)

    def regions(p, gr, gc):
        c, r, w = p.shape
        a.fill(0)
        b.fill(0)
        np.log(p, out=a, where=p > 0)
        np.multiply(p, a, out=a)
        np.subtract(1, p, out=q)
        np.log(q, out=b, where=q > 0)
        np.multiply(q, b, out=b)
        np.add(a, b, out=a)
        per_class = -a.reshape(c, gr, r // gr, gc, w // gc).sum(axis=(2, 4))
        return per_class, per_class.sum(axis=0)

    return regions


def check(fn, maps, ref, gr, gc):
    worst = 0.0
    for scene_id, p in maps:
        per_class, total = fn(p, gr, gc)
        got = np.concatenate([per_class.reshape(per_class.shape[0], -1), total.reshape(1, -1)])
        want = ref[scene_id].astype(np.float64)
        rel = np.abs(got - want) / np.maximum(np.abs(want), 1e-6)
        worst = max(worst, float(rel.max()))
    return worst


def time_per_map(fn, maps, gr, gc, passes=3):
    for _, p in maps[:20]:  # warm-up
        fn(p, gr, gc)
    times = []
    for _ in range(passes):
        for _, p in maps:
            t = time.perf_counter_ns()
            fn(p, gr, gc)
            times.append(time.perf_counter_ns() - t)
    return float(np.median(times)) / 1e9


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--logs", required=True)
    ap.add_argument("--reference", required=True)
    ap.add_argument("--maps", type=int, default=500)
    ap.add_argument("--grid", default="20x20")
    args = ap.parse_args()
    gr, gc = (int(x) for x in args.grid.split("x"))
    maps = read_maps(args.logs, args.maps)
    ref = read_reference(args.reference)
    c, r, w = maps[0][1].shape
    assert r % gr == 0 and w % gc == 0, "reshape-sum needs anchors evenly split by the grid"
    variants = [("formula+nan-fix", regions_nan_fix), ("out=/where=", make_regions_buffers((c, r, w)))]
    best = None
    for name, fn in variants:
        err = check(fn, maps, ref, gr, gc)
        secs = time_per_map(fn, maps, gr, gc)
        ok = err <= REL_TOL
        print(
            f"numpy variant {name}: rate={1 / secs:.0f} maps/s, median {secs * 1e6:.0f} us/map,"
            f" max rel err vs Tessera {err:.2e} ({'ok' if ok else 'MISMATCH'})"
        )
        if ok and (best is None or secs < best[1]):
            best = (name, secs, err)
    if best is None:
        print("numpy: no variant matched Tessera within 1e-3 relative")
        sys.exit(1)
    name, secs, err = best
    print(
        f"numpy: maps_per_s={1 / secs:.1f} median_us={secs * 1e6:.1f} max_rel_err={err:.3e}"
        f" best={name} maps={len(maps)} numpy={np.__version__}"
    )


if __name__ == "__main__":
    main()
