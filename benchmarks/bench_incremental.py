"""Benchmark: time per added demonstration of the incremental trajectory learning (Fig. 12).

For every activity of a dataset, the demonstrations (limb-difference features ξ of the
shared skeleton, DTW-aligned per activity to ``--length`` frames; alignment not timed) are
added one at a time to the activity's :class:`haul.trajectory.incremental.IncrementalGMM`
(``K`` components, all ``F`` features of the activity in one tensor program, one thread by
default).  Printed per activity: the wall time of the first fit and the median / mean / max
time per *added* demonstration (demos 2..n; each the minimum over ``--repeats`` identical,
deterministic runs, to filter out scheduler noise on a shared machine), the mean EM
iterations per update, and, for comparison, the time of one batch refit on all ``n``
demonstrations (what a non-incremental learner pays for every added demo) and
``ΔLL = LL(incremental) - LL(batch)``, the mean log-likelihood per point of the learnt demos.  Then one step of all
activities at once (:meth:`IncrementalGMM.partial_fit_many`, ``sum F`` mixtures batched).

Datasets: the synthetic default (:class:`haul.data.synthetic.SyntheticSource`) and, when
the folder exists, HDM05 (``Hdm05Source(root, downsample=4, min_frames=8)``).

Usage::

    python benchmarks/bench_incremental.py                     # synthetic (+ HDM05 if present)
    python benchmarks/bench_incremental.py --hdm05 none --K 10 --repeats 3 --threads 1

Floor (exit status 1 if it fails): every activity's median time per added demonstration
is at most ``--floor-ms`` (default 50 ms).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import Dict, List

import numpy as np
import torch

DEFAULT_HDM05 = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "data", "hdm05")


def load_features(name: str, root: str = "") -> Dict[str, List[torch.Tensor]]:
    """``class -> [ξ (T_i, F, 3)]`` for the synthetic default or HDM05."""
    from haul.features.limb_diff import LimbDifference
    from haul.skeleton.models import MODELS
    from haul.skeleton.shared import normalise, to_shared

    if name == "synthetic":
        from haul.data.synthetic import SyntheticSource

        recs = SyntheticSource(progress=False).load()
    else:
        from haul.data.sources.mocap import Hdm05Source

        recs = Hdm05Source(root, downsample=4, min_frames=8, progress=False).load()
    f = LimbDifference()
    by: Dict[str, List[torch.Tensor]] = {}
    for r in recs:
        pos = normalise(to_shared(r.positions, MODELS[r.skeleton]))
        by.setdefault(r.label, []).append(f(torch.from_numpy(pos)))
    return by


def bench_dataset(name: str, by, args) -> List[str]:
    from haul.trajectory.incremental import IncrementalGMM, align_demos

    opts = dict(K=args.K, dtype=getattr(torch, args.dtype), tol=args.tol, init=args.init)
    t0 = time.perf_counter()
    aligned = {c: align_demos(d, args.length) for c, d in by.items() if len(d) >= 2}
    t_align = time.perf_counter() - t0
    n_dem = sum(a.shape[0] for a, _ in aligned.values())
    F = next(iter(aligned.values()))[0].shape[2]
    print(f"\n== {name}: {len(aligned)} activities, {n_dem} demonstrations, F = {F} features, "
          f"K = {args.K}, {args.length} aligned frames, {args.dtype}, {torch.get_num_threads()} thread(s); "
          f"DTW alignment {t_align:.2f} s (not timed below)")
    hdr = (f"{'activity':28s} {'n':>3s} {'first':>7s} {'median':>7s} {'mean':>7s} {'max':>7s} {'iters':>5s}"
           f" {'batch':>8s} {'ΔLL':>7s}")
    print(hdr + "\n" + "-" * len(hdr))
    failed, all_med, all_times = [], [], []
    for c, (al, tt) in aligned.items():
        runs = []
        for _ in range(args.repeats):
            m = IncrementalGMM(**opts)
            ts, its = [], []
            for i in range(al.shape[0]):
                s = time.perf_counter()
                m.partial_fit(al[i], tt[i])
                ts.append(1e3 * (time.perf_counter() - s))
                its.append(float(m.n_iter_.double().mean()))
            runs.append(ts)
        best = np.min(np.array(runs), axis=0)  # deterministic runs: min per demo filters noise
        upd = best[1:]
        s = time.perf_counter()
        b = IncrementalGMM(**opts).fit(list(al))
        t_batch = 1e3 * (time.perf_counter() - s)
        dll = float(m.log_likelihood_many(list(al)).mean() - b.log_likelihood_many(list(al)).mean())
        med = float(np.median(upd))
        all_med.append(med)
        all_times.extend(upd.tolist())
        flag = "" if med <= args.floor_ms else "  <-- above floor"
        if flag:
            failed.append(c)
        print(f"{c[:28]:28s} {al.shape[0]:3d} {best[0]:7.1f} {med:7.1f} {upd.mean():7.1f} {upd.max():7.1f}"
              f" {np.mean(its[1:]):5.1f} {t_batch:8.1f} {dll:+7.3f}{flag}")
    print(f"{'all activities':28s} {n_dem:3d} {'':7s} {statistics.median(all_times):7.1f} "
          f"{np.mean(all_times):7.1f} {np.max(all_times):7.1f}   (ms per added demonstration; batch = one "
          f"refit on all n demos; ΔLL = LL_inc - LL_batch on the learnt demos, nats/point)")
    # all activities at once: one tensor program of sum F mixtures per step
    names = list(aligned)
    n_steps = min(a.shape[0] for a, _ in aligned.values())
    models = [IncrementalGMM(**opts) for _ in names]
    steps = []
    for i in range(n_steps):
        s = time.perf_counter()
        IncrementalGMM.partial_fit_many(models, [aligned[c][0][i] for c in names], [aligned[c][1][i] for c in names])
        steps.append(1e3 * (time.perf_counter() - s))
    print(f"all {len(names)} activities batched ({len(names) * F} mixtures): median {np.median(steps[1:]):.1f} ms "
          f"per step = {np.median(steps[1:]) / len(names):.1f} ms per activity-demo ({n_steps - 1} steps)")
    return [f"{name}/{c}" for c in failed]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--K", type=int, default=10)
    p.add_argument("--length", type=int, default=200, help="aligned frames per demonstration")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    p.add_argument("--tol", type=float, default=1e-3)
    p.add_argument("--init", default="kmeans++", choices=("kmeans++", "time_bins"))
    p.add_argument("--hdm05", default=DEFAULT_HDM05, help="HDM05 folder ('none' to skip)")
    p.add_argument("--floor-ms", type=float, default=50.0)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    sets = [("synthetic", "")]
    if args.hdm05 != "none" and os.path.isdir(args.hdm05):
        sets.append(("hdm05", os.path.abspath(args.hdm05)))
    else:
        print(f"(HDM05 skipped: {args.hdm05} is not a folder)")
    failed: List[str] = []
    for name, root in sets:
        by = load_features(name, root)
        failed += bench_dataset(name, by, args)
    if failed:
        print(f"\nFLOOR FAILED: median per added demonstration above {args.floor_ms} ms for {', '.join(failed)}")
        return 1
    print(f"\nfloor ok: every activity's median per added demonstration <= {args.floor_ms} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
