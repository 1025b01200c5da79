"""Fisher vectors against one universal GMM per feature (``encoder=fisher``).

Where :class:`~haul.encoders.gmm.GMMEncoder` fits ``F`` GMMs to every sequence (EM per test
activity), this encoder fits one *universal* diagonal GMM per feature once, over the frames of
all training sequences (:meth:`FisherEncoder.fit_universal`, batched EM of
:class:`~haul.encoders.gmm.BatchedGMM`: ``F`` models in one call), and encodes any sequence by
its Fisher vector against it: one E-step and a few small matrix products, no EM.

Points per frame and feature
----------------------------
``ξ`` (3 values), optionally its per-frame velocity ``velocity * dξ/dframe`` (3 more,
``velocity > 0``), its acceleration ``acceleration * d²ξ/dframe²`` (3 more,
``acceleration > 0``) and the normalised time ``t`` (``time=True``); ``D`` = 3 to 10.

Representation (improved Fisher vector, Perronnin et al. 2010)
---------------------------------------------------------------
For every temporal-pyramid cell (``pyramid=[1, 2, 3]``: the whole sequence, its halves, its
thirds, by normalised time), every feature ``f`` and component ``k``, with posteriors
``γ_nk`` of the cell's ``n`` frames and whitened offsets ``z_nk = (x_n - μ_k) / σ_k``:

* ``"means"``: ``Σ_n γ_nk z_nk / (n sqrt(π_k))`` (``D`` values);
* ``"variances"``: ``Σ_n γ_nk (z_nk² - 1) / (n sqrt(2 π_k))`` (``D`` values);
* ``"priors"``: ``(Σ_n γ_nk / n - π_k) / sqrt(π_k)`` (1 value).

Each cell's vector is power-normalised (``sign(v) |v|^power``), optionally intra-normalised
(``intra=True``: every (feature, component) block to unit L2 norm), and L2-normalised, and the
concatenation is L2-normalised again.  Layout: cell-major (cells in pyramid order), then
feature-major, then component, then the parts in the given order.
"""
from __future__ import annotations

import logging
import math
from typing import Any, Dict, Optional, Sequence, Tuple, Union

import torch

from haul.encoders.base import Encoder, TensorLike, check_batch, default_times
from haul.encoders.gmm import BatchedGMM
from haul.schema import FisherEncoderConfig

log = logging.getLogger(__name__)

__all__ = ["FisherEncoder", "frame_points", "normalise_fv", "packed_frame_points", "pyramid_cells", "register"]

_PARTS = ("means", "variances", "priors")

#: the keyword defaults are the app's (``encoder=fisher``, :class:`haul.schema.FisherEncoderConfig`)
_DEFAULTS = FisherEncoderConfig()


