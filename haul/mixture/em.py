"""Batched Gaussian mixture models: EM for many independent GMMs in one tensor program.

:class:`BatchedGMM` fits ``B`` independent mixtures of ``K`` Gaussians, one per row of a
padded tensor ``X`` of shape ``(B, N, D)``, with every E- and M-step a handful of batched
tensor operations over all models at once (no Python loop over models).
:class:`haul.encoders.gmm.GMMEncoder` uses it to encode every (sample, feature) sequence of
points ``(t, ξ)`` by one GMM (Section III-B of the paper).  :func:`select_k_bic` compares
numbers of components by BIC.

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
  statistics (counts, sums, second moments) are another, ``R^T Φ``.  With diagonal
  covariances the map is the shorter ``φ(x) = [x_d², x, 1]`` (``Q = 2 D + 1``,
  :func:`~haul.mixture.kernels.diagonal_features`).  Both products work on the ``(B, K, N)``
  layout with a preallocated buffer, in blocks of 128 models on CPUs (their ``(128, K, N)``
  tensors stay in a core's cache); the softmax over components runs in place.
* Small per-component algebra (covariances, batched Cholesky via
  :func:`torch.linalg.cholesky_ex`, triangular inverses, log-determinants) runs in float64
  whatever the working dtype; it costs ``O(B K D^3)``, negligible beside the ``O(B K N Q)``
  bulk.  A component whose covariance is not positive definite follows the package's one
  Cholesky policy (:func:`haul.mixture.kernels.jittered_cholesky`): its regularisation is
  raised (x10, a few times) for that component only; if that still fails it falls back to
  the model's overall spread.  Failures are detected per model, never raised, and counted
  (``n_jitter_``, ``n_cov_failed_``, ``stopped_``, :meth:`BatchedGMM.diagnostics`).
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
from typing import Any, Dict, Iterable, List, Optional, Tuple, Union

import numpy as np
import torch

from haul.mixture.init import kmeans, kmeans_trials, nearest_center, time_bins
from haul.mixture.kernels import (
    StandardFrame,
    as_device,
    as_dtype,
    default_jitter,
    diagonal_coefficients,
    diagonal_features,
    gaussian_coefficients,
    jittered_cholesky,
    quadratic_features,
    responsibilities_,
    stable_exp_floor,
    tri_index,
)

log = logging.getLogger(__name__)

__all__ = ["BatchedGMM", "COV_TYPES", "INITS", "select_k_bic", "summarize_diagnostics"]

#: Covariance types of :class:`BatchedGMM`.
COV_TYPES = ("full", "diag")
#: Initialisations of :class:`BatchedGMM`.
INITS = ("kmeans++", "time_bins")

TensorLike = Union[torch.Tensor, np.ndarray]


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
    init_points : int, optional
        For ``init="kmeans++"``: seed and iterate the k-means on at most this many of each
        model's points, evenly spaced (every ``ceil(N / init_points)``-th); every point is then
        assigned to its nearest centre for the first M-step, and EM runs on all points.
        ``None``: the k-means uses all points.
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
    n_jitter_ : Tensor of int64, shape (B,)
        Covariance factorisations of each model, over the whole fit (every iteration and the
        best initialisation), that needed a raised regularisation (the Cholesky policy of
        :mod:`haul.mixture.kernels`; scikit-learn would have raised there).
    n_cov_failed_ : Tensor of int64, shape (B,)
        Of those, the covariances replaced by the model's overall spread (jitter not enough).
    stopped_ : Tensor of bool, shape (B,)
        Models whose EM was halted at their last good state by a non-finite update.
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
        init_points: Optional[int] = None,
        batch_size: Optional[int] = None,
        weights_init: Optional[TensorLike] = None,
        means_init: Optional[TensorLike] = None,
        covariances_init: Optional[TensorLike] = None,
    ) -> None:
        if int(n_components) < 1:
            raise ValueError(f"n_components must be >= 1, got {n_components}")
        if covariance_type not in COV_TYPES:
            raise ValueError(f"covariance_type must be one of {COV_TYPES}, got {covariance_type!r}")
        if init not in INITS:
            raise ValueError(f"init must be one of {INITS}, got {init!r}")
        if reg_covar < 0:
            raise ValueError(f"reg_covar must be >= 0, got {reg_covar}")
        if int(max_iter) < 1 or int(n_init) < 1:
            raise ValueError("max_iter and n_init must be >= 1")
        if init_points is not None and int(init_points) < 1:
            raise ValueError(f"init_points must be >= 1 or None, got {init_points}")
        self.n_components = int(n_components)
        self.covariance_type = covariance_type
        self.reg_covar = float(reg_covar)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.init = init
        self.n_init = int(n_init)
        self.random_state = random_state
        self.dtype = as_dtype(dtype)
        self.device = as_device(device)
        self.init_iter = int(init_iter)
        self.init_points = None if init_points is None else int(init_points)
        self.batch_size = batch_size
        self.weights_init = weights_init
        self.means_init = means_init
        self.covariances_init = covariances_init
        self._score_cache: Optional[Tuple[torch.Tensor, StandardFrame]] = None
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
                draws.append(torch.rand(B, 1 + (K - 1) * kmeans_trials(K), generator=gen, device=dev, dtype=torch.float64))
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
                Xc, wc = X[:, :Nc].index_select(0, ids), w[:, :Nc].index_select(0, ids)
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
        self.n_jitter_ = res["n_jitter"]
        self.n_cov_failed_ = res["n_cov_failed"]
        self.stopped_ = res["stopped"]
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
        frame = StandardFrame.from_data(X, w, self.reg_covar)
        Xs = frame.points(X, self.dtype).masked_fill_((w <= 0)[..., None], 0.0)
        reg_s = self.reg_covar / frame.scale**2  # (B, D) float64
        iu = tri_index(D, X.device)
        # (B, N, Q), contiguous: the M-step's bmm is ~2x faster than on a transposed view, the
        # E-step's as fast on this one's
        FtT = self._features(Xs, iu, points_last=False).contiguous()
        best = None
        for u in draws:
            p0 = self._initialize(X, Xs, w, FtT, frame, reg_s, iu, u, user)
            res = self._em(FtT, w, n, p0, reg_s, iu)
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

    def diagnostics(self) -> Dict[str, Any]:
        """Convergence and covariance-fallback summary of the last :meth:`fit` (JSON-ready).

        Returns
        -------
        dict
            ``models`` (with valid points), ``converged``, ``not_converged``, ``max_iter``,
            ``n_iter_mean``, ``n_iter_max``, ``covariance_jitter_models`` (models with at least
            one jittered factorisation), ``covariance_jitter_events`` (their total),
            ``covariance_fallback_models`` (models with a covariance replaced by the overall
            spread), ``stopped_models`` (halted by a non-finite update) and ``failed_models``
            (models with any of the last three: the count benchmarks report as failures).
        """
        if not hasattr(self, "converged_"):
            raise RuntimeError("BatchedGMM is not fitted yet: call fit() first")
        return summarize_diagnostics(
            self.converged_, self.n_iter_, self.n_points_, self.n_jitter_, self.n_cov_failed_, self.stopped_,
            max_iter=self.max_iter,
        )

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
        self.n_jitter_ = torch.zeros(B, dtype=torch.long, device=dev)
        self.n_cov_failed_ = torch.zeros(B, dtype=torch.long, device=dev)
        self.stopped_ = torch.zeros(B, dtype=torch.bool, device=dev)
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

    def _initialize(self, X, Xs, w, FtT, frame, reg_s, iu, u, user) -> Dict[str, torch.Tensor]:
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
            labels = nearest_center(Xs * frame.scale[:, None].to(self.dtype), centers * frame.scale[:, None].to(self.dtype))
        elif self.init == "time_bins":
            labels, centers = time_bins(Xs, valid, K)
        else:
            Xc = Xs * frame.scale[:, None].to(self.dtype)  # centred, data units (k-means metric)
            step = 1 if self.init_points is None else -(-N // self.init_points)
            if step > 1:  # k-means on every step-th point, then every point to its nearest centre
                centers_c = kmeans(Xc[:, ::step].contiguous(), w[:, ::step].contiguous(), K, self.init_iter, u)[1]
                labels = nearest_center(Xc, centers_c)
            else:
                labels, centers_c = kmeans(Xc, w, K, self.init_iter, u)
            centers = centers_c / frame.scale[:, None].to(self.dtype)
        Q = FtT.shape[2]
        M = torch.zeros(B, K, Q, dtype=self.dtype, device=X.device)
        M.scatter_add_(1, labels[..., None].expand(B, N, Q), FtT * w[..., None])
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

    def _features(self, Xs: torch.Tensor, iu, points_last: bool = True) -> torch.Tensor:
        """``φ`` of standardised points ``Xs`` (B, N, D): (B, Q, N), or (B, N, Q) with ``points_last=False``."""
        if self.covariance_type == "diag":
            return diagonal_features(Xs, points_last=points_last)
        return quadratic_features(Xs, iu, points_last=points_last)

    def _coefficients(self, log_w: torch.Tensor, mu: torch.Tensor, L: torch.Tensor, cov: torch.Tensor,
                      iu) -> torch.Tensor:
        """E-step coefficients ``A`` (B, K, Q) of :meth:`_features`: from the diagonal of ``cov``
        (``diag``) or from its Cholesky factor ``L`` (``full``)."""
        if self.covariance_type == "diag":
            return diagonal_coefficients(log_w, mu, torch.diagonal(cov, dim1=-2, dim2=-1))
        return gaussian_coefficients(log_w, mu, L, iu)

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
            Second moments, sums and counts, in the layout of :meth:`_features`.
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
        Dq = Q - D - 1  # second moments: D (diagonal) or D (D + 1) / 2
        eps = torch.finfo(self.dtype).eps
        nk_raw = M[..., -1]
        nk = nk_raw + 10.0 * eps
        mu = M[..., Dq:Dq + D] / nk[..., None]
        if self.covariance_type == "diag":
            var = (M[..., :Dq] / nk[..., None] - mu * mu).clamp_min(0.0)
            cov = torch.diag_embed(var + reg_s[:, None, :])
        else:
            mi, mj = iu.pairs(mu)
            cov = iu.full(M[..., :Dq] / nk[..., None] - mi * mj + iu.diag_up(reg_s)[:, None, :])
        dead = nk_raw < 1e-8
        if bool(dead.any()):
            mu = torch.where(dead[..., None], prev["mu"], mu)
            cov = torch.where(dead[..., None, None], prev["cov"], cov)
        weights = nk / nk.sum(1, keepdim=True)
        return {"log_w": torch.log(weights), "mu": mu, "cov": cov}

    #: rows (models) per block of the E-step
    _estep_rows = 128
    #: on CPUs, a block of rows is also cut into runs of points whose (rows, K, points)
    #: log-densities take about this many bytes, so that they stay in a core's cache through
    #: the passes of the E-step (about 10 % off the universal fit of 30 models of 11 277 points)
    _estep_block_bytes = 1 << 21

    def _estep(self, ws, lp_buf, exp_floor) -> Tuple[torch.Tensor, torch.Tensor]:
        """E-step and sufficient statistics of the working set ``ws``, block by block.

        ``log w_k N(x_n | k) = A_k · φ(x_n)`` for every (model, component, point), turned into
        weighted responsibilities ``R`` in place (in ``lp_buf``, shape (>= Bw, K, N)).

        Returns
        -------
        lb : Tensor, shape (Bw,), float64
            Mean log-likelihood per point of each model (summed in float64).
        M : Tensor, shape (Bw, K, Q)
            ``R^T φ``: counts, sums and second moments of every component.
        """
        FtT, A, w = ws["FtT"], ws["A"], ws["w"]
        Bw, N, Q = FtT.shape
        K = A.shape[1]
        lb = torch.empty(Bw, dtype=torch.float64, device=FtT.device)
        M = torch.empty(Bw, K, Q, dtype=A.dtype, device=FtT.device)
        cpu = FtT.device.type == "cpu"
        step = self._estep_rows if cpu else Bw
        flat = lp_buf.view(-1)
        for s in range(0, Bw, step):
            e = slice(s, min(s + step, Bw))
            b = e.stop - s
            n = max(256, self._estep_block_bytes // (b * K * FtT.element_size())) if cpu else N
            lb[e], M[e] = 0.0, 0.0
            for p in range(0, N, n):  # points in blocks of n (all at once off CPUs)
                q = min(p + n, N)
                F = FtT[e, p:q]
                lp = torch.bmm(A[e], F.transpose(1, 2), out=flat[:b * K * (q - p)].view(b, K, q - p))  # (b, K, n)
                lse = responsibilities_(lp, w[e, :, p:q], exp_floor)  # (b, 1, n)
                lb[e] += (lse[:, 0] * w[e, 0, p:q]).sum(1, dtype=torch.float64)
                M[e].baddbmm_(lp, F)
        return lb.div_(ws["n"]), M

    def _em(self, FtT, w, n, p0, reg_s, iu) -> Dict[str, torch.Tensor]:
        """EM with per-model convergence on a working set that is compacted as models stop.

        Parameters
        ----------
        FtT : Tensor, shape (B, N, Q), contiguous
            Feature map ``φ`` of the standardised points.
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
            ``lower_bound`` (standardised frame), ``n_iter``, ``converged``, ``n_fallback``,
            ``n_jitter``, ``n_cov_failed``, ``stopped``.
        """
        B, N, _ = FtT.shape
        dev, dt = FtT.device, self.dtype
        jitter0, exp_floor = default_jitter(dt), stable_exp_floor(dt)
        ch = jittered_cholesky(p0["cov"], jitter0)
        # the result of every model; a model's row is written once, when it stops
        out = {"log_w": p0["log_w"].clone(), "mu": p0["mu"].clone(), "cov": ch.cov.clone(), "L": ch.L.clone(),
               "n_fallback": ch.jittered.sum(1), "lower_bound": torch.zeros(B, dtype=torch.float64, device=dev),
               "n_iter": torch.zeros(B, dtype=torch.long, device=dev), "converged": n <= 0,
               "n_jitter": ch.jittered.sum(1), "n_cov_failed": ch.failed.sum(1),
               "stopped": torch.zeros(B, dtype=torch.bool, device=dev)}
        idx = torch.nonzero(n > 0).flatten()
        take = (lambda t: t) if idx.numel() == B else (lambda t: t.index_select(0, idx))  # noqa: E731
        # the working set: data and current parameters of the models still iterating, row by row
        ws = {"idx": idx, "FtT": take(FtT), "w": take(w)[:, None, :], "n": take(n),
              "reg": take(reg_s), "log_w": take(out["log_w"]), "mu": take(out["mu"]), "cov": take(out["cov"]),
              "L": take(out["L"]), "fb": take(out["n_fallback"]), "live": torch.ones_like(idx, dtype=torch.bool),
              "lb_prev": torch.full(idx.shape, -math.inf, dtype=torch.float64, device=dev)}
        ws["A"] = self._coefficients(ws["log_w"], ws["mu"], ws["L"], ws["cov"], iu).to(dt)
        params = ("log_w", "mu", "cov", "L")
        lp_buf = torch.empty(idx.numel(), self.n_components, N, dtype=dt, device=dev)  # (Bw, K, N) reused

        def settle(rows: torch.Tensor, state: Dict[str, torch.Tensor], lb: torch.Tensor, it: int) -> torch.Tensor:
            """Write the final state of working-set ``rows`` into ``out``; their model indices."""
            g = ws["idx"].index_select(0, rows)
            for key in params:
                out[key].index_copy_(0, g, state[key].index_select(0, rows))
            out["n_fallback"].index_copy_(0, g, state["fb"].index_select(0, rows))
            out["lower_bound"].index_copy_(0, g, lb.index_select(0, rows))
            out["n_iter"].index_fill_(0, g, it)
            return g

        for it in range(1, self.max_iter + 1):
            Bw = ws["idx"].numel()
            if Bw == 0:
                break
            lb, M = self._estep(ws, lp_buf, exp_floor)
            # ---- M-step: the parameters from the sufficient statistics, and their factors
            new = self._mstep(M, ws["n"], ws["reg"], iu, ws)
            ch = jittered_cholesky(new["cov"], jitter0)
            new.update(cov=ch.cov, L=ch.L, fb=ch.jittered.sum(1))
            A = self._coefficients(new["log_w"], new["mu"], ch.L, ch.cov, iu)  # float64: non-finite if the update is
            ok = torch.isfinite(lb) & torch.isfinite(A).flatten(1).all(1)
            upd, failed = ws["live"] & ok, ws["live"] & ~ok
            if bool(ch.jittered.any()):
                out["n_jitter"].index_add_(0, ws["idx"], (ch.jittered & upd[:, None]).sum(1))
                out["n_cov_failed"].index_add_(0, ws["idx"], (ch.failed & upd[:, None]).sum(1))
            if bool(failed.any()):  # rare: such a model stops at its last good state
                out["stopped"][settle(torch.nonzero(failed).flatten(), ws, lb, it)] = True
            # Rows that stopped stay in the working set until it is compacted; their (ignored)
            # updates go on, their results were settled when they stopped.
            ws.update(new, A=A.to(dt))
            # ---- per-model convergence (as scikit-learn: change of the mean log-likelihood)
            done = upd & ((lb - ws["lb_prev"]).abs() < self.tol)
            ws["lb_prev"] = lb
            if bool(done.any()):
                out["converged"][settle(torch.nonzero(done).flatten(), ws, lb, it)] = True
            ws["live"] = live = upd & ~done
            n_live = int(live.sum())
            if n_live and it == self.max_iter:
                settle(torch.nonzero(live).flatten(), ws, lb, it)
            if n_live == 0 or it == self.max_iter:
                break
            if n_live <= self._compact_at * Bw:  # keep only the live models
                keep = torch.nonzero(live).flatten()
                ws = {k: v.index_select(0, keep) for k, v in ws.items()}
        del out["L"]
        return out

    def _finish(self, res: Dict[str, torch.Tensor], frame: StandardFrame, n: torch.Tensor) -> Dict[str, torch.Tensor]:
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
            "n_jitter": res["n_jitter"].to(torch.long),
            "n_cov_failed": res["n_cov_failed"].to(torch.long),
            "stopped": res["stopped"],
        }

    def _scoring_params(self) -> Tuple[torch.Tensor, StandardFrame]:
        """E-step coefficients ``A`` (B, K, Q) and frame of the fitted models (cached)."""
        if not hasattr(self, "means_"):
            raise RuntimeError("BatchedGMM is not fitted yet: call fit() first")
        if self._score_cache is None:
            frame = StandardFrame.from_params(self.weights_, self.means_, self.covariances_)
            mu = frame.means_in(self.means_)
            cov = frame.covs_in(self.covariances_)
            ch = jittered_cholesky(cov, default_jitter(self.dtype))
            log_w = torch.log(self.weights_.double().clamp_min(1e-300))
            iu = tri_index(mu.shape[-1], mu.device)
            self._score_cache = (self._coefficients(log_w, mu, ch.L, ch.cov, iu).to(self.dtype), frame)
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
        iu = tri_index(D, X.device)
        bs = self._batch_size(X.shape[0])
        out = []
        for s in range(0, X.shape[0], bs):
            ix = idx[s:s + bs]
            fr = frame.index(ix)
            Ft = self._features(fr.points(X[s:s + bs], self.dtype), iu)  # (b, Q, N)
            lp = torch.bmm(A[ix], Ft).sub_(fr.log_det().to(self.dtype)[:, None, None])
            out.append(reduce(lp))
        return torch.cat(out, 0)


def summarize_diagnostics(
    converged: torch.Tensor,
    n_iter: torch.Tensor,
    n_points: torch.Tensor,
    n_jitter: torch.Tensor,
    n_cov_failed: torch.Tensor,
    stopped: torch.Tensor,
    *,
    max_iter: int,
) -> Dict[str, Any]:
    """The dict of :meth:`BatchedGMM.diagnostics` from per-model tensors, each shape (B,).

    Models without any valid point (``n_points == 0``) are left out of every count.
    """
    has = n_points.reshape(-1) > 0
    conv = converged.reshape(-1)[has]
    it = n_iter.reshape(-1)[has].double()
    jit = n_jitter.reshape(-1)[has]
    fb = n_cov_failed.reshape(-1)[has]
    st = stopped.reshape(-1)[has]
    m = int(has.sum())
    return {
        "models": m,
        "converged": int(conv.sum()),
        "not_converged": int(m - conv.sum()),
        "max_iter": int(max_iter),
        "n_iter_mean": float(it.mean()) if m else 0.0,
        "n_iter_max": int(it.max()) if m else 0,
        "covariance_jitter_models": int((jit > 0).sum()),
        "covariance_jitter_events": int(jit.sum()),
        "covariance_fallback_models": int((fb > 0).sum()),
        "stopped_models": int(st.sum()),
        "failed_models": int(((jit > 0) | (fb > 0) | st).sum()),
    }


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


