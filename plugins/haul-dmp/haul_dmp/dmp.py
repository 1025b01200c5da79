"""Batched discrete Dynamic Movement Primitives: many DMPs fitted and rolled out in one tensor program.

The paper encodes every (sample, feature) sequence by a GMM over ``(t, ξ)`` and names Dynamic
Movement Primitives as an alternative (Section V).  :class:`DMPEncoder` is that alternative:
one discrete DMP per (sample, feature, dimension) of the 3-D vectors ξ, so ``B * F * 3``
one-dimensional DMPs, all fitted by one ridge regression and rolled out by one batched Euler
integration.

Formulation (Ijspeert et al. 2013, in the convention of ``movement_primitives.dmp.DMP``)
-----------------------------------------------------------------------------------------
With execution time ``τ`` (here ``τ = 1``: every demonstration's time span is mapped to [0, 1]),

* canonical system ``τ ẋ = -α_x x``, ``x(0) = 1``, so ``x(t) = exp(-α_x t / τ)``
  (``α_x = ln 100`` gives ``x(τ) = 0.01``; movement_primitives' ``canonical_system_alpha(0.01, ...)``);
* ``K`` Gaussian basis functions in phase, ``ψ_k(x) = exp(-h_k (x - c_k)^2)`` with centres
  ``c_k = x(k τ / (K - 1))`` and widths ``h_k = -ln(overlap) / (c_{k+1} - c_k)^2``
  (``h_{K-1} = h_{K-2}``), so that a basis function is ``overlap`` at the next centre;
* forcing term ``f(x) = x Σ_k w_k ψ_k(x) / Σ_k ψ_k(x)`` — **not** scaled by ``(g - y_0)``, as in
  movement_primitives (``smooth_scaling=False``);
* transformation system ``τ² ÿ = α_z (β_z (g - y) - τ ẏ) + f(x)``  (movement_primitives'
  ``alpha_y``, ``beta_y``; default ``α_z = 25``, ``β_z = α_z / 4``).

Learning from a demonstration ``y(t_n)`` on a uniform grid (``n_points`` frames): velocities and
accelerations by ``numpy.gradient`` (central differences, one-sided at the ends), the final
velocity and acceleration set to 0, ``g = y(τ)``, ``y_0 = y(0)``, target forces
``f_n = τ² ÿ_n - α_z (β_z (g - y_n) - τ ẏ_n)`` and ridge regression on the design matrix
``Φ[k, n] = x_n ψ_k(x_n) / Σ_j ψ_j(x_n)``: ``w = f Φᵀ (Φ Φᵀ + λ I)^+`` (movement_primitives'
``ridge_regression``).  ``Φ`` is the same for every demonstration, so the fit of all ``B F 3``
trajectories is one ``(M, N) @ (N, K)`` product.

Rollouts integrate the transformation system with semi-implicit Euler steps of ``int_dt``
between output frames (the last step of each frame interval shorter), exactly the schedule of
movement_primitives' ``dmp_step_euler``; all trajectories step together.

Variable lengths, pooled demonstrations, missing values
--------------------------------------------------------
Each (sample, feature) sequence is resampled by linear interpolation in its own time to
``n_points`` uniform frames over ``[t_first, t_last]``.  A sample whose time goes backwards is a
pool of several demonstrations (haul's batch mode concatenates DTW-aligned instances, each
with times 0..1): it is cut into segments at every decrease of ``t``, every segment is
resampled, and the segments are averaged — since the target forces are linear in the
trajectory, that is the least-squares DMP of all the segments stacked (with the mean goal).
Non-finite points inside the valid frames are replaced by the nearest earlier finite point of
the same feature (else the next one; an all-missing feature is 0).
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.encoders.base import Encoder, check_batch, default_times

__all__ = [
    "DMPEncoder",
    "basis_centers_widths",
    "design_matrix",
    "euler_schedule",
    "fit_weights",
    "forcing_features",
    "resample_demos",
    "rollout_dmp",
    "register",
]

TensorLike = Union[torch.Tensor, np.ndarray]
_LOG_2PI = math.log(2.0 * math.pi)


# ------------------------------------------------------------------------------ the DMP pieces
def basis_centers_widths(K: int, alpha_x: float, overlap: float = 0.8, tau: float = 1.0) -> Tuple[np.ndarray, np.ndarray]:
    """Centres (in phase) and widths of the ``K`` Gaussian basis functions (movement_primitives'
    ``ForcingTerm._init_rbfs``).

    Returns
    -------
    centers, widths : ndarray, shape (K,), float64
    """
    if K < 2:
        raise ValueError(f"a DMP needs K >= 2 basis functions, got {K}")
    if not 0.0 < overlap < 1.0:
        raise ValueError(f"overlap must lie in (0, 1), got {overlap}")
    step = tau / (K - 1)
    centers = np.exp(-alpha_x * (np.arange(K) * step) / tau)
    widths = np.empty(K)
    widths[:-1] = -math.log(overlap) / np.diff(centers) ** 2
    widths[-1] = widths[-2]
    return centers, widths


def forcing_features(x: np.ndarray, centers: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """``x ψ_k(x) / Σ_j ψ_j(x)`` for every phase value.

    Parameters
    ----------
    x : ndarray, shape (S,)
        Phase values.

    Returns
    -------
    ndarray, shape (S, K), float64
    """
    x = np.asarray(x, dtype=np.float64)
    act = np.exp(-widths[None, :] * (x[:, None] - centers[None, :]) ** 2)
    act /= act.sum(1, keepdims=True)
    return x[:, None] * act


def design_matrix(n_points: int, K: int, alpha_x: float, overlap: float = 0.8) -> np.ndarray:
    """``Φ``, shape (K, n_points): forcing features on the uniform grid of ``τ = 1``."""
    t = np.linspace(0.0, 1.0, n_points)
    c, h = basis_centers_widths(K, alpha_x, overlap)
    return forcing_features(np.exp(-alpha_x * t), c, h).T


def _ridge_operator(n_points: int, K: int, alpha_x: float, overlap: float, reg: float) -> np.ndarray:
    """``P = (Φ Φᵀ + λ I)^+ Φ``, shape (K, n_points), so that ``w = P f`` (float64)."""
    Phi = design_matrix(n_points, K, alpha_x, overlap)
    return np.linalg.pinv(Phi @ Phi.T + reg * np.eye(K)) @ Phi


def _gradient(y: torch.Tensor, dt: float) -> torch.Tensor:
    """``numpy.gradient(y, axis=-1) / dt`` for uniform spacing (edge order 1)."""
    out = torch.empty_like(y)
    n = y.shape[-1]
    if n == 1:
        return out.zero_()
    out[..., 1:-1] = (y[..., 2:] - y[..., :-2]) * (0.5 / dt)
    out[..., 0] = (y[..., 1] - y[..., 0]) / dt
    out[..., -1] = (y[..., -1] - y[..., -2]) / dt
    return out


def target_forces(Y: torch.Tensor, alpha_z: float, beta_z: float, tau: float = 1.0) -> torch.Tensor:
    """Forces ``f_n = τ² ÿ_n - α_z (β_z (g - y_n) - τ ẏ_n)`` of trajectories on a uniform grid of ``[0, τ]``.

    Parameters
    ----------
    Y : Tensor, shape (M, N)

    Returns
    -------
    Tensor, shape (M, N)
    """
    N = Y.shape[-1]
    dt = tau / (N - 1)
    Yd = _gradient(Y, dt)
    Yd[..., -1] = 0.0  # no final velocity (movement_primitives' allow_final_velocity=False)
    Ydd = _gradient(Yd, dt)
    Ydd[..., -1] = 0.0
    g = Y[..., -1:]
    return tau * tau * Ydd - alpha_z * (beta_z * (g - Y) - tau * Yd)


def fit_weights(Y: torch.Tensor, K: int, *, alpha_z: float = 25.0, beta_z: float = 6.25,
                alpha_x: float = math.log(100.0), overlap: float = 0.8, reg: float = 0.0) -> torch.Tensor:
    """Forcing-term weights of ``M`` one-dimensional DMPs, one ridge regression for all.

    Parameters
    ----------
    Y : Tensor, shape (M, N)
        Demonstrations on the uniform grid ``linspace(0, 1, N)`` (``τ = 1``), ``N >= 3``.

    Returns
    -------
    Tensor, shape (M, K), dtype and device of ``Y``.  Start and goal are ``Y[:, 0]``, ``Y[:, -1]``.
    """
    N = Y.shape[-1]
    if N < 3:
        raise ValueError(f"a DMP demonstration needs at least 3 grid points, got {N}")
    P = torch.as_tensor(_ridge_operator(N, K, alpha_x, overlap, reg), dtype=Y.dtype, device=Y.device)
    return target_forces(Y, alpha_z, beta_z) @ P.T


def euler_schedule(n_frames: int, int_dt: float, tau: float = 1.0) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Euler sub-steps between ``n_frames`` output frames on ``[0, τ]``.

    The schedule of movement_primitives' ``dmp_step_euler`` called on ``T_i = i τ / (n - 1)``:
    from ``T_{i-1}`` steps of ``int_dt`` while the time is below ``T_i``, the last one cut to
    end on ``T_i`` (float accumulation included).

    Returns
    -------
    t : ndarray, shape (S,)
        Time after each sub-step (where the forcing term is evaluated).
    dt : ndarray, shape (S,)
        Length of each sub-step.
    frame_end : ndarray of int, shape (n_frames - 1,)
        Number of sub-steps done when output frame ``i + 1`` is reached.
    """
    if n_frames < 2:
        raise ValueError(f"a rollout needs n_frames >= 2, got {n_frames}")
    if not int_dt > 0:
        raise ValueError(f"int_dt must be > 0, got {int_dt}")
    step = tau / (n_frames - 1)
    T = np.arange(n_frames) * step
    ts: List[float] = []
    ds: List[float] = []
    ends = np.empty(n_frames - 1, dtype=np.int64)
    for i in range(1, n_frames):
        cur, stop = float(T[i - 1]), float(T[i])
        while cur < stop:
            d = int_dt if stop - cur >= int_dt else stop - cur
            cur += d
            ts.append(cur)
            ds.append(d)
        ends[i - 1] = len(ts)
    return np.asarray(ts), np.asarray(ds), ends


