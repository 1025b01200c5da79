"""Batched Gaussian mixture models: EM for many independent GMMs in one tensor program.

:class:`BatchedGMM` fits ``B`` independent mixtures of ``K`` Gaussians, one per row of a
padded tensor ``X`` of shape ``(B, N, D)``, with every E- and M-step a handful of batched
tensor operations over all models at once (no Python loop over models).
:class:`GMMEncoder` uses it to encode every (sample, feature) sequence of points ``(t, ξ)``
by one GMM, as in Section III-B of the paper, and builds the representation of Eq. (6).

Numerical design
----------------
* Every model is fitted in its own *standardised frame*: its valid points are centred on
  their mean and each dimension is divided by ``s_d = sqrt(var_d + reg_covar)``.  The
  regularisation is carried over exactly (``reg_covar / s_d**2`` on the diagonal), so the
  fit is the same maximum-likelihood problem as in the data's own units (scikit-learn's
  semantics: ``reg_covar`` is added to the diagonal of every covariance in data units), but
  the arithmetic is scale-free and float32 is accurate enough.
* The Gaussian log densities are a quadratic form, so with the per-point feature vector
  ``φ(x) = [x_i x_j (i <= j), x, 1]`` (``Q = D (D + 1) / 2 + D + 1`` terms) the E-step is one
  batched matrix product ``log p(x_n, k) = A_k · φ(x_n)`` and the M-step's sufficient
  statistics (counts, sums, second moments) are another, ``R^T Φ``.  Both work on the
  ``(B, K, N)`` layout with preallocated buffers; the softmax over components runs in place.
* Small per-component algebra (covariances, batched Cholesky via
  :func:`torch.linalg.cholesky_ex`, triangular inverses, log-determinants) runs in float64
  whatever the working dtype; it costs ``O(B K D^3)``, negligible beside the ``O(B K N Q)``
  bulk.  A component whose covariance is not positive definite has its regularisation raised
  (x10, a few times) for that component only; if that still fails it falls back to the
  model's overall spread.  Failures are detected per model, never raised.
* Convergence is per model (``|Δ mean log-likelihood| < tol``, as scikit-learn); a converged
  model's parameters stop changing, and the working set is compacted as models converge.
  In float32 the mean log-likelihood is resolved to about 1e-5..1e-4, so a ``tol`` below
  ~1e-4 needs float64.
* Large batches are split into chunks of ``batch_size`` models of similar length, each cut to
  its longest valid extent (cache-friendly on CPUs).  All random numbers (k-means++ seeding)
  are drawn per model up front from a :class:`torch.Generator` seeded by ``random_state``,
  so a model's fit does not depend on the chunking, nor on trailing padding.
* Degenerate input does not crash or produce NaN: constant sequences (zero variance; the
  covariance is ``reg_covar``), fewer valid points than components (the extra components are
  duplicates of data points with tiny weights and keep their initial parameters), all-masked
  rows (uniform weights, zero means, identity covariances, ``lower_bound_ = 0``), and
  non-finite points (treated as masked).
"""
from __future__ import annotations

import logging
import math
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.encoders.base import Encoder, sequence_points
from haul.schema import GMMEncoderConfig

log = logging.getLogger(__name__)

__all__ = ["BatchedGMM", "GMMEncoder", "select_k_bic", "register"]

_COV_TYPES = ("full", "diag")
_INITS = ("kmeans++", "time_bins")
_LOG_2PI = math.log(2.0 * math.pi)

TensorLike = Union[torch.Tensor, np.ndarray]


def _as_dtype(dtype: Union[str, torch.dtype]) -> torch.dtype:
    if isinstance(dtype, torch.dtype):
        out = dtype
    else:
        out = getattr(torch, str(dtype).replace("torch.", ""), None)
    if out not in (torch.float32, torch.float64):
        raise ValueError(f"dtype must be float32 or float64, got {dtype!r}")
    return out


