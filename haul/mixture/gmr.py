"""Batched Gaussian Mixture Regression (paper Section III-D, Eqs. 7-9).

:func:`gmr` conditions ``M`` Gaussian mixtures at once (e.g. every class x every feature of
a dataset) on the values of their input dimensions (time, by default) at ``Q`` queries and
returns the conditional mean and covariance of the output dimensions — one tensor program,
no Python loop over models, components or queries.

For a mixture ``{π_k, μ_k, Σ_k}`` over ``ξ = (ξ_t, ξ_s)`` (input ``t``, output ``s``), with

.. math::

    μ_k = \\begin{pmatrix} μ_{t,k} \\\\ μ_{s,k} \\end{pmatrix}, \\qquad
    Σ_k = \\begin{pmatrix} Σ_{t,k} & Σ_{ts,k} \\\\ Σ_{st,k} & Σ_{s,k} \\end{pmatrix},

the per-component conditionals (Eq. 7) are

.. math::

    \\hat ξ_{s,k} = μ_{s,k} + Σ_{st,k} Σ_{t,k}^{-1} (ξ_t - μ_{t,k}), \\qquad
    \\hat Σ_{s,k} = Σ_{s,k} - Σ_{st,k} Σ_{t,k}^{-1} Σ_{ts,k},

the responsibilities (Eq. 8) ``β_k(ξ_t) ∝ π_k N(ξ_t; μ_{t,k}, Σ_{t,k})`` (the standard GMR
of Calinon et al. and of the ``gmr`` package; Eq. 8 as printed omits the prior ``π_k``, which
``priors=False`` reproduces), and the mixture's conditional mean (Eq. 9)
``ξ_s = Σ_k β_k \\hat ξ_{s,k}``.  Two conditional covariances are offered:

* ``covariance="paper"`` — Eq. 9, ``Σ_s = Σ_k β_k² \\hat Σ_{s,k}``: the covariance of the
  β-weighted *average* of independent component estimates (the classic GMR formula of
  Calinon et al.); narrow, and it ignores how far apart the component means are;
* ``covariance="total"`` — the exact covariance of the conditional mixture ``p(ξ_s | ξ_t)``
  by the law of total covariance,
  ``Σ_s = Σ_k β_k (\\hat Σ_{s,k} + \\hat ξ_{s,k} \\hat ξ_{s,k}^T) - ξ_s ξ_s^T``, computed in the
  equivalent centred form ``Σ_k β_k (\\hat Σ_{s,k} + (\\hat ξ_{s,k} - ξ_s)(\\hat ξ_{s,k} - ξ_s)^T)``
  (no cancellation).  This is what ``gmr.GMM.condition(...)`` describes.

Numerics: the per-component algebra (Cholesky of ``Σ_{t,k}``, regression matrices, Schur
complements, log-determinants; ``O(M K D³)``) runs in float64 whatever the working dtype,
then the per-query work (``O(M K Q D²)``) runs in the inputs' dtype.  The responsibilities are
normalised in log space (log-sum-exp), so queries far from every component (extrapolation in
time) still give finite, well-defined β (all weight on the nearest component in Mahalanobis
terms) instead of 0/0.  A ``Σ_{t,k}`` that is not positive definite follows the package's one
Cholesky policy (:func:`haul.mixture.kernels.jittered_cholesky`): a small relative jitter on
its diagonal, raised until it factors; one that still fails (non-finite entries) is replaced
by the identity, and a :class:`RuntimeWarning` says how many were.
"""
from __future__ import annotations

import warnings
from typing import Dict, Sequence, Tuple, Union

import numpy as np
import torch

from haul.mixture.kernels import LOG_2PI, jittered_cholesky

__all__ = ["gmr", "gaussian_mixture_regression", "COVARIANCES"]

#: Choices of the conditional covariance of :func:`gmr`.
COVARIANCES = ("paper", "total")

TensorLike = Union[torch.Tensor, np.ndarray]


