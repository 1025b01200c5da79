"""Numerical kernels shared by every mixture model in haul (GMM EM, incremental GMM, GMR, HMM).

* :func:`as_dtype`, :func:`as_device`, :func:`dtype_name` — the one parser of the ``dtype`` and
  ``device`` options (``"float32"``, ``torch.float64``, ``"cuda:0"``, ...).
* :class:`TriIndex` — index tables of the upper triangle of a ``D x D`` matrix.
* :class:`StandardFrame` — a per-model affine frame ``x' = (x - shift) / scale`` in which
  every model is fitted (scale-free arithmetic, float32 is accurate enough).
* :func:`quadratic_features` — ``φ(x) = [x_i x_j (i <= j), x, 1]``: Gaussian log densities
  are ``A_k · φ(x)`` (:func:`gaussian_coefficients`), so E-steps and sufficient statistics
  are batched matrix products.  :func:`diagonal_features` and :func:`diagonal_coefficients`
  are the same for diagonal covariances, with ``φ(x) = [x_d², x, 1]`` (``2 D + 1`` terms).
* :func:`jittered_cholesky` — the **one** Cholesky policy (below).
* :func:`stable_exp_floor` — the argument below which ``exp`` is flushed (log-sum-exp).

Cholesky policy
---------------
:func:`jittered_cholesky` never raises.  A matrix whose Cholesky factorisation fails gets an
extra diagonal term ``jitter * size`` (``size`` = mean absolute diagonal entry, at least
``size_floor``), starting at ``jitter0`` and multiplied by 10 up to ``jitter = 1``; a matrix
that still fails (non-finite entries) is replaced by ``fallback`` (default the identity: in a
:class:`StandardFrame`, the model's overall spread).  Every such event is *counted* and
returned (:class:`CholeskyResult` ``jittered`` / ``failed``), and the estimators report the
counts (``BatchedGMM.n_jitter_``, ``diagnostics()``, a warning from :func:`haul.mixture.gmr`),
so a fallback is visible but one bad component never aborts a batch of thousands of models.
"""
from __future__ import annotations

import math
from typing import Dict, List, NamedTuple, Optional, Tuple, Union

import torch

__all__ = [
    "LOG_2PI",
    "CholeskyResult",
    "StandardFrame",
    "TriIndex",
    "as_device",
    "as_dtype",
    "default_jitter",
    "diagonal_coefficients",
    "diagonal_features",
    "dtype_name",
    "gaussian_coefficients",
    "jittered_cholesky",
    "quadratic_features",
    "responsibilities_",
    "scale_from_var",
    "stable_exp_floor",
    "tri_index",
]

#: ``log(2 π)``.
LOG_2PI = math.log(2.0 * math.pi)

_FLOATS = (torch.float32, torch.float64)


# ------------------------------------------------------------------------- dtype and device
def as_dtype(dtype: Union[str, torch.dtype], *, allowed: Tuple[torch.dtype, ...] = _FLOATS) -> torch.dtype:
    """Parse a working dtype option.

    Parameters
    ----------
    dtype : torch.dtype or str
        ``torch.float32``, ``"float32"``, ``"torch.float64"``, ...
    allowed : tuple of torch.dtype
        Accepted dtypes (default float32 and float64).

    Returns
    -------
    torch.dtype

    Raises
    ------
    ValueError
        ``dtype must be float32 or float64, got ...`` for anything else.
    """
    if isinstance(dtype, torch.dtype):
        out: Optional[torch.dtype] = dtype
    else:
        out = getattr(torch, str(dtype).replace("torch.", ""), None)
    if out not in allowed:
        names = " or ".join(dtype_name(d) for d in allowed)
        raise ValueError(f"dtype must be {names}, got {dtype!r}")
    return out


def dtype_name(dtype: torch.dtype) -> str:
    """``torch.float32 -> "float32"`` (the form stored in configs and state dicts)."""
    return str(dtype).replace("torch.", "")