def _neighbours(lengths: torch.Tensor, T: int) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Next and previous frame of every frame inside its sequence, and their distance.

    Returns ``(nxt, prv, span)``, each LongTensor of shape (B, T): positions within the sequence
    (the frame itself at an end), ``span = max(nxt - prv, 1)``.
    """
    idx = torch.arange(T, device=lengths.device)[None]
    last = (lengths - 1).clamp_min(0)[:, None]
    nxt = torch.minimum(idx + 1, last).clamp_min(0)
    prv = torch.minimum((idx - 1).clamp_min(0), last)
    return nxt, prv, (nxt - prv).clamp_min(1)


def _frame_diff(X: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """``dX/dframe`` inside each sequence: central differences, one-sided at its ends, 0 for a
    sequence of one frame.  X : Tensor, shape (B, T, F, E); lengths : LongTensor, shape (B,)."""
    B, T = X.shape[:2]
    nxt, prv, span = _neighbours(lengths, T)
    gx = lambda i: torch.gather(X, 1, i[:, :, None, None].expand(B, T, *X.shape[2:]))  # noqa: E731
    return (gx(nxt) - gx(prv)) / span.to(X.dtype)[:, :, None, None]


def frame_points(X: torch.Tensor, lengths: torch.Tensor, times: torch.Tensor, velocity: float,
                 use_time: bool, acceleration: float = 0.0) -> torch.Tensor:
    """The per-frame points of every feature.

    Parameters
    ----------
    X : Tensor, shape (B, T, F, 3)
    lengths : LongTensor, shape (B,)
    times : Tensor, shape (B, T)
    velocity : float
        Scale of the appended velocity ``dξ/dframe`` (central differences inside each
        sequence, one-sided at its ends; 0 for a sequence of one frame); 0 leaves it out.
    use_time : bool
        Prepend the normalised time.
    acceleration : float
        Scale of the appended acceleration ``d²ξ/dframe²`` (the same differences applied to
        the velocity); 0 leaves it out.

    Returns
    -------
    Tensor, shape (B, T, F, D)
        ``[t], ξ, [velocity], [acceleration]`` on the last axis.
    """
    return _stack_points(X, times, lambda V: _frame_diff(V, lengths), velocity, use_time, acceleration)


def _stack_points(X: torch.Tensor, times: torch.Tensor, diff, velocity: float, use_time: bool,
                  acceleration: float) -> torch.Tensor:
    """``[t], X, [velocity diff(X)], [acceleration diff(diff(X))]`` on the last axis of ``X``
    (..., F, 3), with ``times`` of shape ``X.shape[:-2]`` and ``diff`` the frame difference."""
    parts = []
    if use_time:
        parts.append(times[..., None, None].expand(*X.shape[:-1], 1).to(X.dtype))
    parts.append(X)
    if velocity > 0 or acceleration > 0:
        v = diff(X)
        if velocity > 0:
            parts.append(v * velocity)
        if acceleration > 0:
            parts.append(diff(v) * acceleration)
    return torch.cat(parts, -1) if len(parts) > 1 else parts[0]


def packed_frame_points(X: torch.Tensor, lengths: torch.Tensor, times: torch.Tensor, velocity: float,
                        use_time: bool, acceleration: float = 0.0) -> torch.Tensor:
    """:func:`frame_points` of the valid frames only, packed sequence after sequence.

    The same values as ``frame_points(...)[valid]`` (the same differences, in the same order),
    without computing the padding: with sequences of very different lengths that is most of
    a padded batch.

    Parameters
    ----------
    X : Tensor, shape (B, T, F, 3)
    lengths : LongTensor, shape (B,)
    times : Tensor, shape (B, T)
    velocity, use_time, acceleration
        As in :func:`frame_points`.

    Returns
    -------
    Tensor, shape (N, F, D)
        ``N = lengths.sum()``.
    """
    B, T = X.shape[:2]
    valid = torch.arange(T, device=X.device)[None] < lengths[:, None]
    nxt, prv, span = _neighbours(lengths, T)
    start = (torch.cumsum(lengths, 0) - lengths)[:, None]  # where each sequence begins in the packing
    nxt, prv = (nxt + start)[valid], (prv + start)[valid]
    span = span[valid].to(X.dtype)[:, None, None]
    return _stack_points(X[valid], times[valid], lambda V: (V[nxt] - V[prv]) / span, velocity, use_time, acceleration)


def normalise_fv(V: torch.Tensor, power: float, intra: bool = False) -> torch.Tensor:
    """Power, (optionally intra-) and L2 normalisation of Fisher-vector blocks.

    Parameters
    ----------
    V : Tensor, shape (B, C, F, K, P)
        Unnormalised blocks: cells, features, components, values per component.
    power : float
        Exponent of the power normalisation (1: none).
    intra : bool
        L2-normalise every (cell, feature, component) block after the power normalisation.

    Returns
    -------
    Tensor, shape (B, C * F * K * P)
        Every cell L2-normalised, then the concatenation.
    """
    B, C = V.shape[:2]
    if power != 1.0:
        V = V.sign() * V.abs().pow(power)
    if intra:
        V = V / V.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    V = V.reshape(B, C, -1)
    V = V / V.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    V = V.reshape(B, -1)
    return V / V.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def pyramid_cells(times: torch.Tensor, pyramid: Sequence[int]) -> torch.Tensor:
    """Cell index of every frame at every pyramid level.

    Parameters
    ----------
    times : Tensor, shape (B, T)
        Normalised time in [0, 1].
    pyramid : sequence of int
        Cells per level.

    Returns
    -------
    LongTensor, shape (B, T, n_levels)
        Global cell number (cells of all levels numbered consecutively).
    """
    out, base = [], 0
    for lv in pyramid:
        out.append(torch.clamp((times * lv).long(), 0, lv - 1) + base)
        base += lv
    return torch.stack(out, -1)


class FisherEncoder(Encoder):
    """Fisher vectors of sequences against universal per-feature GMMs (module docstring).

    Every keyword default is the app's ``encoder=fisher`` default
    (:class:`haul.schema.FisherEncoderConfig`): K 16, velocity 5, acceleration 10, pyramid
    1/2/3, means and variances, power 1 (no power step), intra-normalisation.

    Parameters
    ----------
    K : int
        Components of each universal GMM.
    random_state : int
        Seed of the k-means++ initialisation of the universal GMMs.
    dtype : torch.dtype or str
    device : str or torch.device
    velocity : float
        Scale of the velocity appended to each ξ (0: no velocity).
    acceleration : float
        Scale of the acceleration appended to each ξ (0: none).
    time : bool
        Include the normalised time in the GMM points.
    pyramid : sequence of int
        Temporal pyramid: cells per level.
    representation : sequence of str
        Parts from ``"means"``, ``"variances"``, ``"priors"``.
    power : float
        Exponent of the power normalisation (1: none).
    intra : bool
        Intra-normalisation: L2-normalise every (cell, feature, component) block after the
        power normalisation (Arandjelovic & Zisserman 2013), before the cell and global L2.
    reg_covar, tol, max_iter, init, init_iter, init_points : options of the universal fit (:class:`BatchedGMM`)
    max_frames : int, optional
        Fit the universal GMMs on at most this many frames, drawn evenly (``None``: all).

    Attributes
    ----------
    weights_ : Tensor, shape (F, K)
    means_ : Tensor, shape (F, K, D)
    variances_ : Tensor, shape (F, K, D)
    fit_seconds_, fit_cpu_seconds_ : float
        Wall and CPU (this thread) time of the last universal fit.
    """

    name = "fisher"
    parts = _PARTS

    def __init__(
        self,
        K: int = _DEFAULTS.K,
        *,
        random_state: Optional[int] = 0,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
        velocity: float = _DEFAULTS.velocity,
        time: bool = _DEFAULTS.time,
        pyramid: Sequence[int] = tuple(_DEFAULTS.pyramid),
        representation: Sequence[str] = tuple(_DEFAULTS.representation),
        power: float = _DEFAULTS.power,
        intra: bool = _DEFAULTS.intra,
        reg_covar: float = _DEFAULTS.reg_covar,
        tol: float = _DEFAULTS.tol,
        max_iter: int = _DEFAULTS.max_iter,
        init: str = _DEFAULTS.init,
        init_iter: int = _DEFAULTS.init_iter,
        init_points: Optional[int] = _DEFAULTS.init_points,
        max_frames: Optional[int] = _DEFAULTS.max_frames,
        acceleration: float = _DEFAULTS.acceleration,
        **options: Any,
    ) -> None:
        super().__init__(K, random_state=random_state, dtype=dtype, device=device, **options)
        self.velocity = float(velocity)
        self.acceleration = float(acceleration)
        if self.velocity < 0 or self.acceleration < 0:
            raise ValueError(f"encoder 'fisher': velocity and acceleration must be >= 0, got {velocity}, {acceleration}")
        self.time = bool(time)
        self.pyramid = tuple(int(p) for p in pyramid)
        if not self.pyramid or min(self.pyramid) < 1:
            raise ValueError(f"encoder 'fisher': pyramid must list cell counts >= 1, got {list(pyramid)}")
        self.default_parts = tuple(representation)
        self._check_parts(self.default_parts)
        if float(power) <= 0:
            raise ValueError(f"encoder 'fisher': power must be > 0, got {power}")
        self.power = float(power)
        self.intra = bool(intra)
        self.reg_covar = float(reg_covar)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.init = init
        self.init_iter = int(init_iter)
        self.init_points = None if init_points is None else int(init_points)
        self.max_frames = None if max_frames is None else int(max_frames)
        BatchedGMM(self.K, **self._gmm_options())  # validate the options now
        self.weights_: Optional[torch.Tensor] = None
        self._diagnostics: Optional[Dict[str, Any]] = None
        self._all: Optional[torch.Tensor] = None
        self.fit_seconds_ = float("nan")
        #: samples encoded together by :meth:`transform`
        self.chunk = 16

    # ------------------------------------------------------------------ config
    def _gmm_options(self) -> Dict[str, Any]:
        return dict(covariance_type="diag", reg_covar=self.reg_covar, tol=self.tol, max_iter=self.max_iter,
                    init=self.init, init_iter=self.init_iter, init_points=self.init_points,
                    random_state=self.random_state, dtype=self.dtype,
                    device=self.device)

    def config(self) -> Dict[str, Any]:
        cfg = super().config()
        cfg.update(velocity=self.velocity, acceleration=self.acceleration, time=self.time, pyramid=list(self.pyramid),
                   representation=list(self.default_parts), power=self.power, intra=self.intra, reg_covar=self.reg_covar,
                   tol=self.tol, max_iter=self.max_iter, init=self.init, init_iter=self.init_iter,
                   init_points=self.init_points,
                   max_frames=self.max_frames)
        return cfg

    @property
    def D(self) -> int:
        """Dimension of the points of one feature."""
        return 3 + 3 * (self.velocity > 0) + 3 * (self.acceleration > 0) + int(self.time)

    @property
    def fitted(self) -> bool:
        return self.weights_ is not None

    # ------------------------------------------------------------------ fitting
    def _inputs(self, X, lengths, times) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Checked ``X`` (B, T, F, 3), ``lengths`` (B,) and times (B, T) on the device."""
        X, lengths = check_batch(X, lengths, dtype=self.dtype, device=self.device)
        B, T = X.shape[:2]
        t = default_times(lengths, T, dtype=self.dtype, device=self.device) if times is None else \
            torch.as_tensor(times).to(self.device, self.dtype)
        if t.shape != (B, T):
            raise ValueError(f"times must have shape {(B, T)}, got {tuple(t.shape)}")
        return X, lengths, t

    def _points(self, X, lengths, times) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        X, lengths, t = self._inputs(X, lengths, times)
        valid = torch.arange(X.shape[1], device=self.device)[None] < lengths[:, None]
        return frame_points(X, lengths, t, self.velocity, self.time, self.acceleration), valid, t

    def universal_points(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None) -> torch.Tensor:
        """The points of every valid frame, packed: what :meth:`fit_universal` fits on.

        Parameters
        ----------
        X : Tensor, shape (B, T, F, 3)
        lengths : Tensor of int, shape (B,)
        times : Tensor, shape (B, T), optional

        Returns
        -------
        Tensor, shape (N, F, D)
            ``N = lengths.sum()`` (before ``max_frames``).
        """
        X, lengths, t = self._inputs(X, lengths, times)
        return packed_frame_points(X, lengths, t, self.velocity, self.time, self.acceleration)

    def fit_universal(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None) -> "FisherEncoder":
        """Fit the ``F`` universal GMMs on every valid frame of the given (training) samples.

        Parameters
        ----------
        X : Tensor, shape (B, T, F, 3)
        lengths : Tensor of int, shape (B,)
        times : Tensor, shape (B, T), optional

        Returns
        -------
        self
        """
        import time as _time

        t0, c0 = _time.perf_counter(), _time.thread_time()
        pts = self.universal_points(X, lengths, times)  # (N, F, D)
        if pts.shape[0] == 0:
            raise ValueError("encoder 'fisher': no valid frame to fit the universal GMMs on")
        if self.max_frames is not None and pts.shape[0] > self.max_frames:
            pts = pts[torch.linspace(0, pts.shape[0] - 1, self.max_frames, device=pts.device).long()]
        g = BatchedGMM(self.K, **self._gmm_options()).fit(pts.transpose(0, 1).contiguous())
        self.weights_ = g.weights_.clamp_min(1e-8)
        self.weights_ = self.weights_ / self.weights_.sum(-1, keepdim=True)
        self.means_ = g.means_
        self.variances_ = torch.diagonal(g.covariances_, dim1=-2, dim2=-1).clamp_min(1e-12)
        self.n_features_ = int(pts.shape[1])
        self.fit_seconds_ = _time.perf_counter() - t0
        self.fit_cpu_seconds_ = _time.thread_time() - c0
        d = g.diagnostics()
        self._diagnostics = {**d, "frames": int(pts.shape[0]), "fit_seconds": round(self.fit_seconds_, 4),
                             "mean_log_likelihood": round(float(g.lower_bound_.mean()), 6)}
        if d["failed_models"]:
            log.warning("fisher encoder: %d of %d universal GMMs needed a covariance fallback (jittered or replaced "
                        "covariances); see encoder_diagnostics", d["failed_models"], d["models"])
        if d["not_converged"]:
            log.info("fisher encoder: %d of %d universal GMMs did not converge in max_iter=%d", d["not_converged"],
                     d["models"], self.max_iter)
        return self

    @property
    def diagnostics_(self) -> Optional[Dict[str, Any]]:
        """Convergence and covariance fallbacks of the ``F`` universal GMMs (JSON-ready), or None.

        :meth:`haul.mixture.BatchedGMM.diagnostics` of the last :meth:`fit_universal`, plus
        ``frames`` (the points each GMM was fitted on), ``fit_seconds`` and
        ``mean_log_likelihood`` (per frame, averaged over the features); kept in the state
        dict, None for an encoder that was never fitted or was loaded from a state without
        them.  The main job writes it to ``metrics.json`` as ``encoder_diagnostics``.
        """
        return None if self._diagnostics is None else dict(self._diagnostics)

    def _check_fitted(self) -> None:
        if not self.fitted:
            raise RuntimeError("FisherEncoder: the universal GMMs are not fitted; call fit_universal() first")

    def _posteriors(self, P: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(γ, z, log p)`` for points ``P`` of shape (..., F, D): γ (..., F, K), z (..., F, K, D)."""
        sd = self.variances_.sqrt()
        z = (P[..., None, :] - self.means_) / sd
        lp = torch.log(self.weights_) - 0.5 * (z * z).sum(-1) - torch.log(sd).sum(-1) - 0.5 * self.D * math.log(2 * math.pi)
        return torch.softmax(lp, -1), z, torch.logsumexp(lp, -1)

    def transform(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None,
                  parts: Optional[Sequence[str]] = None) -> torch.Tensor:
        """Fisher vectors of the given samples (one E-step, no EM).

        Parameters
        ----------
        X : Tensor, shape (B, T, F, 3)
        lengths : Tensor of int, shape (B,)
        times : Tensor, shape (B, T), optional
        parts : sequence of str, optional
            Default: the constructor's ``representation``.

        Returns
        -------
        Tensor, shape (B, R) with ``R = representation_size(parts)``
        """
        self._check_fitted()
        parts = self.default_parts if parts is None else tuple(parts)
        self._check_parts(parts)
        X, lengths = check_batch(X, lengths)
        if X.shape[0] > self.chunk:  # bounded memory: (chunk, T, F, K, D) working values
            B = X.shape[0]
            ts = [None if times is None else torch.as_tensor(times)[i:i + self.chunk] for i in range(0, B, self.chunk)]
            return torch.cat([self.transform(X[i:i + self.chunk, :max(int(lengths[i:i + self.chunk].max()), 1)],
                                             lengths[i:i + self.chunk],
                                             None if tc is None else tc[:, :max(int(lengths[i:i + self.chunk].max()), 1)],
                                             parts) for i, tc in zip(range(0, B, self.chunk), ts)])
        return normalise_fv(self._stats(X, lengths, times, parts), self.power, self.intra)

    def _stats(self, X, lengths, times, parts) -> torch.Tensor:
        """Unnormalised Fisher-vector blocks, shape (B, C, F, K, P) (``P`` values per component)."""
        P, valid, t = self._points(X, lengths, times)
        B, T, F, D = P.shape
        if F != self.n_features_:
            raise ValueError(f"X has {F} features, the universal GMMs were fitted on {self.n_features_}")
        K, C = self.K, sum(self.pyramid)
        P = torch.where(valid[:, :, None, None], P, torch.zeros((), dtype=P.dtype, device=P.device))
        gam, z, _ = self._posteriors(P)  # (B,T,F,K), (B,T,F,K,D)
        gam = gam * valid[:, :, None, None]
        # one-hot cell membership (B, C, T), frames counted once per level
        cells = pyramid_cells(t, self.pyramid)  # (B, T, levels)
        A = torch.zeros(B, T, C, dtype=P.dtype, device=P.device)
        A.scatter_(2, cells, 1.0)
        A = (A * valid[:, :, None]).transpose(1, 2)  # (B, C, T)
        n = A.sum(-1).clamp_min(1.0)[:, :, None, None]  # (B, C, 1, 1)
        w = self.weights_  # (F, K)
        blocks = []
        for p in parts:
            if p == "priors":
                S0 = torch.bmm(A, gam.reshape(B, T, F * K)).reshape(B, C, F, K)
                blocks.append(((S0 / n - w) / w.sqrt())[..., None])
            else:
                v = gam[..., None] * (z if p == "means" else z * z - 1.0)
                S = torch.bmm(A, v.reshape(B, T, F * K * D)).reshape(B, C, F, K, D)
                scale = (w if p == "means" else 2.0 * w).sqrt()[..., None]
                blocks.append(S / n[..., None] / scale)
        return torch.cat(blocks, -1)

    # ------------------------------------------------------------------ the Encoder interface
    def fit_many(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None) -> "FisherEncoder":
        """Encode the given samples against the universal GMMs (fitted on them first if not yet
        fitted: call :meth:`fit_universal` on training samples to keep test data out of it).
        ``X``, ``lengths``, ``times`` as in :meth:`fit_universal`; returns ``self``."""
        if not self.fitted:
            self.fit_universal(X, lengths, times)
        self._all = self.transform(X, lengths, times)
        self.n_samples_ = int(self._all.shape[0])
        return self

    def part_size(self, part: str) -> int:
        """Values per feature of one part, all pyramid cells together."""
        per = {"means": self.K * self.D, "variances": self.K * self.D, "priors": self.K}[part]
        return per * sum(self.pyramid)

    def representation(self, parts: Optional[Sequence[str]] = None) -> torch.Tensor:
        """Fisher vectors of the samples of the last :meth:`fit_many`.

        Parameters
        ----------
        parts : sequence of str, optional
            Must be the constructor's ``representation`` (the vectors are normalised jointly).

        Returns
        -------
        Tensor, shape (B, R)
        """
        if self._all is None:
            raise RuntimeError("FisherEncoder: call fit_many() first")
        if parts is not None and tuple(parts) != self.default_parts:
            raise ValueError(f"encoder 'fisher' was built with representation {list(self.default_parts)}; "
                             f"got {list(parts)} (rebuild it, the vectors are normalised jointly)")
        return self._all

    def log_likelihood(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None, *,
                       models: Optional[TensorLike] = None) -> torch.Tensor:
        """Mean log-likelihood per valid frame of every (sample, feature) under the universal GMMs.

        ``models`` is accepted for the interface; every sample is scored by the same GMMs.

        Returns
        -------
        Tensor, shape (B', F), float64
        """
        self._check_fitted()
        P, valid, _ = self._points(X, lengths, times)
        _, _, ll = self._posteriors(P)  # (B, T, F)
        v = valid[:, :, None].to(ll.dtype)
        return ((ll * v).sum(1) / v.sum(1).clamp_min(1.0)).double()

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> Dict[str, Any]:
        state = super().state_dict()
        if self.fitted:
            state["n_features"] = int(self.n_features_)
            state["n_samples"] = int(getattr(self, "n_samples_", 0))
            state["tensors"] = {"weights": self.weights_.detach().cpu().clone(),
                                "means": self.means_.detach().cpu().clone(),
                                "variances": self.variances_.detach().cpu().clone()}
            if self._diagnostics is not None:
                state["diagnostics"] = dict(self._diagnostics)
        return state

    @classmethod
    def from_state_dict(cls, state: Dict[str, Any], **overrides: Any) -> "FisherEncoder":
        """As :meth:`haul.encoders.base.Encoder.from_state_dict`; a state written before
        ``acceleration`` existed was fitted without it and loads with ``acceleration=0``."""
        state = dict(state, config={"acceleration": 0.0, **state.get("config", {})})
        return super().from_state_dict(state, **overrides)

    def load_state_dict(self, state: Dict[str, Any]) -> "FisherEncoder":
        self._check_state(state)
        t = state.get("tensors")
        if t is None:
            self.weights_ = None
            return self
        F, K, D = t["means"].shape
        if K != self.K or D != self.D:
            raise ValueError(f"state has K={K}, D={D}; this encoder K={self.K}, D={self.D}")
        self.weights_ = t["weights"].to(self.device, self.dtype)
        self.means_ = t["means"].to(self.device, self.dtype)
        self.variances_ = t["variances"].to(self.device, self.dtype)
        self.n_features_ = int(F)
        self.n_samples_ = int(state.get("n_samples", 0))
        d = state.get("diagnostics")
        self._diagnostics = dict(d) if isinstance(d, dict) else None
        return self


def register(reg) -> None:
    """Add the ``fisher`` encoder to ``reg``."""
    reg.encoders.add("fisher", FisherEncoder)
