"""Batched Baum-Welch (haul-hmm) against a Python loop over hmmlearn, side by side.

Both fit the same Gaussian HMMs (left-to-right by default, full covariances) to the same
sequences from the same initial parameters, for a fixed number of EM iterations without
priors or regularisation (hmmlearn ``covars_prior=0``; ours ``reg_covar=0``), i.e. the same
algorithm; one run each.  Printed per setting: wall times, the speed ratio (hmmlearn time /
ours) and the mean log-likelihood per frame after fitting (hmmlearn's ``score`` and ours).

    python plugins/haul-hmm/benchmarks/bench_hmm.py                 # B = 100, 1000; K = 5, 10
    python plugins/haul-hmm/benchmarks/bench_hmm.py --B 100 --K 5 --n-iter 5
    python plugins/haul-hmm/benchmarks/bench_hmm.py --device cuda   # ours on a GPU, hmmlearn on the CPU

Needs ``pip install hmmlearn==0.3.3``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def make_data(B: int, T_min: int, T_max: int, D: int, seed: int, noise: float = 0.3):
    """Smooth random 3-D trajectories (random walks plus noise), padded with NaN."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(T_min, T_max + 1, size=B)
    T = int(lengths.max())
    X = np.full((B, T, D), np.nan)
    seqs = []
    for b, L in enumerate(lengths):
        s = np.cumsum(rng.normal(size=(L, D)), 0) * 0.3 + rng.normal(size=(L, D)) * noise
        X[b, :L] = s
        seqs.append(s)
    return torch.tensor(X), torch.tensor(lengths), seqs