def rollout_dmp(W: torch.Tensor, start: torch.Tensor, goal: torch.Tensor, n_frames: int, *,
                alpha_z: float = 25.0, beta_z: float = 6.25, alpha_x: float = math.log(100.0),
                overlap: float = 0.8, int_dt: float = 1e-3, chunk: int = 256) -> torch.Tensor:
    """Open-loop rollouts of ``M`` one-dimensional DMPs (``τ = 1``), batched semi-implicit Euler.

    Starts at rest at ``start``; ``ÿ = α_z (β_z (g - y) - ẏ) + f(x(t))``, ``ẏ += dt ÿ``,
    ``y += dt ẏ`` per sub-step (movement_primitives' ``dmp_step_euler``).

    Parameters
    ----------
    W : Tensor, shape (M, K)
    start, goal : Tensor, shape (M,)
    n_frames : int
        Output frames on ``linspace(0, 1, n_frames)``; frame 0 is ``start``.
    chunk : int
        Sub-steps whose forcing values are computed together (one GEMM each).

    Returns
    -------
    Tensor, shape (M, n_frames)
    """
    M, K = W.shape
    dev, dt_ = W.device, W.dtype
    ts, ds, ends = euler_schedule(n_frames, int_dt)
    c, h = basis_centers_widths(K, alpha_x, overlap)
    phi = torch.as_tensor(forcing_features(np.exp(-alpha_x * ts), c, h), dtype=dt_, device=dev)  # (S, K)
    y = start.to(dev, dt_).reshape(M).clone()
    yd = torch.zeros_like(y)
    g_term = (alpha_z * beta_z) * goal.to(dev, dt_).reshape(M)  # α β g
    out = torch.empty(n_frames, M, dtype=dt_, device=dev)  # frame-major: contiguous writes
    out[0] = y
    frame_at = {int(e) - 1: i + 1 for i, e in enumerate(ends)}
    ydd = torch.empty_like(y)
    S = len(ts)
    Wt = W.T.contiguous()  # (K, M)
    for s0 in range(0, S, chunk):
        F = phi[s0:s0 + chunk] @ Wt  # (chunk, M) forcing values, one contiguous row per sub-step
        F += g_term[None, :]
        for j in range(F.shape[0]):
            s = s0 + j
            d = float(ds[s])
            # ydd = α β g - α β y - α ẏ + f
            torch.add(F[j], y, alpha=-alpha_z * beta_z, out=ydd)
            ydd.add_(yd, alpha=-alpha_z)
            yd.add_(ydd, alpha=d)
            y.add_(yd, alpha=d)
            fr = frame_at.get(s)
            if fr is not None:
                out[fr] = y
    return out.T.contiguous()


