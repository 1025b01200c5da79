"""Benchmark: batched wavefront torch DTW vs per-pair DTW loops.

Compares, on the same random pairs of variable-length sequences (D = 3 * F features):

* ``haul.align.dtw.dtw``: all pairs in one batched call (costs only, and with paths);
* a loop of a straightforward numpy DTW (vectorised cost matrix, Python double loop for
  the cumulative cost);
* ``tslearn.metrics.dtw`` and ``dtaidistance.dtw_ndim.distance`` loops when importable
  (skipped otherwise).  Both use squared-distance accumulation variants, so only their
  timings are compared, not their values.

Usage::

    python benchmarks/bench_dtw.py                      # 100 and 1000 pairs, lengths 100-200
    python benchmarks/bench_dtw.py --pairs 100 --numpy-max 50
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from haul.align.dtw import dtw


def numpy_dtw(x: np.ndarray, y: np.ndarray) -> float:
    """Straightforward Euclidean DTW: numpy cost matrix, Python loops for the recursion."""
    n, m = len(x), len(y)
    C = np.sqrt(((x[:, None, :] - y[None, :, :]) ** 2).sum(-1))
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        Di, Dp, Ci = D[i], D[i - 1], C[i - 1]
        for j in range(1, m + 1):
            a, b, c = Dp[j - 1], Dp[j], Di[j - 1]
            Di[j] = Ci[j - 1] + (a if a <= b and a <= c else (b if b <= c else c))
    return float(D[n, m])


def _timeit(fn, repeat: int = 1) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--min-len", type=int, default=100)
    ap.add_argument("--max-len", type=int, default=200)
    ap.add_argument("--features", type=int, default=16, help="F; D = 3 F")
    ap.add_argument("--numpy-max", type=int, default=None,
                    help="time the per-pair loops on at most this many pairs and extrapolate")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    D = 3 * args.features
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, D = {D}, "
          f"lengths {args.min_len}-{args.max_len}, float32 (torch) / float64 (numpy)")

    others = {}
    try:
        from tslearn.metrics import dtw as ts_dtw

        others["tslearn"] = lambda x, y: ts_dtw(x, y)
    except ImportError:
        print("tslearn: not importable, skipped")
    try:
        from dtaidistance import dtw_ndim

        others["dtaidistance"] = lambda x, y: dtw_ndim.distance(x, y, use_c=True)
    except ImportError:
        print("dtaidistance: not importable, skipped")

    for B in args.pairs:
        rng = np.random.default_rng(args.seed)
        Lx = rng.integers(args.min_len, args.max_len + 1, B)
        Ly = rng.integers(args.min_len, args.max_len + 1, B)
        T = args.max_len
        X = rng.standard_normal((B, T, D)).astype(np.float32)
        Y = rng.standard_normal((B, T, D)).astype(np.float32)
        tX, tY = torch.from_numpy(X), torch.from_numpy(Y)
        tLx, tLy = torch.from_numpy(Lx), torch.from_numpy(Ly)
        dtw(tX[:2], tY[:2], tLx[:2], tLy[:2])  # warm-up

        holder = {}
        t_cost = _timeit(lambda: holder.update(c=dtw(tX, tY, tLx, tLy, return_paths=False)[0]), repeat=3)
        t_path = _timeit(lambda: dtw(tX, tY, tLx, tLy, return_paths=True), repeat=3)
        cells = int((Lx * Ly).sum())
        print(f"\n{B} pairs ({cells / 1e6:.1f} M cells)")
        print(f"  torch batched, cost only : {t_cost:8.3f} s")
        print(f"  torch batched, with paths: {t_path:8.3f} s")

        nb = B if args.numpy_max is None else min(B, args.numpy_max)
        X64, Y64 = X.astype(np.float64), Y.astype(np.float64)
        ref = np.empty(nb)

        def loop():
            for b in range(nb):
                ref[b] = numpy_dtw(X64[b, : Lx[b]], Y64[b, : Ly[b]])

        t_np = _timeit(loop) * B / nb
        rel = float(np.max(np.abs(holder["c"][:nb].double().numpy() - ref) / ref))
        note = "" if nb == B else f" (timed on {nb} pairs, scaled)"
        print(f"  numpy loop               : {t_np:8.3f} s{note}   ratio numpy / torch(cost) = {t_np / t_cost:7.1f}x"
              f", / torch(paths) = {t_np / t_path:7.1f}x; max rel. cost difference {rel:.1e}")
        for name, fn in others.items():
            def oloop(fn=fn):
                for b in range(nb):
                    fn(X64[b, : Lx[b]], Y64[b, : Ly[b]])

            t_o = _timeit(oloop) * B / nb
            print(f"  {name:<25}: {t_o:8.3f} s{note}   ratio {name} / torch(cost) = {t_o / t_cost:7.1f}x")


if __name__ == "__main__":
    main()
