"""One raw sequence to a label in about a millisecond: the fast path of ``encoder=fisher``.

:class:`FastRecognizer` holds, as plain NumPy arrays, everything a fitted
:class:`haul.recognition.Recognizer` with a universal encoder (``encoder=fisher``) and a linear
classifier (``classifier=linear_svm``) needs to label one sequence: the shared-skeleton
mapping and normalisation (the app's own functions), the feature extractor (the app's, on one
small tensor), the universal GMMs and the classifier's weights.  The encoding is the same
Fisher vector as :meth:`haul.encoders.fisher.FisherEncoder.transform`, written for one
sequence in NumPy (no batching, no padding), and the classifier is one matrix-vector product.
"""
from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

from haul.errors import ConfigError
from haul.skeleton.shared import normalise, to_shared

__all__ = ["FastRecognizer", "fisher_vector", "record_predictor"]


def _velocity(x: np.ndarray) -> np.ndarray:
    """``dx/dframe`` as :func:`haul.encoders.fisher.frame_points`: central differences, one-sided at the ends."""
    T = x.shape[0]
    if T < 2:
        return np.zeros_like(x)
    v = np.empty_like(x)
    v[1:-1] = (x[2:] - x[:-2]) * 0.5
    v[0] = x[1] - x[0]
    v[-1] = x[-1] - x[-2]
    return v


