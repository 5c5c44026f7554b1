"""The numpy peer of Tessera's Core-Set selection: k-center greedy in the style of the widely
copied reference (google/active-learning `sampling_methods/kcenter_greedy.py`, Sener &
Savarese 2018): one running minimum distance per point; each step takes the argmax, then
updates the minimum with the distance of every point to the new centre, vectorised.

    for _ in range(k):
        ind = first if min_d is None else np.argmax(min_d)
        min_d = np.minimum(min_d, dist(X, X[ind]))   # update_distances([ind])
        picks.append(ind)

Inputs are written by Tessera's benchmark (`crates/select/benches/kcenter.rs`):

    TESSERA_KCENTER_DUMP=/tmp/kcenter cargo bench -p tessera-select --bench kcenter
    kcenter_numpy.py --dump /tmp/kcenter [--runs 3] [--variants faithful,idiomatic,sklearn,gemv]

`embeddings.f32` (N x d little-endian f32) and `picks.json` (Tessera's picks: pool index in
selection order, distance at selection). The first centre is drawn here with a port of
Tessera's SplitMix64 stream (`Rng::new(seed, "coreset", 0).below(N)`) and checked against
Tessera's first pick; argmax takes the lowest index on ties, as Tessera takes the lowest
scene id (scene ids ascend with the index).

Variants (`dist(X, c)`; the argmax is invariant under sqrt, so squared distances suffice):

* `faithful`  — f32 `(X - c)**2` summed exactly as Tessera's `sq_dist`: eight lanes over the
  16 column blocks in order, then `((l0+l4)+(l1+l5))+((l2+l6)+(l3+l7))`. Bit-identical to
  Tessera: picks and every distance must match, else exit 1. Preallocated buffers.
* `idiomatic` — `np.sum((X - c) ** 2, axis=1)` in f32: what one writes in numpy. numpy sums a
  row pairwise in 8 accumulators combined `((r0+r1)+(r2+r3))+((r4+r5)+(r6+r7))`, a different
  rounding from Tessera's, so distances differ in the last bits and picks can diverge.
* `sklearn`   — the reference's `pairwise_distances(features, x)` (euclidean) transcribed in
  numpy, as scikit-learn computes it for f32 input: the finite check, row chunks of 1,024
  upcast to f64, `-2 x.c + ||x||^2 + ||c||^2` stored as f32, clipped at 0, sqrt
  (scikit-learn is not installed here).
* `gemv`      — the fastest formulation found: `||x||^2` precomputed once (f32), each step one
  BLAS sgemv `X @ c`: `xx - 2 X.c + cc`. Cancellation makes it the least exact.

Each variant runs once untimed (its picks are compared with Tessera's; the warm-up), then
`--runs` timed runs, each re-checked. numpy runs with OPENBLAS/OMP/MKL threads = 2 (only the
BLAS call of `gemv`/`sklearn` is multithreaded; numpy's ufuncs are single-threaded).

Prints one line per variant, then a final JSON line for the checked peer (`faithful`, or
`idiomatic` if it is identical too), with every variant's numbers under "variants".
"""

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "2"

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

M64 = (1 << 64) - 1


def fnv1a(data):
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x00000100000001B3) & M64
    return h


class Rng:
    """Port of tessera_select::rng::Rng (SplitMix64, Lemire's bounded draw)."""

    def __init__(self, seed, purpose, key):
        f = fnv1a(purpose.encode())
        rot = ((f << 17) | (f >> 47)) & M64
        self.s = seed ^ rot ^ ((key * 0x9E3779B97F4A7C15) & M64)
        self.next_u64()

    def next_u64(self):
        self.s = (self.s + 0x9E3779B97F4A7C15) & M64
        z = self.s
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
        return z ^ (z >> 31)

    def below(self, n):
        threshold = ((1 << 64) - n) % n
        while True:
            m = self.next_u64() * n
            if (m & M64) >= threshold:
                return m >> 64


