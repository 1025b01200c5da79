"""Batched Gaussian hidden Markov models: Baum-Welch for many independent HMMs at once.

:class:`BatchedHMM` fits ``M`` independent Gaussian HMMs of ``K`` states, one per row of a
padded tensor ``X`` of shape ``(M, T, D)``, with every E-step (forward-backward in log space)
and M-step a handful of batched tensor operations over all models (the only Python loop is
over time steps).  :class:`HMMEncoder` uses it to encode every (sample, feature) sequence of
3-D limb-difference vectors ξ by one HMM: an alternative to the GMM of the paper (Section
III-B) that models time through its state sequence rather than as a coordinate, which is
what Section V suggests for periodic activities.

Numerical design
----------------
* Log space throughout: the forward and backward recursions are ``logsumexp`` over the
  predecessor (successor) states, batched over models; the transition statistics are
  ``exp(log α_t(i) + log a_ij + log b_j(x_{t+1}) + log β_{t+1}(j) - log P)``.  For a
  left-to-right (banded) transition matrix only the ``max_jump + 1`` diagonals are touched
  (``O(M K)`` per step instead of ``O(M K^2)``); the band is detected from the zeros of the
  transition matrix, which Baum-Welch preserves.
* Variable lengths: rows are padded to ``T``; frames at or after ``lengths[m]`` are padding.
  A masked or non-finite frame *inside* a sequence is a missing observation: its emission
  log-density is 0 (the state chain still advances through it), so it changes neither the
  likelihood nor the posteriors of the other frames.  Transition statistics count the steps
  ``t -> t + 1`` with ``t + 1 < lengths[m]`` only; the likelihood is read at the last frame.
* Every model is fitted in its own standardised frame (valid points centred and divided by
  ``sqrt(var_d + reg_covar)``, as :class:`haul.encoders.gmm.BatchedGMM`), with ``reg_covar``
  carried over exactly (added to the diagonal of every covariance in data units, as
  scikit-learn), so float32 is accurate enough; Gaussian log-densities are one batched matrix
  product with the quadratic feature map ``φ(x) = [x_i x_j (i <= j), x, 1]``, and the M-step's
  sufficient statistics another one.  Per-state algebra (Cholesky factors, precisions,
  log-determinants) runs in float64 on ``(M, K)`` planes, entry by entry (``D`` is 3 or 4).
* Convergence is per model: ``|Δ mean log-likelihood per valid frame| < tol`` between
  successive E-steps (the M-step following that E-step is still applied, as hmmlearn);
  converged models leave the working set.  Sequences are fitted in chunks of similar length,
  each cut to its longest sequence.
* Initialisation: ``segments`` (default for ``left_to_right``; deterministic) splits each
  sequence's valid frames into ``K`` equal consecutive segments, one per state, with
  self-transitions ``1 - K / n``; ``kmeans`` (default for ``ergodic``) runs batched
  k-means++ / Lloyd on the frames (random numbers drawn per model up front from
  ``random_state``, so a model's fit does not depend on the chunking) and counts the label
  transitions.  Ergodic states are finally sorted by their mean occupancy time, so that
  parameters are comparable across models (left-to-right states are in time order already).
* Degenerate input does not crash: a sequence shorter than ``K`` (states without frames keep
  the model's overall spread), constant sequences (covariance ``reg_covar``), and sequences
  without any valid frame (log-likelihood 0, initial parameters kept).
"""
from __future__ import annotations

import math
import os
import sys
import warnings
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.encoders.base import Encoder, sequence_points
from haul.mixture.init import kmeans
from haul.mixture.kernels import (
    LOG_2PI,
    as_dtype,
    gaussian_coefficients,
    jittered_cholesky,
    quadratic_features,
    tri_index,
)

__all__ = ["BatchedHMM", "HMMEncoder", "register"]

TOPOLOGIES = ("left_to_right", "ergodic")
COV_TYPES = ("full", "diag")
INITS = ("auto", "segments", "kmeans")
_NEG_INF = -math.inf

TensorLike = Union[torch.Tensor, np.ndarray]


# ------------------------------------------------------------------------------ small algebra
def _emission_coefficients(mu: torch.Tensor, cov: torch.Tensor) -> torch.Tensor:
    """Coefficients ``A`` with ``log N(x; mu_k, cov_k) = A_k · φ(x)`` (no mixture weight).

    Parameters
    ----------
    mu : Tensor, shape (M, K, D), float64
    cov : Tensor, shape (M, K, D, D), float64 (made positive definite by the Cholesky policy
        of :func:`haul.mixture.jittered_cholesky` if it is not)

    Returns
    -------
    Tensor, shape (M, K, Q), float64
    """
    L = _cholesky(cov).L
    tri = tri_index(mu.shape[-1], mu.device)
    return gaussian_coefficients(torch.zeros(mu.shape[:-1], dtype=mu.dtype, device=mu.device), mu, L, tri)


def _cholesky(cov: torch.Tensor):
    """The package's jittered Cholesky with this model's jitter (relative ``1e-6``, floor ``1e-12``)."""
    return jittered_cholesky(cov, 1e-6, size_floor=1e-12)


def _second_moments_to_cov(sec: torch.Tensor, mu: torch.Tensor) -> torch.Tensor:
    """Covariances ``E[x x^T] - μ μ^T`` from upper-triangle second moments.

    Parameters
    ----------
    sec : Tensor, shape (M, K, Dq)
        ``E[x_i x_j]`` for ``(i, j), i <= j`` in row-major order (the order of ``φ``).
    mu : Tensor, shape (M, K, D)

    Returns
    -------
    Tensor, shape (M, K, D, D)
    """
    tri = tri_index(mu.shape[-1], mu.device)
    mi, mj = tri.pairs(mu)
    return tri.full(sec - mi * mj)


def _log(x: torch.Tensor) -> torch.Tensor:
    """``log`` with exact zeros mapped to ``-inf`` (no warnings)."""
    return torch.where(x > 0, torch.log(x.clamp_min(1e-300)), torch.full_like(x, _NEG_INF))


def _band_of(logA: torch.Tensor) -> Optional[int]:
    """Largest forward jump ``J`` if every transition is ``i -> i + d`` with ``0 <= d <= J``, else None."""
    K = logA.shape[-1]
    allowed = torch.isfinite(logA).any(0)  # (K, K) union over models
    if bool(torch.tril(allowed, diagonal=-1).any()):
        return None
    J = 0
    for d in range(1, K):
        if bool(torch.diagonal(allowed, offset=d).any()):
            J = d
    return J


# ---------------------------------------------------------------------- forward-backward
_NEG = -1e30  # "log 0" inside the lattices: finite, so that differences never give NaN


def _exp_floor(dtype: torch.dtype) -> float:
    """Arguments below this underflow in ``dtype``: their ``exp`` is taken as exactly 0.

    (``exp`` of arguments whose results are subnormal or zero is 10-100 times slower on
    CPUs than of ordinary ones, so such arguments are clamped before and zeroed after.)
    """
    return -80.0 if dtype == torch.float32 else -700.0


def _safe_exp(x: torch.Tensor, exact: bool = True) -> torch.Tensor:
    """``exp(x)``; arguments below :func:`_exp_floor` give 0 (``exact``) or ``exp(floor)``
    (about 1e-35 in float32, 1e-304 in float64: harmless in sums, and cheaper)."""
    lo = _exp_floor(x.dtype)
    out = torch.exp(x.clamp_min(lo))
    return out.masked_fill_(x <= lo, 0.0) if exact else out


def _lae(x: torch.Tensor, y: torch.Tensor, lo: float) -> torch.Tensor:
    """``log(exp x + exp y)`` of finite arguments (the smaller term is dropped below ``lo``)."""
    mx = torch.maximum(x, y)
    d = (torch.minimum(x, y) - mx).clamp_min_(lo)
    return mx + d.exp_().log1p_()


# The banded recursions work on the flattened (M * K) state vector of all models: the
# predecessor ``j - d`` of state ``j`` is ``d`` places earlier, and the terms that would cross
# from one model into the next carry ``log a = _NEG`` (the band tables hold it there), so a
# jump is a contiguous slice rather than a strided one.
def _forward_band(logB: torch.Tensor, log_pi: torch.Tensor, dn: List[torch.Tensor], lo: float) -> torch.Tensor:
    """Forward lattice ``log α``; ``logB`` (T, M*K), ``log_pi`` (M*K,), ``dn[d][m*K + j] = log a_{j-d, j}``."""
    T = logB.shape[0]
    alpha = torch.empty_like(logB)
    a = log_pi + logB[0]
    alpha[0] = a
    for t in range(1, T):
        x = a + dn[0]
        for d in range(1, len(dn)):
            x[d:] = _lae(x[d:], a[:-d] + dn[d][d:], lo)
        a = x + logB[t]
        alpha[t] = a
    return alpha