def _prepare(gmm: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
    """Per-model constants of :func:`fisher_vector`, computed once per GMM set.

    With ``ι = 1/σ²`` the log-density of component ``k`` is ``c_k + Σ_d (-ι/2) x_d² + (μ ι) x_d``,
    one matrix product over ``[x², x]``; the Fisher-vector parts are linear in the zeroth,
    first and second moments ``S0 = Σ γ``, ``S1 = Σ γ x``, ``S2 = Σ γ x²`` of every cell.
    """
    w, mu, isd = (np.asarray(gmm[k], np.float64) for k in ("weights", "means", "inv_sd"))
    iv = isd ** 2
    sm, sv = (1.0 / np.sqrt(w))[..., None], (1.0 / np.sqrt(2.0 * w))[..., None]
    f = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
    return {"Wt": f(np.concatenate([-0.5 * iv, mu * iv], -1)),  # (F, K, 2D)
            "c": f((np.asarray(gmm["log_norm"], np.float64) - 0.5 * (mu * mu * iv).sum(-1))[..., None]),  # (F, K, 1)
            "A1": f(isd * sm), "B1": f(mu * isd * sm),  # means: S1 A1 - S0 B1
            "A2": f(iv * sv), "B2": f(2.0 * mu * iv * sv), "C2": f((mu * mu * iv - 1.0) * sv),  # variances
            "pw": f(w[..., None]), "ps": f(1.0 / np.sqrt(w)[..., None])}  # priors: (S0 - w) / sqrt(w)


_CELLS: Dict[Tuple, Tuple] = {}


def _cells(times: np.ndarray, pyramid: Sequence[int]) -> Tuple[List[Tuple[int, int]], np.ndarray]:
    """Runs of consecutive frames that share their cell at every pyramid level, and the
    (C, n_runs) matrix that turns run sums into cell means (cells in pyramid order)."""
    key = (tuple(pyramid), times.tobytes())
    hit = _CELLS.get(key)
    if hit is not None:
        return hit
    cells = np.stack([np.minimum((times * lv).astype(np.int64), lv - 1) for lv in pyramid], 1)  # (T, levels)
    change = (np.flatnonzero((np.diff(cells, axis=0) != 0).any(1)) + 1).tolist()
    runs = list(zip([0] + change, change + [len(times)]))
    offsets = np.cumsum([0] + list(pyramid[:-1]))
    M = np.zeros((sum(pyramid), len(runs)), np.float32)
    for r, (a, _) in enumerate(runs):
        M[cells[a] + offsets, r] = 1.0
    M /= np.maximum(M @ np.array([b - a for a, b in runs], np.float32), 1.0)[:, None]
    if len(_CELLS) > 4096:
        _CELLS.clear()
    _CELLS[key] = out = (runs, M)
    return out


def fisher_vector(xi: np.ndarray, times: np.ndarray, gmm: Dict[str, np.ndarray], *, velocity: float, use_time: bool,
                  pyramid: Sequence[int], parts: Sequence[str], power: float, intra: bool = False,
                  acceleration: float = 0.0) -> np.ndarray:
    """The Fisher vector of one sequence (layout of :class:`haul.encoders.fisher.FisherEncoder`).

    The same vector as the encoder's, computed from moments: one matrix product gives the
    log-densities, one per run of frames with the same pyramid cells gives ``Σγ``, ``Σγx``,
    ``Σγx²``, and the parts are a few element-wise products of those (no ``(T, F, K, D)`` array).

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
    """
    g = gmm.get("_prep")
    if g is None:
        g = gmm["_prep"] = _prepare(gmm)
    T, F, _ = xi.shape
    xi = np.asarray(xi, np.float32)
    pts = [xi]
    if velocity > 0 or acceleration > 0:
        v = _velocity(xi)
        if velocity > 0:
            pts.append(v * np.float32(velocity))
        if acceleration > 0:
            pts.append(_velocity(v) * np.float32(acceleration))
    if use_time:
        pts.insert(0, np.broadcast_to(np.asarray(times, np.float32)[:, None, None], (T, F, 1)))
    D = g["A1"].shape[-1]
    Pt = np.concatenate(pts, -1).transpose(1, 2, 0)  # (F, D, T)
    Y = np.concatenate([Pt * Pt, Pt], 1)  # (F, 2D, T): x², x
    gam = g["Wt"] @ Y  # (F, K, T) log-densities up to a constant
    gam += g["c"]
    gam -= gam.max(1, keepdims=True)
    np.exp(gam, out=gam)
    gam /= gam.sum(1, keepdims=True)
    Z = np.concatenate([np.ones((F, 1, T), np.float32), Y], 1).transpose(0, 2, 1)  # (F, T, 1 + 2D): 1, x², x
    runs, M = _cells(np.asarray(times, np.float32), pyramid)
    R = np.stack([gam[:, :, a:b] @ Z[:, a:b] for a, b in runs])  # (runs, F, K, 1 + 2D)
    S = (M @ R.reshape(len(runs), -1)).reshape(M.shape[0], F, -1, 1 + 2 * D)  # cell means of the moments
    S0, S2, S1 = (np.ascontiguousarray(S[..., i]) for i in (slice(0, 1), slice(1, 1 + D), slice(1 + D, None)))
    blocks = []
    for p in parts:
        if p == "means":
            b = S1 * g["A1"]
            b -= S0 * g["B1"]
        elif p == "variances":
            b = S2 * g["A2"]
            b -= S1 * g["B2"]
            b += S0 * g["C2"]
        else:  # priors
            b = (S0 - g["pw"]) * g["ps"]
        blocks.append(b)
    V = np.concatenate(blocks, -1) if len(blocks) > 1 else blocks[0]  # (C, F, K, P)
    if power == 0.5:
        V = np.copysign(np.sqrt(np.abs(V)), V)
    elif power != 1.0:
        V = np.copysign(np.abs(V) ** power, V)
    if intra:
        V /= np.maximum(np.sqrt((V * V) @ np.ones(V.shape[-1], np.float32)), 1e-12)[..., None]
    C = V.shape[0]
    V = V.reshape(C, -1)
    V /= np.maximum(np.sqrt((V * V).sum(1, keepdims=True)), 1e-12)
    V = V.reshape(-1)
    return V / max(float(np.sqrt(V @ V)), 1e-12)


class FastRecognizer:
    """Label one raw sequence with a fitted universal-encoder recognizer (module docstring).

    Build it with :meth:`from_recognizer` (a fitted :class:`haul.recognition.Recognizer`) or
    :meth:`from_plain` (what :meth:`to_plain` returned: plain lists, numbers and strings).
    """

    def __init__(self, cfg: Dict, gmm: Dict[str, np.ndarray], coef: np.ndarray, intercept: np.ndarray,
                 classes: Sequence[str], registries) -> None:
        enc = cfg["encoder"]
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
        self.coef = np.ascontiguousarray(coef, np.float32)
        self.intercept = np.asarray(intercept, np.float32)
        self.classes = [str(c) for c in classes]
        self.registries = registries
        self.extractor = registries.features.create(cfg["features"], "features", device="cpu")
        self._models: Dict[str, object] = {}

    @classmethod
    def from_recognizer(cls, rec) -> "FastRecognizer":
        """From a fitted recognizer with a universal encoder and a ``linear_svm`` classifier."""
        enc, clf = rec.encoder_, rec.classifier
        if not has_fast_path(rec):
            raise ConfigError("encoder", "the fast path needs encoder=fisher with classifier=linear_svm "
                                         f"(got encoder={rec.cfg.encoder.name}, classifier={rec.cfg.classifier.name})")
        from omegaconf import OmegaConf

        cfg = OmegaConf.to_container(rec.cfg, resolve=True)
        cfg["encoder"] = {"name": enc.name, **enc.config()}  # every option, defaults included
        gmm = {"weights": enc.weights_.cpu().numpy(), "means": enc.means_.cpu().numpy(),
               "variances": enc.variances_.cpu().numpy()}
        return cls(cfg, gmm, clf.coef_, clf.intercept_, clf.classes_, rec.registries)

    def to_plain(self) -> Dict:
        """Plain data for a model file: CPU tensors, lists, numbers and strings."""
        var = 1.0 / self.gmm["inv_sd"] ** 2
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a, np.float32))  # noqa: E731
        return {"config": self.cfg, "classes": list(self.classes), "coef": t(self.coef), "intercept": t(self.intercept),
                "gmm": {"weights": t(self.gmm["weights"]), "means": t(self.gmm["means"]), "variances": t(var)}}

    @classmethod
    def from_plain(cls, d: Dict, registries) -> "FastRecognizer":
        """From :meth:`to_plain`'s dictionary."""
        arr = lambda a: np.asarray(a.numpy() if isinstance(a, torch.Tensor) else a, np.float32)  # noqa: E731
        return cls(d["config"], {k: arr(v) for k, v in d["gmm"].items()}, arr(d["coef"]), arr(d["intercept"]),
                   d["classes"], registries)

    @staticmethod
    def plain_or_none(rec) -> Optional[Dict]:
        """:meth:`to_plain` of a fitted recognizer, or None when it has no fast path."""
        return FastRecognizer.from_recognizer(rec).to_plain() if has_fast_path(rec) else None

    # ------------------------------------------------------------------ the path
    def positions(self, positions: np.ndarray, skeleton: str) -> np.ndarray:
        """Shared-skeleton, normalised positions of one raw sequence, shape (T, 16, 3)."""
        model = self._models.get(skeleton)
        if model is None:
            model = self._models[skeleton] = self.registries.skeletons.get(skeleton)
        s = self.cfg["skeleton"]
        return normalise(to_shared(positions, model), center=s["center"], scale=s["scale"], body_frame=s["body_frame"],
                         reference_frames=s["reference_frames"])

    def features(self, shared: np.ndarray) -> np.ndarray:
        """Features of one normalised sequence, shape (T, F, 3)."""
        with torch.inference_mode():
            return self.extractor(torch.from_numpy(np.ascontiguousarray(shared, np.float32))).numpy()

    def encode(self, xi: np.ndarray, times: Optional[np.ndarray] = None) -> np.ndarray:
        """Fisher vector of one feature sequence (T, F, 3), shape (R,)."""
        T = xi.shape[0]
        if times is None:
            times = np.linspace(0.0, 1.0, T, dtype=np.float32) if T > 1 else np.zeros(1, np.float32)
        return fisher_vector(xi, times, self.gmm, velocity=self.velocity, use_time=self.use_time,
                             pyramid=self.pyramid, parts=self.parts, power=self.power, intra=self.intra,
                             acceleration=self.acceleration)

    def scores(self, xi: np.ndarray) -> np.ndarray:
        """Classifier scores of one feature sequence, shape (n_classes,)."""
        return self.coef @ self.encode(xi) + self.intercept

    def predict_features(self, xi: np.ndarray) -> str:
        return self.classes[int(np.argmax(self.scores(xi)))]

    def predict(self, positions: np.ndarray, skeleton: str) -> str:
        """Label of one raw sequence ``positions`` (T, J, 3) of skeleton model ``skeleton``."""
        return self.predict_features(self.features(self.positions(positions, skeleton)))

    def predict_records(self, records) -> List[str]:
        return [self.predict(r.positions, r.skeleton) for r in records]

    def timed(self, records, repeat: int = 1) -> Tuple[List[str], List[float]]:
        """Labels and milliseconds per record (median over ``repeat`` runs of each)."""
        import time

        labels, ms = [], []
        for r in records:
            best = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                lab = self.predict(r.positions, r.skeleton)
                best.append(1000.0 * (time.perf_counter() - t0))
            labels.append(lab)
            ms.append(float(np.median(best)))
        return labels, ms


def has_fast_path(rec) -> bool:
    """Whether a fitted recognizer has a universal encoder and a linear classifier."""
    return rec.encoder_ is not None and hasattr(rec.encoder_, "fit_universal") and hasattr(rec.classifier, "coef_")


def record_predictor(rec):
    """``record -> label`` for one raw record: the fast path when ``rec`` has one, else
    :meth:`haul.recognition.Recognizer.predict_records` on that record alone."""
    if has_fast_path(rec):
        from threadpoolctl import threadpool_limits

        fast = FastRecognizer.from_recognizer(rec)

        def predict(r):
            with threadpool_limits(1):  # small products: BLAS threads only add waiting
                return fast.predict(r.positions, r.skeleton)

        return predict
    return lambda r: rec.predict_records([r])[0]
