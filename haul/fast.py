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


def fisher_vector(xi: np.ndarray, times: np.ndarray, gmm: Dict[str, np.ndarray], *, velocity: float, use_time: bool,
                  pyramid: Sequence[int], parts: Sequence[str], power: float, intra: bool = False) -> np.ndarray:
    """The Fisher vector of one sequence (layout of :class:`haul.encoders.fisher.FisherEncoder`).

    Parameters
    ----------
    xi : ndarray, shape (T, F, 3)
    times : ndarray, shape (T,)
        Normalised time in [0, 1].
    gmm : dict
        ``weights`` (F, K), ``means`` (F, K, D), ``inv_sd`` (F, K, D), ``log_norm`` (F, K):
        ``log π_k - Σ log σ_kd``.
    velocity, use_time, pyramid, parts, power, intra
        The encoder's options (:class:`haul.encoders.fisher.FisherEncoder`).

    Returns
    -------
    ndarray, shape (R,), float32
    """
    T, F, _ = xi.shape
    pts = [xi]
    if velocity > 0:
        pts.append(_velocity(xi) * velocity)
    if use_time:
        pts.insert(0, np.broadcast_to(times[:, None, None], (T, F, 1)))
    P = np.concatenate(pts, -1) if len(pts) > 1 else xi  # (T, F, D)
    K, D = gmm["means"].shape[1:]
    z = np.empty((T, F, K, D), np.result_type(P, gmm["means"]))
    np.subtract(P[:, :, None, :], gmm["means"], out=z)
    z *= gmm["inv_sd"]  # (T, F, K, D)
    zz = z * z
    lp = gmm["log_norm"] - 0.5 * (zz @ np.ones(D, zz.dtype))  # a product is faster than sum(-1) over D
    lp -= lp.max(-1, keepdims=True)
    g = np.exp(lp)
    g /= g.sum(-1, keepdims=True)  # (T, F, K)
    w = gmm["weights"]
    # cell membership of every frame, divided by the cell's frame count: (C, T)
    rows = []
    for lv in pyramid:
        cell = np.minimum((times * lv).astype(np.int64), lv - 1)
        rows.append(cell[None, :] == np.arange(lv)[:, None])
    A = np.concatenate(rows).astype(np.float32)
    A /= np.maximum(A.sum(1, keepdims=True), 1.0)
    C = A.shape[0]
    blocks = []
    for p in parts:
        if p == "priors":
            s0 = (A @ g.reshape(T, -1)).reshape(C, F, K)
            blocks.append(((s0 - w) / np.sqrt(w))[..., None])
        else:
            s = (A @ (g[..., None] * (z if p == "means" else zz)).reshape(T, -1)).reshape(C, F, K, -1)
            if p == "variances":  # sum of g (z^2 - 1) = sum of g z^2 - sum of g
                s -= (A @ g.reshape(T, -1)).reshape(C, F, K, 1)
            blocks.append(s / np.sqrt(w if p == "means" else 2.0 * w)[..., None])
    V = np.concatenate(blocks, -1)  # (C, F, K, P)
    if power == 0.5:
        V = np.sign(V) * np.sqrt(np.abs(V))
    elif power != 1.0:
        V = np.sign(V) * np.abs(V) ** power
    if intra:
        V /= np.maximum(np.linalg.norm(V, axis=-1, keepdims=True), 1e-12)
    V = V.reshape(C, -1)
    V /= np.maximum(np.linalg.norm(V, axis=1, keepdims=True), 1e-12)
    V = V.reshape(-1)
    return V / max(float(np.linalg.norm(V)), 1e-12)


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
                             pyramid=self.pyramid, parts=self.parts, power=self.power, intra=self.intra)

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