def _backward_band(logB: torch.Tensor, up: List[torch.Tensor], last: torch.Tensor, min_last: int,
                   lo: float) -> torch.Tensor:
    """Backward lattice ``log β`` (0 at and after each model's last frame); ``up[d][m*K + i] = log a_{i, i+d}``,
    ``last`` (M*K,) the last frame of each state's model."""
    T = logB.shape[0]
    beta = torch.empty_like(logB)
    b = torch.zeros_like(logB[0])
    beta[T - 1] = b
    for s in range(T - 1):
        t = T - 2 - s
        v = b + logB[t + 1]
        x = v + up[0]
        for d in range(1, len(up)):
            x[:-d] = _lae(x[:-d], v[d:] + up[d][:-d], lo)
        if t >= min_last:
            x = torch.where(last > t, x, torch.zeros_like(x))
        b = x
        beta[t] = b
    return beta


def _forward_full(logB: torch.Tensor, log_pi: torch.Tensor, logA: torch.Tensor, lo: float) -> torch.Tensor:
    """Forward lattice of full chains; ``logB`` (T, M, K), ``log_pi`` (M, K), ``logA`` (M, K, K)."""
    T = logB.shape[0]
    alpha = torch.empty_like(logB)
    a = log_pi + logB[0]
    alpha[0] = a
    for t in range(1, T):
        x = a[:, :, None] + logA
        mx = x.amax(1)
        a = mx + (x - mx[:, None, :]).clamp_min_(lo).exp_().sum(1).log_() + logB[t]
        alpha[t] = a
    return alpha


def _backward_full(logB: torch.Tensor, logA: torch.Tensor, last: torch.Tensor, min_last: int,
                   lo: float) -> torch.Tensor:
    """Backward lattice of full chains; ``last`` (M, 1)."""
    T = logB.shape[0]
    beta = torch.empty_like(logB)
    b = torch.zeros_like(logB[0])
    beta[T - 1] = b
    for s in range(T - 1):
        t = T - 2 - s
        x = logA + (b + logB[t + 1])[:, None, :]
        mx = x.amax(2)
        x = mx + (x - mx[:, :, None]).clamp_min_(lo).exp_().sum(2).log_()
        if t >= min_last:
            x = torch.where(last > t, x, torch.zeros_like(x))
        b = x
        beta[t] = b
    return beta


_SCRIPTED: Dict[str, Any] = {}


#: Set to "0" to run the time recursions as plain Python (TorchScript is used by default
#: before Python 3.14: it removes most of the per-step interpreter overhead, about 2x).
JIT_ENV = "HAUL_HMM_JIT"


def _kernel(name: str):
    """The TorchScript version of a recursion, else the Python one (same results)."""
    if name not in _SCRIPTED:
        fn = globals()[name]
        use_jit = os.environ.get(JIT_ENV, "1") != "0" and sys.version_info < (3, 14)
        if use_jit:
            try:
                with warnings.catch_warnings():  # deprecated, still the fastest path on CPU here
                    warnings.simplefilter("ignore", DeprecationWarning)
                    fn = torch.jit.script(fn)
            except Exception:  # pragma: no cover - TorchScript unavailable
                fn = globals()[name]
        _SCRIPTED[name] = fn
    return _SCRIPTED[name]


