"""One raw sequence to a label in a few milliseconds: the fast path of ``encoder=fisher``.

:class:`FastRecognizer` holds, as plain NumPy arrays, everything a fitted
:class:`haul.recognition.Recognizer` with a universal encoder (``encoder=fisher``) and a linear
classifier (``classifier=linear_svm``) needs to label one sequence:

* features: when the feature set is linear in the joints (:mod:`haul.features.linear_map`, e.g.
  ``features=combined_arms``; unit bone directions, as in ``features=combined``, are such rows
  scaled to length 1 after the product), the skeleton mapping, the normalisation (one rotation and one
  scale per sequence, :func:`haul.skeleton.shared.normalise`) and the extractor are folded
  into two matrix products of the raw positions; otherwise the app's own functions run;
* the Fisher vector of :meth:`haul.encoders.fisher.FisherEncoder.transform`, for one sequence
  in NumPy, from the moments of the posteriors (no batching, no padding): one small product
  per run of frames that share their pyramid cells, the parts taken on the runs with the
  per-model constants broadcast over them, then mixed into the cells, cell-major, by one product;
* the classifier: one matrix-vector product with the weights permuted once to that layout;
  for ``classifier=fv_nbnn`` fused with the NBNN class distances of the same frame points
  (:class:`haul.classifiers.nbnn.FrameBank`: one projection and one product with the bank).
"""
from __future__ import annotations

from contextlib import contextmanager
from functools import lru_cache
from math import sqrt
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

from haul.errors import ConfigError
from haul.features.linear_map import linear_map_of, pair_rows
from haul.skeleton.models import SHARED
from haul.skeleton.shared import _gather_matrix, nearest_rotation, normalise, to_shared

__all__ = ["FastRecognizer", "fisher_vector", "flush_denormals", "record_predictor"]


def _rotation(left_up: List, body_frame: str) -> np.ndarray:
    """:func:`haul.skeleton.shared.body_rotation` for a few reference frames given as their
    left and up vectors, nested lists ``[[left, up], ...]`` (the rows ``_LEFT_UP``), in plain
    floats (a handful of 3-vectors is cheaper in Python than in NumPy calls): the mean of
    :func:`haul.skeleton.shared.body_axes`, its nearest rotation and, for ``heading``, the turn
    about the vertical of :func:`haul.skeleton.shared.nearest_rotation`, the same to rounding.

    The nearest rotation is the orthogonal polar factor of the mean, found by Newton's
    iteration ``X <- (X + X^-T) / 2`` (quadratic from a mean of nearby frames, a few steps);
    a mean that is nearly singular or does not settle goes to the SVD of ``nearest_rotation``.
    """
    n = len(left_up)
    m0 = m1 = m2 = m3 = m4 = m5 = m6 = m7 = m8 = 0.0  # sums of the per-frame [fwd, left, up] columns, row-major
    for (lx, ly, lz), (ux, uy, uz) in left_up:
        nu = max(sqrt(ux * ux + uy * uy + uz * uz), 1e-9)
        ux, uy, uz = ux / nu, uy / nu, uz / nu
        d = lx * ux + ly * uy + lz * uz
        lx, ly, lz = lx - d * ux, ly - d * uy, lz - d * uz
        nl = max(sqrt(lx * lx + ly * ly + lz * lz), 1e-9)
        lx, ly, lz = lx / nl, ly / nl, lz / nl
        m0 += ly * uz - lz * uy
        m3 += lz * ux - lx * uz
        m6 += lx * uy - ly * ux
        m1, m4, m7, m2, m5, m8 = m1 + lx, m4 + ly, m7 + lz, m2 + ux, m5 + uy, m8 + uz
    m = [v / n for v in (m0, m1, m2, m3, m4, m5, m6, m7, m8)]
    R = _polar(m)
    if R is None:
        return nearest_rotation(np.array(m).reshape(3, 3), body_frame)
    if body_frame != "heading":
        return np.array(R).reshape(3, 3)
    fx, fy = R[0], R[3]  # the forward column, projected on the ground (_yaw_only)
    nf = sqrt(fx * fx + fy * fy)
    if nf < 1e-6:  # lying or leaning: the left column turned back by a quarter
        fx, fy = R[4], -R[1]
        nf = max(sqrt(fx * fx + fy * fy), 1e-9)
    c, s = fx / nf, fy / nf
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _polar(m: List[float]) -> Optional[List[float]]:
    """The orthogonal polar factor ``U Vᵀ`` of a 3 × 3 matrix given row-major as nine floats,
    by Newton's iteration on ``X^-T = cof(X) / det(X)``; None when ``det`` is below 1e-6 of
    the scale or 12 steps do not bring the change under 1e-13."""
    a, b, c, d, e, f, g, h, i = m
    for _ in range(12):
        c0, c1, c2 = e * i - f * h, f * g - d * i, d * h - e * g  # cofactors of the first row
        det = a * c0 + b * c1 + c * c2
        scale = a * a + b * b + c * c + d * d + e * e + f * f + g * g + h * h + i * i
        if not abs(det) > 1e-6 * scale * sqrt(scale):
            return None
        k = 0.5 / det
        y = (0.5 * a + k * c0, 0.5 * b + k * c1, 0.5 * c + k * c2, 0.5 * d + k * (c * h - b * i),
             0.5 * e + k * (a * i - c * g), 0.5 * f + k * (b * g - a * h), 0.5 * g + k * (b * f - c * e),
             0.5 * h + k * (c * d - a * f), 0.5 * i + k * (a * e - b * d))
        step = (a - y[0]) ** 2 + (b - y[1]) ** 2 + (c - y[2]) ** 2 + (d - y[3]) ** 2 + (e - y[4]) ** 2 + \
            (f - y[5]) ** 2 + (g - y[6]) ** 2 + (h - y[7]) ** 2 + (i - y[8]) ** 2
        if step < 1e-26:
            return list(y)
        a, b, c, d, e, f, g, h, i = y
    return None