def as_device(device: Union[str, torch.device, None]) -> torch.device:
    """Parse a device option (``None`` means the CPU).

    Raises
    ------
    ValueError
        For a string torch does not recognise as a device.
    """
    if device is None:
        return torch.device("cpu")
    try:
        return torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device must be a torch device such as 'cpu' or 'cuda:0', got {device!r}") from exc


def default_jitter(dtype: torch.dtype) -> float:
    """First relative jitter of :func:`jittered_cholesky` for a working dtype (``100 eps``)."""
    return max(float(torch.finfo(dtype).eps) * 100.0, 1e-10)


def stable_exp_floor(dtype: torch.dtype) -> float:
    """Arguments of ``exp`` below this are flushed (responsibility < 1e-34 in float32).

    ``exp`` of very negative arguments takes a slow path on CPUs; clamping the log-sum-exp's
    shifted arguments here changes nothing representable.
    """
    return -80.0 if dtype == torch.float32 else -700.0


# ------------------------------------------------------------------------- triangle indices
class TriIndex:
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


def tri_index(D: int, device) -> TriIndex:
    """Index tables of the upper triangle of a ``D x D`` matrix on ``device``."""
    return TriIndex(D, device)


# ---------------------------------------------------------------------- standardised frames
class StandardFrame:
    """Per-model affine frame ``x' = (x - shift) / scale``.

    Parameters
    ----------
    shift, scale : Tensor, shape (B, D), float64
    """

    def __init__(self, shift: torch.Tensor, scale: torch.Tensor) -> None:
        self.shift = shift
        self.scale = scale

    @staticmethod
    def from_data(X: torch.Tensor, w: torch.Tensor, reg: float) -> "StandardFrame":
        """Frame of the weighted points: mean and ``sqrt(var + reg)`` per dimension.

        ``X`` (B, N, D) with masked points already zeroed, ``w`` (B, N).
        """
        X64, w64 = X.double(), w.double()[:, None, :]  # (B, N, D), (B, 1, N)
        nn = w64.sum(-1).clamp_min(1e-300)  # (B, 1)
        shift = torch.bmm(w64, X64)[:, 0] / nn  # (B, D)
        var = torch.bmm(w64, (X64 - shift[:, None]) ** 2)[:, 0] / nn
        return StandardFrame(shift, scale_from_var(var, reg))

    @staticmethod
    def from_params(weights: torch.Tensor, means: torch.Tensor, covs: torch.Tensor) -> "StandardFrame":
        """Frame of a fitted mixture (its overall mean and spread); deterministic in the params."""
        w = weights.double()
        mu = means.double()
        var_k = torch.diagonal(covs.double(), dim1=-2, dim2=-1)  # (B, K, D)
        shift = (w[..., None] * mu).sum(1)
        var = (w[..., None] * (var_k + (mu - shift[:, None]) ** 2)).sum(1)
        return StandardFrame(shift, scale_from_var(var, 0.0))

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

    def index(self, idx: torch.Tensor) -> "StandardFrame":
        return StandardFrame(self.shift[idx], self.scale[idx])


def scale_from_var(var: torch.Tensor, reg: float) -> torch.Tensor:
    s2 = var.clamp_min(0.0) + max(float(reg), 0.0)
    # a dimension with no spread at all (and reg_covar = 0) keeps unit scale
    return torch.where(s2 > 1e-300, s2, torch.ones_like(s2)).sqrt()


