"""Benchmark: BatchedGMM against a Python loop over sklearn's GaussianMixture (and gmr).

Fits the same ``B`` GMMs (``K = 10``, ``D = 4`` points ``(t, ξ)``, ~200 points each of
smooth random 3-D trajectories with noise and rest phases, variable lengths; full
covariances) with

* :class:`haul.mixture.BatchedGMM` — one call for all ``B`` models (padded + mask),
* a loop over :class:`sklearn.mixture.GaussianMixture` (same ``K``, ``tol``, ``max_iter``,
  ``reg_covar``, ``n_init = 1``, k-means(++) initialisation, same stopping rule: the change of
  the mean log-likelihood per point below ``tol``), and
* with ``--gmr``, a loop over :class:`gmr.GMM` (when the ``gmr`` package is importable),

and prints, per ``B``: wall and process-CPU time of each and the speed-ups, the mean
log-likelihood per point of each (scored *the same way* for all: one float64 NumPy scorer
applied to every method's fitted parameters on the training points, averaged over models),
failed fits, mean EM iterations and the fraction of batched models that converged.  A failed
fit is, for scikit-learn, an exception (e.g. "ill-defined empirical covariance") or non-finite
parameters / log-likelihood; for BatchedGMM, non-finite parameters / log-likelihood *or any
covariance fallback* (a jittered or replaced covariance, or an EM halted by a non-finite
update: :meth:`BatchedGMM.diagnostics` ``failed_models``) — the places where scikit-learn
would have raised.  ``dLL`` is the mean of the per-model paired differences, with its
standard error.  CPU time is shown because on a shared machine other processes inflate wall
time; with one thread it is the honest cost.  ``--repeats R`` times every method ``R`` times
on the same data (same seeds) and keeps each one's fastest run.

Usage::

    python benchmarks/bench_gmm.py                      # B = 40, 400, 4000, one thread
    python benchmarks/bench_gmm.py --sizes 4000 --repeats 2
    python benchmarks/bench_gmm.py --sizes 40 400 --dtype float64 --threads 2 --gmr

Floors checked at the largest size (exit status 1 if one fails): >= 30x faster than the
sklearn loop in CPU time (wall time is printed; it is at the mercy of other processes on a
shared machine), mean log-likelihood no worse than sklearn's (paired difference >= -2
standard errors), zero failed fits on the batched side.  Thread pools are limited with threadpoolctl *after* importing sklearn and scipy (a pool
loaded later would escape the limit and use every core).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from typing import Dict, List, Optional, Tuple

import numpy as np
import torch

from haul.mixture import BatchedGMM

K_DEFAULT = 10


# ------------------------------------------------------------------------------------ data
def make_data(B: int, n_mean: int = 200, seed: int = 0) -> Tuple[np.ndarray, np.ndarray]:
    """``B`` sequences of points ``(t, ξ_x, ξ_y, ξ_z)``, padded.

    Each is a smooth random 3-D curve (a few random sinusoids plus an offset, like a
    limb-difference vector during an action) sampled along a monotone time warp with rest
    phases, plus sensor noise; lengths vary uniformly in ``[0.75, 1.25] * n_mean``.

    Returns
    -------
    X : ndarray, shape (B, N, 4), float64 (padding is NaN)
    lengths : ndarray of int, shape (B,)
    """
    rng = np.random.default_rng(seed)
    lengths = rng.integers(int(0.75 * n_mean), int(1.25 * n_mean) + 1, size=B)
    N = int(lengths.max())
    X = np.full((B, N, 4), np.nan)
    for b in range(B):
        n = lengths[b]
        t = np.linspace(0.0, 1.0, n)
        inc = rng.random(n) ** 3 + 0.05  # slow and fast phases
        u = np.cumsum(inc)
        u = (u - u[0]) / (u[-1] - u[0])
        n_terms = 3
        freq = rng.uniform(0.3, 2.5, size=(3, n_terms))
        amp = rng.uniform(0.05, 0.3, size=(3, n_terms))
        phase = rng.uniform(0, 2 * np.pi, size=(3, n_terms))
        offset = rng.normal(0.0, 0.3, size=3)
        xi = offset + (amp[None] * np.sin(2 * np.pi * freq[None] * u[:, None, None] + phase[None])).sum(-1)
        xi = xi + rng.normal(0.0, rng.uniform(0.003, 0.02), size=xi.shape)
        X[b, :n, 0] = t
        X[b, :n, 1:] = xi
    return X, lengths


# --------------------------------------------------------------------------------- scoring
def mean_loglik(
    weights: np.ndarray, means: np.ndarray, covs: np.ndarray, X: np.ndarray, lengths: np.ndarray
) -> np.ndarray:
    """Mean log density per training point of each model, float64 NumPy (the common scorer).

    Parameters
    ----------
    weights : ndarray, shape (B, K)
    means : ndarray, shape (B, K, D)
    covs : ndarray, shape (B, K, D, D)
    X : ndarray, shape (B, N, D), padded
    lengths : ndarray of int, shape (B,)

    Returns
    -------
    ndarray, shape (B,)
        NaN where a model's parameters are not finite or a covariance is not positive definite.
    """
    B, N, D = X.shape
    out = np.full(B, np.nan)
    for s in range(0, B, 512):
        sl = slice(s, s + 512)
        w, mu, cov = weights[sl], means[sl], covs[sl]
        good = np.isfinite(w).all(1) & np.isfinite(mu).all((1, 2)) & np.isfinite(cov).all((1, 2, 3))
        L = np.zeros_like(cov)
        for i in range(len(w)):
            if not good[i]:
                continue
            try:
                L[i] = np.linalg.cholesky(cov[i])
            except np.linalg.LinAlgError:
                good[i] = False
        L[~good] = np.eye(D)
        x = np.nan_to_num(X[sl])  # (b, N, D)
        diff = x[:, None, :, :] - np.nan_to_num(mu)[:, :, None, :]  # (b, K, N, D)
        y = np.linalg.solve(L[:, :, None], diff[..., None])[..., 0]  # (b, K, N, D)
        maha = (y**2).sum(-1)
        logdet = 2 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)  # (b, K)
        with np.errstate(divide="ignore"):
            lw = np.log(np.nan_to_num(w))
        lp = lw[..., None] - 0.5 * (D * math.log(2 * math.pi) + logdet[..., None] + maha)
        m = lp.max(1, keepdims=True)
        lse = (m + np.log(np.exp(lp - m).sum(1, keepdims=True)))[:, 0]  # (b, N)
        valid = np.arange(N)[None] < lengths[sl][:, None]
        ll = (lse * valid).sum(1) / valid.sum(1)
        ll[~good] = np.nan
        out[sl] = ll
    return out


# ---------------------------------------------------------------------------------- methods
def run_batched(X, lengths, K, tol, max_iter, reg, dtype) -> Dict:
    c0, t0 = time.process_time(), time.perf_counter()
    Xt = torch.as_tensor(np.nan_to_num(X))
    mask = torch.arange(X.shape[1])[None] < torch.as_tensor(lengths)[:, None]
    g = BatchedGMM(K, covariance_type="full", reg_covar=reg, tol=tol, max_iter=max_iter, init="kmeans++", dtype=dtype)
    g.fit(Xt, mask)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    diag = g.diagnostics()
    return dict(
        wall=wall,
        cpu=cpu,
        weights=g.weights_.double().numpy(),
        means=g.means_.double().numpy(),
        covs=g.covariances_.double().numpy(),
        exceptions=0,
        fallbacks=diag["failed_models"],
        fallback_mask=(g.n_jitter_ > 0).numpy() | (g.n_cov_failed_ > 0).numpy() | g.stopped_.numpy(),
        n_iter=g.n_iter_.double().mean().item(),
        converged=g.converged_.double().mean().item(),
    )


def run_sklearn(X, lengths, K, tol, max_iter, reg) -> Dict:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    B, _, D = X.shape
    W, MU, C = np.full((B, K), np.nan), np.full((B, K, D), np.nan), np.full((B, K, D, D), np.nan)
    exc, iters, conv = 0, [], []
    c0, t0 = time.process_time(), time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for b in range(B):
            try:
                gm = GaussianMixture(
                    K, covariance_type="full", tol=tol, max_iter=max_iter, reg_covar=reg,
                    init_params="kmeans", random_state=b,
                ).fit(X[b, : lengths[b]])
                W[b], MU[b], C[b] = gm.weights_, gm.means_, gm.covariances_
                iters.append(gm.n_iter_)
                conv.append(gm.converged_)
            except Exception:  # noqa: BLE001 - a failed fit is counted, not raised
                exc += 1
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return dict(wall=wall, cpu=cpu, weights=W, means=MU, covs=C, exceptions=exc,
                n_iter=float(np.mean(iters)) if iters else float("nan"),
                converged=float(np.mean(conv)) if conv else float("nan"))


def run_gmr(X, lengths, K, tol, max_iter, reg) -> Optional[Dict]:
    try:
        from gmr import GMM
    except ImportError:
        return None
    B, _, D = X.shape
    W, MU, C = np.full((B, K), np.nan), np.full((B, K, D), np.nan), np.full((B, K, D, D), np.nan)
    exc = 0
    c0, t0 = time.process_time(), time.perf_counter()
    for b in range(B):
        try:
            gm = GMM(n_components=K, random_state=b)
            gm.from_samples(X[b, : lengths[b]], R_diff=tol, n_iter=max_iter, init_params="kmeans++")
            W[b], MU[b] = gm.priors, gm.means
            C[b] = gm.covariances + reg * np.eye(D)  # gmr has no reg_covar; add it for scoring
        except Exception:  # noqa: BLE001
            exc += 1
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return dict(wall=wall, cpu=cpu, weights=W, means=MU, covs=C, exceptions=exc, n_iter=float("nan"),
                converged=float("nan"))


def summarise(res: Dict, X, lengths) -> Dict:
    """Adds ``ll_models`` (per-model LL), ``ll`` (their mean) and ``failed`` (per-model failures:
    non-finite LL, an exception, or a covariance fallback of the batched side)."""
    ll = mean_loglik(res["weights"], res["means"], res["covs"], X, lengths)
    bad = ~np.isfinite(ll)
    if "fallback_mask" in res:
        bad = bad | res["fallback_mask"]
    res["ll_models"] = ll
    res["failed"] = int(bad.sum())
    res["ll"] = float(np.mean(ll[np.isfinite(ll)])) if np.isfinite(ll).any() else float("nan")
    return res


def paired_dll(rb: Dict, rs: Dict) -> Tuple[float, float]:
    """Mean and standard error of the per-model LL differences (batched - sklearn)."""
    d = rb["ll_models"] - rs["ll_models"]
    d = d[np.isfinite(d)]
    if d.size == 0:
        return float("nan"), float("nan")
    return float(d.mean()), float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else 0.0


def best_of(repeats: int, fn, *args) -> Dict:
    """Run ``fn(*args)`` ``repeats`` times (same data, same seeds); keep the fastest (CPU time)."""
    best = None
    for _ in range(max(int(repeats), 1)):
        r = fn(*args)
        if best is None or r["cpu"] < best["cpu"]:
            best = r
    return best


# --------------------------------------------------------------------------------------- main
def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[40, 400, 4000], help="numbers of models B")
    ap.add_argument("--threads", type=int, default=1, help="torch and BLAS/OpenMP threads (default 1)")
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float32", help="BatchedGMM dtype")
    ap.add_argument("--points", type=int, default=200, help="mean points per model")
    ap.add_argument("--K", type=int, default=K_DEFAULT)
    ap.add_argument("--tol", type=float, default=1e-3)
    ap.add_argument("--max-iter", type=int, default=100)
    ap.add_argument("--reg-covar", type=float, default=1e-6)
    ap.add_argument("--no-sklearn", action="store_true", help="time BatchedGMM only")
    ap.add_argument("--gmr", action="store_true", help="also time a loop over the gmr package's GMM")
    ap.add_argument("--repeats", type=int, default=1, help="runs per method (same data); the fastest is kept")
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    # import every library that brings a thread pool *before* limiting them: threadpoolctl
    # only limits the pools that are loaded when it is called (sklearn's own libgomp and
    # scipy's OpenBLAS would otherwise use every core)
    import scipy.linalg  # noqa: F401
    import sklearn.cluster  # noqa: F401
    import sklearn.mixture  # noqa: F401

    try:
        from threadpoolctl import threadpool_info, threadpool_limits

        limiter = threadpool_limits(args.threads)
        pools = sorted({(p["internal_api"], p["num_threads"]) for p in threadpool_info()})
    except ImportError:  # pragma: no cover
        limiter, pools = None, []
    dtype = getattr(torch, args.dtype)

    # warm-up (first-call allocations, lazy imports)
    Xw, lw = make_data(8, args.points, seed=123)
    run_batched(Xw, lw, args.K, args.tol, args.max_iter, args.reg_covar, dtype)
    if not args.no_sklearn:
        run_sklearn(Xw[:2], lw[:2], args.K, args.tol, args.max_iter, args.reg_covar)

    have_gmr = args.gmr and run_gmr(Xw[:1], lw[:1], args.K, args.tol, 2, args.reg_covar) is not None
    others = " vs gmr loop" if have_gmr else ""
    print(f"# BatchedGMM ({args.dtype}) vs sklearn GaussianMixture loop{others}")
    print(f"# K={args.K} D=4 full covariances, ~{args.points} points/model, tol={args.tol}, "
          f"max_iter={args.max_iter}, reg_covar={args.reg_covar}, threads={args.threads}, repeats={args.repeats}, "
          f"torch {torch.__version__}")
    print(f"# thread pools (api, threads): {pools}, torch threads {torch.get_num_threads()}")
    head = (f"{'B':>5} | {'batched s':>9} {'sklearn s':>9} {'ratio':>6} | {'cpu b s':>7} {'cpu s s':>8} {'ratio':>6} | "
            f"{'LL batched':>10} {'LL sklearn':>10} {'dLL':>7} {'se':>6} | {'fail b':>6} {'fail s':>6} | "
            f"{'iter b':>6} {'iter s':>6} {'conv b':>6}")
    if have_gmr:
        head += f" | {'gmr s':>8} {'LL gmr':>8} {'fail g':>6}"
    print(head)
    print("-" * len(head))
    last = None
    for B in args.sizes:
        X, lengths = make_data(B, args.points, seed=B)
        rb = summarise(best_of(args.repeats, run_batched, X, lengths, args.K, args.tol, args.max_iter,
                               args.reg_covar, dtype), X, lengths)
        if args.no_sklearn:
            rs = dict(wall=float("nan"), cpu=float("nan"), ll=float("nan"), failed=0, exceptions=0,
                      n_iter=float("nan"), ll_models=np.full(B, np.nan))
        else:
            rs = summarise(best_of(args.repeats, run_sklearn, X, lengths, args.K, args.tol, args.max_iter,
                                   args.reg_covar), X, lengths)
        fb, fs = rb["failed"] + rb["exceptions"], rs["failed"] + rs["exceptions"]
        dll, se = paired_dll(rb, rs)
        row = (f"{B:>5} | {rb['wall']:>9.3f} {rs['wall']:>9.3f} {rs['wall'] / rb['wall']:>5.1f}x | "
               f"{rb['cpu']:>7.3f} {rs['cpu']:>8.3f} {rs['cpu'] / rb['cpu']:>5.1f}x | "
               f"{rb['ll']:>10.4f} {rs['ll']:>10.4f} {dll:>+7.4f} {se:>6.4f} | {fb:>6d} {fs:>6d} | "
               f"{rb['n_iter']:>6.1f} {rs['n_iter']:>6.1f} {rb['converged']:>6.3f}")
        if have_gmr:
            rg = summarise(run_gmr(X, lengths, args.K, args.tol, args.max_iter, args.reg_covar), X, lengths)
            row += f" | {rg['wall']:>8.2f} {rg['ll']:>8.4f} {rg['failed'] + rg['exceptions']:>6d}"
        print(row, flush=True)
        if rb["fallbacks"]:
            print(f"#   batched covariance fallbacks at B={B}: {rb['fallbacks']} models (counted as failed)")
        last = (B, rb, rs, fb, dll, se)
    print("# ratio = sklearn time / batched time; cpu = process CPU time (robust to other load on a "
          "shared machine); LL = mean log-likelihood per point, same float64 scorer for all; dLL = mean "
          "paired per-model difference (batched - sklearn), se its standard error; fail b counts "
          "covariance fallbacks")
    if last is not None and not args.no_sklearn:
        B, rb, rs, fb, dll, se = last
        wall_x, cpu_x = rs["wall"] / rb["wall"], rs["cpu"] / rb["cpu"]
        checks = [
            (f"speed-up at B={B} >= 30x in CPU time (cpu {cpu_x:.1f}x; wall {wall_x:.1f}x)", cpu_x >= 30.0),
            (f"mean LL no worse than sklearn's (paired dLL {dll:+.4f} >= -2 se = {-2 * se:.4f})", dll >= -2 * se),
            (f"zero failed fits, covariance fallbacks included ({fb})", fb == 0),
        ]
        for name, ok in checks:
            print(f"# {'PASS' if ok else 'FAIL'}: {name}")
        return 0 if all(ok for _, ok in checks) else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