def _prepare(gmm: Dict[str, np.ndarray], parts: Sequence[str]) -> Dict:
    """Per-model constants of the Fisher vector, computed once per GMM set and parts.

    With ``ι = 1/σ²`` the log-density of component ``k`` is ``c_k + Σ_d (μ ι) x_d + (-ι/2) x_d²``,
    one matrix product ``Wt @ [1, ..., 1, x, x²]`` (the row of ones repeated ``D`` times, so
    that the zeroth moment comes out in the shape of the others); ``c`` is shifted per feature
    so that no log-density exceeds 0 (``exp`` cannot overflow; the posteriors do not change).
    The Fisher-vector parts are linear in the zeroth, first and second moments ``S0 = Σ γ``,
    ``S1 = Σ γ x``, ``S2 = Σ γ x²`` of every run or cell; their coefficients are stored as
    ``(F, ·, K)`` arrays, the layout of the moments (:func:`_blocks`): means
    ``S1 A1 - S0 B1``, variances ``S2 A2 - S1 B2 + S0 C2`` (``MV1`` stacks ``A1, A2`` and
    ``MV0`` stacks ``-B1, -B2``, so that both parts are taken in one pass), priors ``(S0 - w) ps``.
    """
    w, mu, isd = (np.asarray(gmm[k], np.float64) for k in ("weights", "means", "inv_sd"))
    F, K, D = mu.shape
    iv = isd ** 2
    c = np.asarray(gmm["log_norm"], np.float64) - 0.5 * (mu * mu * iv).sum(-1)  # (F, K)
    c -= c.max(1, keepdims=True)
    sm, sv = (1.0 / np.sqrt(w))[..., None], (1.0 / np.sqrt(2.0 * w))[..., None]
    f = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
    e = lambda a: f(np.broadcast_to(a, (F, K, a.shape[-1])).transpose(0, 2, 1))  # noqa: E731  (F, K, n) -> (F, n, K)
    lead = np.zeros((F, K, D))
    lead[..., 0] = c
    return {"Wt": f(np.concatenate([lead, mu * iv, -0.5 * iv], -1)),  # (F, K, 3D): rows [1]*D, x, x² of Z
            "MV1": e(np.concatenate([isd * sm, iv * sv], -1)),  # (F, 2D, K): A1, A2 (times S1, S2)
            "MV0": e(np.concatenate([-mu * isd * sm, -2.0 * mu * iv * sv], -1)),  # -B1, -B2 (times S0, S1)
            "C2": e((mu * mu * iv - 1.0) * sv),
            "pw": f(w[:, None]), "ps": f(1.0 / np.sqrt(w)[:, None]),  # (F, 1, K)
            "widths": [D if p in _MOMENT_PARTS else 1 for p in parts]}


def _body_rows() -> Tuple[np.ndarray, np.ndarray]:
    """Rows on the shared joints: the nine segments of :func:`haul.skeleton.shared.body_height`
    (six leg segments, weight 1/2 as both legs are averaged, then three trunk segments), and
    the left and up vectors of :func:`haul.skeleton.shared.body_axes`."""
    j = SHARED.index
    height = (("ankle_l", "knee_l"), ("knee_l", "hip_l"), ("hip_l", "root"), ("ankle_r", "knee_r"),
              ("knee_r", "hip_r"), ("hip_r", "root"), ("root", "spine"), ("spine", "neck"), ("neck", "head"))
    segments = pair_rows([[j(a), j(b)] for a, b in height], (1.0, -1.0), SHARED.n_joints)
    left = pair_rows([[j("hip_l"), j("hip_r"), j("shoulder_l"), j("shoulder_r")]], (1.0, -1.0, 1.0, -1.0),
                     SHARED.n_joints)
    up = pair_rows([[j("neck"), j("root")]], (1.0, -1.0), SHARED.n_joints)
    return segments, np.concatenate([left, up])


_HEIGHT_SEGMENTS, _LEFT_UP = _body_rows()
_HEIGHT_WEIGHTS = np.array([0.5] * 6 + [1.0] * 3)


_RUNS: Dict[Tuple, Tuple] = {}

#: the parts that are linear in the moments, in the order of their stacked constants (:func:`_prepare`)
_MOMENT_PARTS = ("means", "variances")


def _runs(times: np.ndarray, pyramid: Sequence[int]) -> Tuple[List[Tuple[int, int]], np.ndarray]:
    """Runs of consecutive frames that share their cell at every pyramid level, and the
    ``(C, n_runs)`` matrix that turns run sums into cell means (cells in pyramid order)."""
    key = (tuple(pyramid), times.tobytes())
    hit = _RUNS.get(key)
    if hit is not None:
        return hit
    cells = np.stack([np.minimum((times * lv).astype(np.int64), lv - 1) for lv in pyramid], 1)  # (T, levels)
    change = (np.flatnonzero((np.diff(cells, axis=0) != 0).any(1)) + 1).tolist()
    runs = list(zip([0] + change, change + [len(times)]))
    offsets = np.cumsum([0] + list(pyramid[:-1]))
    mix = np.zeros((len(runs), sum(pyramid)), np.float32)
    for r, (a, _) in enumerate(runs):
        mix[r, cells[a] + offsets] = 1.0
    mix /= np.maximum(np.array([b - a for a, b in runs], np.float32) @ mix, 1.0)[None]
    mix = np.ascontiguousarray(mix.T)
    mix.setflags(write=False)
    if len(_RUNS) > 4096:
        _RUNS.clear()
    _RUNS[key] = out = (runs, mix)
    return out


