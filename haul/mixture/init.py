"""Initialisation kernels of the batched mixtures: k-means++ / Lloyd and time bins.

All functions work on ``B`` independent point sets at once, padded to ``N`` points with
weights ``w`` (0 = masked), and take their random numbers as given uniforms (drawn per model
up front), so a model's result does not depend on batching or on trailing padding.
"""
from __future__ import annotations

import math
from typing import Optional, Tuple

import torch

__all__ = ["cluster_sums", "kmeans", "kmeans_trials", "nearest_center", "sample_indices", "time_bins"]

#: Lloyd's working set is compacted when the models still moving drop to this fraction of it.
_LLOYD_COMPACT_AT = 0.8


#: Points per block of :func:`nearest_center`, chosen so that a block's (B, K, n) distances take
#: about this many bytes: small enough to stay in a CPU core's cache through the four passes
#: over them (about 1.4x faster than one (B, K, N) array for 30 models of 11 277 points).
_NEAREST_BLOCK_BYTES = 1 << 21


def nearest_center(X: torch.Tensor, C: torch.Tensor, out: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Index of the nearest centre for every point.

    Parameters
    ----------
    X : Tensor, shape (B, N, D)
    C : Tensor, shape (B, K, D)
    out : Tensor, shape (>= B, K, N), optional
        Work buffer for the distances (avoids a large allocation per call).

    Returns
    -------
    Tensor of int64, shape (B, N)
    """
    B, K = C.shape[:2]
    N = X.shape[1]
    cc = (C * C).sum(-1)[..., None]
    Xt = X.transpose(1, 2)
    # first index of the minimum, K - max_k [d_k <= min] (K - k), with the comparison written
    # in place into the distances as 1.0 / 0.0: on CPUs these float passes are several times
    # faster than min(1).indices, argmin or a boolean comparison; a column without a minimum
    # (NaN) gets the last centre.  The distances are |c|^2 - 2 c.x (|x|^2 does not change the argmin).
    rev = torch.arange(K, 0, -1, dtype=X.dtype, device=C.device)[None, :, None]
    n = N if X.device.type != "cpu" else max(512, _NEAREST_BLOCK_BYTES // max(1, B * K * X.element_size()))
    n = max(1, min(n, N))  # blocks of n points (one block off CPUs)
    buf = torch.empty(B * K * n, dtype=X.dtype, device=X.device) if out is None else out.reshape(-1)
    first = torch.empty(B, N, dtype=X.dtype, device=X.device)
    for s in range(0, N, n):
        e = min(s + n, N)
        d = torch.baddbmm(cc, C, Xt[:, :, s:e], alpha=-2.0, out=buf[:B * K * (e - s)].view(B, K, e - s))
        torch.amax(d.le_(d.amin(1, keepdim=True)).mul_(rev), 1, out=first[:, s:e])
    return (K - first.long()).clamp_(max=K - 1)


def cluster_sums(
    X: torch.Tensor, w: torch.Tensor, labels: torch.Tensor, K: int, Xw: Optional[torch.Tensor] = None
) -> Tuple[torch.Tensor, torch.Tensor]:
    """Weighted sums and counts per cluster, ``(B, K, D)`` and ``(B, K)``, by scatter-add.

    ``Xw`` (B, N, D), optional: ``X * w[..., None]`` when the caller already has it.
    """
    B, N, D = X.shape
    sums = torch.zeros(B, K, D, dtype=X.dtype, device=X.device)
    sums.scatter_add_(1, labels[..., None].expand(B, N, D), X * w[..., None] if Xw is None else Xw)
    cnt = torch.zeros(B, K, dtype=X.dtype, device=X.device)
    cnt.scatter_add_(1, labels, w)
    return sums, cnt


def kmeans_trials(K: int) -> int:
    """Candidates per k-means++ step (scikit-learn's greedy rule)."""
    return 2 + int(math.log(K))


def sample_indices(weights: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Indices drawn with probability proportional to ``weights`` (B, N), one per uniform.

    Inverse-CDF sampling with given uniforms ``u`` (B, L) in [0, 1): the draws do not depend
    on trailing zero-weight entries, so padded and unpadded data get the same samples (unlike
    ``torch.multinomial``), and zero-weight entries are never drawn.  Returns (B, L) int64.
    """
    cdf = torch.cumsum(weights.double(), dim=1)  # float64: the same draws in any working dtype
    u = u * cdf[:, -1:]
    idx = torch.searchsorted(cdf, u, right=True)
    return idx.clamp_(max=weights.shape[1] - 1)


def kmeans(
    X: torch.Tensor, w: torch.Tensor, K: int, n_iter: int, u: torch.Tensor, n_trials: Optional[int] = None
) -> Tuple[torch.Tensor, torch.Tensor]:
    """Batched weighted k-means: greedy k-means++ seeding, then Lloyd iterations.

    Parameters
    ----------
    X : Tensor, shape (B, N, D)
    w : Tensor, shape (B, N)
        Point weights (0 = masked).
    K : int
    n_iter : int
        Lloyd iterations at most; a model stops as soon as none of its points moves.
    u : Tensor, shape (B, 1 + (K - 1) L), float64
        Uniforms in [0, 1) for the seeding (``L`` candidates per step).
    n_trials : int, optional
        Candidates ``L`` per seeding step; default :func:`kmeans_trials` (scikit-learn's
        greedy k-means++); 1 is the classic k-means++ of Arthur and Vassilvitskii.

    Returns
    -------
    labels : Tensor of int64, shape (B, N)
        Nearest centre of every point.
    centers : Tensor, shape (B, K, D)
    """
    B, N, D = X.shape
    dev = X.device
    # rows without any valid point sample uniformly (their result is discarded)
    w_s = torch.where(w.sum(1, keepdim=True) > 0, w, torch.ones_like(w))
    n_trials = kmeans_trials(K) if n_trials is None else int(n_trials)
    Xt = X.transpose(1, 2)
    xx = (X * X).sum(-1)[:, None, :]  # (B, 1, N)
    first = sample_indices(w_s, u[:, :1])[:, 0]
    centers = torch.empty(B, K, D, dtype=X.dtype, device=dev)
    centers[:, 0] = torch.gather(X, 1, first[:, None, None].expand(B, 1, D))[:, 0]
    c0 = centers[:, :1]
    closest = (torch.baddbmm(xx + (c0 * c0).sum(-1)[..., None], c0, Xt, alpha=-2.0)[:, 0]).clamp_min_(0.0)
    d = torch.empty(B, n_trials, N, dtype=X.dtype, device=dev)
    for c in range(1, K):
        pot = closest * w_s
        tot = pot.sum(1, keepdim=True)
        probs = torch.where(tot > 0, pot, w_s)  # all points already centres: pick uniformly
        cand = sample_indices(probs, u[:, 1 + (c - 1) * n_trials: 1 + c * n_trials])  # (B, L)
        Cc = torch.gather(X, 1, cand[..., None].expand(B, n_trials, D))
        # squared distances to the candidates, capped by the current closest distance
        torch.baddbmm(xx + (Cc * Cc).sum(-1)[..., None], Cc, Xt, alpha=-2.0, out=d)
        torch.minimum(d, closest[:, None, :], out=d)
        best = torch.bmm(d, w_s[..., None])[..., 0].argmin(1)  # (B,) lowest potential
        centers[:, c] = torch.gather(Cc, 1, best[:, None, None].expand(B, 1, D))[:, 0]
        closest = torch.gather(d, 1, best[:, None, None].expand(B, 1, N))[:, 0].clamp_min_(0.0)
    buf = torch.empty(B, K, N, dtype=X.dtype, device=dev)
    labels = nearest_center(X, centers, buf)
    # Lloyd iterations on a working set that shrinks as models stop moving.  A model whose
    # labels did not move is at a fixed point (the same labels give the same centres), so it
    # may stay in the working set until enough models have stopped to make compacting pay.
    idx = torch.nonzero(w.sum(1) > 0).flatten()
    Xa, wa, la, Ca = (t.index_select(0, idx) for t in (X, w, labels, centers))
    Xwa = Xa * wa[..., None]
    for it in range(n_iter):
        if idx.numel() == 0:
            break
        sums, cnt = cluster_sums(Xa, wa, la, K, Xw=Xwa)
        Ca = torch.where(cnt[..., None] > 0, sums / cnt.clamp_min(1e-30)[..., None], Ca)
        new = nearest_center(Xa, Ca, buf)
        moved = ((new != la) & (wa > 0)).any(1)
        la = new
        n_live = int(moved.sum())
        if n_live <= _LLOYD_COMPACT_AT * idx.numel() or it == n_iter - 1:
            centers.index_copy_(0, idx, Ca)
            labels.index_copy_(0, idx, la)
            if n_live == 0:
                break
            keep = torch.nonzero(moved).flatten()
            idx, Xa, wa, Xwa, la, Ca = (t.index_select(0, keep) for t in (idx, Xa, wa, Xwa, la, Ca))
    return labels, centers


def time_bins(Xs: torch.Tensor, valid: torch.Tensor, K: int) -> Tuple[torch.Tensor, torch.Tensor]:
    """Split each model's valid points into ``K`` equal-count bins along dimension 0.

    Parameters
    ----------
    Xs : Tensor, shape (B, N, D)
    valid : Tensor of bool, shape (B, N)

    Returns
    -------
    labels : Tensor of int64, shape (B, N)
        Bin of every point (masked points: an arbitrary bin; they carry no weight).
    centers : Tensor, shape (B, K, D)
        The valid point at the middle rank of each bin (stands in for an empty bin).
    """
    B, N, D = Xs.shape
    t = torch.where(valid, Xs[..., 0], torch.full_like(Xs[..., 0], math.inf))
    order = torch.argsort(t, dim=1, stable=True)
    rank = torch.empty_like(order)
    rank.scatter_(1, order, torch.arange(N, device=Xs.device).expand(B, N))
    n = valid.sum(1, keepdim=True).clamp_min(1)  # (B, 1)
    labels = torch.div(rank * K, n, rounding_mode="floor").clamp_(0, K - 1)
    mid = torch.div((2 * torch.arange(K, device=Xs.device)[None] + 1) * n, 2 * K, rounding_mode="floor")
    mid = mid.clamp_(max=N - 1)
    pick = torch.gather(order, 1, mid)  # (B, K)
    centers = torch.gather(Xs, 1, pick[..., None].expand(B, K, D))
    return labels, centers