# ---------------------------------------------------------------------- quadratic features
def quadratic_features(Xs: torch.Tensor, tri: Optional[TriIndex] = None, *, points_last: bool = True) -> torch.Tensor:
    """Quadratic feature map ``φ(x) = [x_i x_j (i <= j, row-major), x, 1]``.

    ``log(w N(x; μ, Σ)) = A · φ(x)`` for the coefficients ``A`` of
    :func:`gaussian_coefficients`, so E-steps and sufficient statistics are matrix products.

    Parameters
    ----------
    Xs : Tensor, shape (B, N, D)
        Points (in a :class:`StandardFrame`, typically).
    tri : TriIndex, optional
        Index tables for ``D`` (built when omitted).
    points_last : bool
        ``True``: return shape (B, Q, N) (the E-step layout); ``False``: (B, N, Q).

    Returns
    -------
    Tensor, shape (B, Q, N) or (B, N, Q) with ``Q = D (D + 1) / 2 + D + 1``
    """
    if tri is None:
        tri = tri_index(Xs.shape[-1], Xs.device)
    if not points_last:
        quad = Xs[..., tri.i] * Xs[..., tri.j]  # (B, N, Dq)
        return torch.cat([quad, Xs, torch.ones_like(Xs[..., :1])], dim=-1)
    Xt = Xs.transpose(1, 2).contiguous()  # (B, D, N)
    quad = Xt[:, tri.i] * Xt[:, tri.j]  # (B, Dq, N)
    return torch.cat([quad, Xt, torch.ones_like(Xt[:, :1])], dim=1)


def diagonal_features(Xs: torch.Tensor, *, points_last: bool = True) -> torch.Tensor:
    """Feature map of diagonal Gaussians, ``φ(x) = [x_d² (d = 1..D), x, 1]``.

    ``log(w N(x; μ, diag σ²)) = A · φ(x)`` for the coefficients ``A`` of
    :func:`diagonal_coefficients`: the diagonal counterpart of :func:`quadratic_features`,
    with ``Q = 2 D + 1`` terms instead of ``D (D + 1) / 2 + D + 1``.

    Parameters
    ----------
    Xs : Tensor, shape (B, N, D)
    points_last : bool
        ``True``: return shape (B, Q, N); ``False``: (B, N, Q).

    Returns
    -------
    Tensor, shape (B, Q, N) or (B, N, Q) with ``Q = 2 D + 1``
    """
    X = Xs.transpose(1, 2) if points_last else Xs
    dim = 1 if points_last else -1
    ones = torch.ones_like(X.narrow(dim, 0, 1))
    return torch.cat([X * X, X, ones], dim=dim)


def diagonal_coefficients(log_w: torch.Tensor, mu: torch.Tensor, var: torch.Tensor) -> torch.Tensor:
    """Coefficients ``A`` with ``log(w_k N(x; mu_k, diag var_k)) = A_k · φ(x)`` (:func:`diagonal_features`).

    Parameters
    ----------
    log_w : Tensor, shape (B, K)
    mu : Tensor, shape (B, K, D)
    var : Tensor, shape (B, K, D)
        Positive variances.

    Returns
    -------
    Tensor, shape (B, K, 2 D + 1)
        ``[-1 / (2 var), mu / var, log w - (D log 2π + Σ log var + Σ mu² / var) / 2]``.
    """
    prec = torch.reciprocal(var)
    pmu = mu * prec
    const = log_w - 0.5 * (mu.shape[-1] * LOG_2PI + torch.log(var).sum(-1) + (pmu * mu).sum(-1))
    return torch.cat([-0.5 * prec, pmu, const[..., None]], dim=-1)


def responsibilities_(lp: torch.Tensor, weights: torch.Tensor, exp_floor: float) -> torch.Tensor:
    """Turn log joint densities into weighted responsibilities, in place (stable log-sum-exp).

    Parameters
    ----------
    lp : Tensor, shape (B, K, N)
        ``log(w_k N(x_n | k))``; overwritten by ``p(k | x_n) * weights[n]``.
    weights : Tensor, shape (B, 1, N)
        Point weights (0 for masked points).
    exp_floor : float
        :func:`stable_exp_floor` of the dtype.

    Returns
    -------
    Tensor, shape (B, 1, N)
        ``log p(x_n)``, the log-sum-exp over components.
    """
    mx = lp.amax(1, keepdim=True)  # (B, 1, N)
    lp.sub_(mx).clamp_min_(exp_floor).exp_()
    s = lp.sum(1, keepdim=True)
    lse = torch.log(s).add_(mx)
    lp.mul_(s.reciprocal_().mul_(weights))
    return lse