def _points(P: np.ndarray, times: np.ndarray, velocity: float, acceleration: float, use_time: bool) -> np.ndarray:
    """The per-frame points ``[t], ξ, [velocity], [acceleration]`` of every feature
    (:func:`haul.encoders.fisher.frame_points`), by :func:`_time_points`.

    P : ndarray, shape (F, 3, T); returns ndarray, shape (F, D, T), float32
    """
    F, E, T = P.shape
    Y = _time_points(np.asarray(P, np.float64).reshape(F * E, T).T, velocity, acceleration)  # (B, T, F E)
    pts = Y.reshape(-1, T, F, E).transpose(2, 0, 3, 1).reshape(F, -1, T)
    if use_time:
        pts = np.concatenate([np.broadcast_to(np.asarray(times, pts.dtype), (F, 1, T)), pts], 1)
    return np.ascontiguousarray(pts, np.float32)


def _blocks(P: np.ndarray, times: np.ndarray, gmm: Dict[str, np.ndarray], pyramid: Sequence[int],
            parts: Sequence[str]) -> np.ndarray:
    """Unnormalised Fisher-vector blocks from moments (``gmm`` as :func:`fisher_vector` takes it).

    P : ndarray, shape (F, D, T) (:func:`_points`); returns ndarray, shape (C, F, P, K): the
    parts' values per cell, feature, value and component.
    """
    F, D, T = P.shape
    Z = np.empty((F, 3 * D, T), np.float32)  # rows: 1 (D times), x, x²
    Z[:, :D] = 1.0
    Z[:, D:2 * D] = P
    np.multiply(P, P, out=Z[:, 2 * D:])
    runs, mix = _runs(times, pyramid)
    C, R = mix.shape
    g = _constants(gmm, parts)
    L = g["Wt"] @ Z  # (F, K, T) log-densities, at most about 0
    K = L.shape[1]
    ones = _ones(K)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):  # checked just below
        gam = np.exp(L)
        s = ones @ gam  # (F, 1, T): Σ_k, as a product (faster than a reduction over the middle axis)
    if not (s.min() > 1e-30 and s.max() < 1e30):  # underflow far from every component, or rounding:
        L -= L.max(1, keepdims=True)  # shift every frame by its own maximum
        np.exp(L, out=gam)
        s = ones @ gam
    np.divide(1.0, s, out=s)
    gam *= s  # posteriors γ
    # the moments of every run of frames (1, x, x² times γ), one product per run; both operands
    # are passed as transposes of contiguous arrays, which OpenBLAS multiplies fastest here
    ZT = np.ascontiguousarray(Z.transpose(0, 2, 1))  # (F, T, 3D)
    gt = gam.transpose(0, 2, 1)  # (F, T, K)
    S = np.empty((R, F, 3 * D, K), np.float32)
    for r, (a, b) in enumerate(runs):
        np.matmul(ZT[:, a:b].transpose(0, 2, 1), gt[:, a:b], out=S[r])
    # the means and variances parts are linear in the moments, so they are taken on the R runs
    # and mixed into the C >= R cells after; the priors part is affine, taken on the cells.
    # Every operand is a (F, D, K) block per run, the constants broadcast over the runs
    S0 = S[:, :, :D]
    V = np.empty((R, F, sum(g["widths"]), K), np.float32)
    o, prior, i = 0, None, 0
    while i < len(parts):
        if parts[i] == "priors":  # below
            V[:, :, o] = 0.0
            prior, o, i = o, o + 1, i + 1
            continue
        # part j (0: means, 1: variances) is S_(j+1) MV1_j + S_j MV0_j (+ S0 C2 for the
        # variances); means followed by variances are one pass over (F, 2D, K)
        j0 = _MOMENT_PARTS.index(parts[i])
        j1 = 2 if j0 == 0 and tuple(parts[i + 1:i + 2]) == ("variances",) else j0 + 1
        b = V[:, :, o:o + (j1 - j0) * D]
        np.multiply(S[:, :, (j0 + 1) * D:(j1 + 1) * D], g["MV1"][:, j0 * D:j1 * D], out=b)
        b += S[:, :, j0 * D:j1 * D] * g["MV0"][:, j0 * D:j1 * D]
        if j1 == 2:
            V[:, :, o + (1 - j0) * D:o + (2 - j0) * D] += S0 * g["C2"]
        o, i = o + (j1 - j0) * D, i + (j1 - j0)
    V = (mix @ V.reshape(R, -1)).reshape(C, F, -1, K)
    if prior is not None:  # (S0 - w) / sqrt(w) of the cell means of γ
        b = V[:, :, prior:prior + 1]
        b[...] = (mix @ S0[:, :, :1].reshape(R, -1)).reshape(C, F, 1, K)
        b -= g["pw"]
        b *= g["ps"]
    return V