def make_faithful(X):
    n, d = X.shape
    assert d % 8 == 0, "the lane formulation below assumes d % 8 == 0 (no tail)"
    sq = np.empty_like(X)
    lanes = np.empty((n, 8), np.float32)
    t = np.empty((4, n), np.float32)
    out = np.empty(n, np.float32)

    def dist(c):
        np.subtract(X, c, out=sq)
        np.multiply(sq, sq, out=sq)
        v = sq.reshape(n, d // 8, 8)
        np.copyto(lanes, v[:, 0, :])
        for j in range(1, d // 8):  # lane l accumulates column blocks in order, like acc[l]
            np.add(lanes, v[:, j, :], out=lanes)
        for m in range(4):  # (l_m + l_{m+4})
            np.add(lanes[:, m], lanes[:, m + 4], out=t[m])
        np.add(t[0], t[1], out=t[0])
        np.add(t[2], t[3], out=t[2])
        np.add(t[0], t[2], out=out)  # + tail (0.0 for d % 8 == 0: exact)
        return out

    return dist


def make_idiomatic(X):
    return lambda c: np.sum((X - c) ** 2, axis=1)


def make_sklearn(X):
    # sklearn.metrics.pairwise.euclidean_distances(X, c[None]) for f32 input, as the
    # reference's pairwise_distances(features, x) calls it (n_jobs=None): input validation
    # (the finite check: a sum over X), then _euclidean_distances_upcast — X in row chunks
    # upcast to f64 with their squared norms recomputed (none is passed), d = -2 x.c + ||x||^2
    # + ||c||^2 in f64, stored as f32, clipped at 0, sqrt in f32. Chunk size as scikit-learn
    # computes it: maxmem = max(((n+1)*d + n)/10, 10*2**17) 8-byte blocks, batch = the root
    # of x^2 + 2 d x = maxmem (1,024 rows here).
    n, d = X.shape
    maxmem = max(((n + 1) * d + n) / 10, 10 * 2**17)
    batch = max(int((-2 * d + np.sqrt((2 * d) ** 2 + 4 * maxmem)) / 2), 1)

    def dist(c):
        if not np.isfinite(X.sum()):
            raise ValueError("Input contains NaN or infinity")
        y = c.astype(np.float64)[None, :]
        yy = np.einsum("ij,ij->i", y, y)[None, :]
        out = np.empty((n, 1), np.float32)
        for s in range(0, n, batch):
            xc = X[s : s + batch].astype(np.float64)
            xx = np.einsum("ij,ij->i", xc, xc)[:, None]
            dd = -2 * (xc @ y.T)
            dd += xx
            dd += yy
            out[s : s + batch] = dd.astype(np.float32, copy=False)
        np.maximum(out, 0, out=out)
        return np.sqrt(out, out=out)[:, 0]

    return dist


def make_gemv(X):
    xx = np.einsum("ij,ij->i", X, X)

    def dist(c):
        return xx - 2 * (X @ c) + np.float32(c @ c)

    return dist


VARIANTS = {
    "faithful": make_faithful,
    "idiomatic": make_idiomatic,
    "sklearn": make_sklearn,
    "gemv": make_gemv,
}


def kcenter(X, first, k, dist):
    """The reference's loop: k picks, each followed by update_distances([ind])."""
    min_d = None
    picks, at = [], []
    for _ in range(k):
        ind = first if min_d is None else int(np.argmax(min_d))
        at.append(0.0 if min_d is None else min_d[ind])
        d = dist(X[ind])
        min_d = d.copy() if min_d is None else np.minimum(min_d, d)
        picks.append(ind)
    return picks, at


def compare(picks, tess):
    same = 0
    while same < len(picks) and picks[same] == tess[same]:
        same += 1
    return same, len(set(picks) & set(tess))


def blas_name():
    try:
        b = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        return f"{b.get('name')} {b.get('version')}"
    except Exception as e:  # noqa: BLE001
        return f"unknown ({e})"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dump", default=os.environ.get("TESSERA_KCENTER_DUMP", "/tmp/kcenter-dump"))
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--variants", default="faithful,idiomatic,sklearn,gemv")
    a = ap.parse_args()

    ref = json.load(open(os.path.join(a.dump, "picks.json")))
    n, d, k, seed = ref["n"], ref["d"], ref["k"], ref["seed"]
    tess = ref["picks"]
    tess_sq = np.float32(np.array(ref["dist"], np.float64) ** 2)  # exact: d is an f32, sqrt in f64
    X = np.fromfile(os.path.join(a.dump, "embeddings.f32"), dtype="<f4").reshape(n, d)
    print(f"numpy {np.__version__}, BLAS {blas_name()}, threads 2; N={n} d={d} k={k}")

    first = Rng(seed, "coreset", 0).below(n)
    if first != tess[0]:
        print(f"first centre {first} != Tessera's {tess[0]}", file=sys.stderr)
        sys.exit(1)

    results = {}
    for name in a.variants.split(","):
        dist = VARIANTS[name](X)
        picks, at = kcenter(X, first, k, dist)
        same, overlap = compare(picks, tess)
        identical = same == k
        bits = None
        if name == "faithful":
            bits = bool(np.array_equal(np.float32(np.array(at, np.float64)), tess_sq))
            identical = identical and bits
        runs = []
        for _ in range(a.runs):
            t = time.perf_counter()
            p, _ = kcenter(X, first, k, dist)
            runs.append(time.perf_counter() - t)
            assert p == picks, "a variant must be deterministic"
        med = statistics.median(runs)
        results[name] = {
            "median_s": round(med, 3),
            "runs": [round(r, 3) for r in runs],
            "identical": identical,
            "common_prefix": same,
            "overlap": overlap,
        }
        extra = "" if bits is None else f", distances bit-identical: {bits}"
        print(
            f"{name:<10} median {med:7.3f} s  runs {[round(r, 2) for r in runs]}  "
            f"picks identical: {identical} (first {same} in order, {overlap}/{k} shared){extra}",
            flush=True,
        )
        if name == "faithful" and not identical:
            print("faithful variant does not reproduce Tessera's picks", file=sys.stderr)
            sys.exit(1)

    head = "idiomatic" if results.get("idiomatic", {}).get("identical") else "faithful"
    if head not in results:
        head = next(iter(results))
    h = results[head]
    print(
        json.dumps(
            {
                "peer": "numpy-kcenter",
                "variant": head,
                "n": n,
                "d": d,
                "k": k,
                "median_s": h["median_s"],
                "runs": h["runs"],
                "identical": h["identical"],
                "blas": blas_name(),
                "threads": 2,
                "tessera_select_s_in_dump": ref.get("select_s"),
                "variants": results,
            }
        )
    )
    if not h["identical"]:
        sys.exit(1)


if __name__ == "__main__":
    main()