# ----------------------------------------------------------------------- data to demonstrations
def _fill_nonfinite(X: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Replace non-finite points of valid frames by the nearest earlier finite one of the same
    feature (else the next one; 0 when there is none).  ``X`` (B, T, F, 3), ``valid`` (B, T)."""
    finite = torch.isfinite(X.sum(-1))  # (B, T, F): any non-finite coordinate makes the sum non-finite
    bad = valid[..., None] & ~finite
    if not bool(bad.any()):
        return X
    B, T, F, _ = X.shape
    good = valid[..., None] & finite
    ar = torch.arange(T, device=X.device)[None, :, None].expand(B, T, F)
    prev = torch.where(good, ar, torch.full_like(ar, -1)).cummax(1).values
    nxt = torch.where(good, ar, torch.full_like(ar, T)).flip(1).cummin(1).values.flip(1)
    src = torch.where(prev >= 0, prev, nxt)
    has = src < T
    src = src.clamp(0, T - 1)
    Xf = torch.gather(X, 1, src[..., None].expand(B, T, F, 3))
    Xf = torch.where(has[..., None], Xf, torch.zeros_like(Xf))
    return torch.where(good[..., None], X, Xf)


def _segments(t: torch.Tensor, lengths: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Demonstrations inside padded samples: cut wherever time decreases.

    Returns ``sample, start, end`` (each (S,) int64): segment ``s`` is frames
    ``start[s] <= i < end[s]`` of sample ``sample[s]``; samples of length 0 have none.
    """
    B, T = t.shape
    dev = t.device
    valid = torch.arange(T, device=dev)[None] < lengths[:, None]
    first = torch.zeros(B, T, dtype=torch.bool, device=dev)
    if T:
        first[:, 0] = True
    if T > 1:
        first[:, 1:] = t[:, 1:] < t[:, :-1]
    first &= valid
    b, i = torch.nonzero(first, as_tuple=True)  # row-major: sorted by sample, then frame
    end = torch.empty_like(i)
    if i.numel():
        same = b[1:] == b[:-1]
        end[:-1] = torch.where(same, i[1:], lengths[b[:-1]])
        end[-1] = lengths[b[-1]]
    return b, i, end


def resample_demos(X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None, n_points: int = 100, *,
                   dtype: torch.dtype = torch.float32, device: Union[str, torch.device] = "cpu",
                   return_phase: bool = False):
    """Every (sample, feature) sequence on ``n_points`` uniform frames of its own time span.

    Parameters
    ----------
    X : Tensor, shape (B, T, F, 3)
    lengths : Tensor of int, shape (B,)
    times : Tensor, shape (B, T), optional
        Default :func:`haul.encoders.base.default_times`.
    n_points : int
    return_phase : bool
        Also return every frame's normalised time within its segment.

    Returns
    -------
    Y : Tensor, shape (B, F, 3, n_points)
        Linear interpolation on ``t_first + u (t_last - t_first)``, ``u = linspace(0, 1,
        n_points)``, averaged over the segments of a pooled sample (module docstring); zeros
        for a sample of length 0.
    u : Tensor, shape (B, T), only with ``return_phase``
        ``(t - t_first) / (t_last - t_first)`` of each frame's segment (0 for a one-frame
        segment or padding).
    """
    X, lengths = check_batch(X, lengths, dtype=dtype, device=device)
    B, T, F, _ = X.shape
    if times is None:
        t = default_times(lengths, T, dtype=torch.float64, device=device)
    else:
        t = torch.as_tensor(times).to(device, torch.float64)
        if t.shape != (B, T):
            raise ValueError(f"times must have shape {(B, T)}, got {tuple(t.shape)}")
    valid = torch.arange(T, device=device)[None] < lengths[:, None]
    X = _fill_nonfinite(X, valid)
    sb, s0, s1 = _segments(t, lengths)
    S = sb.numel()
    Y = torch.zeros(B, F, 3, n_points, dtype=dtype, device=device)
    u_frames = torch.zeros(B, T, dtype=torch.float64, device=device)
    if S:
        n = s1 - s0  # (S,) >= 1
        Lmax = int(n.max())
        ar = torch.arange(Lmax, device=device)
        idx = (s0[:, None] + ar[None]).minimum(s1[:, None] - 1)  # (S, Lmax), padded by the last frame
        tt = t[sb[:, None], idx]  # nondecreasing rows
        t0, t1 = tt[:, 0], t[sb, s1 - 1]
        span = t1 - t0
        u = torch.linspace(0.0, 1.0, n_points, dtype=torch.float64, device=device)
        q = t0[:, None] + u[None] * span[:, None]  # (S, n_points)
        pos = torch.searchsorted(tt.contiguous(), q.contiguous(), right=True) - 1
        pos = pos.clamp(min=0).minimum((n - 2).clamp(min=0)[:, None])
        nxt = (pos + 1).minimum((n - 1)[:, None])
        ta, tb = torch.gather(tt, 1, pos), torch.gather(tt, 1, nxt)
        den = tb - ta
        lam = torch.where(den > 0, (q - ta) / torch.where(den > 0, den, torch.ones_like(den)), torch.zeros_like(den))
        lam = lam.clamp(0.0, 1.0).to(dtype)
        fa = (s0[:, None] + pos)  # frame indices in the sample
        fb = (s0[:, None] + nxt)
        Xa = X[sb[:, None], fa]  # (S, n_points, F, 3)
        Xb = X[sb[:, None], fb]
        Ys = torch.lerp(Xa, Xb, lam[..., None, None]).permute(0, 2, 3, 1)  # (S, F, 3, n_points)
        if S == B and bool((sb == torch.arange(B, device=device)).all()):  # one demonstration per sample
            Y = Ys.contiguous()
        else:
            Y.index_add_(0, sb, Ys)
            cnt = torch.bincount(sb, minlength=B).to(dtype)
            Y /= cnt.clamp(min=1.0)[:, None, None, None]
        if return_phase:
            # every valid frame's normalised time in its own segment
            seg_of = torch.zeros(B, T, dtype=torch.long, device=device)
            seg_of[sb, s0] = 1
            seg_of = seg_of.cumsum(1)  # 1-based segment number within the sample
            base = torch.zeros(B + 1, dtype=torch.long, device=device)
            base[1:] = torch.bincount(sb, minlength=B).cumsum(0)
            gid = (base[:B, None] + seg_of - 1).clamp(0, S - 1)  # global segment of each frame
            safe = torch.where(span > 0, span, torch.ones_like(span))
            uf = ((t - t0[gid]) / safe[gid]).clamp(0.0, 1.0)
            uf = torch.where((span[gid] > 0) & valid, uf, torch.zeros_like(uf))
            u_frames = uf
    if return_phase:
        return Y, u_frames
    return Y


# -------------------------------------------------------------------------------- the encoder
class DMPEncoder(Encoder):
    """One discrete DMP per (sample, feature, dimension) of ξ, weights by batched ridge regression.

    See the module docstring for the formulation.

    Parameters
    ----------
    K : int
        Basis functions of each forcing term (``>= 2``).
    random_state : int or None
        Unused (the fit is deterministic); kept for the interface.
    dtype : torch.dtype or str
        Working dtype (float32 or float64); the ridge operator is built in float64.
    device : str or torch.device
    alpha_z, beta_z : float
        Transformation-system gains (movement_primitives' ``alpha_y``, ``beta_y``).
    alpha_x : float
        Canonical-system decay (movement_primitives' ``forcing_term.alpha_z``); ``ln 100`` by default.
    overlap : float
        Value of a basis function at the next centre (movement_primitives uses 0.8).
    reg : float
        Ridge coefficient ``λ`` of the weight regression (movement_primitives'
        ``regularization_coefficient``).
    n_points : int
        Frames every demonstration is resampled to before fitting.
    int_dt : float
        Euler sub-step of the rollouts, in units of ``τ = 1``.
    var_floor : float
        Added to the fitted residual variance (ξ units squared) used by :meth:`log_likelihood`.
    batch_size : int, optional
        Samples fitted per chunk (bounds memory); default all at once.
    representation : sequence of str
        Default ``parts`` of :meth:`representation`.

    Representation layout
    ---------------------
    Feature-major: for feature ``f = 0..F-1``, for every part in ``parts`` (in the order given):

    * ``"weights"`` — ``3 K`` forcing weights, dimension-major: ``w_x[0..K-1], w_y[...], w_z[...]``;
    * ``"goal"`` — ``g_x, g_y, g_z`` (the demonstration's end, ξ units);
    * ``"start"`` — ``y0_x, y0_y, y0_z`` (its start).

    Likelihood
    ----------
    A DMP is deterministic; :meth:`log_likelihood` uses the Gaussian reproduction model
    ``ξ(t) ~ N(ŷ(t), σ² I_3)``, where ``ŷ`` is the fitted DMP's rollout (from its own start to its
    own goal, or the scored sequence's with ``endpoints="data"``), linearly interpolated at each
    frame's normalised time, and ``σ²_{b,f}`` is the mean squared residual of the rollout against
    the (resampled) training demonstration of that sample and feature, plus ``var_floor``.
    """

    name = "dmp"
    parts = ("weights", "goal", "start")

    def __init__(
        self,
        K: int = 10,
        *,
        random_state: Optional[int] = 0,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
        alpha_z: float = 25.0,
        beta_z: float = 6.25,
        alpha_x: float = math.log(100.0),
        overlap: float = 0.8,
        reg: float = 1.0,
        n_points: int = 100,
        int_dt: float = 1e-3,
        var_floor: float = 1e-6,
        batch_size: Optional[int] = None,
        representation: Sequence[str] = ("weights", "goal", "start"),
        **options: Any,
    ) -> None:
        super().__init__(K, random_state=random_state, dtype=dtype, device=device, **options)
        if self.K < 2:
            raise ValueError(f"encoder 'dmp': K must be >= 2 basis functions, got {self.K}")
        self.alpha_z = float(alpha_z)
        self.beta_z = float(beta_z)
        self.alpha_x = float(alpha_x)
        self.overlap = float(overlap)
        self.reg = float(reg)
        self.n_points = int(n_points)
        self.int_dt = float(int_dt)
        self.var_floor = float(var_floor)
        self.batch_size = None if batch_size is None else int(batch_size)
        self.default_parts = tuple(representation)
        self._check_parts(self.default_parts)
        if self.alpha_x <= 0 or self.alpha_z <= 0 or self.beta_z <= 0:
            raise ValueError("encoder 'dmp': alpha_z, beta_z and alpha_x must be > 0")
        if not 0.0 < self.overlap < 1.0:
            raise ValueError(f"encoder 'dmp': overlap must lie in (0, 1), got {self.overlap}")
        if self.reg < 0:
            raise ValueError(f"encoder 'dmp': reg must be >= 0, got {self.reg}")
        if self.n_points < 3:
            raise ValueError(f"encoder 'dmp': n_points must be >= 3, got {self.n_points}")
        if not self.int_dt > 0:
            raise ValueError(f"encoder 'dmp': int_dt must be > 0, got {self.int_dt}")
        if self.var_floor < 0:
            raise ValueError(f"encoder 'dmp': var_floor must be >= 0, got {self.var_floor}")
        if self.batch_size is not None and self.batch_size < 1:
            raise ValueError(f"encoder 'dmp': batch_size must be >= 1, got {self.batch_size}")
        self._w: Optional[torch.Tensor] = None  # (B, F, 3, K)
        self._start: Optional[torch.Tensor] = None  # (B, F, 3)
        self._goal: Optional[torch.Tensor] = None
        self._var: Optional[torch.Tensor] = None  # (B, F)

    def config(self) -> Dict[str, Any]:
        cfg = super().config()
        cfg.update(alpha_z=self.alpha_z, beta_z=self.beta_z, alpha_x=self.alpha_x, overlap=self.overlap,
                   reg=self.reg, n_points=self.n_points, int_dt=self.int_dt, var_floor=self.var_floor,
                   batch_size=self.batch_size, representation=list(self.default_parts))
        return cfg

    def _dmp_kw(self) -> Dict[str, float]:
        return dict(alpha_z=self.alpha_z, beta_z=self.beta_z, alpha_x=self.alpha_x, overlap=self.overlap)

    # ---------------------------------------------------------------------------- fitting
    def fit_many(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None) -> "DMPEncoder":
        """Fit one DMP per (sample, feature, dimension): ``3 B F`` DMPs in batched calls.

        Parameters
        ----------
        X : Tensor, shape (B, T, F, 3)
        lengths : Tensor of int, shape (B,)
        times : Tensor, shape (B, T), optional
            Normalised time of every frame; default ``linspace(0, 1, lengths[b])``.

        Returns
        -------
        self
        """
        X, lengths = check_batch(X, lengths)
        B, T, F, _ = X.shape
        tms = None if times is None else torch.as_tensor(times)
        step = self.batch_size or max(B, 1)
        ws, ss, gs, vs = [], [], [], []
        for b0 in range(0, B, step):
            sl = slice(b0, b0 + step)
            Y = resample_demos(X[sl], lengths[sl], None if tms is None else tms[sl], self.n_points,
                               dtype=self.dtype, device=self.device)  # (b, F, 3, N)
            nb = Y.shape[0]
            Yf = Y.reshape(nb * F * 3, self.n_points)
            W = fit_weights(Yf, self.K, reg=self.reg, **self._dmp_kw())
            rep = rollout_dmp(W, Yf[:, 0], Yf[:, -1], self.n_points, int_dt=self.int_dt, **self._dmp_kw())
            var = ((rep - Yf) ** 2).reshape(nb, F, 3 * self.n_points).mean(-1)
            ws.append(W.reshape(nb, F, 3, self.K))
            ss.append(Y[..., 0])
            gs.append(Y[..., -1])
            vs.append(var.double() + self.var_floor)
        if B:
            self._w, self._start, self._goal = torch.cat(ws), torch.cat(ss), torch.cat(gs)
            self._var = torch.cat(vs)
        else:
            self._w = torch.zeros(0, F, 3, self.K, dtype=self.dtype, device=self.device)
            self._start = torch.zeros(0, F, 3, dtype=self.dtype, device=self.device)
            self._goal = self._start.clone()
            self._var = torch.zeros(0, F, dtype=torch.float64, device=self.device)
        self.n_samples_, self.n_features_ = B, F
        return self

    def _require_fit(self) -> None:
        if self._w is None:
            raise RuntimeError("DMPEncoder is not fitted yet: call fit_many() first")

    @property
    def weights_(self) -> torch.Tensor:
        """Tensor, shape (B, F, 3, K): forcing weights per sample, feature and dimension."""
        self._require_fit()
        return self._w

    @property
    def start_(self) -> torch.Tensor:
        """Tensor, shape (B, F, 3): start ``y_0`` of every DMP."""
        self._require_fit()
        return self._start

    @property
    def goal_(self) -> torch.Tensor:
        """Tensor, shape (B, F, 3): goal ``g`` of every DMP."""
        self._require_fit()
        return self._goal

    @property
    def residual_var_(self) -> torch.Tensor:
        """Tensor, shape (B, F), float64: ``σ²`` of :meth:`log_likelihood` (``var_floor`` included)."""
        self._require_fit()
        return self._var

    # ------------------------------------------------------------------------- generation
    def _models(self, models: Optional[TensorLike]) -> torch.Tensor:
        if models is None:
            return torch.arange(self.n_samples_, device=self.device)
        m = torch.as_tensor(models, device=self.device).to(torch.long).flatten()
        if m.numel() and (int(m.min()) < 0 or int(m.max()) >= self.n_samples_):
            raise ValueError(f"models must index the {self.n_samples_} fitted samples")
        return m

    def rollout(self, start: Optional[TensorLike] = None, goal: Optional[TensorLike] = None,
                n_frames: Optional[int] = None, *, models: Optional[TensorLike] = None) -> torch.Tensor:
        """Generate trajectories from the fitted DMPs, optionally with new starts and goals.

        Parameters
        ----------
        start, goal : Tensor, broadcastable to (B', F, 3), optional
            Default each DMP's own (the demonstration's) start and goal.
        n_frames : int, optional
            Frames on normalised time ``linspace(0, 1, n_frames)``; default ``n_points``.
        models : Tensor of int64, shape (B',), optional
            Which fitted samples to roll out; default all (``B' = B``).

        Returns
        -------
        Tensor, shape (B', F, n_frames, 3)
        """
        self._require_fit()
        m = self._models(models)
        n = self.n_points if n_frames is None else int(n_frames)
        W = self._w[m]
        Bm, F = W.shape[:2]
        s = self._start[m] if start is None else torch.as_tensor(start).to(self.device, self.dtype).expand(Bm, F, 3)
        g = self._goal[m] if goal is None else torch.as_tensor(goal).to(self.device, self.dtype).expand(Bm, F, 3)
        Y = rollout_dmp(W.reshape(-1, self.K), s.reshape(-1), g.reshape(-1), n, int_dt=self.int_dt, **self._dmp_kw())
        return Y.reshape(Bm, F, 3, n).transpose(2, 3).contiguous()

    # ---------------------------------------------------------------------- representation
    def part_size(self, part: str) -> int:
        """Values per feature of one part."""
        return {"weights": 3 * self.K, "goal": 3, "start": 3}[part]

    def representation(self, parts: Optional[Sequence[str]] = None) -> torch.Tensor:
        """The fixed-length vector of every sample (layout in the class docstring).

        Returns
        -------
        Tensor, shape (B, R) with ``R = representation_size(parts)``
        """
        parts = self.default_parts if parts is None else tuple(parts)
        self._check_parts(parts)
        self._require_fit()
        B, F = self.n_samples_, self.n_features_
        blocks = []
        for p in parts:
            if p == "weights":
                blocks.append(self._w.reshape(B, F, 3 * self.K))
            elif p == "goal":
                blocks.append(self._goal)
            else:
                blocks.append(self._start)
        return torch.cat(blocks, dim=-1).reshape(B, -1)

    # ---------------------------------------------------------------------------- scoring
    def _predict_frames(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike],
                        models: Optional[TensorLike], endpoints: str):
        """Rollouts of the scoring models at every frame of ``X``: (xi, pred, valid, m)."""
        self._require_fit()
        if endpoints not in ("model", "data"):
            raise ValueError(f"endpoints must be 'model' or 'data', got {endpoints!r}")
        X, lengths = check_batch(X, lengths, dtype=self.dtype, device=self.device)
        B2, T, F, _ = X.shape
        if F != self.n_features_:
            raise ValueError(f"X has {F} features, the encoder was fitted on {self.n_features_}")
        if models is None and B2 != self.n_samples_:
            raise ValueError(f"X has {B2} samples for {self.n_samples_} fitted ones; pass models=")
        m = self._models(models) if models is not None else torch.arange(B2, device=self.device)
        if m.numel() != B2:
            raise ValueError(f"models has {m.numel()} entries for {B2} samples")
        Yd, u = resample_demos(X, lengths, times, self.n_points, dtype=self.dtype, device=self.device,
                               return_phase=True)
        if endpoints == "data":
            rep = self.rollout(Yd[..., 0], Yd[..., -1], models=m)  # (B2, F, N, 3)
        else:
            rep = self.rollout(models=m)
        N = self.n_points
        pos = u.to(self.dtype) * (N - 1)  # (B2, T)
        i0 = pos.floor().long().clamp(0, N - 2)
        lam = (pos - i0.to(pos.dtype)).clamp(0.0, 1.0)
        idx0 = i0[:, None, :, None].expand(B2, F, T, 3)
        a = torch.gather(rep, 2, idx0)
        b = torch.gather(rep, 2, idx0 + 1)
        pred = torch.lerp(a, b, lam[:, None, :, None])  # (B2, F, T, 3)
        xi = X.permute(0, 2, 1, 3)
        valid = (torch.arange(T, device=self.device)[None] < lengths[:, None])[:, None, :] & torch.isfinite(xi.sum(-1))
        return xi, pred, valid, m

    def log_likelihood(
        self,
        X: TensorLike,
        lengths: TensorLike,
        times: Optional[TensorLike] = None,
        *,
        models: Optional[TensorLike] = None,
        endpoints: str = "model",
    ) -> torch.Tensor:
        """Mean Gaussian reproduction log-likelihood per valid point (class docstring).

        Parameters
        ----------
        X : Tensor, shape (B', T, F, 3)
        lengths : Tensor of int, shape (B',)
        times : Tensor, shape (B', T), optional
        models : Tensor of int64, shape (B',), optional
            Which fitted sample's DMPs score each sample; default ``arange(B')``.
        endpoints : {"model", "data"}
            Roll out from the model's own start and goal, or from the scored sequence's
            (then only the shape is scored).

        Returns
        -------
        Tensor, shape (B', F), float64 (0 where a sample has no valid point)
        """
        xi, pred, valid, m = self._predict_frames(X, lengths, times, models, endpoints)
        var = self._var[m]  # (B2, F)
        r2 = ((xi.double() - pred.double()) ** 2).sum(-1)  # (B2, F, T)
        r2 = torch.where(valid, r2, torch.zeros_like(r2))
        n = valid.sum(-1)
        lp = -0.5 * (3.0 * (_LOG_2PI + torch.log(var)) * n + r2.sum(-1) / var)
        return torch.where(n > 0, lp / n.clamp(min=1), torch.zeros_like(lp))

    def reproduction_rmse(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None, *,
                          models: Optional[TensorLike] = None, endpoints: str = "model") -> torch.Tensor:
        """RMSE per coordinate of the rollouts against the sequences, over their valid frames.

        Returns
        -------
        Tensor, shape (B', F), float64 (NaN where a sample has no valid point)
        """
        xi, pred, valid, _ = self._predict_frames(X, lengths, times, models, endpoints)
        r2 = ((xi.double() - pred.double()) ** 2).sum(-1)
        r2 = torch.where(valid, r2, torch.zeros_like(r2))
        n = valid.sum(-1).double() * 3
        return torch.where(n > 0, (r2.sum(-1) / n.clamp(min=1)).sqrt(), torch.full_like(n, float("nan")))

    # ----------------------------------------------------------------------- persistence
    def state_dict(self) -> Dict[str, Any]:
        """Plain CPU tensors and the config; see :meth:`haul.encoders.base.Encoder.state_dict`.

        ``tensors``: ``weights`` (B, F, 3, K), ``start`` (B, F, 3), ``goal`` (B, F, 3),
        ``residual_var`` (B, F) float64.
        """
        state = super().state_dict()
        if self._w is not None:
            state["tensors"] = {
                "weights": self._w.detach().cpu().clone(),
                "start": self._start.detach().cpu().clone(),
                "goal": self._goal.detach().cpu().clone(),
                "residual_var": self._var.detach().cpu().clone(),
            }
        return state

    def load_state_dict(self, state: Dict[str, Any]) -> "DMPEncoder":
        """Restore fitted DMPs saved by :meth:`state_dict` (config must match)."""
        self._check_state(state)
        t = state.get("tensors")
        if t is None:
            self._w = self._start = self._goal = self._var = None
            for a in ("n_samples_", "n_features_"):
                self.__dict__.pop(a, None)
            return self
        B, F, three, K = t["weights"].shape
        if K != self.K or three != 3:
            raise ValueError(f"state has weights of shape {tuple(t['weights'].shape)}, this encoder K={self.K}")
        self._w = t["weights"].to(self.device, self.dtype)
        self._start = t["start"].to(self.device, self.dtype)
        self._goal = t["goal"].to(self.device, self.dtype)
        self._var = t["residual_var"].to(self.device, torch.float64)
        self.n_samples_, self.n_features_ = B, F
        return self


def register(reg) -> None:
    """Add the ``dmp`` encoder to ``reg`` (a :class:`haul.registry.Registries`)."""
    reg.encoders.add("dmp", DMPEncoder)