class _Lattice:
    """Log-space forward-backward for ``M`` models over ``T`` steps, layout ``(T, M, K)``.

    Parameters
    ----------
    log_pi : Tensor, shape (M, K)
    logA : Tensor, shape (M, K, K)
    band : int or None
        Forward band width ``J`` (left-to-right) or None (full matrix).
    """

    def __init__(self, log_pi: torch.Tensor, logA: torch.Tensor, band: Optional[int]) -> None:
        M, K, _ = logA.shape
        self.band = None if band is None else min(band, K - 1)
        self.log_pi = log_pi.clamp_min(_NEG).contiguous()  # (M, K)
        self.lo = _exp_floor(logA.dtype)
        self.logA = logA.clamp_min(_NEG).contiguous()
        if self.band is not None:
            self.up, self.dn = [], []
            for d in range(self.band + 1):
                diag = torch.diagonal(self.logA, offset=d, dim1=1, dim2=2)  # (M, K - d): log a_{i, i+d}
                pad = diag.new_full((M, d), _NEG)
                self.up.append(torch.cat([diag, pad], 1).reshape(-1).contiguous())
                self.dn.append(torch.cat([pad, diag], 1).reshape(-1).contiguous())

    def forward(self, logB: torch.Tensor, last: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        """Forward pass.

        Parameters
        ----------
        logB : Tensor, shape (T, M, K)
            Emission log-densities, 0 on missing and padding frames.
        last : Tensor of int64, shape (M,)
            Index of each model's last frame (``lengths - 1``, at least 0).

        Returns
        -------
        logP : Tensor, shape (M,)
        alpha : Tensor, shape (T, M, K)
        """
        T, M, K = logB.shape
        if self.band is not None:
            alpha = _kernel("_forward_band")(logB.view(T, M * K), self.log_pi.view(-1), self.dn, self.lo).view(T, M, K)
        else:
            alpha = _kernel("_forward_full")(logB, self.log_pi, self.logA, self.lo)
        end = alpha[last, torch.arange(M, device=logB.device)]  # (M, K)
        mx = end.amax(-1, keepdim=True)
        logP = mx[:, 0] + (end - mx).clamp_min(self.lo).exp().sum(-1).log()
        return logP, alpha

    def backward(self, logB: torch.Tensor, last: torch.Tensor) -> torch.Tensor:
        """Backward lattice ``log β`` (0 at and after each model's last frame); (T, M, K)."""
        T, M, K = logB.shape
        min_last = int(last.min()) if last.numel() else 0
        if self.band is not None:
            lastf = last[:, None].expand(M, K).reshape(-1)
            return _kernel("_backward_band")(logB.view(T, M * K), self.up, lastf, min_last, self.lo).view(T, M, K)
        return _kernel("_backward_full")(logB, self.logA, last[:, None], min_last, self.lo)

    def transition_counts(self, alpha: torch.Tensor, beta: torch.Tensor, logB: torch.Tensor, logP: torch.Tensor,
                          occ: torch.Tensor, live: torch.Tensor, budget: int) -> torch.Tensor:
        """Expected transition counts ``sum_t ξ_t(i, j)`` over the steps ``t -> t + 1 <= last``; (M, K, K).

        ``occ`` (M, K) is ``sum_t γ_t(i)`` over the same ``t`` (missing frames included), ``live``
        (T - 1, M) the indicator of those steps.
        """
        T, M, K = alpha.shape
        out = alpha.new_zeros(M, K, K)
        if T < 2:
            return out
        v = beta[1:] + logB[1:]  # (T-1, M, K): log b_j(x_{t+1}) + log β_{t+1}(j) - log P
        v -= logP[None, :, None]
        v.masked_fill_((live <= 0)[..., None], _NEG)  # steps past the end contribute nothing
        idx = torch.arange(K, device=alpha.device)
        if self.band is not None:
            # ξ_t(i, i + d) for d >= 1 exactly; the self-transitions as the rest of γ_t(i)
            af = alpha[:-1].reshape(T - 1, M * K)
            vf = v.view(T - 1, M * K)
            rest = occ.clone()
            for d in range(1, self.band + 1):
                x = af[:, :-d] + self.up[d][None, :-d] + vf[:, d:]
                s = torch.cat([_safe_exp(x, exact=False).sum(0), x.new_zeros(d)]).view(M, K)  # s[:, i] = ξ(i, i + d)
                out[:, idx[:K - d], idx[:K - d] + d] = s[:, :K - d]
                rest -= s
            out[:, idx, idx] = rest.clamp_min(0.0)
            return out
        tc = max(1, budget // max(M * K * K, 1))
        for t0 in range(0, T - 1, tc):
            t1 = min(T - 1, t0 + tc)
            x = alpha[t0:t1, :, :, None] + self.logA[None] + v[t0:t1, :, None, :]  # (tc, M, K, K)
            out += _safe_exp(x, exact=False).sum(0)
        return out


# ----------------------------------------------------------------------------- the model
class BatchedHMM:
    """Many independent Gaussian HMMs fitted by Baum-Welch in one tensor program.

    Row ``m`` of the data, ``X[m, :lengths[m]]`` (with its mask), is the one training
    sequence of model ``m``.  All models share ``n_states``, the options and the iteration
    budget; each one has its own convergence test.

    Parameters
    ----------
    n_states : int
        Number of hidden states ``K``.
    topology : {"left_to_right", "ergodic"}
        ``left_to_right``: start in state 0, transitions ``i -> i + d`` for
        ``0 <= d <= max_jump`` only (the last state absorbs); ``ergodic``: all transitions.
    covariance_type : {"full", "diag"}
        Full or diagonal covariances (always returned as ``(D, D)`` matrices).
    n_iter : int
        Baum-Welch iterations at most (0: initialisation only).
    tol : float
        A model has converged when its mean log-likelihood per valid frame changes by less
        between successive E-steps.
    reg_covar : float
        Non-negative value added to the diagonal of every covariance, in data units.
    max_jump : int
        Largest forward jump of the left-to-right topology (1: no state skipped).
    init : {"auto", "segments", "kmeans"}
        ``auto``: ``segments`` for left-to-right, ``kmeans`` for ergodic (see the module
        docstring).  ``kmeans`` with left-to-right orders the clusters by mean time.
    random_state : int or None
        Seed of the k-means++ draws.
    dtype : torch.dtype or str
        Working dtype of the ``(T, M, K)`` lattices: float32 or float64.
    device : str or torch.device
    batch_size : int, optional
        Models fitted together at most; default 4096 on the CPU, 65536 on GPUs.  Chunks are
        also bounded so that one ``(T, M, K)`` lattice holds at most ``budget`` values (a
        handful of lattices are alive at once: about ``6 * budget`` working values).
    kmeans_iter : int
        Lloyd iterations at most for ``init="kmeans"``.
    budget : int
        Largest number of values of one lattice of a chunk (memory bound).
    startprob_init : Tensor, shape (M, K), optional
    transmat_init : Tensor, shape (M, K, K), optional
    means_init : Tensor, shape (M, K, D), optional
    covariances_init : Tensor, shape (M, K, D, D), optional
        User-supplied initial parameters in data units (each overrides the initialisation's
        value; zeros of the transition matrix stay zero).

    Attributes
    ----------
    startprob_ : Tensor, shape (M, K)
    transmat_ : Tensor, shape (M, K, K)
        Rows sum to one.
    means_ : Tensor, shape (M, K, D)
    covariances_ : Tensor, shape (M, K, D, D)
    converged_ : Tensor of bool, shape (M,)
    n_iter_ : Tensor of int64, shape (M,)
    lower_bound_ : Tensor, shape (M,), float64
        Mean log-likelihood per valid frame at the last E-step (0 without valid frames).
    occupancy_ : Tensor, shape (M, K)
        Expected fraction of the valid frames spent in each state (last E-step).
    state_times_ : Tensor, shape (M, K)
        Occupancy-weighted mean of the frames' times (``times`` of :meth:`fit`) per state.
    n_points_ : Tensor, shape (M,), float64
        Valid frames of each model's training sequence.
    """

    def __init__(
        self,
        n_states: int = 5,
        *,
        topology: str = "left_to_right",
        covariance_type: str = "full",
        n_iter: int = 50,
        tol: float = 1e-3,
        reg_covar: float = 1e-4,
        max_jump: int = 1,
        init: str = "auto",
        random_state: Optional[int] = 0,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
        batch_size: Optional[int] = None,
        kmeans_iter: int = 20,
        budget: int = 1 << 23,
        startprob_init: Optional[TensorLike] = None,
        transmat_init: Optional[TensorLike] = None,
        means_init: Optional[TensorLike] = None,
        covariances_init: Optional[TensorLike] = None,
    ) -> None:
        if int(n_states) < 1:
            raise ValueError(f"n_states must be >= 1, got {n_states}")
        if topology not in TOPOLOGIES:
            raise ValueError(f"topology must be one of {TOPOLOGIES}, got {topology!r}")
        if covariance_type not in COV_TYPES:
            raise ValueError(f"covariance_type must be one of {COV_TYPES}, got {covariance_type!r}")
        if init not in INITS:
            raise ValueError(f"init must be one of {INITS}, got {init!r}")
        if float(reg_covar) < 0:
            raise ValueError(f"reg_covar must be >= 0, got {reg_covar}")
        if int(n_iter) < 0:
            raise ValueError(f"n_iter must be >= 0, got {n_iter}")
        if int(max_jump) < 1:
            raise ValueError(f"max_jump must be >= 1, got {max_jump}")
        self.n_states = int(n_states)
        self.topology = topology
        self.covariance_type = covariance_type
        self.n_iter = int(n_iter)
        self.tol = float(tol)
        self.reg_covar = float(reg_covar)
        self.max_jump = int(max_jump)
        self.init = init
        self.random_state = None if random_state is None else int(random_state)
        self.dtype = as_dtype(dtype)
        self.device = torch.device(device)
        self.batch_size = None if batch_size is None else int(batch_size)
        self.kmeans_iter = int(kmeans_iter)
        self.budget = int(budget)
        self.startprob_init = startprob_init
        self.transmat_init = transmat_init
        self.means_init = means_init
        self.covariances_init = covariances_init
        #: the working set is compacted when the live models drop to this fraction of it
        self._compact_at = 0.8

    # ------------------------------------------------------------------------- inputs
    def _inputs(self, X: TensorLike, lengths: Optional[TensorLike], mask: Optional[TensorLike],
                times: Optional[TensorLike] = None):
        """``X`` in float64 with invalid frames zeroed, observed-frame mask, lengths, times."""
        X = torch.as_tensor(X).to(self.device, torch.float64)
        if X.dim() != 3:
            raise ValueError(f"X must have shape (M, T, D), got {tuple(X.shape)}")
        M, T, D = X.shape
        if lengths is None:
            L = torch.full((M,), T, dtype=torch.long, device=self.device)
        else:
            L = torch.as_tensor(lengths, device=self.device).to(torch.long).flatten()
            if L.numel() != M:
                raise ValueError(f"lengths has {L.numel()} entries for {M} sequences")
            if bool((L < 0).any()) or bool((L > T).any()):
                raise ValueError(f"lengths must lie in [0, {T}]")
        inside = torch.arange(T, device=self.device)[None] < L[:, None]
        ok = inside & torch.isfinite(X).all(-1)
        if mask is not None:
            m = torch.as_tensor(mask, device=self.device)
            if m.shape != (M, T):
                raise ValueError(f"mask must have shape {(M, T)}, got {tuple(m.shape)}")
            ok = ok & (m > 0 if m.dtype != torch.bool else m)
        X = torch.where(ok[..., None], X, torch.zeros_like(X))
        if times is None:
            tt = torch.arange(T, device=self.device, dtype=torch.float64)[None] / (L[:, None] - 1).clamp_min(1)
        else:
            tt = torch.as_tensor(times).to(self.device, torch.float64)
            if tt.shape != (M, T):
                raise ValueError(f"times must have shape {(M, T)}, got {tuple(tt.shape)}")
        tt = torch.where(ok, torch.nan_to_num(tt), torch.zeros_like(tt))
        return X, ok, L, tt

    def _chunks(self, L: torch.Tensor, K: int) -> List[torch.Tensor]:
        """Indices of models in chunks of similar length (sorted), bounded in size and memory."""
        M = L.numel()
        bs = self.batch_size or (4096 if self.device.type == "cpu" else 65536)
        bs = -(-M // -(-M // bs))  # equal chunks rather than a full one and a small rest
        order = torch.argsort(L, stable=True)
        Ls = L[order].tolist()
        chunks, start = [], 0
        for i in range(M):
            n = i - start + 1
            if n > bs or n * max(Ls[i], 1) * K > self.budget and n > 1:
                chunks.append(order[start:i])
                start = i
        chunks.append(order[start:M])
        return [c for c in chunks if c.numel()]

    # ---------------------------------------------------------------------------- fit
    def fit(self, X: TensorLike, lengths: Optional[TensorLike] = None, mask: Optional[TensorLike] = None,
            times: Optional[TensorLike] = None) -> "BatchedHMM":
        """Fit one HMM per row of ``X``.

        Parameters
        ----------
        X : Tensor, shape (M, T, D)
            One padded observation sequence per model.
        lengths : Tensor of int, shape (M,), optional
            Frames of each sequence (default ``T``); later frames are padding.
        mask : Tensor of bool, shape (M, T), optional
            Observed frames; a masked (or non-finite) frame inside a sequence is missing.
        times : Tensor, shape (M, T), optional
            Time of every frame, only for :attr:`state_times_`; default ``linspace(0, 1, L)``.

        Returns
        -------
        self
        """
        X, ok, L, tt = self._inputs(X, lengths, mask, times)
        M, T, D = X.shape
        if M == 0 or D == 0:
            raise ValueError(f"X must hold at least one sequence of at least one dimension, got {tuple(X.shape)}")
        K = self.n_states
        dev = self.device
        user = {
            "startprob": self._user(self.startprob_init, (M, K)),
            "transmat": self._user(self.transmat_init, (M, K, K)),
            "means": self._user(self.means_init, (M, K, D)),
            "covariances": self._user(self.covariances_init, (M, K, D, D)),
        }
        gen = torch.Generator(device=dev)
        if self.random_state is None:
            gen.seed()
        else:
            gen.manual_seed(self.random_state)
        draws = None
        if self._init_kind() == "kmeans":
            draws = torch.rand(M, K, generator=gen, device=dev, dtype=torch.float64)
        res: Dict[str, torch.Tensor] = {}
        for ids in self._chunks(L, K):
            Tc = max(int(L[ids].max()), 1)
            part = self._fit_chunk(
                X[ids, :Tc], ok[ids, :Tc], L[ids], tt[ids, :Tc],
                None if draws is None else draws[ids],
                {k: (None if v is None else v[ids]) for k, v in user.items()},
            )
            for key, val in part.items():
                if key not in res:
                    res[key] = val.new_zeros((M,) + tuple(val.shape[1:]))
                res[key][ids] = val
        dt = self.dtype
        self.startprob_ = res["startprob"].to(dt)
        self.transmat_ = res["transmat"].to(dt)
        self.means_ = res["means"].to(dt)
        self.covariances_ = res["covariances"].to(dt)
        self.occupancy_ = res["occupancy"].to(dt)
        self.state_times_ = res["state_times"].to(dt)
        self.converged_ = res["converged"].bool()
        self.n_iter_ = res["n_iter"].long()
        self.lower_bound_ = res["lower_bound"].double()
        self.n_points_ = res["n_points"].double()
        return self

    def _init_kind(self) -> str:
        if self.init != "auto":
            return self.init
        return "segments" if self.topology == "left_to_right" else "kmeans"

    def _user(self, v: Optional[TensorLike], shape: Tuple[int, ...]) -> Optional[torch.Tensor]:
        if v is None:
            return None
        t = torch.as_tensor(v).to(self.device, torch.float64)
        if t.shape != shape:
            raise ValueError(f"initial parameter of shape {tuple(t.shape)}, expected {shape}")
        return t

    def _fit_chunk(self, X, ok, L, tt, draws, user) -> Dict[str, torch.Tensor]:
        """Baum-Welch for one chunk of models; returns data-unit parameters (float64)."""
        M, T, D = X.shape
        K, dt = self.n_states, self.dtype
        okf = ok.double()
        n = okf.sum(1)  # (M,)
        nn = n.clamp_min(1.0)
        shift = (X * okf[..., None]).sum(1) / nn[:, None]
        var = (((X - shift[:, None]) ** 2) * okf[..., None]).sum(1) / nn[:, None]
        s2 = var + self.reg_covar
        scale = torch.where(s2 > 1e-300, s2, torch.ones_like(s2)).sqrt()  # (M, D)
        Xs = ((X - shift[:, None]) / scale[:, None]) * okf[..., None]
        reg_s = self.reg_covar / scale ** 2  # (M, D)
        log_scale = torch.log(scale).sum(-1)  # (M,)
        Phi = quadratic_features(Xs.to(dt), points_last=False)  # (M, T, Q) zero rows on missing frames
        Phi = Phi * ok[..., None].to(dt)
        Ph64 = Phi.double()
        last = (L - 1).clamp_min(0)

        # ---- initialisation (standardised frame)
        log_pi, logA, mu, cov = self._initialize(Xs, ok, n, L, tt, reg_s, draws, Ph64)
        if user["startprob"] is not None:
            log_pi = _log(user["startprob"] / user["startprob"].sum(-1, keepdim=True).clamp_min(1e-300))
        if user["transmat"] is not None:
            A = user["transmat"]
            logA = _log(A / A.sum(-1, keepdim=True).clamp_min(1e-300))
        if user["means"] is not None:
            mu = (user["means"] - shift[:, None]) / scale[:, None]
        if user["covariances"] is not None:
            cov = user["covariances"] / (scale[:, None, :, None] * scale[:, None, None, :])
        band = _band_of(logA)

        # ---- EM on a working set that shrinks as models converge
        out = {
            "log_pi": log_pi.clone(), "logA": logA.clone(), "mu": mu.clone(), "cov": cov.clone(),
            "lower_bound": torch.zeros(M, dtype=torch.float64, device=X.device),
            "occupancy": torch.full((M, K), 1.0 / K, dtype=torch.float64, device=X.device),
            "state_times": torch.zeros(M, K, dtype=torch.float64, device=X.device),
            "converged": torch.zeros(M, dtype=torch.bool, device=X.device),
            "n_iter": torch.zeros(M, dtype=torch.long, device=X.device),
        }
        if self.n_iter == 0:  # occupancy from the initial parameters, one E-step without M-step
            st = self._estep(Phi, tt.to(dt), ok, last, n, log_pi, logA, mu, cov, band, stats=True)
            out["lower_bound"] = (st["logP"] - n * log_scale) / nn
            out["occupancy"], out["state_times"] = st["occupancy"], st["state_times"]
        idx = torch.arange(M, device=X.device)
        cur = dict(Phi=Phi, tt=tt.to(dt), ok=ok, last=last, n=n, log_scale=log_scale, reg_s=reg_s,
                   log_pi=log_pi, logA=logA, mu=mu, cov=cov,
                   prev=torch.full((M,), -math.inf, dtype=torch.float64, device=X.device),
                   done=torch.zeros(M, dtype=torch.bool, device=X.device))
        for it in range(self.n_iter):
            st = self._estep(cur["Phi"], cur["tt"], cur["ok"], cur["last"], cur["n"], cur["log_pi"], cur["logA"],
                             cur["mu"], cur["cov"], band, stats=True)
            ll = (st["logP"] - cur["n"] * cur["log_scale"]) / cur["n"].clamp_min(1.0)
            ll = torch.where(cur["n"] > 0, ll, torch.zeros_like(ll))
            lp, lA, m2, c2 = self._mstep(st, cur["log_pi"], cur["logA"], cur["mu"], cur["cov"], cur["reg_s"])
            cur.update(log_pi=lp, logA=lA, mu=m2, cov=c2)
            conv = (ll - cur["prev"]).abs() < self.tol
            conv = conv | (cur["n"] == 0)
            cur["prev"] = ll
            # models that converged earlier stay in the working set until it is compacted,
            # but their recorded results are frozen
            w = torch.nonzero(~cur["done"]).flatten()
            rows = idx[w]
            out["lower_bound"][rows] = ll[w]
            out["occupancy"][rows] = st["occupancy"][w]
            out["state_times"][rows] = st["state_times"][w]
            out["n_iter"][rows] = it + 1
            out["converged"][rows] = conv[w]
            for k in ("log_pi", "logA", "mu", "cov"):
                out[k][rows] = cur[k][w]
            cur["done"] = cur["done"] | conv
            live = ~cur["done"]
            n_live = int(live.sum())
            if n_live == 0:
                break
            if n_live <= self._compact_at * idx.numel():
                keep = torch.nonzero(live).flatten()
                idx = idx[keep]
                Tn = int(cur["last"][keep].max()) + 1
                for k, v in list(cur.items()):
                    v = v[keep]
                    if k in ("Phi", "tt", "ok"):
                        v = v[:, :Tn]
                    cur[k] = v
        # ---- order ergodic states by mean occupancy time; back to data units
        if self.topology == "ergodic":
            order = torch.argsort(out["state_times"], dim=1, stable=True)
            out = _permute_states(out, order)
        mu_d = out["mu"] * scale[:, None] + shift[:, None]
        cov_d = out["cov"] * (scale[:, None, :, None] * scale[:, None, None, :])
        return {
            "startprob": torch.exp(out["log_pi"]),
            "transmat": torch.exp(out["logA"]),
            "means": mu_d,
            "covariances": cov_d,
            "occupancy": out["occupancy"],
            "state_times": out["state_times"],
            "converged": out["converged"],
            "n_iter": out["n_iter"],
            "lower_bound": out["lower_bound"],
            "n_points": n,
        }

    # ------------------------------------------------------------------ E and M steps
    def _log_emissions(self, Phi: torch.Tensor, ok: torch.Tensor, mu: torch.Tensor, cov: torch.Tensor) -> torch.Tensor:
        """Emission log-densities in the layout ``(T, M, K)``, 0 on missing frames."""
        A = _emission_coefficients(mu.double(), cov.double()).to(Phi.dtype)  # (M, K, Q)
        logB = torch.bmm(Phi, A.transpose(1, 2))  # (M, T, K)
        logB = logB.masked_fill_(~ok[..., None], 0.0)
        M, T, K = logB.shape
        return torch.empty(T, M, K, dtype=logB.dtype, device=logB.device).copy_(logB.transpose(0, 1))

    def _estep(self, Phi, tt, ok, last, n, log_pi, logA, mu, cov, band, stats: bool) -> Dict[str, torch.Tensor]:
        dt = Phi.dtype
        logB = self._log_emissions(Phi, ok, mu, cov)
        lat = _Lattice(log_pi.to(dt), logA.to(dt), band)
        logP, alpha = lat.forward(logB, last)
        out = {"logP": logP.double()}
        if not stats:
            return out
        beta = lat.backward(logB, last)
        T, M, K = alpha.shape
        lg = (alpha + beta).sub_(logP[None, :, None])  # log γ, (T, M, K)
        g0 = _safe_exp(lg[0]).double()  # start statistics (also when frame 0 is missing); exact zeros
        gamma = _safe_exp(lg, exact=False)  # impossible states: ~1e-35, negligible in the sums
        del lg
        live = (torch.arange(1, T, device=ok.device)[:, None] <= last[None]).to(dt)  # (T-1, M): steps t -> t+1
        occ = (gamma[:-1] * live[..., None]).sum(0)  # (M, K)
        xi = lat.transition_counts(alpha, beta, logB, logP, occ, live, self.budget).double()
        del alpha, beta, logB
        gamma.mul_(ok.t()[..., None].to(dt))  # missing frames out of the emission statistics
        gm = gamma.permute(1, 2, 0)  # (M, K, T)
        S = torch.bmm(gm, Phi).double()  # (M, K, Q)
        ts = torch.bmm(gm, tt[..., None])[..., 0].double()  # (M, K)
        nk = S[..., -1]
        out.update(S=S, start=g0, xi=xi, nk=nk,
                   occupancy=nk / n.clamp_min(1.0)[:, None],
                   state_times=torch.where(nk > 1e-10, ts / nk.clamp_min(1e-300), torch.zeros_like(ts)),
                   has=(n > 0))
        return out

    def _mstep(self, st, log_pi, logA, mu, cov, reg_s):
        """Maximisation in the standardised frame (float64); states without weight keep theirs."""
        M, K, D = mu.shape
        S, nk, has = st["S"], st["nk"], st["has"]
        Dq = D * (D + 1) // 2
        live = nk > 1e-10 * st["S"][..., -1].sum(-1, keepdim=True).clamp_min(1e-300)  # (M, K)
        live = live & (nk > 1e-300)
        inv = torch.reciprocal(nk.clamp_min(1e-300))[..., None]
        new_mu = S[..., Dq:Dq + D] * inv
        sec = S[..., :Dq] * inv  # E[x_i x_j]
        C = _second_moments_to_cov(sec, new_mu)
        if self.covariance_type == "diag":
            C = torch.diag_embed(torch.diagonal(C, dim1=-2, dim2=-1))
        C = C + torch.diag_embed(reg_s)[:, None]
        new_mu = torch.where(live[..., None], new_mu, mu.double())
        C = torch.where(live[..., None, None], C, cov.double())
        C = _cholesky(C).cov  # keep what the emissions will use
        # start and transitions
        g0 = st["start"]
        sp = g0 / g0.sum(-1, keepdim=True).clamp_min(1e-300)
        new_pi = torch.where(has[:, None] & (g0.sum(-1, keepdim=True) > 0), _log(sp), log_pi.double())
        xi = st["xi"]
        rows = xi.sum(-1, keepdim=True)
        A = xi / rows.clamp_min(1e-300)
        new_A = torch.where(rows > 0, _log(A), logA.double())
        # transitions that were impossible stay impossible (ξ holds ~1e-35 there, not exact zeros)
        new_A = torch.where(torch.isfinite(logA.double()), new_A, torch.full_like(new_A, _NEG_INF))
        return new_pi, new_A, new_mu, C

    # ------------------------------------------------------------------------ initialise
    def _initialize(self, Xs, ok, n, L, tt, reg_s, draws, Ph64):
        """Initial ``(log π, log A, μ, Σ)`` in the standardised frame (float64)."""
        M, T, D = Xs.shape
        K = self.n_states
        dev = Xs.device
        kind = self._init_kind()
        if kind == "segments":
            rank = torch.cumsum(ok.long(), 1) - 1
            lab = torch.div(rank.clamp_min(0) * K, n.long().clamp_min(1)[:, None], rounding_mode="floor")
            lab = lab.clamp_(0, K - 1)
        else:
            lab = kmeans(Xs, ok.double(), K, self.kmeans_iter, draws, n_trials=1)[0]
        R = torch.nn.functional.one_hot(lab, K).double() * ok.double()[..., None]  # (M, T, K)
        S = torch.bmm(R.transpose(1, 2), Ph64)  # (M, K, Q)
        nk = S[..., -1]
        Dq = D * (D + 1) // 2
        has = nk > 0
        inv = torch.reciprocal(nk.clamp_min(1e-300))[..., None]
        mu = torch.where(has[..., None], S[..., Dq:Dq + D] * inv, torch.zeros(M, K, D, dtype=torch.float64, device=dev))
        sec = S[..., :Dq] * inv
        C = _second_moments_to_cov(sec, mu)
        if self.covariance_type == "diag":
            C = torch.diag_embed(torch.diagonal(C, dim1=-2, dim2=-1))
        C = C + torch.diag_embed(reg_s)[:, None]
        # a state with fewer than 2 frames gets the model's overall spread (unit in this frame)
        eye = torch.eye(D, dtype=torch.float64, device=dev)
        C = torch.where((nk >= 2)[..., None, None], C, eye.expand(M, K, D, D))
        if self.topology == "left_to_right":
            if kind == "kmeans":  # order clusters by the mean time of their frames
                tmean = torch.bmm(R.transpose(1, 2), tt[..., None])[..., 0] / nk.clamp_min(1e-300)
                tmean = torch.where(has, tmean, torch.full_like(tmean, math.inf))
                order = torch.argsort(tmean, 1, stable=True)
                mu = torch.gather(mu, 1, order[..., None].expand(M, K, D))
                C = torch.gather(C, 1, order[..., None, None].expand(M, K, D, D))
            log_pi = torch.full((M, K), _NEG_INF, dtype=torch.float64, device=dev)
            log_pi[:, 0] = 0.0
            seg = (n / K).clamp_min(1.0)  # expected frames per state
            stay = (1.0 - 1.0 / seg).clamp(0.1, 1.0 - 1e-6)  # (M,)
            J = self.max_jump
            A = torch.zeros(M, K, K, dtype=torch.float64, device=dev)
            for i in range(K):
                jumps = list(range(1, min(J, K - 1 - i) + 1))
                if not jumps:
                    A[:, i, i] = 1.0
                    continue
                A[:, i, i] = stay
                w = torch.tensor([10.0 ** (1 - d) for d in jumps], dtype=torch.float64, device=dev)
                w = w / w.sum()
                for d, wd in zip(jumps, w.tolist()):
                    A[:, i, i + d] = (1.0 - stay) * wd
            logA = _log(A)
        else:
            log_pi = torch.full((M, K), -math.log(K), dtype=torch.float64, device=dev)
            # label transition counts between consecutive observed frames, plus one
            pair = (ok[:, :-1] & ok[:, 1:]).double()
            cnt = torch.bmm((R[:, :-1] * pair[..., None]).transpose(1, 2), R[:, 1:]) + 1.0
            logA = torch.log(cnt / cnt.sum(-1, keepdim=True))
        return log_pi, logA, mu, C

    # -------------------------------------------------------------------------- scoring
    @classmethod
    def from_parameters(cls, startprob: TensorLike, transmat: TensorLike, means: TensorLike,
                        covariances: TensorLike, **kwargs: Any) -> "BatchedHMM":
        """A fitted estimator from given parameters (data units).

        Parameters
        ----------
        startprob : Tensor, shape (M, K)
        transmat : Tensor, shape (M, K, K)
        means : Tensor, shape (M, K, D)
        covariances : Tensor, shape (M, K, D, D)
        **kwargs
            Constructor options (``n_states`` is taken from ``startprob``); also
            ``occupancy``, ``state_times`` (M, K) and ``n_points`` (M,) if known.
        """
        extra = {k: kwargs.pop(k, None) for k in ("occupancy", "state_times", "n_points")}
        startprob = torch.as_tensor(startprob)
        kwargs["n_states"] = int(startprob.shape[1])
        self = cls(**kwargs)
        dev, dt = self.device, self.dtype
        self.startprob_ = startprob.to(dev, dt)
        self.transmat_ = torch.as_tensor(transmat).to(dev, dt)
        self.means_ = torch.as_tensor(means).to(dev, dt)
        self.covariances_ = torch.as_tensor(covariances).to(dev, dt)
        M, K = self.startprob_.shape
        self.occupancy_ = (torch.full((M, K), 1.0 / K) if extra["occupancy"] is None
                           else torch.as_tensor(extra["occupancy"])).to(dev, dt)
        self.state_times_ = (torch.zeros(M, K) if extra["state_times"] is None
                             else torch.as_tensor(extra["state_times"])).to(dev, dt)
        self.n_points_ = (torch.zeros(M) if extra["n_points"] is None
                          else torch.as_tensor(extra["n_points"])).to(dev, torch.float64)
        self.converged_ = torch.ones(M, dtype=torch.bool, device=dev)
        self.n_iter_ = torch.zeros(M, dtype=torch.long, device=dev)
        self.lower_bound_ = torch.zeros(M, dtype=torch.float64, device=dev)
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "means_"):
            raise RuntimeError("BatchedHMM is not fitted yet: call fit() first")

    def log_prob(self, X: TensorLike, lengths: Optional[TensorLike] = None, mask: Optional[TensorLike] = None,
                 models: Optional[TensorLike] = None) -> torch.Tensor:
        """Total log-likelihood ``log p(x_1..x_L)`` of every sequence under its model (forward algorithm).

        Parameters
        ----------
        X : Tensor, shape (M', T, D)
        lengths : Tensor of int, shape (M',), optional
        mask : Tensor of bool, shape (M', T), optional
            As in :meth:`fit` (missing frames are marginalised out).
        models : Tensor of int64, shape (M',), optional
            Which fitted model scores each row; default ``arange(M)`` (then ``M' = M``).

        Returns
        -------
        Tensor, shape (M',), float64  (0 for a sequence without observed frames)
        """
        return self._score(X, lengths, mask, models)[0]

    def score(self, X: TensorLike, lengths: Optional[TensorLike] = None, mask: Optional[TensorLike] = None,
              models: Optional[TensorLike] = None) -> torch.Tensor:
        """Mean log-likelihood per observed frame of every sequence; shape (M',), float64."""
        lp, n = self._score(X, lengths, mask, models)
        return torch.where(n > 0, lp / n.clamp_min(1.0), torch.zeros_like(lp))

    def _score(self, X, lengths, mask, models) -> Tuple[torch.Tensor, torch.Tensor]:
        self._check_fitted()
        X, ok, L, _ = self._inputs(X, lengths, mask)
        M2, T, D = X.shape
        if D != self.means_.shape[-1]:
            raise ValueError(f"X has D={D}, the models have D={self.means_.shape[-1]}")
        if models is None:
            if M2 != self.means_.shape[0]:
                raise ValueError(f"X has {M2} sequences for {self.means_.shape[0]} models; pass models=")
            rows = torch.arange(M2, device=self.device)
        else:
            rows = torch.as_tensor(models, device=self.device).to(torch.long).flatten()
            if rows.numel() != M2:
                raise ValueError(f"models has {rows.numel()} entries for {M2} sequences")
        K = self.n_states
        out = torch.zeros(M2, dtype=torch.float64, device=self.device)
        n_all = ok.double().sum(1)
        band = _band_of(_log(self.transmat_.double()))
        for ids in self._chunks(L, K):
            Tc = max(int(L[ids].max()), 1)
            r = rows[ids]
            mu, cov = self.means_[r].double(), self.covariances_[r].double()
            w = self.occupancy_[r].double()
            w = w / w.sum(-1, keepdim=True).clamp_min(1e-300)
            # frame of the models (overall mean and spread), deterministic in the parameters
            shift = (w[..., None] * mu).sum(1)
            var = (w[..., None] * (torch.diagonal(cov, dim1=-2, dim2=-1) + (mu - shift[:, None]) ** 2)).sum(1)
            scale = torch.where(var > 1e-300, var, torch.ones_like(var)).sqrt()
            okc = ok[ids, :Tc]
            Xs = ((X[ids, :Tc] - shift[:, None]) / scale[:, None]) * okc[..., None].double()
            Phi = quadratic_features(Xs.to(self.dtype), points_last=False) * okc[..., None].to(self.dtype)
            mu_s = (mu - shift[:, None]) / scale[:, None]
            cov_s = cov / (scale[:, None, :, None] * scale[:, None, None, :])
            n = n_all[ids]
            st = self._estep(Phi, None, okc, (L[ids] - 1).clamp_min(0), n, _log(self.startprob_[r].double()),
                             _log(self.transmat_[r].double()), mu_s, cov_s, band, stats=False)
            lp = st["logP"] - n * torch.log(scale).sum(-1)
            out[ids] = torch.where(n > 0, lp, torch.zeros_like(lp))
        return out, n_all

    # ----------------------------------------------------------------------- generation
    def expected_trajectory(self, n_frames: int, models: Optional[TensorLike] = None, method: str = "durations",
                            smooth: bool = True) -> torch.Tensor:
        """A trajectory of ``n_frames`` observations generated from every model.

        ``method="durations"`` (the expected-duration model): the states are visited one after
        the other, each for its expected duration, stretched from the training length
        (``n_points_``) to ``n_frames``, and the state means are read along that path (linearly
        interpolated between the centres of the state segments with ``smooth``, else piecewise
        constant).  Left-to-right models visit ``0, 1, ..., K - 1`` for their expected
        occupancies (:attr:`occupancy_`, the posterior share of the frames); other models
        start in their most probable start state, stay ``1 / (1 - a_kk)`` frames and move on to
        the most probable next state, so periodic motions give cycles.

        ``method="chain"``: the expected observation ``sum_k p_t(k) μ_k`` of the Markov chain,
        ``p_0`` the start distribution, ``p_t = p_{t-1} A'`` with every state's leaving
        probability scaled by ``n_points / n_frames`` (at most 1).  Geometric durations spread
        quickly, so this blurs the later states together.

        Parameters
        ----------
        n_frames : int
        models : Tensor of int64, shape (M',), optional
            Default all models.
        method : {"durations", "chain"}
        smooth : bool
            ``method="durations"`` only.

        Returns
        -------
        Tensor, shape (M', n_frames, D)
        """
        self._check_fitted()
        n_frames = int(n_frames)
        if n_frames < 1:
            raise ValueError(f"n_frames must be >= 1, got {n_frames}")
        if method not in ("durations", "chain"):
            raise ValueError(f"method must be 'durations' or 'chain', got {method!r}")
        rows = (torch.arange(self.means_.shape[0], device=self.device) if models is None
                else torch.as_tensor(models, device=self.device).to(torch.long).flatten())
        A = self.transmat_[rows].double()
        mu = self.means_[rows].double()
        npts = self.n_points_[rows].double()
        factor = torch.where(npts > 0, n_frames / npts.clamp_min(1.0), torch.ones_like(npts))  # frames per frame
        M, K, D = mu.shape
        idx = torch.arange(K, device=self.device)
        if method == "chain":
            p = self.startprob_[rows].double()
            stay = A[:, idx, idx]
            leave = 1.0 - stay
            new_leave = (leave / factor[:, None]).clamp(max=1.0)
            ratio = torch.where(leave > 1e-300, new_leave / leave.clamp_min(1e-300), torch.zeros_like(leave))
            A = A * ratio[..., None]
            A[:, idx, idx] = torch.where(leave > 1e-300, 1.0 - new_leave, stay)
            out = []
            for _ in range(n_frames):
                out.append(torch.bmm(p[:, None], mu)[:, 0])
                p = torch.bmm(p[:, None], A)[:, 0]
            return torch.stack(out, 1).to(self.dtype)
        # the state path and the duration (in output frames) of each of its segments
        if self.topology == "left_to_right":
            path = idx.expand(M, K)
            occ = self.occupancy_[rows].double()
            occ = torch.where(occ.sum(-1, keepdim=True) > 0, occ, torch.full_like(occ, 1.0 / K))
            dur = occ / occ.sum(-1, keepdim=True) * n_frames
        else:
            stay = A[:, idx, idx]
            d_state = torch.minimum(torch.reciprocal((1.0 - stay).clamp_min(1e-12)), npts.clamp_min(1.0)[:, None])
            d_state = (d_state * factor[:, None]).clamp_min(1.0)  # at least one output frame per segment
            nxt = A.masked_fill(torch.eye(K, dtype=torch.bool, device=self.device), -1.0).argmax(-1)  # (M, K)
            ar = torch.arange(M, device=self.device)
            s = self.startprob_[rows].double().argmax(-1)
            states, durs, total = [], [], torch.zeros(M, dtype=torch.float64, device=self.device)
            for _ in range(n_frames):
                states.append(s)
                durs.append(d_state[ar, s])
                total = total + durs[-1]
                if bool((total >= n_frames).all()):
                    break
                s = nxt[ar, s]
            path = torch.stack(states, 1)
            dur = torch.stack(durs, 1)
        P = path.shape[1]
        vals = torch.gather(mu, 1, path[..., None].expand(M, P, D))  # (M, P, D)
        ends = torch.cumsum(dur, 1)  # (M, P)
        t = torch.arange(n_frames, device=self.device, dtype=torch.float64) + 0.5  # frame centres
        if not smooth:
            seg = torch.searchsorted(ends, t.expand(M, n_frames).contiguous(), right=True).clamp_(max=P - 1)
            out = torch.gather(vals, 1, seg[..., None].expand(M, n_frames, D))
            return out.to(self.dtype)
        centres = (ends - 0.5 * dur).contiguous()
        j = torch.searchsorted(centres, t.expand(M, n_frames).contiguous())  # first centre >= t
        j0, j1 = (j - 1).clamp(0, P - 1), j.clamp(0, P - 1)
        c0, c1 = torch.gather(centres, 1, j0), torch.gather(centres, 1, j1)
        w = torch.where(c1 > c0, (t[None] - c0) / (c1 - c0).clamp_min(1e-12), torch.zeros_like(c0)).clamp(0.0, 1.0)
        v0 = torch.gather(vals, 1, j0[..., None].expand(M, n_frames, D))
        v1 = torch.gather(vals, 1, j1[..., None].expand(M, n_frames, D))
        return (v0 + w[..., None] * (v1 - v0)).to(self.dtype)


def _permute_states(out: Dict[str, torch.Tensor], order: torch.Tensor) -> Dict[str, torch.Tensor]:
    """Reorder the states of every model (``order`` (M, K): new position -> old state)."""
    M, K = order.shape
    res = dict(out)
    g = lambda v: torch.gather(v, 1, order)  # noqa: E731
    res["log_pi"], res["occupancy"], res["state_times"] = g(out["log_pi"]), g(out["occupancy"]), g(out["state_times"])
    D = out["mu"].shape[-1]
    res["mu"] = torch.gather(out["mu"], 1, order[..., None].expand(M, K, D))
    res["cov"] = torch.gather(out["cov"], 1, order[..., None, None].expand(M, K, D, D))
    lA = torch.gather(out["logA"], 1, order[..., None].expand(M, K, K))
    res["logA"] = torch.gather(lA, 2, order[:, None, :].expand(M, K, K))
    return res


# ---------------------------------------------------------------------------- the encoder
class HMMEncoder(Encoder):
    """One Gaussian HMM per (sample, feature) over the feature vectors ξ (optionally with time).

    Parameters
    ----------
    K : int
        States per HMM.
    random_state : int
        Seed of the k-means++ initialisation (ergodic topology).
    dtype : torch.dtype or str
        Working dtype (float32 or float64).
    device : str or torch.device
    topology : {"left_to_right", "ergodic"}
    covariance_type : {"full", "diag"}
    n_iter : int
        Baum-Welch iterations at most.
    tol : float
        Convergence threshold on the mean log-likelihood per frame.
    reg_covar : float
        Added to every covariance's diagonal (data units).
    max_jump : int
        Largest forward jump of the left-to-right topology.
    init_method : {"auto", "segments", "kmeans"}
        Initialisation (``auto``: segments for left-to-right, k-means for ergodic).
        (Not called ``init``: the main job's trajectory stage reads ``encoder.init`` as a
        GMM option.)
    use_time : bool
        Observe ``(t, ξ)`` (D = 4) instead of ξ (D = 3).
    representation : sequence of str
        Default ``parts`` of :meth:`representation`.
    batch_size : int, optional
        Models fitted together at most (see :class:`BatchedHMM`).

    Representation layout
    ---------------------
    Feature-major: for feature ``f``, for every part in ``parts`` (in the order given), the
    values of the ``K`` states in state order (left-to-right order, or mean occupancy time
    for ergodic models):

    * ``"means"`` — ``K x D`` state means (``ξ``, or ``(t, ξ)`` with ``use_time``);
    * ``"transitions"`` — ``K`` self-transition probabilities ``a_kk``;
    * ``"durations"`` — ``K`` expected state durations ``1 / (1 - a_kk)`` as fractions of
      the sequence length (at most 1);
    * ``"occupancy"`` — ``K`` expected fractions of the frames spent in each state;
    * ``"times"`` — ``K`` occupancy-weighted mean times of the states (normalised time);
    * ``"start"`` — ``K`` start probabilities;
    * ``"transmat"`` — ``K x K`` transition matrix, row-major;
    * ``"covariances"`` — ``K x D (D + 1) / 2`` upper-triangular covariance terms, row-major.
    """

    name = "hmm"
    parts = ("means", "transitions", "durations", "occupancy", "times", "start", "transmat", "covariances")

    def __init__(
        self,
        K: int = 5,
        *,
        random_state: Optional[int] = 0,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
        topology: str = "left_to_right",
        covariance_type: str = "full",
        n_iter: int = 50,
        tol: float = 1e-3,
        reg_covar: float = 3e-2,
        max_jump: int = 1,
        init_method: str = "auto",
        use_time: bool = False,
        representation: Sequence[str] = ("means", "transitions", "covariances"),
        batch_size: Optional[int] = None,
        **options: Any,
    ) -> None:
        super().__init__(K, random_state=random_state, dtype=dtype, device=device, **options)
        self.topology = str(topology)
        self.covariance_type = str(covariance_type)
        self.n_iter = int(n_iter)
        self.tol = float(tol)
        self.reg_covar = float(reg_covar)
        self.max_jump = int(max_jump)
        self.init_method = str(init_method)
        self.use_time = bool(use_time)
        self.default_parts = tuple(representation)
        self._check_parts(self.default_parts)
        self.batch_size = None if batch_size is None else int(batch_size)
        self._hmm: Optional[BatchedHMM] = None
        BatchedHMM(self.K, **self._hmm_options())  # validate the options now

    @property
    def D(self) -> int:
        """Observation dimension: 3 (ξ) or 4 (t, ξ)."""
        return 4 if self.use_time else 3

    def _hmm_options(self) -> Dict[str, Any]:
        return dict(topology=self.topology, covariance_type=self.covariance_type, n_iter=self.n_iter, tol=self.tol,
                    reg_covar=self.reg_covar, max_jump=self.max_jump, init=self.init_method,
                    random_state=self.random_state, dtype=self.dtype, device=self.device, batch_size=self.batch_size)

    def config(self) -> Dict[str, Any]:
        cfg = super().config()
        cfg.update(topology=self.topology, covariance_type=self.covariance_type, n_iter=self.n_iter, tol=self.tol,
                   reg_covar=self.reg_covar, max_jump=self.max_jump, init_method=self.init_method,
                   use_time=self.use_time, representation=list(self.default_parts), batch_size=self.batch_size)
        return cfg

    def _observations(self, X, lengths, times):
        P, mask, (B, F) = sequence_points(X, lengths, times, dtype=torch.float64, device=self.device)
        obs = P if self.use_time else P[..., 1:]
        L = torch.as_tensor(lengths, device=self.device).to(torch.long).flatten()
        rows_len = L[:, None].expand(B, F).reshape(-1)
        return obs, rows_len, mask, P[..., 0], B, F

    # ---------------------------------------------------------------------------- fitting
    def fit_many(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None) -> "HMMEncoder":
        """Fit one HMM per (sample, feature): ``B * F`` models in batched calls.

        Parameters
        ----------
        X : Tensor, shape (B, T, F, 3)
            Feature vectors ξ of ``B`` samples padded to ``T`` frames.
        lengths : Tensor of int, shape (B,)
        times : Tensor, shape (B, T), optional
            Normalised time of every frame; default ``linspace(0, 1, lengths[b])``.

        Returns
        -------
        self
        """
        obs, L, mask, t, B, F = self._observations(X, lengths, times)
        self._hmm = BatchedHMM(self.K, **self._hmm_options()).fit(obs, L, mask, t)
        self.n_samples_, self.n_features_ = B, F
        return self

    @property
    def hmm(self) -> BatchedHMM:
        """The fitted :class:`BatchedHMM` of all ``B * F`` models (row ``b * F + f``)."""
        if self._hmm is None:
            raise RuntimeError("HMMEncoder is not fitted yet: call fit_many() first")
        return self._hmm

    def _bf(self, v: torch.Tensor) -> torch.Tensor:
        return v.reshape((self.n_samples_, self.n_features_) + tuple(v.shape[1:]))

    @property
    def startprob_(self) -> torch.Tensor:
        """Tensor, shape (B, F, K)."""
        return self._bf(self.hmm.startprob_)

    @property
    def transmat_(self) -> torch.Tensor:
        """Tensor, shape (B, F, K, K)."""
        return self._bf(self.hmm.transmat_)

    @property
    def means_(self) -> torch.Tensor:
        """Tensor, shape (B, F, K, D)."""
        return self._bf(self.hmm.means_)

    @property
    def covariances_(self) -> torch.Tensor:
        """Tensor, shape (B, F, K, D, D)."""
        return self._bf(self.hmm.covariances_)

    # ---------------------------------------------------------------------- representation
    def part_size(self, part: str) -> int:
        """Values per feature of one part."""
        K, D = self.K, self.D
        sizes = {"means": K * D, "transitions": K, "durations": K, "occupancy": K, "times": K, "start": K,
                 "transmat": K * K, "covariances": K * D * (D + 1) // 2}
        if part not in sizes:
            raise ValueError(f"encoder 'hmm': unknown representation part {part!r}; parts: {list(self.parts)}")
        return sizes[part]

    def representation(self, parts: Optional[Sequence[str]] = None) -> torch.Tensor:
        """The fixed-length vector of every sample (layout in the class docstring).

        Returns
        -------
        Tensor, shape (B, R) with ``R = representation_size(parts)``
        """
        parts = self.default_parts if parts is None else tuple(parts)
        self._check_parts(parts)
        h = self.hmm
        B, F, K, D = self.n_samples_, self.n_features_, self.K, self.D
        blocks = []
        for p in parts:
            if p == "means":
                v = h.means_.reshape(B * F, K * D)
            elif p == "transitions":
                v = torch.diagonal(h.transmat_, dim1=-2, dim2=-1)
            elif p == "durations":
                stay = torch.diagonal(h.transmat_, dim1=-2, dim2=-1).double()
                npts = h.n_points_.double().clamp_min(1.0)[:, None]
                dur = torch.reciprocal((1.0 - stay).clamp_min(1e-12))
                v = (torch.minimum(dur, npts) / npts).to(h.means_.dtype)
            elif p == "occupancy":
                v = h.occupancy_
            elif p == "times":
                v = h.state_times_
            elif p == "start":
                v = h.startprob_
            elif p == "transmat":
                v = h.transmat_.reshape(B * F, K * K)
            else:
                iu = torch.triu_indices(D, D, device=h.covariances_.device)
                v = h.covariances_[:, :, iu[0], iu[1]].reshape(B * F, -1)
            blocks.append(v.reshape(B, F, -1))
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
        """Mean log-likelihood per observed frame of every (sample, feature) (forward algorithm).

        Parameters
        ----------
        X : Tensor, shape (B', T, F, 3)
        lengths : Tensor of int, shape (B',)
        times : Tensor, shape (B', T), optional
            Used only with ``use_time``.
        models : Tensor of int64, shape (B',), optional
            Which fitted sample's models score each sample; default ``arange(B')``.

        Returns
        -------
        Tensor, shape (B', F), float64 (0 for a sample of length 0)
        """
        obs, L, mask, _, B2, F = self._observations(X, lengths, times)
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
        return self.hmm.score(obs, L, mask, models=rows).reshape(B2, F)

    # ------------------------------------------------------------------------- generation
    def generate(self, n_frames: int, sample: int = 0, method: str = "durations", smooth: bool = True) -> torch.Tensor:
        """Trajectory of ξ of every feature of one fitted sample.

        By default the expected-duration model: the states in order, each held for its
        expected share of ``n_frames``, the state means linearly interpolated between the
        segment centres (see :meth:`BatchedHMM.expected_trajectory` for both methods).

        Parameters
        ----------
        n_frames : int
        sample : int
            Which fitted sample's models.
        method : {"durations", "chain"}
        smooth : bool

        Returns
        -------
        Tensor, shape (F, n_frames, 3)
        """
        h = self.hmm
        b = int(sample)
        if not 0 <= b < self.n_samples_:
            raise IndexError(f"sample {b} out of range for {self.n_samples_} fitted samples")
        rows = b * self.n_features_ + torch.arange(self.n_features_, device=self.device)
        traj = h.expected_trajectory(n_frames, rows, method=method, smooth=smooth)
        return traj[..., 1:] if self.use_time else traj

    # ----------------------------------------------------------------------- persistence
    def state_dict(self) -> Dict[str, Any]:
        """Plain tensors (on the CPU) and the config; see :meth:`Encoder.state_dict`."""
        state = super().state_dict()
        if self._hmm is not None:
            h = self._hmm
            c = lambda v: self._bf(v).detach().cpu().clone()  # noqa: E731
            state["tensors"] = {
                "startprob": c(h.startprob_), "transmat": c(h.transmat_), "means": c(h.means_),
                "covariances": c(h.covariances_), "occupancy": c(h.occupancy_), "state_times": c(h.state_times_),
                "n_points": c(h.n_points_), "converged": c(h.converged_), "n_iter": c(h.n_iter_),
                "lower_bound": c(h.lower_bound_),
            }
        return state

    def load_state_dict(self, state: Dict[str, Any]) -> "HMMEncoder":
        """Restore fitted parameters saved by :meth:`state_dict` (config must match)."""
        self._check_state(state)
        t = state.get("tensors")
        if t is None:
            self._hmm = None
            return self
        B, F, K, D = t["means"].shape
        if K != self.K:
            raise ValueError(f"state has K={K}, this encoder K={self.K}")
        if D != self.D:
            raise ValueError(f"state has D={D}, this encoder D={self.D} (use_time={self.use_time})")
        flat = lambda v: v.reshape((B * F,) + tuple(v.shape[2:]))  # noqa: E731
        h = BatchedHMM.from_parameters(flat(t["startprob"]), flat(t["transmat"]), flat(t["means"]),
                                       flat(t["covariances"]), occupancy=flat(t["occupancy"]),
                                       state_times=flat(t["state_times"]), n_points=flat(t["n_points"]),
                                       **self._hmm_options())
        h.converged_ = flat(t["converged"]).to(h.device)
        h.n_iter_ = flat(t["n_iter"]).to(h.device)
        h.lower_bound_ = flat(t["lower_bound"]).to(h.device, torch.float64)
        self._hmm = h
        self.n_samples_, self.n_features_ = B, F
        return self


def register(reg) -> None:
    """Add the ``hmm`` encoder to ``reg`` (a :class:`haul.registry.Registries`)."""
    reg.encoders.add("hmm", HMMEncoder)