# ------------------------------------------------------------------------ Cholesky policy
class CholeskyResult(NamedTuple):
    """What :func:`jittered_cholesky` returns.

    Attributes
    ----------
    L : Tensor, shape (..., D, D)
        Lower Cholesky factor of ``cov``.
    cov : Tensor, shape (..., D, D)
        The matrices actually factored: the input plus the extra diagonal terms that were
        needed, ``fallback`` where even the largest jitter failed.
    jittered : Tensor of bool, shape (...)
        Which matrices needed an extra diagonal term (or the fallback).
    failed : Tensor of bool, shape (...)
        Which matrices were replaced by the fallback.
    """

    L: torch.Tensor
    cov: torch.Tensor
    jittered: torch.Tensor
    failed: torch.Tensor


def jittered_cholesky(
    cov: torch.Tensor,
    jitter0: float,
    *,
    size_floor: float = 1.0,
    fallback: Optional[torch.Tensor] = None,
) -> CholeskyResult:
    """Batched Cholesky with the package's one failure policy (module docstring).

    Only the failing matrices are changed: their diagonal is raised by ``jitter * size``
    with ``jitter = jitter0, 10 jitter0, ..., <= 1`` and ``size`` the matrix's mean absolute
    diagonal entry (at least ``size_floor``); a matrix that still fails is replaced by
    ``fallback``.  Nothing is raised; the events are returned for the caller to count.

    Parameters
    ----------
    cov : Tensor, shape (..., D, D), float64 (or float32)
        Symmetric matrices.
    jitter0 : float
        First relative jitter (see :func:`default_jitter`).
    size_floor : float
        Lower bound of ``size``: 1 in a standardised frame (the jitter is then relative to
        the model's overall spread); a tiny value for matrices in data units.
    fallback : Tensor, shape (D, D) or (..., D, D), optional
        Replacement of a matrix that cannot be factored; default the identity.

    Returns
    -------
    CholeskyResult
        ``(L, cov, jittered, failed)``.
    """
    L, info = torch.linalg.cholesky_ex(cov)
    bad = info != 0
    jittered = bad.clone()
    failed = torch.zeros_like(bad)
    if bool(bad.any()):
        D = cov.shape[-1]
        eye = torch.eye(D, dtype=cov.dtype, device=cov.device)
        jitter = float(jitter0)
        while bool(bad.any()) and jitter <= 1.0:
            size = torch.diagonal(cov, dim1=-2, dim2=-1).abs().mean(-1).clamp_min(size_floor)
            add = (jitter * size)[..., None, None] * eye
            cov = torch.where(bad[..., None, None], cov + add, cov)
            L2, info = torch.linalg.cholesky_ex(cov)
            L = torch.where(bad[..., None, None], L2, L)
            bad = info != 0
            jitter *= 10.0
        if bool(bad.any()):
            fb = eye if fallback is None else fallback.to(cov.dtype)
            fb = fb.expand_as(cov)
            cov = torch.where(bad[..., None, None], fb, cov)
            L = torch.where(bad[..., None, None], torch.linalg.cholesky_ex(fb)[0], L)
            failed = bad
    return CholeskyResult(L, cov, jittered, failed)


# ------------------------------------------------------------------ Gaussian log densities
def gaussian_coefficients(log_w: torch.Tensor, mu: torch.Tensor, L: torch.Tensor, tri: TriIndex) -> torch.Tensor:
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
    tri : TriIndex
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
    for a, b in tri.pair_list:
        acc = inv[b][a] * inv[b][b]
        for c in range(b + 1, D):
            acc = acc + inv[c][a] * inv[c][b]
        P[(a, b)] = acc
    quad = [(-0.5 if a == b else -1.0) * P[(a, b)] for a, b in tri.pair_list]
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
    const = log_w - 0.5 * (D * LOG_2PI + mPm) - logdet
    return torch.stack(quad + pmu + [const], dim=-1)


