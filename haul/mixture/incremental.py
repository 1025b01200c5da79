"""Incremental GMM learning of motion trajectories: the *direct update* method.

The paper (Section III-D) learns each activity's trajectory model incrementally, "adding
each instance to existing models without re-computing preceding data", after its ref. [25]:
S. Calinon and A. Billard, *Incremental learning of gestures by imitation in a humanoid
robot*, HRI 2007.  Of that paper's two methods this module implements the **direct update**:
a new demonstration updates the current mixture by EM iterations over the *new* points only,
with an M-step that combines the new points' statistics with the stored statistics of all
earlier data, summarised by the current parameters and the cumulated posterior counts.

One :class:`IncrementalGMM` models one activity class: ``F`` independent mixtures of ``K``
Gaussians over the points ``(t, ξ_x, ξ_y, ξ_z)`` of its ``F`` features, updated together as one
batched tensor program (the E-step and the sufficient statistics are batched matrix products,
the kernels of :mod:`haul.mixture.kernels`).  :meth:`IncrementalGMM.partial_fit_many` updates the
models of several classes at once (a batch of ``sum_c F_c`` mixtures).

Update equations
----------------
Stored, per feature model and component ``k``: the cumulated posterior count
``E_k = Σ_{j ≤ n} p(k | ξ_j)`` of the ``n`` earlier points (``Σ_k E_k = n``), the mean
``μ_k⁰`` and the unregularised covariance ``S_k⁰`` of the earlier points under their
responsibilities (so the mixing weights are ``π_k = E_k / n``).  A new demonstration
``{ξ̃_j}_{j=1..ñ}`` is absorbed by EM started from the current model, iterating (``t`` is the
iteration; quantities with ⁰ stay fixed during the update):

E-step (new points only)::

    p_{k,j} = π_k N(ξ̃_j; μ_k, Σ_k) / Σ_i π_i N(ξ̃_j; μ_i, Σ_i)
    Ẽ_k     = Σ_j p_{k,j},   m̃_k = Σ_j p_{k,j} ξ̃_j / Ẽ_k,
    C̃_k     = Σ_j p_{k,j} (ξ̃_j - m̃_k)(ξ̃_j - m̃_k)^T          (scatter of the new points)

M-step (stored statistics of the earlier data + the new data's)::

    π_k = (E_k + Ẽ_k) / (n + ñ)
    μ_k = (E_k μ_k⁰ + Ẽ_k m̃_k) / (E_k + Ẽ_k)
    Σ_k = [E_k (S_k⁰ + (μ_k⁰ - μ_k)(μ_k⁰ - μ_k)^T)
           + C̃_k + Ẽ_k (m̃_k - μ_k)(m̃_k - μ_k)^T] / (E_k + Ẽ_k)  +  r I

which is Calinon & Billard's update ``Σ_k = [E_k (Σ_k⁰ + (μ_k⁰ - μ_k)(μ_k⁰ - μ_k)^T) +
Σ_j p_{k,j} (ξ̃_j - μ_k)(ξ̃_j - μ_k)^T] / (E_k + Ẽ_k)`` written with the new points' own
mean and scatter (no cancellation).  ``r`` is ``reg_covar``; it is *not* stored in ``S⁰``,
so it never accumulates over updates.  Iterations stop per model when the mean
log-likelihood of the new points changes by less than ``tol`` (or after ``max_iter``); then
``E_k ← E_k + Ẽ_k``, ``μ_k⁰ ← μ_k``, ``S_k⁰ ← Σ_k - r I``, ``n ← n + ñ``.  With ``E = 0`` this
is plain EM on the new points; the earlier demonstrations are never revisited.

The first demonstration (or :meth:`IncrementalGMM.fit`, the batch refit used for
comparison) is fitted by :class:`haul.mixture.BatchedGMM`; its final statistics are
``E_k = n π_k``, ``μ_k⁰ = μ_k``, ``S_k⁰ = Σ_k - r I``.

Numerics: the bulk (``(B, K, N)``) work runs in the working dtype in each model's
standardised frame of the new points (as :class:`BatchedGMM`); the stored statistics and the
combination above are float64.
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.mixture.em import BatchedGMM
from haul.mixture.kernels import (
    StandardFrame,
    as_device,
    as_dtype,
    default_jitter,
    dtype_name,
    gaussian_coefficients,
    jittered_cholesky,
    quadratic_features,
    responsibilities_,
    stable_exp_floor,
    tri_index,
)

__all__ = ["IncrementalGMM", "demo_points", "direct_update", "STATE_VERSION"]

#: Version of the :meth:`IncrementalGMM.state_dict` layout.
STATE_VERSION = 1

TensorLike = Union[torch.Tensor, np.ndarray]


# ------------------------------------------------------------------------------------ helpers
def demo_points(
    demo: TensorLike,
    times: Optional[TensorLike] = None,
    *,
    dtype: torch.dtype = torch.float32,
    device: Union[str, torch.device] = "cpu",
) -> torch.Tensor:
    """The points ``(t, ξ)`` of every feature of one demonstration.

    Parameters
    ----------
    demo : Tensor, shape (T, F, 3)
    times : Tensor, shape (T,), optional
        Default ``linspace(0, 1, T)``.

    Returns
    -------
    Tensor, shape (F, T, 4)
    """
    X = torch.as_tensor(demo)
    if X.dim() != 3 or X.shape[-1] != 3:
        raise ValueError(f"a demonstration must have shape (T, F, 3), got {tuple(X.shape)}")
    T = X.shape[0]
    if T < 1:
        raise ValueError("a demonstration needs at least one frame")
    t = None
    if times is not None:
        t = torch.as_tensor(times).reshape(-1)
        if t.numel() != T:
            raise ValueError(f"times has {t.numel()} entries for a demonstration of {T} frames")
        t = t[None]
    from haul.encoders.base import sequence_points  # local: haul.encoders imports haul.mixture

    P, _, _ = sequence_points(X[None], torch.tensor([T]), t, dtype=dtype, device=device)
    return P


def _pad_points(points: Sequence[torch.Tensor]) -> Tuple[torch.Tensor, torch.Tensor]:
    """Stack ``(B_i, T_i, D)`` point sets into ``(sum B_i, max T_i, D)`` and a bool mask."""
    T = max(p.shape[1] for p in points)
    rows = sum(p.shape[0] for p in points)
    p0 = points[0]
    X = p0.new_zeros(rows, T, p0.shape[-1])
    m = torch.zeros(rows, T, dtype=torch.bool, device=p0.device)
    r = 0
    for p in points:
        X[r:r + p.shape[0], : p.shape[1]] = p
        m[r:r + p.shape[0], : p.shape[1]] = True
        r += p.shape[0]
    return X, m


# ------------------------------------------------------------------------------ the update
def direct_update(
    counts: torch.Tensor,
    means: torch.Tensor,
    scatter: torch.Tensor,
    X: torch.Tensor,
    mask: Optional[torch.Tensor] = None,
    *,
    reg_covar: float = 1e-4,
    tol: float = 1e-3,
    max_iter: int = 100,
    dtype: torch.dtype = torch.float32,
) -> Dict[str, torch.Tensor]:
    """Absorb new points into ``B`` mixtures by direct-update EM (module docstring).

    Parameters
    ----------
    counts : Tensor, shape (B, K), float64
        Stored cumulated posterior counts ``E_k`` (row sums: earlier points ``n``).
    means : Tensor, shape (B, K, D), float64
        Stored means ``μ_k⁰``.
    scatter : Tensor, shape (B, K, D, D), float64
        Stored unregularised covariances ``S_k⁰``.
    X : Tensor, shape (B, N, D)
        New points of each model (padded).
    mask : Tensor of bool, shape (B, N), optional
        Valid new points (default all; non-finite points are ignored).
    reg_covar : float
        ``r``, added to every covariance's diagonal (data units).
    tol : float
        Per-model stop when the new points' mean log-likelihood changes by less.
    max_iter : int
        EM iterations at most.
    dtype : torch.dtype
        Working dtype of the bulk work.

    Returns
    -------
    dict
        ``counts`` (B, K), ``means`` (B, K, D), ``scatter`` (B, K, D, D) — the updated stored
        statistics (float64); ``n_iter`` (B,) int64; ``converged`` (B,) bool;
        ``lower_bound`` (B,) float64: mean log-likelihood per new point at the last E-step
        (data units).
    """
    dev = X.device
    E0 = counts.double().to(dev)
    mu0 = means.double().to(dev)
    S0 = scatter.double().to(dev)
    B, K, D = mu0.shape
    if X.dim() != 3 or X.shape[0] != B or X.shape[-1] != D:
        raise ValueError(f"direct_update: X must have shape ({B}, N, {D}), got {tuple(X.shape)}")
    new = _NewPoints.build(X, mask, K, reg_covar, dtype)
    regI = float(reg_covar) * torch.eye(D, dtype=torch.float64, device=dev)
    # current parameters (data units, float64) and the statistics they come from
    E_cur, mu_cur, S_cur = E0.clone(), mu0.clone(), S0.clone()
    log_w = torch.log((E0 / E0.sum(1).clamp_min(_TINY)[:, None]).clamp_min(_TINY))
    mu_s = new.frame.means_in(mu0)
    cov_s = new.frame.covs_in(S0 + regI)

    live = new.n > 0
    converged = ~live
    n_iter = torch.zeros(B, dtype=torch.long, device=dev)
    lower = torch.zeros(B, dtype=torch.float64, device=dev)
    lb_prev = torch.full((B,), -math.inf, dtype=torch.float64, device=dev)
    for it in range(1, int(max_iter) + 1):
        if not bool(live.any()):
            break
        lb, nk, m_new, C_new = new.statistics(log_w, mu_s, cov_s)
        E_tot, mu, S = _combine(E0, mu0, S0, nk, m_new, C_new, mu_cur, S_cur)
        ok = torch.isfinite(lb) & torch.isfinite(mu).flatten(1).all(1) & torch.isfinite(S).flatten(1).all(1)
        upd = live & ok
        E_cur = torch.where(upd[:, None], E_tot, E_cur)
        mu_cur = torch.where(upd[:, None, None], mu, mu_cur)
        S_cur = torch.where(upd[:, None, None, None], S, S_cur)
        n_iter = torch.where(live, torch.full_like(n_iter, it), n_iter)
        lower = torch.where(live, lb, lower)
        done = live & ((lb - lb_prev).abs() < tol)
        converged = converged | done
        lb_prev = torch.where(live, lb, lb_prev)
        live = live & ~done & ok
        if not bool(live.any()):
            break
        log_w = torch.log((E_cur / E_cur.sum(1, keepdim=True).clamp_min(_TINY)).clamp_min(_TINY))
        mu_s = new.frame.means_in(mu_cur)
        cov_s = new.frame.covs_in(S_cur + regI)
    return {
        "counts": E_cur,
        "means": mu_cur,
        "scatter": S_cur,
        "n_iter": n_iter,
        "converged": converged,
        "lower_bound": lower,
    }


_TINY = 1e-300


class _NewPoints:
    """The new points of :func:`direct_update` in each model's standardised frame, with their
    quadratic features (fixed during the EM iterations)."""

    def __init__(self, frame: StandardFrame, iu, Ft: torch.Tensor, w: torch.Tensor, K: int, dtype: torch.dtype) -> None:
        B, _, N = Ft.shape
        self.frame, self.iu, self.D = frame, iu, iu.D
        self.Ft, self.FtT, self.w, self.dtype = Ft, Ft.transpose(1, 2), w, dtype
        self.wv = w[:, None, :]  # (B, 1, N)
        self.n = w.double().sum(1)  # (B,)
        self.log_det = frame.log_det()  # (B,)
        self.jitter0 = default_jitter(dtype)
        self.exp_floor = stable_exp_floor(dtype)
        self.lp = torch.empty(B, K, N, dtype=dtype, device=Ft.device)

    @classmethod
    def build(cls, X: torch.Tensor, mask: Optional[torch.Tensor], K: int, reg_covar: float,
              dtype: torch.dtype) -> "_NewPoints":
        """Mask the invalid (or non-finite) points, standardise, and take quadratic features."""
        dev, D = X.device, X.shape[-1]
        X = X.to(dev, torch.float64 if X.dtype == torch.float64 else dtype)
        finite = torch.isfinite(X).all(-1)
        valid = finite if mask is None else (torch.as_tensor(mask, device=dev).bool() & finite)
        w = valid.to(dtype)
        X = X.masked_fill(~valid[..., None], 0.0)
        frame = StandardFrame.from_data(X, w, reg_covar)
        Xs = frame.points(X, dtype).masked_fill_(~valid[..., None], 0.0)
        iu = tri_index(D, dev)
        return cls(frame, iu, quadratic_features(Xs, iu), w, K, dtype)  # features (B, Q, N)

    def statistics(self, log_w: torch.Tensor, mu_s: torch.Tensor, cov_s: torch.Tensor):
        """E-step: the new points' mean log-likelihood (B,) and, per component, their count
        ``Ẽ_k`` (B, K), mean ``m̃_k`` (B, K, D) and scatter ``C̃_k`` (B, K, D, D), in data units."""
        iu, D = self.iu, self.D
        Dq = D * (D + 1) // 2
        L = jittered_cholesky(cov_s, self.jitter0).L
        A = gaussian_coefficients(log_w, mu_s, L, iu).to(self.dtype)  # (B, K, Q)
        torch.bmm(A, self.Ft, out=self.lp)
        lse = responsibilities_(self.lp, self.wv, self.exp_floor)  # (B, 1, N); lp: responsibilities x weights
        lb = (lse[:, 0].double() * self.w.double()).sum(1) / self.n.clamp_min(_TINY) - self.log_det
        Mst = torch.bmm(self.lp, self.FtT).double()  # (B, K, Q): R^T φ
        nk = Mst[..., -1]  # Ẽ_k
        m_s = Mst[..., Dq:Dq + D] / nk.clamp_min(_TINY)[..., None]
        mi, mj = iu.pairs(m_s)
        scat_s = iu.full(Mst[..., :Dq] - nk[..., None] * mi * mj)  # C̃_k, standardised frame
        return lb, nk, self.frame.means_out(m_s), self.frame.covs_out(scat_s)


def _combine(E0, mu0, S0, nk, m_new, C_new, mu_cur, S_cur):
    """M-step: the stored statistics of the earlier data plus the new points' (module docstring).

    Returns the total counts (B, K), means (B, K, D) and covariances (B, K, D, D), float64;
    a component with no mass at all keeps ``mu_cur`` / ``S_cur``.
    """
    E_tot = E0 + nk
    Etc = E_tot.clamp_min(_TINY)
    mu = (E0[..., None] * mu0 + nk[..., None] * m_new) / Etc[..., None]
    d0 = mu0 - mu
    d1 = m_new - mu
    S = (
        E0[..., None, None] * (S0 + d0[..., :, None] * d0[..., None, :])
        + C_new
        + nk[..., None, None] * (d1[..., :, None] * d1[..., None, :])
    ) / Etc[..., None, None]
    S = 0.5 * (S + S.transpose(-1, -2))
    dead = E_tot < 1e-8  # no earlier nor new mass: keep the component as it is
    if bool(dead.any()):
        mu = torch.where(dead[..., None], mu_cur, mu)
        S = torch.where(dead[..., None, None], S_cur, S)
    return E_tot, mu, S


# ----------------------------------------------------------------------------- the estimator
class IncrementalGMM:
    """Per-class trajectory model: ``F`` GMMs over ``(t, ξ)``, learnt one demonstration at a time.

    Parameters
    ----------
    K : int
        Components per feature model.
    reg_covar : float
        Added to every covariance's diagonal, data units (normalised time and ξ); as
        :class:`haul.encoders.gmm.GMMEncoder`.
    tol : float
        Convergence threshold on the mean log-likelihood per point (batch fits and updates).
    max_iter : int
        EM iterations at most (per fit / per update).
    init : {"kmeans++", "time_bins"}
        Initialisation of the first fit (see :class:`BatchedGMM`).
    random_state : int or None
        Seed of the k-means++ initialisation.
    dtype : torch.dtype or str
        Working dtype (float32 or float64); stored statistics are always float64.
    device : str or torch.device

    Attributes
    ----------
    n_demos_ : int
        Demonstrations absorbed so far.
    weights_ : Tensor, shape (F, K)
    means_ : Tensor, shape (F, K, 4)
        ``(t, ξ_x, ξ_y, ξ_z)`` component means, sorted by time (``means_[..., 0]``) after
        every fit and update.
    covariances_ : Tensor, shape (F, K, 4, 4)
        Regularised covariances (``reg_covar`` included).
    counts_ : Tensor, shape (F, K), float64
        Cumulated posterior counts ``E_k``.
    n_points_ : Tensor, shape (F,), float64
        Points absorbed per feature model.
    n_iter_ : Tensor of int64, shape (F,)
        EM iterations of the last fit or update.
    converged_ : Tensor of bool, shape (F,)
    lower_bound_ : Tensor, shape (F,), float64
        Mean log-likelihood per point of the last fit's / update's new data.

    Examples
    --------
    >>> model = IncrementalGMM(K=10)
    >>> for demo in aligned:                     # each (T, F, 3)
    ...     model.partial_fit(demo)
    >>> model.log_likelihood(held_out).shape     # (F,)
    """

    def __init__(
        self,
        K: int = 10,
        *,
        reg_covar: float = 1e-4,
        tol: float = 1e-3,
        max_iter: int = 100,
        init: str = "kmeans++",
        random_state: Optional[int] = 0,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
    ) -> None:
        if int(K) < 1:
            raise ValueError(f"K must be >= 1, got {K}")
        if reg_covar < 0:
            raise ValueError(f"reg_covar must be >= 0, got {reg_covar}")
        if int(max_iter) < 1:
            raise ValueError(f"max_iter must be >= 1, got {max_iter}")
        self.K = int(K)
        self.reg_covar = float(reg_covar)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.init = init
        self.random_state = random_state
        self.dtype = as_dtype(dtype)
        self.device = as_device(device)
        BatchedGMM(self.K, **self._gmm_options())  # validates the options now
        self.n_demos_ = 0
        self._E: Optional[torch.Tensor] = None
        self._mu: Optional[torch.Tensor] = None
        self._S: Optional[torch.Tensor] = None
        self._scorer: Optional[BatchedGMM] = None

    # ------------------------------------------------------------------------- config
    def config(self) -> Dict[str, Any]:
        """Constructor arguments (JSON-serialisable): ``IncrementalGMM(**config())``."""
        return {
            "K": self.K,
            "reg_covar": self.reg_covar,
            "tol": self.tol,
            "max_iter": self.max_iter,
            "init": self.init,
            "random_state": self.random_state,
            "dtype": dtype_name(self.dtype),
            "device": str(self.device),
        }

    def _gmm_options(self) -> Dict[str, Any]:
        return dict(
            reg_covar=self.reg_covar,
            tol=self.tol,
            max_iter=self.max_iter,
            init=self.init,
            random_state=self.random_state,
            dtype=self.dtype,
            device=self.device,
        )

    def __repr__(self) -> str:
        F = None if self._E is None else self._E.shape[0]
        return f"IncrementalGMM(K={self.K}, n_features={F}, n_demos={self.n_demos_})"

    # ------------------------------------------------------------------------- state
    @property
    def fitted(self) -> bool:
        return self._E is not None

    def _check_fitted(self) -> None:
        if self._E is None:
            raise RuntimeError("IncrementalGMM is not fitted yet: call partial_fit() or fit() first")

    @property
    def n_features_(self) -> int:
        self._check_fitted()
        return int(self._E.shape[0])

    @property
    def counts_(self) -> torch.Tensor:
        self._check_fitted()
        return self._E

    @property
    def n_points_(self) -> torch.Tensor:
        self._check_fitted()
        return self._E.sum(1)

    @property
    def weights_(self) -> torch.Tensor:
        self._check_fitted()
        return (self._E / self._E.sum(1, keepdim=True).clamp_min(1e-300)).to(self.dtype)

    @property
    def means_(self) -> torch.Tensor:
        self._check_fitted()
        return self._mu.to(self.dtype)

    @property
    def covariances_(self) -> torch.Tensor:
        self._check_fitted()
        D = self._mu.shape[-1]
        eye = torch.eye(D, dtype=torch.float64, device=self._S.device)
        return (self._S + self.reg_covar * eye).to(self.dtype)

    def _set(self, E, mu, S, n_iter, converged, lower) -> None:
        E = E.double().to(self.device)
        mu = mu.double().to(self.device)
        S = S.double().to(self.device)
        # components in time order (a permutation: the mixtures are unchanged)
        order = torch.argsort(mu[..., 0], dim=1, stable=True)
        B, K, D = mu.shape
        self._E = torch.gather(E, 1, order)
        self._mu = torch.gather(mu, 1, order[..., None].expand(B, K, D))
        self._S = torch.gather(S, 1, order[..., None, None].expand(B, K, D, D))
        self.n_iter_ = n_iter.to(self.device)
        self.converged_ = converged.to(self.device)
        self.lower_bound_ = lower.double().to(self.device)
        self._scorer = None

    def _set_from_gmm(self, g: BatchedGMM) -> None:
        w = g.weights_.double()
        n = g.n_points_.double()
        E = w * n[:, None]
        D = g.means_.shape[-1]
        eye = torch.eye(D, dtype=torch.float64, device=w.device)
        S = g.covariances_.double() - self.reg_covar * eye
        self._set(E, g.means_, S, g.n_iter_, g.converged_, g.lower_bound_)

    # ------------------------------------------------------------------------- fitting
    def _points(self, demo: TensorLike, times: Optional[TensorLike]) -> torch.Tensor:
        P = demo_points(demo, times, dtype=self.dtype, device=self.device)
        if self._E is not None and P.shape[0] != self._E.shape[0]:
            raise ValueError(f"demonstration has {P.shape[0]} features, the model has {self._E.shape[0]}")
        return P

    def fit(self, demos: Sequence[TensorLike], times: Optional[Sequence[Optional[TensorLike]]] = None) -> "IncrementalGMM":
        """Batch fit on all demonstrations at once (the reference the updates are compared to).

        Parameters
        ----------
        demos : sequence of Tensor, each shape (T_i, F, 3)
        times : sequence of Tensor (T_i,) or None, optional
            Time stamps of each demonstration (default ``linspace(0, 1, T_i)``).

        Returns
        -------
        self
        """
        if len(demos) == 0:
            raise ValueError("fit: no demonstrations given")
        ts = [None] * len(demos) if times is None else list(times)
        if len(ts) != len(demos):
            raise ValueError(f"fit: {len(ts)} time vectors for {len(demos)} demonstrations")
        self._E = None
        P = torch.cat([self._points(d, t) for d, t in zip(demos, ts)], dim=1)  # (F, sum T_i, 4)
        g = BatchedGMM(self.K, **self._gmm_options()).fit(P)
        self._set_from_gmm(g)
        self.n_demos_ = len(demos)
        return self

    def partial_fit(self, demo: TensorLike, times: Optional[TensorLike] = None) -> "IncrementalGMM":
        """Absorb one demonstration (the first call fits the initial model on it).

        Parameters
        ----------
        demo : Tensor, shape (T, F, 3)
            Features ξ of one demonstration (DTW-aligned to the class reference, see
            :func:`align_demos`).
        times : Tensor, shape (T,), optional
            Its time stamps; default ``linspace(0, 1, T)``.

        Returns
        -------
        self
        """
        P = self._points(demo, times)
        if self._E is None:
            g = BatchedGMM(self.K, **self._gmm_options()).fit(P)
            self._set_from_gmm(g)
        else:
            r = direct_update(
                self._E, self._mu, self._S, P,
                reg_covar=self.reg_covar, tol=self.tol, max_iter=self.max_iter, dtype=self.dtype,
            )
            self._set(r["counts"], r["means"], r["scatter"], r["n_iter"], r["converged"], r["lower_bound"])
        self.n_demos_ += 1
        return self

    @staticmethod
    def partial_fit_many(
        models: Sequence["IncrementalGMM"],
        demos: Sequence[TensorLike],
        times: Optional[Sequence[Optional[TensorLike]]] = None,
    ) -> List["IncrementalGMM"]:
        """Absorb one demonstration into each of several models (e.g. one per class) at once.

        The direct updates of all already-initialised models run as one tensor program over
        ``sum_c F_c`` mixtures; a model's result is the same as :meth:`partial_fit` up to
        floating-point rounding.  Models that are not fitted yet are initialised one by one
        (so that their seeding is the same as with :meth:`partial_fit`).

        Parameters
        ----------
        models : sequence of IncrementalGMM
            Same ``K``, ``reg_covar``, ``tol``, ``max_iter``, ``dtype`` and ``device``.
        demos : sequence of Tensor, each shape (T_c, F_c, 3)
            One demonstration per model.
        times : sequence of Tensor (T_c,) or None, optional

        Returns
        -------
        list of IncrementalGMM
            ``models``, updated in place.
        """
        models = list(models)
        if len(models) != len(demos):
            raise ValueError(f"partial_fit_many: {len(demos)} demonstrations for {len(models)} models")
        ts = [None] * len(demos) if times is None else list(times)
        if len(ts) != len(demos):
            raise ValueError(f"partial_fit_many: {len(ts)} time vectors for {len(demos)} demonstrations")
        if not models:
            return models
        ref = models[0]
        keys = ("K", "reg_covar", "tol", "max_iter", "dtype", "device")
        for m in models[1:]:
            if any(getattr(m, k) != getattr(ref, k) for k in keys):
                raise ValueError(f"partial_fit_many: models must share {', '.join(keys)}")
        todo = []
        for m, d, t in zip(models, demos, ts):
            if m._E is None:
                m.partial_fit(d, t)
            else:
                todo.append((m, m._points(d, t)))
        if todo:
            X, mask = _pad_points([p for _, p in todo])
            r = direct_update(
                torch.cat([m._E for m, _ in todo]),
                torch.cat([m._mu for m, _ in todo]),
                torch.cat([m._S for m, _ in todo]),
                X, mask,
                reg_covar=ref.reg_covar, tol=ref.tol, max_iter=ref.max_iter, dtype=ref.dtype,
            )
            row = 0
            for m, p in todo:
                sl = slice(row, row + p.shape[0])
                m._set(r["counts"][sl], r["means"][sl], r["scatter"][sl], r["n_iter"][sl],
                       r["converged"][sl], r["lower_bound"][sl])
                m.n_demos_ += 1
                row += p.shape[0]
        return models

    # ------------------------------------------------------------------------- scoring
    def _gmm(self) -> BatchedGMM:
        self._check_fitted()
        if self._scorer is None:
            self._scorer = BatchedGMM.from_parameters(
                self.weights_, self.means_, self.covariances_, **self._gmm_options()
            )
        return self._scorer

    def log_likelihood(self, demo: TensorLike, times: Optional[TensorLike] = None) -> torch.Tensor:
        """Mean log-likelihood per point of one demonstration under each feature model.

        Parameters
        ----------
        demo : Tensor, shape (T, F, 3)
        times : Tensor, shape (T,), optional

        Returns
        -------
        Tensor, shape (F,), float64
        """
        return self.log_likelihood_many([demo], None if times is None else [times])[0]

    def log_likelihood_many(
        self, demos: Sequence[TensorLike], times: Optional[Sequence[Optional[TensorLike]]] = None
    ) -> torch.Tensor:
        """Mean log-likelihood per point of several demonstrations, one batched call.

        Parameters
        ----------
        demos : sequence of Tensor, each shape (T_i, F, 3)
        times : sequence of Tensor (T_i,) or None, optional

        Returns
        -------
        Tensor, shape (n, F), float64
        """
        self._check_fitted()
        ts = [None] * len(demos) if times is None else list(times)
        pts = [self._points(d, t) for d, t in zip(demos, ts)]
        X, mask = _pad_points(pts)
        F = self.n_features_
        rows = torch.arange(F, device=self.device).repeat(len(pts))
        return self._gmm().score(X, mask, models=rows).reshape(len(pts), F)

    def predict_trajectory(
        self, times: TensorLike, *, covariance: str = "paper"
    ) -> Tuple[torch.Tensor, torch.Tensor]:
        """GMR of every feature model on time (Eqs. 7-9), see :func:`haul.mixture.gmr`.

        Parameters
        ----------
        times : Tensor, shape (Q,)
        covariance : {"paper", "total"}

        Returns
        -------
        mean : Tensor, shape (F, Q, 3)
        cov : Tensor, shape (F, Q, 3, 3)
        """
        from haul.mixture.gmr import gmr

        self._check_fitted()
        t = torch.as_tensor(times).to(self.device, self.dtype).reshape(-1)
        return gmr(self.weights_, self.means_, self.covariances_, t, covariance=covariance)

    # ------------------------------------------------------------------------- persistence
    def state_dict(self) -> Dict[str, Any]:
        """Config, counters and plain CPU tensors; :meth:`from_state_dict` restores it exactly.

        Returns
        -------
        dict
            ``{"version", "config", "n_demos", "tensors"}`` with ``tensors`` (absent when not
            fitted): ``counts`` (F, K), ``means`` (F, K, 4), ``scatter`` (F, K, 4, 4)
            (unregularised), ``weights`` (F, K) and ``covariances`` (F, K, 4, 4) (regularised,
            for readers), ``n_iter`` (F,), ``converged`` (F,), ``lower_bound`` (F,); float64.
        """
        state: Dict[str, Any] = {"version": STATE_VERSION, "config": self.config(), "n_demos": int(self.n_demos_)}
        if self._E is not None:
            state["tensors"] = {
                "counts": self._E.detach().cpu().clone(),
                "means": self._mu.detach().cpu().clone(),
                "scatter": self._S.detach().cpu().clone(),
                "weights": (self._E / self._E.sum(1, keepdim=True).clamp_min(1e-300)).cpu(),
                "covariances": (self._S + self.reg_covar * torch.eye(self._S.shape[-1], dtype=torch.float64,
                                                                     device=self._S.device)).cpu(),
                "n_iter": self.n_iter_.cpu().clone(),
                "converged": self.converged_.cpu().clone(),
                "lower_bound": self.lower_bound_.cpu().clone(),
            }
        return state

    def load_state_dict(self, state: Dict[str, Any]) -> "IncrementalGMM":
        """Restore a :meth:`state_dict` (``K`` must match; other options are this model's)."""
        if int(state.get("version", -1)) != STATE_VERSION:
            raise ValueError(f"IncrementalGMM state version {state.get('version')!r}; expected {STATE_VERSION}")
        K = int(state["config"]["K"])
        if K != self.K:
            raise ValueError(f"state has K={K}, this model K={self.K}")
        self.n_demos_ = int(state["n_demos"])
        t = state.get("tensors")
        if t is None:
            self._E = self._mu = self._S = None
            self._scorer = None
            return self
        self._set(t["counts"], t["means"], t["scatter"], t["n_iter"], t["converged"], t["lower_bound"])
        return self

    @classmethod
    def from_state_dict(cls, state: Dict[str, Any], **overrides: Any) -> "IncrementalGMM":
        """A model rebuilt from :meth:`state_dict` (``overrides``: e.g. ``device="cuda"``)."""
        cfg = dict(state["config"])
        cfg.update(overrides)
        return cls(**cfg).load_state_dict(state)