def _normalised(V: np.ndarray, power: float, intra: bool) -> np.ndarray:
    """:func:`haul.encoders.fisher.normalise_fv` of :func:`_blocks`' ``(C, F, P, K)`` blocks, in that layout.

    The block, cell and global norms are computed from the block sums of squares (the square
    of ``sign(v)|v|^p`` is ``|v|^(2p)``: ``|v|`` for ``p = 0.5``), and applied as one scale
    (to ``V`` itself for ``p = 1``).
    """
    if power == 0.5:
        A = np.abs(V)
        bn = np.add.reduce(A, 2)  # (C, F, K) squared norms of the power-normalised blocks
        np.sqrt(A, out=A)
        U = np.copysign(A, V, out=A)
    elif power == 1.0:  # no power step: scaled in place
        U = V
        bn = np.einsum("cfpk,cfpk->cfk", V, V)  # faster here than reducing V * V over axis 2
    else:  # |v|^p as exp(p log|v|): cheaper than np.power (log 0 = -inf gives 0)
        A = np.abs(V)
        with np.errstate(divide="ignore"):
            np.log(A, out=A)
        A *= np.float32(2.0 * power)
        np.exp(A, out=A)  # |v|^(2p), the squares of the power-normalised values
        bn = np.add.reduce(A, 2)
        np.sqrt(A, out=A)
        U = np.copysign(A, V, out=A)
    C = bn.shape[0]
    if intra:  # every block to norm 1: 1 / max(|v|, 1e-12); after it, its squared norm is min(|v|² 1e24, 1)
        beta = np.sqrt(bn)
        np.maximum(beta, np.float32(1e-12), out=beta)
        np.divide(np.float32(1.0), beta, out=beta)
        bn *= np.float32(1e24)
        np.minimum(bn, np.float32(1.0), out=bn)  # a zero block stays 0
    cell = (bn.reshape(C, -1) @ _ones(bn.size // C)[0]).tolist()  # (C,) squared cell norms, by a product
    alpha = [1.0 / max(sqrt(v), 1e-12) for v in cell]
    whole = 1.0 / max(sqrt(sum(v * a * a for v, a in zip(cell, alpha))), 1e-12)
    scale = np.array([a * whole for a in alpha], np.float32)  # (C,): each cell to 1, then the whole
    if intra:
        beta *= scale[:, None, None]
        U *= beta[:, :, None]
    else:
        U *= scale[:, None, None, None]
    return U


def _constants(gmm: Dict[str, np.ndarray], parts: Sequence[str]) -> Dict:
    """:func:`_prepare` of ``gmm`` for ``parts``, cached in it under ``"_prep"``."""
    key = tuple(parts)
    cache = gmm.setdefault("_prep", {})
    g = cache.get(key)
    if g is None:
        g = cache[key] = _prepare(gmm, parts)
    return g


_TINY64, _HALF = 2.2250738585072014e-308, 0.5  # the smallest normal double, and a factor that takes it below


@contextmanager
def flush_denormals():
    """Flush subnormal floats to zero in this thread (:func:`torch.set_flush_denormal`, the CPU's
    FTZ/DAZ mode) for the duration, then restore the mode found.

    Posteriors far from a component are subnormal in float32, and every product with them
    takes a slow path on x86 CPUs (about 8 % of the fast path's time).  Subnormal values are
    below 1.2e-38, far under float32 rounding of the Fisher vector, so flushing them changes
    nothing else.  The mode found is read with one double product (a subnormal result is 0
    under FTZ), so a caller that runs with flushing on keeps it.
    """
    was = _TINY64 * _HALF == 0.0
    if not was:
        torch.set_flush_denormal(True)
    try:
        yield
    finally:
        if not was:
            torch.set_flush_denormal(False)


def _encode_points(pts: np.ndarray, times: np.ndarray, gmm: Dict[str, np.ndarray], pyramid: Sequence[int],
                   parts: Sequence[str], power: float, intra: bool) -> np.ndarray:
    """The normalised Fisher vector of the points ``pts`` (F, D, T) of :func:`_points`, shape
    (C, F, P, K), with subnormals flushed (:func:`flush_denormals`)."""
    with flush_denormals():
        return _normalised(_blocks(pts, times, gmm, pyramid, parts), power, intra)


def _encode(P: np.ndarray, times: np.ndarray, gmm: Dict[str, np.ndarray], *, velocity: float, use_time: bool,
            pyramid: Sequence[int], parts: Sequence[str], power: float, intra: bool, acceleration: float) -> np.ndarray:
    """The normalised Fisher vector of feature values ``P`` (F, 3, T), shape (C, F, P, K)."""
    return _encode_points(_points(P, times, velocity, acceleration, use_time), times, gmm, pyramid, parts, power, intra)


def fisher_vector(xi: np.ndarray, times: np.ndarray, gmm: Dict[str, np.ndarray], *, velocity: float, use_time: bool,
                  pyramid: Sequence[int], parts: Sequence[str], power: float, intra: bool = False,
                  acceleration: float = 0.0) -> np.ndarray:
    """The Fisher vector of one sequence (layout of :class:`haul.encoders.fisher.FisherEncoder`).

    The same vector as the encoder's, computed from moments: one matrix product gives the
    log-densities, one more per run of frames with the same pyramid cells gives its ``Σγ``,
    ``Σγx``, ``Σγx²``, the parts are a few element-wise products of those (no ``(T, F, K, D)``
    array), mixed into the cells by one last product.  Subnormals are flushed meanwhile
    (:func:`flush_denormals`).

    Parameters
    ----------
    xi : ndarray, shape (T, F, 3)
    times : ndarray, shape (T,)
        Normalised time in [0, 1].
    gmm : dict
        ``weights`` (F, K), ``means`` (F, K, D), ``inv_sd`` (F, K, D), ``log_norm`` (F, K):
        ``log π_k - Σ log σ_kd``.  Derived constants are cached in it under ``"_prep"``.
    velocity, use_time, pyramid, parts, power, intra, acceleration
        The encoder's options (:class:`haul.encoders.fisher.FisherEncoder`).

    Returns
    -------
    ndarray, shape (R,), float32
        Cells, then features, components and the parts' values.
    """
    P = np.ascontiguousarray(np.asarray(xi, np.float32).transpose(1, 2, 0))
    U = _encode(P, np.asarray(times, np.float32), gmm, velocity=velocity, use_time=use_time, pyramid=pyramid,
                parts=parts, power=power, intra=intra, acceleration=acceleration)
    return U.transpose(0, 1, 3, 2).reshape(-1)


class FastRecognizer:
    """Label one raw sequence with a fitted universal-encoder recognizer (module docstring).

    Build it with :meth:`from_recognizer` (a fitted :class:`haul.recognition.Recognizer`) or
    :meth:`from_plain` (what :meth:`to_plain` returned: plain lists, numbers and strings).
    """

    def __init__(self, cfg: Dict, gmm: Dict[str, np.ndarray], coef: np.ndarray, intercept: np.ndarray,
                 classes: Sequence[str], registries, frames=None, beta: float = 0.0,
                 fps: Optional[float] = None) -> None:
        enc = cfg["encoder"]
        #: frame rate of the training records (Hz; None when unknown): :class:`haul.stream.OnlineRecognizer`
        #: resamples a stream at another rate to it
        self.fps = float(fps) if fps else None
        #: the frame bank of ``classifier=fv_nbnn`` (:class:`haul.classifiers.nbnn.FrameBank`), fused with weight beta
        self.frames, self.beta = frames, float(beta)
        self.cfg = cfg
        self.velocity, self.use_time = float(enc.get("velocity", 0.0)), bool(enc.get("time", False))
        self.pyramid = [int(p) for p in enc.get("pyramid", [1])]
        self.parts = list(enc.get("representation", ["means", "variances"]))
        self.power = float(enc.get("power", 0.5))
        self.intra = bool(enc.get("intra", False))
        self.acceleration = float(enc.get("acceleration", 0.0))
        w = np.asarray(gmm["weights"], np.float32)
        var = np.asarray(gmm["variances"], np.float32)
        self.gmm = {"weights": w, "means": np.asarray(gmm["means"], np.float32), "inv_sd": 1.0 / np.sqrt(var),
                    "log_norm": np.log(w) - 0.5 * np.log(var).sum(-1)}
        coef = np.asarray(coef, np.float32)
        self.intercept = np.asarray(intercept, np.float32)
        self.classes = [str(c) for c in classes]
        self.registries = registries
        self.extractor = registries.features.create(cfg["features"], "features", device="cpu")
        self.linear = linear_map_of(self.extractor)
        if self.linear is not None:
            self._diff_rows, self._fix_rows = _slices(self.linear.diff), _slices(self.linear.fix)
            self._unit_rows = _slices(self.linear.unit_rows)
        self._models: Dict[str, object] = {}
        self._folds: Dict[str, Optional[Tuple[np.ndarray, np.ndarray]]] = {}
        F, K = w.shape
        self._blocks_shape = (coef.shape[0], sum(self.pyramid), F, K, -1)  # classes, cells, features, components, values
        # the classifier's weights in the fast path's (C, F, P, K) block layout ((C, F, K, P) in the model)
        self._coef = np.ascontiguousarray(coef.reshape(self._blocks_shape).transpose(0, 1, 2, 4, 3).reshape(len(coef), -1))

    @property
    def coef(self) -> np.ndarray:
        """The classifier's weights in the model's cell-major layout, shape (n_classes, R)."""
        n, C, F, K, _ = self._blocks_shape
        return self._coef.reshape(n, C, F, -1, K).transpose(0, 1, 2, 4, 3).reshape(n, -1)

    @classmethod
    def from_recognizer(cls, rec) -> "FastRecognizer":
        """From a fitted recognizer with a universal encoder and a linear classifier (``linear_svm``, ``fv_nbnn``)."""
        enc, clf = rec.encoder_, rec.classifier
        if not has_fast_path(rec):
            raise ConfigError("encoder", "the fast path needs encoder=fisher with classifier=linear_svm or fv_nbnn "
                                         f"(got encoder={rec.cfg.encoder.name}, classifier={rec.cfg.classifier.name})")
        from omegaconf import OmegaConf

        cfg = OmegaConf.to_container(rec.cfg, resolve=True)
        cfg["encoder"] = {"name": enc.name, **enc.config()}  # every option, defaults included
        gmm = {"weights": enc.weights_.cpu().numpy(), "means": enc.means_.cpu().numpy(),
               "variances": enc.variances_.cpu().numpy()}
        return cls(cfg, gmm, clf.coef_, clf.intercept_, clf.classes_, rec.registries,
                   frames=getattr(clf, "frames_", None), beta=getattr(clf, "beta", 0.0), fps=getattr(rec, "fps_", None))

    def to_plain(self) -> Dict:
        """Plain data for a model file: CPU tensors, lists, numbers and strings."""
        var = 1.0 / self.gmm["inv_sd"] ** 2
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a, np.float32))  # noqa: E731
        out = {"config": self.cfg, "classes": list(self.classes), "coef": t(self.coef), "intercept": t(self.intercept),
               "gmm": {"weights": t(self.gmm["weights"]), "means": t(self.gmm["means"]), "variances": t(var)},
               "fps": self.fps}
        if self.frames is not None:
            out["nbnn"] = {"beta": self.beta, "frames": self.frames.state_dict()}
        return out

    @classmethod
    def from_plain(cls, d: Dict, registries) -> "FastRecognizer":
        """From :meth:`to_plain`'s dictionary."""
        arr = lambda a: np.asarray(a.numpy() if isinstance(a, torch.Tensor) else a, np.float32)  # noqa: E731
        nb = d.get("nbnn")
        frames = None
        if nb is not None:
            from haul.classifiers.nbnn import FrameBank

            frames = FrameBank.from_state_dict(nb["frames"])
        return cls(d["config"], {k: arr(v) for k, v in d["gmm"].items()}, arr(d["coef"]), arr(d["intercept"]),
                   d["classes"], registries, frames=frames, beta=nb["beta"] if nb is not None else 0.0,
                   fps=d.get("fps"))  # None in model files written before the rate was kept

    @staticmethod
    def plain_or_none(rec) -> Optional[Dict]:
        """:meth:`to_plain` of a fitted recognizer, or None when it has no fast path."""
        return FastRecognizer.from_recognizer(rec).to_plain() if has_fast_path(rec) else None

    # ------------------------------------------------------------------ the path
    def positions(self, positions: np.ndarray, skeleton: str) -> np.ndarray:
        """Shared-skeleton, normalised positions of one raw sequence, shape (T, 16, 3)."""
        s = self.cfg["skeleton"]
        return normalise(to_shared(positions, self.skeleton_model(skeleton)), center=s["center"], scale=s["scale"],
                         body_frame=s["body_frame"], reference_frames=s["reference_frames"])

    def features(self, shared: np.ndarray) -> np.ndarray:
        """Features of one normalised sequence (the app's extractor), shape (T, F, 3)."""
        with torch.inference_mode():
            return self.extractor(torch.from_numpy(np.ascontiguousarray(shared, np.float32))).numpy()

    def feature_values(self, positions: np.ndarray, skeleton: str) -> np.ndarray:
        """``features(positions(...))`` of one raw sequence in the encoder's layout, shape (F, 3, T).

        When the feature set is linear in the joints (:mod:`haul.features.linear_map`: limb
        differences, relative positions and their velocities; bone directions as unit rows)
        and the body frame is one rotation per sequence, it is one product of the raw positions
        with the skeleton mapping and the feature matrix, rotated and scaled as
        :func:`normalise` would (the same values to float32 rounding).  Otherwise, or when a
        limb difference is near its singularity or a bone nearly zero long, it is the app's own
        normalisation and extractor.
        """
        fold = self._fold(skeleton)
        if fold is not None:
            P = self._linear_values(np.asarray(positions), skeleton, *fold)
            if P is not None:
                return P
        return self._app_values(positions, skeleton)

    def encode(self, xi: np.ndarray, times: Optional[np.ndarray] = None) -> np.ndarray:
        """Fisher vector of one feature sequence (T, F, 3), shape (R,) (the model's layout)."""
        P = np.ascontiguousarray(np.asarray(xi, np.float32).transpose(1, 2, 0))
        return self._blocks_of(P, times).transpose(0, 1, 3, 2).reshape(-1)

    def scores(self, xi: np.ndarray) -> np.ndarray:
        """Classifier scores of one feature sequence (T, F, 3), shape (n_classes,)."""
        return self._scores(np.ascontiguousarray(np.asarray(xi, np.float32).transpose(1, 2, 0)))

    def score_positions(self, positions: np.ndarray, skeleton: str) -> np.ndarray:
        """Classifier scores of one raw sequence ``positions`` (T, J, 3), shape (n_classes,)."""
        fold = self._fold(skeleton)
        if fold is not None and not self.use_time:  # folded features with their frame differences
            pts = self._linear_values(np.asarray(positions), skeleton, *fold, points=True)
            if pts is not None:
                return self._scores_of_points(pts, _uniform_times(pts.shape[-1]))
            return self._scores(self._app_values(positions, skeleton))  # near a singularity
        return self._scores(self.feature_values(positions, skeleton))

    def predict_features(self, xi: np.ndarray) -> str:
        return self.classes[int(np.argmax(self.scores(xi)))]

    def predict(self, positions: np.ndarray, skeleton: str) -> str:
        """Label of one raw sequence ``positions`` (T, J, 3) of skeleton model ``skeleton``."""
        return self.classes[int(np.argmax(self.score_positions(positions, skeleton)))]

    def predict_records(self, records) -> List[str]:
        """The label of each record, at the training rate (:attr:`fps`, as
        :meth:`haul.recognition.Recognizer.predict_records`)."""
        return [self.predict(r.positions, r.skeleton) for r in (r.at_fps(self.fps) for r in records)]

    def timed(self, records, repeat: int = 1) -> Tuple[List[str], List[float]]:
        """Labels and milliseconds per record (median over ``repeat`` runs of each)."""
        import time

        labels, ms = [], []
        for r in records:
            best = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                lab = self.predict(r.at_fps(self.fps).positions, r.skeleton)  # as predict_records
                best.append(1000.0 * (time.perf_counter() - t0))
            labels.append(lab)
            ms.append(float(np.median(best)))
        return labels, ms

    # ------------------------------------------------------------------ internals
    def _app_values(self, positions: np.ndarray, skeleton: str) -> np.ndarray:
        """The app's normalisation and extractor, in the encoder's (F, 3, T) layout."""
        return np.ascontiguousarray(self.features(self.positions(positions, skeleton)).transpose(1, 2, 0))

    def skeleton_model(self, skeleton: str):
        """The :class:`haul.skeleton.models.SkeletonModel` named ``skeleton`` (of this recognizer's registries)."""
        model = self._models.get(skeleton)
        if model is None:
            model = self._models[skeleton] = self.registries.skeletons.get(skeleton)
        return model

    def _blocks_of(self, P: np.ndarray, times: Optional[np.ndarray]) -> np.ndarray:
        if times is None:
            times = _uniform_times(P.shape[-1])
        return _encode(P, np.asarray(times, np.float32), self.gmm, velocity=self.velocity, use_time=self.use_time,
                       pyramid=self.pyramid, parts=self.parts, power=self.power, intra=self.intra,
                       acceleration=self.acceleration)

    def _scores(self, P: np.ndarray) -> np.ndarray:
        times = _uniform_times(P.shape[-1])
        return self._scores_of_points(_points(P, times, self.velocity, self.acceleration, self.use_time), times)

    def _scores_of_points(self, pts: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Classifier scores from the Fisher vector's points (F, D, T) of :func:`_points`: the
        linear SVM's, fused with the frame bank's NBNN distances for ``classifier=fv_nbnn``."""
        fv = _encode_points(pts, times, self.gmm, self.pyramid, self.parts, self.power, self.intra)
        s = self._coef @ fv.reshape(-1) + self.intercept
        if self.frames is None:
            return s
        from haul.classifiers.nbnn import fuse

        F, D, T = pts.shape
        return fuse(s, self.frames.distances(pts.reshape(F * D, T).T, times), self.beta)

    def _fold(self, skeleton: str) -> Optional[Tuple[np.ndarray, np.ndarray]]:
        """``(Kf, Kb)``: ``kron(M W, I3)ᵀ`` for ``M`` the feature rows ``A`` and for ``M`` the
        nine body-height segments plus the body frame's left and up vectors (``W`` the skeleton
        mapping), so that one product of the raw ``(T, 3 J)`` positions gives each; None when
        the features are not a translation-free linear map of the joints or the body frame
        turns with every frame."""
        if skeleton in self._folds:
            return self._folds[skeleton]
        lm, s = self.linear, self.cfg["skeleton"]
        fold = None
        if lm is not None and lm.translation_invariant and s["body_frame"] in ("none", "heading", "first"):
            W = _gather_matrix(self.skeleton_model(skeleton)).astype(np.float64)
            kron = lambda A: np.ascontiguousarray(np.kron(A @ W, np.eye(3)).T)  # noqa: E731
            fold = (kron(lm.A), kron(np.concatenate([_HEIGHT_SEGMENTS, _LEFT_UP])))
        self._folds[skeleton] = fold
        return fold

    def _linear_values(self, raw: np.ndarray, skeleton: str, Kf: np.ndarray, Kb: np.ndarray,
                       points: bool = False) -> Optional[np.ndarray]:
        """The folded feature values (F, 3, T), or with ``points`` the Fisher vector's points
        (F, D, T) of :func:`_points` (without a time row); None near a limb-difference
        singularity or a bone of nearly zero length.  The frame differences are :func:`_time_points`."""
        s, lm = self.cfg["skeleton"], self.linear
        T = raw.shape[0]
        raw = np.asarray(raw, np.float64).reshape(T, -1)
        body = (raw @ Kb).reshape(T, -1, 3)  # (T, 11, 3): height segments, left and up vectors
        h = 1.0
        if s["scale"] == "height":
            seg = body[:, :9]
            h = _median(np.sqrt(np.einsum("tsc,tsc->ts", seg, seg)) @ _HEIGHT_WEIGHTS)
            h = h if h > 1e-6 else 1.0
        R = np.eye(3)
        if s["body_frame"] != "none":
            R = _rotation(body[:s["reference_frames"], 9:].tolist(), s["body_frame"])
        N = len(lm.A)
        X = ((raw @ Kf).reshape(T * N, 3) @ (R / h)).reshape(T, N, 3)  # in the body frame, height 1
        for sl in self._fix_rows:
            xi = X[:, sl]
            if np.einsum("tnc,tnc->tn", xi, xi).min() < lm.eps ** 2:
                return None  # the extractor's singularity fix applies somewhere
        for sl in self._unit_rows:  # bone directions: each row to unit length in every frame
            d = X[:, sl]
            n = np.sqrt(np.einsum("tnc,tnc->tn", d, d))
            if not n.min() >= _UNIT_MIN:
                return None  # a bone of (nearly) zero length: its direction is the extractor's
            d /= n[..., None]
        v, a = (self.velocity, self.acceleration) if points else (0.0, 0.0)
        flat = X.reshape(T, 3 * N)
        Y = _time_points(flat, v, a).reshape(-1, T, N, 3)  # (B, T, N, 3): values, velocities, accelerations
        for sl in self._diff_rows:  # rows that are feature velocities: the central difference first
            Y[:, :, sl] = _time_points(flat[:, 3 * sl.start:3 * sl.stop], v, a, central=True).reshape(
                -1, T, sl.stop - sl.start, 3)
        return np.ascontiguousarray(Y.transpose(2, 0, 3, 1), np.float32).reshape(N, -1, T)


#: a bone direction is folded when the bone is at least this long (body heights) in every frame;
#: shorter, the app's float32 extractor and the folded float64 product could disagree on its
#: direction by more than float32 rounding (about 1e-7 / length), so the extractor gives it
_UNIT_MIN = 1e-3

#: up to this many frames, :func:`_time_points` is one product with the dense (B T, T) operators
#: of :func:`_time_operators` (faster for short sequences); longer, the differences are taken
#: directly, in O(T) time and memory (the dense operators would grow as T²: 0.6 GB at 5 000 frames)
_DENSE_MAX_T = 48


def _time_points(x: np.ndarray, velocity: float, acceleration: float, central: bool = False) -> np.ndarray:
    """``O @ x`` for ``O`` the operator of :func:`_time_operators` (``O_diff`` with ``central``):
    the values, then ``velocity`` times the Fisher encoder's frame difference, then
    ``acceleration`` times that difference twice (the blocks whose scale is > 0).

    x : ndarray, shape (T, M), float64 (a view is fine); returns ndarray, shape (B, T, M), float64.
    """
    T = x.shape[0]
    if T <= _DENSE_MAX_T:
        O, Od = _time_operators(T, velocity, acceleration)
        return ((Od if central else O) @ x).reshape(-1, T, x.shape[1])
    if central:
        x = _frame_diff_of(x, central=True)
    B = 1 + (velocity > 0) + (acceleration > 0)
    Y = np.empty((B, T, x.shape[1]))
    Y[0] = x
    if B > 1:
        d = _frame_diff_of(x)
        if velocity > 0:
            np.multiply(d, velocity, out=Y[1])
        if acceleration > 0:
            _frame_diff_of(d, out=Y[B - 1])
            Y[B - 1] *= acceleration
    return Y


def _frame_diff_of(x: np.ndarray, central: bool = False, out: Optional[np.ndarray] = None) -> np.ndarray:
    """Differences along axis 0 of ``x``: :func:`haul.encoders.fisher._frame_diff` (central,
    one-sided at the ends, 0 for one frame), or with ``central``
    :func:`haul.features.joints.central_difference` (ends replicated: half the one-sided ends)."""
    o = np.empty(x.shape) if out is None else out
    if len(x) < 2:
        o[...] = 0.0
        return o
    np.subtract(x[2:], x[:-2], out=o[1:-1])
    o[1:-1] *= 0.5
    np.subtract(x[1], x[0], out=o[0])
    np.subtract(x[-1], x[-2], out=o[-1])
    if central:
        o[0] *= 0.5
        o[-1] *= 0.5
    return o


@lru_cache(maxsize=2 * _DENSE_MAX_T)
def _time_operators(T: int, velocity: float, acceleration: float) -> Tuple[np.ndarray, np.ndarray]:
    """``(O, O_diff)``, each of shape (B T, T): stacked ``[I; velocity D; acceleration D D]`` (the
    blocks whose scale is > 0) with ``D`` the Fisher encoder's frame difference
    (:func:`haul.encoders.fisher._frame_diff`: central, one-sided at the ends, 0 for one frame),
    and the same times the features' central difference
    (:func:`haul.features.joints.central_difference`: ends replicated), for rows that are
    velocities already; so ``O @ x`` gives the points of
    :func:`haul.encoders.fisher.frame_points` for values ``x`` (T, ...).  Both are
    :func:`_frame_diff_of` applied to the identity (``tests/test_fisher.py`` checks them against
    the app's functions applied to it)."""
    I = np.eye(T)
    D, Dc = _frame_diff_of(I), _frame_diff_of(I, central=True)  # row t: the difference at frame t
    ops = [I] + ([velocity * D] if velocity > 0 else []) + ([acceleration * (D @ D)] if acceleration > 0 else [])
    O = np.concatenate(ops)
    O.setflags(write=False)
    Od = O @ Dc
    Od.setflags(write=False)
    return O, Od


@lru_cache(maxsize=256)
def _ones(K: int) -> np.ndarray:
    """A (1, K) row of float32 ones (read-only), to sum by a product (faster than a reduction)."""
    o = np.ones((1, K), np.float32)
    o.setflags(write=False)
    return o


@lru_cache(maxsize=4096)
def _uniform_times(T: int) -> np.ndarray:
    """``linspace(0, 1, T)`` in float32 (``[0]`` for one frame), read-only and cached by ``T``."""
    t = np.linspace(0.0, 1.0, T, dtype=np.float32) if T > 1 else np.zeros(1, np.float32)
    t.setflags(write=False)
    return t


def _median(x: np.ndarray) -> float:
    """``np.median`` of a 1-D array (the same value, without its overhead)."""
    v = np.sort(x)
    n = len(v)
    return float(v[n // 2]) if n % 2 else float(0.5 * (v[n // 2 - 1] + v[n // 2]))


def _slices(mask: np.ndarray) -> List[slice]:
    """The runs of True in a boolean mask, as slices."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def has_fast_path(rec) -> bool:
    """Whether a fitted recognizer has a universal encoder and a linear classifier."""
    return rec.encoder_ is not None and hasattr(rec.encoder_, "fit_universal") and hasattr(rec.classifier, "coef_")


def record_predictor(rec):
    """``record -> label`` for one raw record: the fast path when ``rec`` has one, else
    :meth:`haul.recognition.Recognizer.predict_records` on that record alone.  Run it under one
    ``threadpoolctl.threadpool_limits(1)`` for the one-thread figures: entering that per record
    would search the loaded thread pools every time (about 8 ms with torch loaded, four times
    the prediction itself)."""
    if has_fast_path(rec):
        fast = FastRecognizer.from_recognizer(rec)
        return lambda r: fast.predict(r.at_fps(fast.fps).positions, r.skeleton)  # as predict_records
    return lambda r: rec.predict_records([r])[0]