def bench(B: int, K: int, args) -> dict:
    import logging

    from hmmlearn.hmm import GaussianHMM

    logging.getLogger("hmmlearn").setLevel(logging.ERROR)  # "Model is not converging" (see 'singular')

    from haul_hmm.hmm import BatchedHMM

    X, L, seqs = make_data(B, args.T_min, args.T_max, 3, args.seed, args.noise)
    common = dict(topology=args.topology, covariance_type=args.covariance_type, reg_covar=0.0, tol=0.0)
    init = BatchedHMM(K, n_iter=0, dtype=torch.float64, **common).fit(X, L)
    p0 = [init.startprob_, init.transmat_, init.means_, init.covariances_]
    n_frames = float(L.sum())

    # warm-up of both (imports, TorchScript compilation) outside the timings
    GaussianHMM(K, covariance_type=args.covariance_type, n_iter=1).fit(seqs[0])
    BatchedHMM(K, n_iter=1, **common).fit(X[:2], L[:2])

    # --- hmmlearn: one model per sequence, in a Python loop
    t0 = time.perf_counter()
    ll_ref = 0.0
    ll_each, bad = [], []
    for b, s in enumerate(seqs):
        h = GaussianHMM(K, covariance_type=args.covariance_type, init_params="", params="stmc", covars_prior=0.0,
                        n_iter=args.n_iter, tol=-np.inf, implementation="log")
        h.startprob_ = p0[0][b].numpy()
        h.transmat_ = p0[1][b].numpy()
        h.means_ = p0[2][b].numpy()
        C = p0[3][b].numpy()
        h.covars_ = C if args.covariance_type == "full" else np.diagonal(C, axis1=1, axis2=2).copy()
        h.fit(s)
        ll_each.append(h.score(s))
        # singular: EM not monotone, or a state collapsed (a covariance with a ~zero eigenvalue)
        hist = np.asarray(h.monitor_.history)
        C = h.covars_ if args.covariance_type == "full" else np.stack([np.diag(c) for c in h.covars_])
        ev = np.linalg.eigvalsh(C)
        bad.append(bool((np.diff(hist) < -1e-6).any() or (ev.min(-1) < 1e-9 * np.abs(ev).max(-1)).any()))
    t_ref = time.perf_counter() - t0
    ll_each, bad = np.array(ll_each), np.array(bad)
    ll_ref = float(ll_each.sum())

    # --- ours: all models in one batched program (fit; scoring timed separately)
    out = {"B": B, "K": K, "frames": int(n_frames), "hmmlearn_s": t_ref, "hmmlearn_ll": ll_ref / n_frames}
    for dt in (torch.float64, torch.float32):
        dev = torch.device(args.device)
        kw = dict(startprob_init=p0[0], transmat_init=p0[1], means_init=p0[2], covariances_init=p0[3])
        Xd, Ld = X.to(dev), L.to(dev)
        if dev.type == "cuda":  # warm-up (kernels, TorchScript) outside the timing
            BatchedHMM(K, n_iter=1, dtype=dt, device=dev, **common, **kw).fit(Xd, Ld)
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        hm = BatchedHMM(K, n_iter=args.n_iter, dtype=dt, device=dev, **common, **kw).fit(Xd, Ld)
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t_fit = time.perf_counter() - t0
        t0 = time.perf_counter()
        lp = hm.log_prob(Xd, Ld).cpu().numpy()
        ll = float(lp.sum())
        t_score = time.perf_counter() - t0
        name = "f64" if dt == torch.float64 else "f32"
        d = np.abs(lp - ll_each)
        out[f"ours_{name}_maxdiff"] = float(d[~bad].max()) if (~bad).any() else float("nan")
        out["n_singular"] = int(bad.sum())
        out[f"ours_{name}_s"] = t_fit
        out[f"ours_{name}_score_s"] = t_score
        out[f"ours_{name}_ll"] = ll / n_frames
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--B", type=int, nargs="+", default=[100, 1000], help="sequences (= models)")
    ap.add_argument("--K", type=int, nargs="+", default=[5, 10], help="states")
    ap.add_argument("--n-iter", type=int, default=10, help="EM iterations (fixed: no early stop)")
    ap.add_argument("--T-min", type=int, default=80)
    ap.add_argument("--T-max", type=int, default=120)
    ap.add_argument("--topology", default="left_to_right", choices=["left_to_right", "ergodic"])
    ap.add_argument("--covariance-type", default="full", choices=["full", "diag"])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1, help="torch and BLAS threads (for both sides)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.3, help="white noise on the random walks (conditioning)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    try:
        import hmmlearn  # noqa: F401
    except ImportError:
        raise SystemExit("hmmlearn is not installed: pip install hmmlearn==0.3.3")
    print(f"Baum-Welch, {args.topology}, {args.covariance_type} covariances, D=3, T ~ U[{args.T_min}, {args.T_max}], "
          f"{args.n_iter} iterations, torch threads {args.threads}, ours on {args.device}")
    hdr = (f"{'B':>5} {'K':>3} {'hmmlearn s':>11} {'ours f64 s':>11} {'ours f32 s':>11} {'ratio f64':>10} "
           f"{'ratio f32':>10} {'ll hmmlearn':>12} {'ll ours f64':>12} {'ll ours f32':>12} {'max|dLL| f64':>13} "
           f"{'singular':>9}")
    print(hdr)
    print("-" * len(hdr))
    try:  # numpy's BLAS (used by hmmlearn) on the same number of threads as torch
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover
        threadpool_limits = None
    for B in args.B:
        for K in args.K:
            if threadpool_limits is not None:
                with threadpool_limits(limits=args.threads):
                    r = bench(B, K, args)
            else:
                r = bench(B, K, args)
            print(f"{r['B']:>5} {r['K']:>3} {r['hmmlearn_s']:>11.3f} {r['ours_f64_s']:>11.3f} {r['ours_f32_s']:>11.3f} "
                  f"{r['hmmlearn_s'] / r['ours_f64_s']:>9.1f}x {r['hmmlearn_s'] / r['ours_f32_s']:>9.1f}x "
                  f"{r['hmmlearn_ll']:>12.6f} {r['ours_f64_ll']:>12.6f} {r['ours_f32_ll']:>12.6f} "
                  f"{r['ours_f64_maxdiff']:>13.2e} {r['n_singular']:>9d}", flush=True)
    print("ll: mean log-likelihood per frame after fitting; ratio: hmmlearn wall time / ours (fit only); "
          "max|dLL|: largest difference of one sequence's total log-likelihood (float64 vs hmmlearn) over the\n"
          "regular sequences; singular: sequences where a state collapsed onto too few frames for its covariance\n"
          "(no regularisation on either side: maximum likelihood is degenerate there, hmmlearn re-regularises the\n"
          "density with min_covar, haul-hmm raises that state's diagonal, so the two fits part ways)")


if __name__ == "__main__":
    main()