def gmr(
    weights: TensorLike,
    means: TensorLike,
    covariances: TensorLike,
    t: TensorLike,
    *,
    in_dims: Sequence[int] = (0,),
    covariance: str = "paper",
    priors: bool = True,
    return_responsibilities: bool = False,
) -> Union[Tuple[torch.Tensor, torch.Tensor], Tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """Gaussian Mixture Regression of ``M`` mixtures at ``Q`` query points, batched.

    Parameters
    ----------
    weights : Tensor, shape (M, K)
        Mixture priors ``π_k`` (each row sums to one; any positive scale is accepted).
    means : Tensor, shape (M, K, D)
    covariances : Tensor, shape (M, K, D, D)
        Symmetric positive (semi-)definite; the input block ``Σ_t,k`` must be positive definite.
    t : Tensor, shape (Q,) or (M, Q) — or (Q, D_in) / (M, Q, D_in) when ``len(in_dims) > 1``
        Query values of the input dimensions: shared by all models, or one set per model.
    in_dims : sequence of int
        Input (conditioning) dimensions, default ``(0,)`` (time).  The outputs are the other
        ``D_out = D - D_in`` dimensions in increasing order.
    covariance : {"paper", "total"}
        ``"paper"``: Eq. 9, ``Σ_k β_k² Σ̂_s,k``; ``"total"``: the covariance of the conditional
        mixture (law of total covariance).  See the module docstring.
    priors : bool
        Weigh the responsibilities by ``π_k`` (standard GMR, default) or not (Eq. 8 as printed).
    return_responsibilities : bool
        Also return ``β``.

    Returns
    -------
    mean : Tensor, shape (M, Q, D_out)
        Conditional expectation ``ξ_s`` (Eq. 9).
    cov : Tensor, shape (M, Q, D_out, D_out)
        Conditional covariance ``Σ_s``.
    beta : Tensor, shape (M, Q, K)
        Only with ``return_responsibilities``: responsibilities ``β_k`` (Eq. 8).

    The outputs have the dtype of ``means`` (float32 or float64) and live on its device.
    """
    if covariance not in COVARIANCES:
        raise ValueError(f"gmr: covariance must be one of {COVARIANCES}, got {covariance!r}")
    w, mu, cov, x, ii, oo = _gmr_inputs(weights, means, covariances, t, in_dims)
    comp = _conditionals(w, mu, cov, ii, oo, priors)
    mean, out_cov, beta = _condition_at(comp, x, mu.dtype, covariance)
    if return_responsibilities:
        return mean, out_cov, beta.transpose(1, 2)
    return mean, out_cov


def _gmr_inputs(weights, means, covariances, t, in_dims):
    """Validated tensors of :func:`gmr` in the working dtype: weights (M, K), means (M, K, D),
    covariances (M, K, D, D), queries (M, Q, D_in), and the input and output dimensions."""
    mu = torch.as_tensor(means)
    dt = mu.dtype if mu.dtype in (torch.float32, torch.float64) else torch.get_default_dtype()
    dev = mu.device
    mu = mu.to(dev, dt)
    w = torch.as_tensor(weights).to(dev, dt)
    cov = torch.as_tensor(covariances).to(dev, dt)
    if mu.dim() != 3:
        raise ValueError(f"gmr: means must have shape (M, K, D), got {tuple(mu.shape)}")
    M, K, D = mu.shape
    if w.shape != (M, K):
        raise ValueError(f"gmr: weights must have shape {(M, K)}, got {tuple(w.shape)}")
    if cov.shape != (M, K, D, D):
        raise ValueError(f"gmr: covariances must have shape {(M, K, D, D)}, got {tuple(cov.shape)}")
    ii = [int(d) for d in in_dims]
    if not ii or len(set(ii)) != len(ii) or min(ii) < 0 or max(ii) >= D:
        raise ValueError(f"gmr: in_dims must be distinct dimensions in [0, {D}), got {tuple(in_dims)}")
    if len(ii) == D:
        raise ValueError("gmr: at least one output dimension is needed")
    oo = [d for d in range(D) if d not in set(ii)]
    Di = len(ii)
    # queries -> (M, Q, Di)
    x = torch.as_tensor(t).to(dev, dt)
    if Di == 1 and (x.dim() in (1, 2)) and not (x.dim() == 2 and x.shape[-1] == 1 and x.shape[0] != M):
        x = x.unsqueeze(-1)
    if x.dim() == 2:
        x = x.unsqueeze(0).expand(M, -1, -1)
    if x.dim() != 3 or x.shape[0] != M or x.shape[-1] != Di:
        raise ValueError(
            f"gmr: t must have shape (Q,) or (M, Q) for one input dimension, (Q, D_in) or (M, Q, D_in) "
            f"otherwise; got {tuple(torch.as_tensor(t).shape)} for M={M}, D_in={Di}"
        )
    return w, mu, cov, x, ii, oo


def _conditionals(w, mu, cov, ii, oo, priors: bool) -> Dict[str, torch.Tensor]:
    """Per-component algebra in float64 (Eq. 7): regression matrices ``A`` (M, K, Do, Di),
    Schur complements ``S_hat`` (M, K, Do, Do), ``Linv`` = L^{-1} of ``Σ_t,k`` (M, K, Di, Di),
    the constant of the input log density ``const`` (M, K), and the means ``mu_i``, ``mu_o``."""
    dev, Di = mu.device, len(ii)
    i_t = torch.tensor(ii, device=dev)
    o_t = torch.tensor(oo, device=dev)
    C = cov.double()
    C = 0.5 * (C + C.transpose(-1, -2))
    S_ii = C.index_select(-2, i_t).index_select(-1, i_t)  # (M, K, Di, Di)
    S_oi = C.index_select(-2, o_t).index_select(-1, i_t)  # (M, K, Do, Di)
    S_oo = C.index_select(-2, o_t).index_select(-1, o_t)  # (M, K, Do, Do)
    ch = jittered_cholesky(S_ii, 1e-12, size_floor=1e-300)  # (M, K, Di, Di)
    L = ch.L
    n_failed = int(ch.failed.sum())
    if n_failed:
        warnings.warn(
            f"gmr: {n_failed} input-block covariance(s) Σ_t,k not positive definite even with jitter; "
            "replaced by the identity", RuntimeWarning, stacklevel=3,
        )
    # A = Σ_oi Σ_ii^{-1}  (solve L L^T A^T = Σ_io)
    A = torch.cholesky_solve(S_oi.transpose(-1, -2), L).transpose(-1, -2)  # (M, K, Do, Di)
    S_hat = S_oo - A @ S_oi.transpose(-1, -2)  # Schur complement (M, K, Do, Do)
    S_hat = 0.5 * (S_hat + S_hat.transpose(-1, -2))
    Linv = torch.linalg.solve_triangular(L, torch.eye(Di, dtype=L.dtype, device=dev).expand_as(L), upper=False)
    logdet = 2.0 * torch.log(torch.diagonal(L, dim1=-2, dim2=-1)).sum(-1)  # (M, K)
    w64 = w.double()
    log_pi = torch.log(w64.clamp_min(1e-300)) if priors else torch.zeros_like(w64)
    mu64 = mu.double()
    return {"A": A, "S_hat": S_hat, "Linv": Linv, "const": log_pi - 0.5 * (Di * LOG_2PI + logdet),
            "mu_i": mu64.index_select(-1, i_t), "mu_o": mu64.index_select(-1, o_t)}


def _condition_at(comp: Dict[str, torch.Tensor], x: torch.Tensor, dt: torch.dtype, covariance: str):
    """Per-query work in the working dtype: responsibilities (Eq. 8, log-space), conditional
    mean and covariance (Eq. 9).  Returns mean (M, Q, Do), cov (M, Q, Do, Do), β (M, K, Q)."""
    A_, Linv_, S_hat_ = comp["A"].to(dt), comp["Linv"].to(dt), comp["S_hat"].to(dt)
    diff = x[:, None, :, :] - comp["mu_i"].to(dt)[:, :, None, :]  # (M, K, Q, Di)
    z = diff @ Linv_.transpose(-1, -2)  # (M, K, Q, Di): L^{-1} (x - μ_t)
    log_b = comp["const"].to(dt)[..., None] - 0.5 * (z * z).sum(-1)  # (M, K, Q)
    beta = torch.softmax(log_b, dim=1)  # log-space normalisation over k
    xi_k = comp["mu_o"].to(dt)[:, :, None, :] + diff @ A_.transpose(-1, -2)  # (M, K, Q, Do)
    mean = torch.einsum("mkq,mkqo->mqo", beta, xi_k)  # (M, Q, Do)
    if covariance == "paper":
        out_cov = torch.einsum("mkq,mkab->mqab", beta * beta, S_hat_)
    else:
        dev_k = xi_k - mean[:, None]  # (M, K, Q, Do)
        out_cov = torch.einsum("mkq,mkab->mqab", beta, S_hat_) + torch.einsum(
            "mkq,mkqa,mkqb->mqab", beta, dev_k, dev_k
        )
    return mean, out_cov, beta


#: Alias of :func:`gmr` (exported by :mod:`haul.trajectory`, where ``gmr`` names a module).
gaussian_mixture_regression = gmr