class _Tri:
    """Index tables for the upper triangle ``(i, j), i <= j`` of a ``D x D`` matrix.

    Attributes
    ----------
    i, j : Tensor of int64, shape (Dq,)
        Row-major upper-triangle indices, ``Dq = D (D + 1) / 2``.
    flat : Tensor of int64, shape (Dq,)
        ``i * D + j``: positions in a flattened ``D x D`` matrix.
    sym : Tensor of int64, shape (D * D,)
        For every entry of a flattened symmetric matrix, its position in the ``Dq`` list.
    diag : Tensor of int64, shape (D,)
        Positions of the diagonal entries in the ``Dq`` list.
    """

    def __init__(self, D: int, device) -> None:
        iu = torch.triu_indices(D, D, device=device)
        self.D = D
        self.i, self.j = iu[0], iu[1]
        self.flat = self.i * D + self.j
        pos = torch.empty(D, D, dtype=torch.long, device=device)
        q = torch.arange(self.i.numel(), device=device)
        pos[self.i, self.j] = q
        pos[self.j, self.i] = q
        self.sym = pos.flatten()
        self.diag = pos.diagonal().clone()
        self.offdiag = self.i != self.j
        self.pair_list: List[Tuple[int, int]] = list(zip(self.i.tolist(), self.j.tolist()))

        self._mats: Dict[torch.dtype, Tuple[torch.Tensor, ...]] = {}

    # Selections are products with constant one-hot matrices: one large GEMM over all the
    # batch dimensions, much faster on CPU than index_select / advanced indexing on a last
    # dimension of size 4..16.
    def _sel(self, dtype: torch.dtype) -> Tuple[torch.Tensor, ...]:
        if dtype not in self._mats:
            D, Dq, dev = self.D, self.i.numel(), self.i.device
            q = torch.arange(Dq, device=dev)
            Si = torch.zeros(D, Dq, dtype=dtype, device=dev)
            Si[self.i, q] = 1.0
            Sj = torch.zeros(D, Dq, dtype=dtype, device=dev)
            Sj[self.j, q] = 1.0
            Sup = torch.zeros(D * D, Dq, dtype=dtype, device=dev)
            Sup[self.flat, q] = 1.0
            Ssym = torch.zeros(Dq, D * D, dtype=dtype, device=dev)
            Ssym[self.sym, torch.arange(D * D, device=dev)] = 1.0
            Sd = torch.zeros(D, Dq, dtype=dtype, device=dev)
            Sd[torch.arange(D, device=dev), self.diag] = 1.0
            self._mats[dtype] = (Si, Sj, Sup, Ssym, Sd)
        return self._mats[dtype]

    def pairs(self, x: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        """``(..., D) -> ((..., Dq), (..., Dq))``: ``x_i`` and ``x_j`` for every pair ``i <= j``."""
        Si, Sj = self._sel(x.dtype)[:2]
        return x @ Si, x @ Sj

    def diag_up(self, d: torch.Tensor) -> torch.Tensor:
        """``(..., D) -> (..., Dq)``: a diagonal matrix in the upper-triangle layout."""
        Sd = self._sel(d.dtype)[4]
        return d @ Sd

    def upper(self, M: torch.Tensor) -> torch.Tensor:
        """``(..., D, D) -> (..., Dq)`` upper-triangle entries."""
        return M.flatten(-2) @ self._sel(M.dtype)[2]

    def full(self, U: torch.Tensor) -> torch.Tensor:
        """``(..., Dq) -> (..., D, D)`` symmetric matrix."""
        return (U @ self._sel(U.dtype)[3]).unflatten(-1, (self.D, self.D))


def _tri(D: int, device) -> _Tri:
    return _Tri(D, device)


class _Frame:
    """Per-model affine frame ``x' = (x - shift) / scale``.

    Parameters
    ----------
    shift, scale : Tensor, shape (B, D), float64
    """

    def __init__(self, shift: torch.Tensor, scale: torch.Tensor) -> None:
        self.shift = shift
        self.scale = scale

    @staticmethod
    def from_data(X: torch.Tensor, w: torch.Tensor, reg: float) -> "_Frame":
        """Frame of the weighted points: mean and ``sqrt(var + reg)`` per dimension.

        ``X`` (B, N, D) with masked points already zeroed, ``w`` (B, N).
        """
        X64, w64 = X.double(), w.double()[:, None, :]  # (B, N, D), (B, 1, N)
        nn = w64.sum(-1).clamp_min(1e-300)  # (B, 1)
        shift = torch.bmm(w64, X64)[:, 0] / nn  # (B, D)
        var = torch.bmm(w64, (X64 - shift[:, None]) ** 2)[:, 0] / nn
        return _Frame(shift, _scale_from_var(var, reg))

    @staticmethod
    def from_params(weights: torch.Tensor, means: torch.Tensor, covs: torch.Tensor) -> "_Frame":
        """Frame of a fitted mixture (its overall mean and spread); deterministic in the params."""
        w = weights.double()
        mu = means.double()
        var_k = torch.diagonal(covs.double(), dim1=-2, dim2=-1)  # (B, K, D)
        shift = (w[..., None] * mu).sum(1)
        var = (w[..., None] * (var_k + (mu - shift[:, None]) ** 2)).sum(1)
        return _Frame(shift, _scale_from_var(var, 0.0))

    def points(self, X: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        """``(X - shift) / scale`` computed in ``X``'s dtype, returned in ``dtype``; (B, N, D)."""
        dt = X.dtype
        return ((X - self.shift.to(dt)[:, None]) * torch.reciprocal(self.scale).to(dt)[:, None]).to(dtype)

    def means_in(self, mu: torch.Tensor) -> torch.Tensor:
        return (mu.double() - self.shift[:, None]) / self.scale[:, None]

    def means_out(self, mu: torch.Tensor) -> torch.Tensor:
        return mu * self.scale[:, None] + self.shift[:, None]

    def covs_in(self, cov: torch.Tensor) -> torch.Tensor:
        s = self.scale[:, None]
        return cov.double() / (s[..., :, None] * s[..., None, :])

    def covs_out(self, cov: torch.Tensor) -> torch.Tensor:
        s = self.scale[:, None]
        return cov * (s[..., :, None] * s[..., None, :])

    def log_det(self) -> torch.Tensor:
        """``sum_d log scale_d``, shape (B,): subtract from standardised log densities."""
        return torch.log(self.scale).sum(-1)

    def index(self, idx: torch.Tensor) -> "_Frame":
        return _Frame(self.shift[idx], self.scale[idx])


def _scale_from_var(var: torch.Tensor, reg: float) -> torch.Tensor:
    s2 = var.clamp_min(0.0) + max(float(reg), 0.0)
    # a dimension with no spread at all (and reg_covar = 0) keeps unit scale
    return torch.where(s2 > 1e-300, s2, torch.ones_like(s2)).sqrt()


def _features_t(Xs: torch.Tensor, iu: _Tri) -> torch.Tensor:
    """Quadratic feature map ``φ(x) = [x_i x_j (i <= j), x, 1]``, points last.

    Parameters
    ----------
    Xs : Tensor, shape (B, N, D)

    Returns
    -------
    Tensor, shape (B, Q, N) with ``Q = D (D + 1) / 2 + D + 1``
    """
    Xt = Xs.transpose(1, 2).contiguous()  # (B, D, N)
    quad = Xt[:, iu.i] * Xt[:, iu.j]  # (B, Dq, N)
    return torch.cat([quad, Xt, torch.ones_like(Xt[:, :1])], dim=1)


def _safe_cholesky(cov: torch.Tensor, jitter0: float) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Batched Cholesky that raises the diagonal of the failing matrices only.

    Parameters
    ----------
    cov : Tensor, shape (..., D, D), float64
    jitter0 : float
        First extra diagonal term tried for a failing matrix (then x10, up to 1).

    Returns
    -------
    L : Tensor, shape (..., D, D)
        Lower Cholesky factor of the returned ``cov``.
    cov : Tensor, shape (..., D, D)
        ``cov`` with the extra diagonal terms that were needed (identity where all failed).
    bumped : Tensor of bool, shape (...)
        Which matrices needed the fallback.
    """
    L, info = torch.linalg.cholesky_ex(cov)
    bad = info != 0
    bumped = bad.clone()
    if bool(bad.any()):
        D = cov.shape[-1]
        eye = torch.eye(D, dtype=cov.dtype, device=cov.device)
        jitter = jitter0
        while bool(bad.any()) and jitter <= 1.0:
            # scale the jitter by the matrix's own size so that it acts in relative terms
            size = torch.diagonal(cov, dim1=-2, dim2=-1).abs().mean(-1).clamp_min(1.0)
            add = (jitter * size)[..., None, None] * eye
            cov = torch.where(bad[..., None, None], cov + add, cov)
            L2, info = torch.linalg.cholesky_ex(cov)
            L = torch.where(bad[..., None, None], L2, L)
            bad = info != 0
            jitter *= 10.0
        if bool(bad.any()):
            cov = torch.where(bad[..., None, None], eye.expand_as(cov), cov)
            L = torch.where(bad[..., None, None], eye.expand_as(L), L)
    return L, cov, bumped


def _coefficients(log_w: torch.Tensor, mu: torch.Tensor, L: torch.Tensor, iu: _Tri) -> torch.Tensor:
    """Coefficients ``A`` with ``log(w_k N(x; mu_k, L_k L_k^T)) = A_k · φ(x)``.

    The triangular inverse ``L^{-1}`` (forward substitution), the precision
    ``P = L^{-T} L^{-1}``, ``P mu`` and the log-determinant are computed entry by entry on
    ``(B, K)`` planes: ``O(D^3)`` element-wise operations over all models at once, much faster
    on CPU than ``B K`` tiny LAPACK / GEMM calls.

    Parameters
    ----------
    log_w : Tensor, shape (B, K)
    mu : Tensor, shape (B, K, D)
    L : Tensor, shape (B, K, D, D)
        Lower Cholesky factors of the covariances (positive diagonal).
    iu : _Tri
        Upper-triangle index tables.

    Returns
    -------
    Tensor, shape (B, K, Q), same dtype as the inputs
        ``[-P_ii / 2 (i = j) or -P_ij (i < j) for (i, j) upper, P mu, log w - (D log 2π +
        log|Σ| + mu^T P mu) / 2]``.
    """
    D = mu.shape[-1]
    Ls = L.permute(2, 3, 0, 1).contiguous()  # (D, D, B, K): Ls[i, j] is a (B, K) plane
    ms = mu.permute(2, 0, 1).contiguous()  # (D, B, K)
    rdiag = [torch.reciprocal(Ls[i, i]) for i in range(D)]
    inv: List[List[Optional[torch.Tensor]]] = [[None] * D for _ in range(D)]
    for i in range(D):
        inv[i][i] = rdiag[i]
        for j in range(i):
            acc = Ls[i, j] * inv[j][j]
            for m in range(j + 1, i):
                acc = acc + Ls[i, m] * inv[m][j]
            inv[i][j] = -acc * rdiag[i]
    P: Dict[Tuple[int, int], torch.Tensor] = {}
    for a, b in iu.pair_list:
        acc = inv[b][a] * inv[b][b]
        for c in range(b + 1, D):
            acc = acc + inv[c][a] * inv[c][b]
        P[(a, b)] = acc
    quad = [(-0.5 if a == b else -1.0) * P[(a, b)] for a, b in iu.pair_list]
    pmu = []
    for a in range(D):
        acc = P[(0, a)] * ms[0]
        for b in range(1, D):
            acc = acc + P[(min(a, b), max(a, b))] * ms[b]
        pmu.append(acc)
    mPm = pmu[0] * ms[0]
    logdet = torch.log(Ls[0, 0])
    for a in range(1, D):
        mPm = mPm + pmu[a] * ms[a]
        logdet = logdet + torch.log(Ls[a, a])
    const = log_w - 0.5 * (D * _LOG_2PI + mPm) - logdet
    return torch.stack(quad + pmu + [const], dim=-1)


class BatchedGMM:
    """Many independent Gaussian mixture models fitted by EM in one tensor program.

    Row ``b`` of the data, ``X[b]`` with its mask ``mask[b]``, is the training set of model
    ``b``.  All models share ``n_components``, the options and the iteration budget; each one
    has its own convergence test.  After fitting, the components of every model are sorted by
    their mean along dimension 0 (time), so that parameters are comparable across models.

    Parameters
    ----------
    n_components : int
        Number of mixture components ``K``.
    covariance_type : {"full", "diag"}
        Full or diagonal covariance matrices (always returned as ``(D, D)`` matrices).
    reg_covar : float
        Non-negative value added to the diagonal of every covariance, in data units
        (as :class:`sklearn.mixture.GaussianMixture`).
    tol : float
        A model has converged when its mean log-likelihood per point changes by less.
    max_iter : int
        EM iterations at most.
    init : {"kmeans++", "time_bins"}
        ``"kmeans++"``: batched k-means++ seeding (greedy, ``2 + log K`` local trials, as
        scikit-learn) then up to ``init_iter`` batched Lloyd iterations, then one M-step from
        the hard assignment.  ``"time_bins"``: split each model's valid points into ``K``
        bins of equal count along dimension 0 (time) and take one M-step from them.
    n_init : int
        Number of initialisations; per model, the fit with the best lower bound is kept.
    random_state : int or None
        Seed of the :class:`torch.Generator` used by the k-means++ seeding.
    dtype : torch.dtype or str
        Working dtype of the bulk (``(B, K, N)``) tensors: float32 or float64.
    device : str or torch.device
        Where the tensors live (``"cpu"``, ``"cuda"``, ...).
    init_iter : int
        Lloyd iterations at most for ``init="kmeans++"`` (stops early when no point moves).
    batch_size : int, optional
        Models fitted together in one tensor program; larger ``B`` is split into chunks of
        models of similar length, each cut to its longest valid extent.  Default 1024 on the
        CPU (cache-friendly), 32768 on GPUs.  Results do not depend on it (random numbers
        are drawn per model up front) beyond floating-point rounding.
    weights_init : Tensor, shape (B, K), optional
    means_init : Tensor, shape (B, K, D), optional
    covariances_init : Tensor, shape (B, K, D, D), optional
        User-supplied initial parameters (data units).  Any one that is missing is computed
        from a hard assignment of each point to its nearest initial mean (``means_init``) or,
        without ``means_init``, from ``init``.

    Attributes
    ----------
    weights_ : Tensor, shape (B, K)
        Mixture weights; each row sums to one.
    means_ : Tensor, shape (B, K, D)
        Component means, sorted by ``means_[..., 0]`` (time) within each model.
    covariances_ : Tensor, shape (B, K, D, D)
        Component covariances (``reg_covar`` included).
    converged_ : Tensor of bool, shape (B,)
    n_iter_ : Tensor of int64, shape (B,)
        EM iterations run by each model (the best initialisation's).
    lower_bound_ : Tensor, shape (B,), float64
        Mean log-likelihood per valid point at the last E-step (0 for an all-masked row).
    n_points_ : Tensor, shape (B,), float64
        Total weight of the valid points of each model.
    n_fallback_ : Tensor of int64, shape (B,)
        Components of each final model whose covariance needed a raised regularisation.
    """

    def __init__(
        self,
        n_components: int = 10,
        *,
        covariance_type: str = "full",
        reg_covar: float = 1e-6,
        tol: float = 1e-3,
        max_iter: int = 100,
        init: str = "kmeans++",
        n_init: int = 1,
        random_state: Optional[int] = 0,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
        init_iter: int = 30,
        batch_size: Optional[int] = None,
        weights_init: Optional[TensorLike] = None,
        means_init: Optional[TensorLike] = None,
        covariances_init: Optional[TensorLike] = None,
    ) -> None:
        if int(n_components) < 1:
            raise ValueError(f"n_components must be >= 1, got {n_components}")
        if covariance_type not in _COV_TYPES:
            raise ValueError(f"covariance_type must be one of {_COV_TYPES}, got {covariance_type!r}")
        if init not in _INITS:
            raise ValueError(f"init must be one of {_INITS}, got {init!r}")
        if reg_covar < 0:
            raise ValueError(f"reg_covar must be >= 0, got {reg_covar}")
        if int(max_iter) < 1 or int(n_init) < 1:
            raise ValueError("max_iter and n_init must be >= 1")
        self.n_components = int(n_components)
        self.covariance_type = covariance_type
        self.reg_covar = float(reg_covar)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.init = init
        self.n_init = int(n_init)
        self.random_state = random_state
        self.dtype = _as_dtype(dtype)
        self.device = torch.device(device)
        self.init_iter = int(init_iter)
        self.batch_size = batch_size
        self.weights_init = weights_init
        self.means_init = means_init
        self.covariances_init = covariances_init
        self._score_cache: Optional[Tuple[torch.Tensor, _Frame]] = None
        #: the working set is compacted when the live models drop to this fraction of it
        self._compact_at = 0.8

    # ------------------------------------------------------------------------------- public
    def fit(self, X: TensorLike, mask: Optional[TensorLike] = None) -> "BatchedGMM":
        """Fit one GMM per row of ``X``.

        Parameters
        ----------
        X : Tensor, shape (B, N, D)
            ``B`` independent data sets of (up to) ``N`` points each, padded.
        mask : Tensor of bool or float, shape (B, N), optional
            Which points are valid (bool) or their non-negative weights (float).  Default:
            all points valid.  Non-finite points are always ignored.

        Returns
        -------
        self
        """
        X, w = self._validate(X, mask)
        B, N, D = X.shape
        if B == 0 or D == 0:
            raise ValueError(f"X must hold at least one model and one dimension, got shape {tuple(X.shape)}")
        if N == 0:  # no points at all: one masked dummy point per model
            X, w, N = X.new_zeros(B, 1, D), w.new_zeros(B, 1), 1
        K = self.n_components
        dev = X.device
        user = {
            "weights": self._user(self.weights_init, (B, K)),
            "means": self._user(self.means_init, (B, K, D)),
            "covariances": self._user(self.covariances_init, (B, K, D, D)),
        }
        # all random numbers are drawn up front, per model: the result of a model does not
        # depend on how the models are split into chunks
        gen = torch.Generator(device=dev)
        if self.random_state is None:
            gen.seed()
        else:
            gen.manual_seed(int(self.random_state))
        draws = []
        for _ in range(self.n_init):
            if self.init == "kmeans++" and user["means"] is None:
                draws.append(torch.rand(B, 1 + (K - 1) * _n_trials(K), generator=gen, device=dev, dtype=torch.float64))
            else:
                draws.append(torch.zeros(B, 0, dtype=torch.float64, device=dev))
        # chunks of models with similar lengths, each cut to its longest valid extent
        pos = torch.arange(1, N + 1, device=dev)
        extent = ((w > 0) * pos).amax(1)  # (B,) one past the last valid point
        bs = self._batch_size(B)
        if B <= bs:
            chunks = [None]
        else:
            order = torch.argsort(extent, stable=True)
            chunks = [order[i:i + bs] for i in range(0, B, bs)]
        parts = []
        for ids in chunks:
            if ids is None:
                Nc = max(int(extent.max()), 1)
                Xc, wc = X[:, :Nc], w[:, :Nc]
                dc = draws
                uc = user
            else:
                Nc = max(int(extent[ids].max()), 1)
                Xc, wc = X[ids, :Nc], w[ids, :Nc]
                dc = [d[ids] for d in draws]
                uc = {k: (None if v is None else v[ids]) for k, v in user.items()}
            parts.append(self._fit_chunk(Xc, wc, dc, uc))
        if chunks == [None]:
            res = parts[0]
        else:
            idx = torch.cat(chunks)
            res = {}
            for key in parts[0]:
                cat = torch.cat([p[key] for p in parts], 0)
                res[key] = torch.empty_like(cat).index_copy_(0, idx, cat)
        dt = self.dtype
        self.weights_ = res["weights"].to(dt)
        self.means_ = res["means"].to(dt)
        self.covariances_ = res["covariances"].to(dt)
        self.converged_ = res["converged"]
        self.n_iter_ = res["n_iter"]
        self.lower_bound_ = res["lower_bound"]
        self.n_points_ = res["n_points"]
        self.n_fallback_ = res["n_fallback"]
        self._score_cache = None
        return self

    def _batch_size(self, B: int) -> int:
        if self.batch_size is not None:
            return max(int(self.batch_size), 1)
        # CPU: ~1000 models keep the (models, K, N) working tensors cache-friendly
        return 1024 if self.device.type == "cpu" else 32768

    def _fit_chunk(
        self, X: torch.Tensor, w: torch.Tensor, draws: List[torch.Tensor], user: Dict[str, Optional[torch.Tensor]]
    ) -> Dict[str, torch.Tensor]:
        """EM (``n_init`` times, best kept) for one chunk of models; data units, time-sorted."""
        B, N, D = X.shape
        n = w.double().sum(1)  # (B,)
        frame = _Frame.from_data(X, w, self.reg_covar)
        Xs = frame.points(X, self.dtype).masked_fill_((w <= 0)[..., None], 0.0)
        reg_s = self.reg_covar / frame.scale**2  # (B, D) float64
        iu = _tri(D, X.device)
        Ft = _features_t(Xs, iu)  # (B, Q, N)
        best = None
        for u in draws:
            p0 = self._initialize(X, Xs, w, Ft, frame, reg_s, iu, u, user)
            res = self._em(Ft, w, n, p0, reg_s, iu)
            if best is None:
                best = res
            else:
                better = res["lower_bound"] > best["lower_bound"]
                for key, val in res.items():
                    shape = (-1,) + (1,) * (val.dim() - 1)
                    best[key] = torch.where(better.view(shape), val, best[key])
        return self._finish(best, frame, n)

    def score_samples(self, X: TensorLike, models: Optional[TensorLike] = None) -> torch.Tensor:
        """Log density of every point under its model.

        Parameters
        ----------
        X : Tensor, shape (B', N, D)
        models : Tensor of int64, shape (B',), optional
            Which fitted model scores each row of ``X``; default ``arange(B)`` (then ``B' = B``).

        Returns
        -------
        Tensor, shape (B', N)
            ``log p(x_n)`` in data units (non-finite input points give non-finite values).
        """
        return self._rows(X, models, lambda lp: torch.logsumexp(lp, dim=1))

    def predict_proba(self, X: TensorLike, models: Optional[TensorLike] = None) -> torch.Tensor:
        """Posterior probability of each component for every point.

        Parameters
        ----------
        X : Tensor, shape (B', N, D)
        models : Tensor of int64, shape (B',), optional
            As in :meth:`score_samples`.

        Returns
        -------
        Tensor, shape (B', N, K)
        """
        return self._rows(X, models, lambda lp: torch.softmax(lp, dim=1).transpose(1, 2))

    def predict(self, X: TensorLike, models: Optional[TensorLike] = None) -> torch.Tensor:
        """Most probable component of every point, shape (B', N), int64."""
        return self._rows(X, models, lambda lp: lp.argmax(1))

    def score(
        self, X: TensorLike, mask: Optional[TensorLike] = None, models: Optional[TensorLike] = None
    ) -> torch.Tensor:
        """Mean log-likelihood per valid point of each data set under its model.

        Parameters
        ----------
        X : Tensor, shape (B', N, D)
        mask : Tensor of bool or float, shape (B', N), optional
        models : Tensor of int64, shape (B',), optional
            As in :meth:`score_samples`.

        Returns
        -------
        Tensor, shape (B',), float64
            ``sum_n w_n log p(x_n) / sum_n w_n`` (0 for a row without valid points).
        """
        Xv, w = self._validate(X, mask, check_d=True)
        ll = self.score_samples(Xv, models).double()
        w64 = w.double()
        tot = (torch.where(w64 > 0, ll, torch.zeros_like(ll)) * w64).sum(1)
        n = w64.sum(1)
        return torch.where(n > 0, tot / n.clamp_min(1e-300), torch.zeros_like(tot))

    def bic(
        self, X: TensorLike, mask: Optional[TensorLike] = None, models: Optional[TensorLike] = None
    ) -> torch.Tensor:
        """Bayesian information criterion of each model on its data (lower is better).

        ``BIC = -2 n score + p log n`` with ``n`` the total weight of the valid points and
        ``p`` the number of free parameters (:meth:`n_parameters`), as scikit-learn.

        Parameters
        ----------
        X : Tensor, shape (B', N, D)
        mask : Tensor of bool or float, shape (B', N), optional
        models : Tensor of int64, shape (B',), optional

        Returns
        -------
        Tensor, shape (B',), float64  (0 for a row without valid points)
        """
        Xv, w = self._validate(X, mask, check_d=True)
        n = w.double().sum(1)
        s = self.score(Xv, w, models)
        return -2.0 * s * n + self.n_parameters() * torch.log(n.clamp_min(1.0))

    def n_parameters(self) -> int:
        """Free parameters of one model: ``K - 1`` weights, ``K D`` means and the covariances."""
        K, D = self.n_components, self.means_.shape[-1]
        cov = K * D * (D + 1) // 2 if self.covariance_type == "full" else K * D
        return int(cov + K * D + K - 1)

    @classmethod
    def from_parameters(
        cls,
        weights: TensorLike,
        means: TensorLike,
        covariances: TensorLike,
        **kwargs: Any,
    ) -> "BatchedGMM":
        """A fitted estimator from given parameters (e.g. loaded from a state dict).

        Parameters
        ----------
        weights : Tensor, shape (B, K)
        means : Tensor, shape (B, K, D)
        covariances : Tensor, shape (B, K, D, D)
        **kwargs
            Constructor options (``n_components`` is taken from ``weights``).

        Returns
        -------
        BatchedGMM
        """
        weights = torch.as_tensor(weights)
        kwargs["n_components"] = int(weights.shape[1])
        self = cls(**kwargs)
        dev, dt = self.device, self.dtype
        self.weights_ = weights.to(dev, dt)
        self.means_ = torch.as_tensor(means).to(dev, dt)
        self.covariances_ = torch.as_tensor(covariances).to(dev, dt)
        B = self.weights_.shape[0]
        self.converged_ = torch.ones(B, dtype=torch.bool, device=dev)
        self.n_iter_ = torch.zeros(B, dtype=torch.long, device=dev)
        self.lower_bound_ = torch.zeros(B, dtype=torch.float64, device=dev)
        self.n_points_ = torch.zeros(B, dtype=torch.float64, device=dev)
        self.n_fallback_ = torch.zeros(B, dtype=torch.long, device=dev)
        self._score_cache = None
        return self

    # ------------------------------------------------------------------------------ internals
    def _validate(
        self, X: TensorLike, mask: Optional[TensorLike], check_d: bool = False
    ) -> Tuple[torch.Tensor, torch.Tensor]:
        """``X`` on the device in the working dtype with invalid points zeroed, and weights.

        Returns
        -------
        X : Tensor, shape (B, N, D)
        w : Tensor, shape (B, N), working dtype, 0 for masked or non-finite points
        """
        X = torch.as_tensor(X)
        # float64 input stays float64 until it is centred (large offsets lose nothing)
        X = X.to(self.device, torch.float64 if X.dtype == torch.float64 else self.dtype)
        if X.dim() != 3:
            raise ValueError(f"X must have shape (B, N, D), got {tuple(X.shape)}")
        if check_d and hasattr(self, "means_") and X.shape[-1] != self.means_.shape[-1]:
            raise ValueError(f"X has D={X.shape[-1]}, the models have D={self.means_.shape[-1]}")
        B, N, _ = X.shape
        finite = torch.isfinite(X).all(-1)  # (B, N)
        if mask is None:
            w = finite.to(self.dtype)
        else:
            m = torch.as_tensor(mask).to(self.device)
            if m.shape != (B, N):
                raise ValueError(f"mask must have shape {(B, N)}, got {tuple(m.shape)}")
            w = m.to(self.dtype)
            if m.dtype != torch.bool:
                if bool((w < 0).any()):
                    raise ValueError("mask weights must be non-negative")
                finite = finite & torch.isfinite(w)
            w = w.masked_fill(~finite, 0.0)
        if mask is not None or not bool(finite.all()):
            X = X.masked_fill((w <= 0)[..., None], 0.0)
        return X, w

    def _initialize(self, X, Xs, w, Ft, frame, reg_s, iu, u, user) -> Dict[str, torch.Tensor]:
        """Initial parameters in the standardised frame (float64).

        ``u`` (B, 1 + (K - 1) L) holds the uniforms of the k-means++ seeding; ``user`` the
        user-supplied initial parameters of these models.  Returns a dict with ``log_w``
        (B, K), ``mu`` (B, K, D) and ``cov`` (B, K, D, D).
        """
        B, N, D = X.shape
        K = self.n_components
        valid = w > 0
        means_init = user["means"]
        if means_init is not None:
            centers = frame.means_in(means_init).to(self.dtype)
            labels = _nearest(Xs * frame.scale[:, None].to(self.dtype), centers * frame.scale[:, None].to(self.dtype))
        elif self.init == "time_bins":
            labels, centers = _time_bins(Xs, valid, K)
        else:
            Xc = Xs * frame.scale[:, None].to(self.dtype)  # centred, data units (k-means metric)
            labels, centers_c = _kmeans(Xc, w, K, self.init_iter, u)
            centers = centers_c / frame.scale[:, None].to(self.dtype)
        Q = Ft.shape[1]
        M = torch.zeros(B, K, Q, dtype=self.dtype, device=X.device)
        M.scatter_add_(1, labels[..., None].expand(B, N, Q), Ft.transpose(1, 2) * w[..., None])
        fallback = {
            "log_w": torch.full((B, K), -math.log(K), dtype=torch.float64, device=X.device),
            "mu": centers.double(),
            "cov": torch.eye(D, dtype=torch.float64, device=X.device).expand(B, K, D, D).clone(),
        }
        p = self._mstep(M, w.double().sum(1), reg_s, iu, fallback)
        if means_init is not None:
            p["mu"] = frame.means_in(means_init)
        cov_init = user["covariances"]
        if cov_init is not None:
            p["cov"] = frame.covs_in(cov_init)
        w_init = user["weights"]
        if w_init is not None:
            wi = w_init.double().clamp_min(1e-300)
            p["log_w"] = torch.log(wi / wi.sum(1, keepdim=True))
        return p

    def _user(self, value, shape) -> Optional[torch.Tensor]:
        if value is None:
            return None
        t = torch.as_tensor(value).to(self.device, torch.float64)
        if tuple(t.shape) != tuple(shape):
            raise ValueError(f"initial parameter has shape {tuple(t.shape)}, expected {tuple(shape)}")
        return t

    def _mstep(self, M, n, reg_s, iu, prev) -> Dict[str, torch.Tensor]:
        """Parameters from the sufficient statistics ``M = R^T Φ``.

        Parameters
        ----------
        M : Tensor, shape (B, K, Q)
        n : Tensor, shape (B,), float64 — total weight of each model's points
        reg_s : Tensor, shape (B, D), float64 — regularisation in the standardised frame
        prev : dict
            Previous parameters (``log_w``, ``mu``, ``cov``), kept by empty components.

        Returns
        -------
        dict with ``log_w`` (B, K), ``mu`` (B, K, D), ``cov`` (B, K, D, D), float64
        """
        M = M.double()
        B, K, Q = M.shape
        D = reg_s.shape[-1]
        Dq = D * (D + 1) // 2
        eps = torch.finfo(self.dtype).eps
        nk_raw = M[..., -1]
        nk = nk_raw + 10.0 * eps
        mu = M[..., Dq:Dq + D] / nk[..., None]
        mi, mj = iu.pairs(mu)
        cov_up = M[..., :Dq] / nk[..., None] - mi * mj
        if self.covariance_type == "diag":
            cov_up = torch.where(iu.offdiag, 0.0, cov_up.clamp_min(0.0))
        cov = iu.full(cov_up + iu.diag_up(reg_s)[:, None, :])
        dead = nk_raw < 1e-8
        if bool(dead.any()):
            mu = torch.where(dead[..., None], prev["mu"], mu)
            cov = torch.where(dead[..., None, None], prev["cov"], cov)
        weights = nk / nk.sum(1, keepdim=True)
        return {"log_w": torch.log(weights), "mu": mu, "cov": cov}

    def _em(self, Ft, w, n, p0, reg_s, iu) -> Dict[str, torch.Tensor]:
        """EM with per-model convergence on a working set that is compacted as models stop.

        Parameters
        ----------
        Ft : Tensor, shape (B, Q, N)
            Feature map ``φ`` of the standardised points, transposed.
        w : Tensor, shape (B, N)
            Point weights.
        n : Tensor, shape (B,), float64
            Total weight per model.
        p0 : dict
            Initial ``log_w`` (B, K), ``mu`` (B, K, D), ``cov`` (B, K, D, D), float64.
        reg_s : Tensor, shape (B, D), float64
            Regularisation in the standardised frame.

        Returns
        -------
        dict
            Final ``log_w``, ``mu``, ``cov`` (standardised frame, float64) and per-model
            ``lower_bound`` (standardised frame), ``n_iter``, ``converged``, ``n_fallback``.
        """
        B, Q, N = Ft.shape
        K = self.n_components
        dev, dt = Ft.device, self.dtype
        jitter0 = max(float(torch.finfo(dt).eps) * 100.0, 1e-10)
        # exp() of very negative arguments takes a slow path on CPU; below this floor the
        # responsibility is < 1e-34 (float32) and is flushed to ~0 anyway
        exp_floor = -80.0 if dt == torch.float32 else -700.0

        full = dict(p0)
        full_L, full["cov"], bumped = _safe_cholesky(full["cov"], jitter0)
        lower = torch.zeros(B, dtype=torch.float64, device=dev)
        n_iter = torch.zeros(B, dtype=torch.long, device=dev)
        has_data = n > 0
        converged = ~has_data
        fallback = bumped.sum(1)

        idx = torch.nonzero(has_data).flatten()
        if idx.numel() == B:  # the common case: no copy
            Ftw, ww, nw, rw = Ft, w[:, None, :], n, reg_s
            pw = {k: full[k] for k in ("log_w", "mu", "cov")}
            Lw, fb_w = full_L, fallback
        else:
            sel = lambda t: t.index_select(0, idx)  # noqa: E731
            Ftw, ww, nw, rw = sel(Ft), sel(w)[:, None, :], sel(n), sel(reg_s)
            pw = {k: sel(full[k]) for k in ("log_w", "mu", "cov")}
            Lw, fb_w = sel(full_L), sel(fallback)
        lp_buf = torch.empty(idx.numel(), K, N, dtype=dt, device=dev)
        M_buf = torch.empty(idx.numel(), K, Q, dtype=dt, device=dev)
        At = _coefficients(pw["log_w"], pw["mu"], Lw, iu).to(dt)
        lb_prev = torch.full((idx.numel(),), -math.inf, dtype=torch.float64, device=dev)
        ww64 = ww.transpose(1, 2).double()  # (Bw, N, 1)
        live = torch.ones(idx.numel(), dtype=torch.bool, device=dev)
        all_live = True

        for it in range(1, self.max_iter + 1):
            Bw = idx.numel()
            if Bw == 0:
                break
            lp = lp_buf[:Bw]
            # ---- E-step: log w_k N(x_n | k) for all (model, component, point), in place
            torch.bmm(At, Ftw, out=lp)  # (Bw, K, N)
            mx = lp.amax(1, keepdim=True)  # (Bw, 1, N)
            lp.sub_(mx).clamp_min_(exp_floor).exp_()
            s = lp.sum(1, keepdim=True)
            lse = torch.log(s).add_(mx)  # (Bw, 1, N) log density of every point
            lp.mul_(s.reciprocal_().mul_(ww))  # responsibilities times point weights
            lb = torch.bmm(lse.double(), ww64).view(-1) / nw  # accumulated in float64
            # ---- M-step: sufficient statistics R^T φ, then the parameters
            M = torch.bmm(lp, Ftw.transpose(1, 2), out=M_buf[:Bw])  # (Bw, K, Q)
            new = self._mstep(M, nw, rw, iu, pw)
            Lnew, new["cov"], bumped = _safe_cholesky(new["cov"], jitter0)
            ok = (
                torch.isfinite(lb)
                & torch.isfinite(new["mu"]).all(-1).all(-1)
                & torch.isfinite(torch.diagonal(Lnew, dim1=-2, dim2=-1)).all(-1).all(-1)
            )
            upd = live & ok
            if all_live and bool(upd.all()):
                pw, Lw, fb_w = new, Lnew, bumped.sum(1)
            else:
                for key in pw:
                    shape = (-1,) + (1,) * (pw[key].dim() - 1)
                    pw[key] = torch.where(upd.view(shape), new[key], pw[key])
                Lw = torch.where(upd[:, None, None, None], Lnew, Lw)
                fb_w = torch.where(upd, bumped.sum(1), fb_w)
            # ---- per-model convergence (as scikit-learn: change of the mean log-likelihood)
            done = live & ((lb - lb_prev).abs() < self.tol)
            lb_prev = torch.where(live, lb, lb_prev)
            gl = idx[live]
            n_iter[gl] = it
            lower[gl] = lb[live]
            converged[idx[done]] = True
            live = live & ~done & ok  # a model whose update failed stops at its last good state
            n_live = int(live.sum())
            all_live = n_live == Bw
            if n_live == 0 or n_live <= self._compact_at * Bw or it == self.max_iter:
                # write the working set back, then keep only the live models
                for key in pw:
                    full[key] = full[key].index_copy(0, idx, pw[key])
                full_L = full_L.index_copy(0, idx, Lw)
                fallback = fallback.index_copy(0, idx, fb_w)
                if n_live == 0 or it == self.max_iter:
                    break
                keep = torch.nonzero(live).flatten()
                sel = lambda t: t.index_select(0, keep)  # noqa: E731
                idx, Ftw, ww, ww64, nw, rw = sel(idx), sel(Ftw), sel(ww), sel(ww64), sel(nw), sel(rw)
                pw = {k: sel(v) for k, v in pw.items()}
                Lw, lb_prev, fb_w, live = sel(Lw), sel(lb_prev), sel(fb_w), sel(live)
                all_live = True
            At = _coefficients(pw["log_w"], pw["mu"], Lw, iu).to(dt)
        full["lower_bound"] = lower
        full["n_iter"] = n_iter
        full["converged"] = converged
        full["n_fallback"] = fallback
        return full

    def _finish(self, res: Dict[str, torch.Tensor], frame: _Frame, n: torch.Tensor) -> Dict[str, torch.Tensor]:
        """Back to data units, components sorted by time; placeholders for empty rows."""
        B, K, D = res["mu"].shape
        mu = frame.means_out(res["mu"])
        cov = frame.covs_out(res["cov"])
        weights = torch.exp(res["log_w"])
        empty = n <= 0
        if bool(empty.any()):
            weights = torch.where(empty[:, None], torch.full_like(weights, 1.0 / K), weights)
            mu = torch.where(empty[:, None, None], torch.zeros_like(mu), mu)
            eye = torch.eye(D, dtype=cov.dtype, device=cov.device).expand_as(cov)
            cov = torch.where(empty[:, None, None, None], eye, cov)
        order = torch.argsort(mu[..., 0], dim=1, stable=True)  # (B, K)
        return {
            "weights": torch.gather(weights, 1, order),
            "means": torch.gather(mu, 1, order[..., None].expand(B, K, D)),
            "covariances": torch.gather(cov, 1, order[..., None, None].expand(B, K, D, D)),
            "converged": res["converged"],
            "n_iter": res["n_iter"],
            "lower_bound": torch.where(empty, torch.zeros_like(n), res["lower_bound"] - frame.log_det()),
            "n_points": n,
            "n_fallback": res["n_fallback"].to(torch.long),
        }

    def _scoring_params(self) -> Tuple[torch.Tensor, _Frame]:
        """E-step coefficients ``A`` (B, K, Q) and frame of the fitted models (cached)."""
        if not hasattr(self, "means_"):
            raise RuntimeError("BatchedGMM is not fitted yet: call fit() first")
        if self._score_cache is None:
            frame = _Frame.from_params(self.weights_, self.means_, self.covariances_)
            mu = frame.means_in(self.means_)
            cov = frame.covs_in(self.covariances_)
            jitter0 = max(float(torch.finfo(self.dtype).eps) * 100.0, 1e-10)
            L, _, _ = _safe_cholesky(cov, jitter0)
            log_w = torch.log(self.weights_.double().clamp_min(1e-300))
            iu = _tri(mu.shape[-1], mu.device)
            self._score_cache = (_coefficients(log_w, mu, L, iu).to(self.dtype), frame)
        return self._score_cache

    def _rows(self, X: TensorLike, models: Optional[TensorLike], reduce) -> torch.Tensor:
        """Apply ``reduce`` to ``log(w_k N(x_n | k))`` (data units, (b, K, N)) chunk by chunk.

        Parameters
        ----------
        X : Tensor, shape (B', N, D)
        models : Tensor of int64, shape (B',), optional
            Which fitted model scores each row; default ``arange(B)``.
        reduce : callable
            ``(b, K, N) tensor -> (b, ...) tensor``; the results are concatenated.
        """
        A, frame = self._scoring_params()
        X = torch.as_tensor(X)
        X = X.to(self.device, torch.float64 if X.dtype == torch.float64 else self.dtype)
        D = self.means_.shape[-1]
        if X.dim() != 3 or X.shape[-1] != D:
            raise ValueError(f"X must have shape (B, N, {D}), got {tuple(X.shape)}")
        B = self.means_.shape[0]
        if models is None:
            if X.shape[0] != B:
                raise ValueError(f"X has {X.shape[0]} rows for {B} models; pass models= to choose")
            idx = torch.arange(B, device=self.device)
        else:
            idx = torch.as_tensor(models, dtype=torch.long, device=self.device).flatten()
            if idx.numel() != X.shape[0]:
                raise ValueError(f"models has {idx.numel()} entries for {X.shape[0]} rows of X")
            if idx.numel() and (int(idx.min()) < 0 or int(idx.max()) >= B):
                raise ValueError(f"models must index the {B} fitted models")
        iu = _tri(D, X.device)
        bs = self._batch_size(X.shape[0])
        out = []
        for s in range(0, X.shape[0], bs):
            ix = idx[s:s + bs]
            fr = frame.index(ix)
            Ft = _features_t(fr.points(X[s:s + bs], self.dtype), iu)  # (b, Q, N)
            lp = torch.bmm(A[ix], Ft).sub_(fr.log_det().to(self.dtype)[:, None, None])
            out.append(reduce(lp))
        return torch.cat(out, 0)


# ------------------------------------------------------------------------------ init helpers
def _nearest(X: torch.Tensor, C: torch.Tensor, out: Optional[torch.Tensor] = None) -> torch.Tensor:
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
    cc = (C * C).sum(-1)[..., None]
    # |c|^2 - 2 c.x  (|x|^2 does not change the argmin)
    if out is None:
        d = torch.baddbmm(cc, C, X.transpose(1, 2), alpha=-2.0)
    else:
        d = torch.baddbmm(cc, C, X.transpose(1, 2), alpha=-2.0, out=out[:B])
    return d.min(1).indices  # min() is much faster than argmin() along dim 1 on CPU


def _centroids(X: torch.Tensor, w: torch.Tensor, labels: torch.Tensor, K: int) -> Tuple[torch.Tensor, torch.Tensor]:
    """Weighted sums and counts per cluster, ``(B, K, D)`` and ``(B, K)``, by scatter-add."""
    B, N, D = X.shape
    sums = torch.zeros(B, K, D, dtype=X.dtype, device=X.device)
    sums.scatter_add_(1, labels[..., None].expand(B, N, D), X * w[..., None])
    cnt = torch.zeros(B, K, dtype=X.dtype, device=X.device)
    cnt.scatter_add_(1, labels, w)
    return sums, cnt


def _n_trials(K: int) -> int:
    """Candidates per k-means++ step (scikit-learn's greedy rule)."""
    return 2 + int(math.log(K))


def _sample(weights: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Indices drawn with probability proportional to ``weights`` (B, N), one per uniform.

    Inverse-CDF sampling with given uniforms ``u`` (B, L) in [0, 1): the draws do not depend
    on trailing zero-weight entries, so padded and unpadded data get the same samples (unlike
    ``torch.multinomial``), and zero-weight entries are never drawn.  Returns (B, L) int64.
    """
    cdf = torch.cumsum(weights.double(), dim=1)  # float64: the same draws in any working dtype
    u = u * cdf[:, -1:]
    idx = torch.searchsorted(cdf, u, right=True)
    return idx.clamp_(max=weights.shape[1] - 1)


def _kmeans(
    X: torch.Tensor, w: torch.Tensor, K: int, n_iter: int, u: torch.Tensor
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

    Returns
    -------
    labels : Tensor of int64, shape (B, N)
        Nearest centre of every point.
    centers : Tensor, shape (B, K, D)
    """
    B, N, D = X.shape
    dev = X.device
    ar = torch.arange(B, device=dev)
    # rows without any valid point sample uniformly (their result is discarded)
    w_s = torch.where(w.sum(1, keepdim=True) > 0, w, torch.ones_like(w))
    n_trials = _n_trials(K)
    Xt = X.transpose(1, 2)
    xx = (X * X).sum(-1)[:, None, :]  # (B, 1, N)
    first = _sample(w_s, u[:, :1])[:, 0]
    centers = torch.empty(B, K, D, dtype=X.dtype, device=dev)
    centers[:, 0] = X[ar, first]
    c0 = centers[:, :1]
    closest = (torch.baddbmm(xx + (c0 * c0).sum(-1)[..., None], c0, Xt, alpha=-2.0)[:, 0]).clamp_min_(0.0)
    d = torch.empty(B, n_trials, N, dtype=X.dtype, device=dev)
    for c in range(1, K):
        pot = closest * w_s
        tot = pot.sum(1, keepdim=True)
        probs = torch.where(tot > 0, pot, w_s)  # all points already centres: pick uniformly
        cand = _sample(probs, u[:, 1 + (c - 1) * n_trials: 1 + c * n_trials])  # (B, L)
        Cc = torch.gather(X, 1, cand[..., None].expand(B, n_trials, D))
        # squared distances to the candidates, capped by the current closest distance
        torch.baddbmm(xx + (Cc * Cc).sum(-1)[..., None], Cc, Xt, alpha=-2.0, out=d)
        torch.minimum(d, closest[:, None, :], out=d)
        best = torch.bmm(d, w_s[..., None])[..., 0].argmin(1)  # (B,) lowest potential
        centers[:, c] = Cc[ar, best]
        closest = d[ar, best].clamp_min_(0.0)
    buf = torch.empty(B, K, N, dtype=X.dtype, device=dev)
    labels = _nearest(X, centers, buf)
    # Lloyd iterations on a working set that shrinks as models stop moving
    idx = torch.nonzero(w.sum(1) > 0).flatten()
    Xa, wa, la, Ca = X[idx], w[idx], labels[idx], centers[idx]
    for _ in range(n_iter):
        if idx.numel() == 0:
            break
        sums, cnt = _centroids(Xa, wa, la, K)
        Ca = torch.where(cnt[..., None] > 0, sums / cnt.clamp_min(1e-30)[..., None], Ca)
        new = _nearest(Xa, Ca, buf)
        moved = ((new != la) & (wa > 0)).any(1)
        la = new
        centers[idx] = Ca
        labels[idx] = la
        if not bool(moved.all()):
            keep = torch.nonzero(moved).flatten()
            idx, Xa, wa, la, Ca = idx[keep], Xa[keep], wa[keep], la[keep], Ca[keep]
    return labels, centers


def _time_bins(Xs: torch.Tensor, valid: torch.Tensor, K: int) -> Tuple[torch.Tensor, torch.Tensor]:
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


# ---------------------------------------------------------------------------- model selection
def select_k_bic(
    X: TensorLike, mask: Optional[TensorLike] = None, ks: Iterable[int] = (2, 4, 6, 8, 10, 15, 20), **kwargs: Any
) -> Dict[int, float]:
    """Mean BIC over models for each candidate number of components.

    Parameters
    ----------
    X : Tensor, shape (B, N, D)
    mask : Tensor of bool or float, shape (B, N), optional
    ks : iterable of int
        Candidate ``K``.
    **kwargs
        :class:`BatchedGMM` options other than ``n_components``.

    Returns
    -------
    dict
        ``K -> mean BIC`` over the models that have valid points (lower is better); the best
        ``K`` is ``min(result, key=result.get)``.
    """
    out: Dict[int, float] = {}
    for k in ks:
        gmm = BatchedGMM(int(k), **kwargs).fit(X, mask)
        b = gmm.bic(X, mask)
        has = gmm.n_points_ > 0
        out[int(k)] = float(b[has].mean()) if bool(has.any()) else float("nan")
        log.info("select_k_bic: K=%d mean BIC %.3f", int(k), out[int(k)])
    return out


# -------------------------------------------------------------------------------- the encoder
_DEFAULTS = GMMEncoderConfig()


class GMMEncoder(Encoder):
    """One GMM per (sample, feature) over the points ``(t, ξ)`` (paper, Section III-B).

    Parameters
    ----------
    K : int
        Components per GMM.
    random_state : int
        Seed of the k-means++ initialisation.
    dtype : torch.dtype or str
        Working dtype (float32 or float64).
    device : str or torch.device
    covariance_type : {"full", "diag"}
    reg_covar : float
        Added to every covariance's diagonal (data units: normalised time and ξ).
    tol : float
    max_iter : int
    init : {"kmeans++", "time_bins"}
    n_init : int
    representation : sequence of str
        Default ``parts`` of :meth:`representation`.
    batch_size : int, optional
        Models fitted together by :class:`BatchedGMM` (bounds memory: about
        ``batch_size * T * (K + 16)`` working values); default 1024 on the CPU, 32768 on GPUs.

    Representation layout
    ---------------------
    Feature-major: for feature ``f = 0..F-1``, for every part in ``parts`` (in the order
    given), the part's values of the ``K`` components in time order:

    * ``"means"`` — ``K x 4`` values ``t_k, μ_k(x), μ_k(y), μ_k(z)`` (Eq. 6; ``4 K`` per feature);
    * ``"priors"`` — ``K`` mixture weights ``π_k``;
    * ``"covariances"`` — ``K x 10`` upper-triangular terms of ``Σ_k`` in row-major order
      ``(0,0), (0,1), (0,2), (0,3), (1,1), (1,2), (1,3), (2,2), (2,3), (3,3)`` with index 0 = time.
    """

    name = "gmm"
    parts = ("means", "priors", "covariances")

    def __init__(
        self,
        K: int = _DEFAULTS.K,
        *,
        random_state: Optional[int] = 0,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
        covariance_type: str = _DEFAULTS.covariance_type,  # defaults: haul.schema.GMMEncoderConfig
        reg_covar: float = _DEFAULTS.reg_covar,
        tol: float = _DEFAULTS.tol,
        max_iter: int = _DEFAULTS.max_iter,
        init: str = _DEFAULTS.init,
        n_init: int = _DEFAULTS.n_init,
        representation: Sequence[str] = tuple(_DEFAULTS.representation),
        batch_size: Optional[int] = _DEFAULTS.batch_size,
        **options: Any,
    ) -> None:
        super().__init__(K, random_state=random_state, dtype=dtype, device=device, **options)
        self.covariance_type = covariance_type
        self.reg_covar = float(reg_covar)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.init = init
        self.n_init = int(n_init)
        self.default_parts = tuple(representation)
        self._check_parts(self.default_parts)
        self.batch_size = None if batch_size is None else int(batch_size)
        self._gmm: Optional[BatchedGMM] = None
        BatchedGMM(self.K, **self._gmm_options())  # validate the options now

    def _gmm_options(self) -> Dict[str, Any]:
        return dict(
            covariance_type=self.covariance_type,
            reg_covar=self.reg_covar,
            tol=self.tol,
            max_iter=self.max_iter,
            init=self.init,
            n_init=self.n_init,
            random_state=self.random_state,
            dtype=self.dtype,
            device=self.device,
            batch_size=self.batch_size,
        )

    def config(self) -> Dict[str, Any]:
        cfg = super().config()
        cfg.update(
            covariance_type=self.covariance_type,
            reg_covar=self.reg_covar,
            tol=self.tol,
            max_iter=self.max_iter,
            init=self.init,
            n_init=self.n_init,
            representation=list(self.default_parts),
            batch_size=self.batch_size,
        )
        return cfg

    # ---------------------------------------------------------------------------- fitting
    def fit_many(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None) -> "GMMEncoder":
        """Fit one GMM per (sample, feature): ``B * F`` models in batched calls.

        Parameters
        ----------
        X : Tensor, shape (B, T, F, 3)
            Feature vectors ξ of ``B`` samples padded to ``T`` frames.
        lengths : Tensor of int, shape (B,)
            Valid frames of each sample.
        times : Tensor, shape (B, T), optional
            Normalised time of every frame; default ``linspace(0, 1, lengths[b])``.

        Returns
        -------
        self
        """
        P, mask, (B, F) = sequence_points(X, lengths, times, dtype=self.dtype, device=self.device)
        self._gmm = BatchedGMM(self.K, **self._gmm_options()).fit(P, mask)
        self.n_samples_, self.n_features_ = B, F
        return self

    @property
    def gmm(self) -> BatchedGMM:
        """The fitted :class:`BatchedGMM` of all ``B * F`` models (row ``b * F + f``)."""
        if self._gmm is None:
            raise RuntimeError("GMMEncoder is not fitted yet: call fit_many() first")
        return self._gmm

    @property
    def weights_(self) -> torch.Tensor:
        """Tensor, shape (B, F, K)."""
        return self.gmm.weights_.reshape(self.n_samples_, self.n_features_, self.K)

    @property
    def means_(self) -> torch.Tensor:
        """Tensor, shape (B, F, K, 4): ``(t, ξ)`` means, time-sorted."""
        return self.gmm.means_.reshape(self.n_samples_, self.n_features_, self.K, -1)

    @property
    def covariances_(self) -> torch.Tensor:
        """Tensor, shape (B, F, K, 4, 4)."""
        D = self.gmm.means_.shape[-1]
        return self.gmm.covariances_.reshape(self.n_samples_, self.n_features_, self.K, D, D)

    # ---------------------------------------------------------------------- representation
    def part_size(self, part: str) -> int:
        """Values per feature of one part (``D = 4``)."""
        D = 4
        return {"means": self.K * D, "priors": self.K, "covariances": self.K * D * (D + 1) // 2}[part]

    def representation(self, parts: Optional[Sequence[str]] = None) -> torch.Tensor:
        """The fixed-length vector of every sample (layout in the class docstring).

        Parameters
        ----------
        parts : sequence of str, optional
            Any of ``"means"``, ``"priors"``, ``"covariances"``; default the constructor's
            ``representation``.

        Returns
        -------
        Tensor, shape (B, R) with ``R = representation_size(parts)``
        """
        parts = self.default_parts if parts is None else tuple(parts)
        self._check_parts(parts)
        B, F, K = self.n_samples_, self.n_features_, self.K
        blocks = []
        for p in parts:
            if p == "means":
                blocks.append(self.means_.reshape(B, F, -1))
            elif p == "priors":
                blocks.append(self.weights_)
            else:
                cov = self.covariances_
                blocks.append(_tri(cov.shape[-1], cov.device).upper(cov).reshape(B, F, -1))
        return torch.cat(blocks, dim=-1).reshape(B, -1)

    # ---------------------------------------------------------------------------- scoring
    def log_likelihood(
        self,
        X: TensorLike,
        lengths: TensorLike,
        times: Optional[TensorLike] = None,
        *,
        models: Optional[TensorLike] = None,
    ) -> torch.Tensor:
        """Mean log-likelihood per point of every (sample, feature) under fitted GMMs.

        Parameters
        ----------
        X : Tensor, shape (B', T, F, 3)
        lengths : Tensor of int, shape (B',)
        times : Tensor, shape (B', T), optional
        models : Tensor of int64, shape (B',), optional
            Which fitted sample's models score each sample; default ``arange(B')`` (model
            ``b`` scores sample ``b``, which needs ``B' = B``).

        Returns
        -------
        Tensor, shape (B', F), float64 (0 for a sample of length 0)
        """
        P, mask, (B2, F) = sequence_points(X, lengths, times, dtype=self.dtype, device=self.device)
        if F != self.n_features_:
            raise ValueError(f"X has {F} features, the encoder was fitted on {self.n_features_}")
        if models is None:
            if B2 != self.n_samples_:
                raise ValueError(f"X has {B2} samples for {self.n_samples_} fitted ones; pass models=")
            models = torch.arange(B2, device=self.device)
        m = torch.as_tensor(models, dtype=torch.long, device=self.device).flatten()
        if m.numel() != B2:
            raise ValueError(f"models has {m.numel()} entries for {B2} samples")
        rows = (m[:, None] * F + torch.arange(F, device=self.device)[None]).flatten()
        return self.gmm.score(P, mask, models=rows).reshape(B2, F)

    # ----------------------------------------------------------------------- persistence
    def state_dict(self) -> Dict[str, Any]:
        """Plain tensors (on the CPU) and the config; see :meth:`Encoder.state_dict`."""
        state = super().state_dict()
        if self._gmm is not None:
            g = self._gmm
            state["tensors"] = {
                "weights": self.weights_.detach().cpu().clone(),
                "means": self.means_.detach().cpu().clone(),
                "covariances": self.covariances_.detach().cpu().clone(),
                "converged": g.converged_.reshape(self.n_samples_, self.n_features_).cpu().clone(),
                "n_iter": g.n_iter_.reshape(self.n_samples_, self.n_features_).cpu().clone(),
                "lower_bound": g.lower_bound_.reshape(self.n_samples_, self.n_features_).cpu().clone(),
            }
        return state

    def load_state_dict(self, state: Dict[str, Any]) -> "GMMEncoder":
        """Restore fitted parameters saved by :meth:`state_dict` (config must match)."""
        self._check_state(state)
        t = state.get("tensors")
        if t is None:
            self._gmm = None
            return self
        B, F, K, D = t["means"].shape
        if K != self.K:
            raise ValueError(f"state has K={K}, this encoder K={self.K}")
        g = BatchedGMM.from_parameters(
            t["weights"].reshape(B * F, K),
            t["means"].reshape(B * F, K, D),
            t["covariances"].reshape(B * F, K, D, D),
            **self._gmm_options(),
        )
        g.converged_ = t["converged"].reshape(-1).to(g.device)
        g.n_iter_ = t["n_iter"].reshape(-1).to(g.device)
        g.lower_bound_ = t["lower_bound"].reshape(-1).to(g.device, torch.float64)
        self._gmm = g
        self.n_samples_, self.n_features_ = B, F
        return self


def register(reg) -> None:
    """Add the ``gmm`` encoder to ``reg`` (a :class:`haul.registry.Registries`)."""
    reg.encoders.add("gmm", GMMEncoder)
