"""``classifier=fv_nbnn``: the Fisher-vector linear SVM fused with a naive-Bayes nearest-neighbour
(NBNN) classifier of frames.

The Fisher vectors pool the frames inside each cell of a temporal pyramid, so what a frame looked
like next to its neighbours is lost inside a cell.  NBNN (Boiman, Shechtman & Irani, CVPR 2008)
keeps it: every frame of a sequence is a descriptor, and the distance of the sequence to a class is
the mean, over its frames, of the squared distance to the nearest descriptor of that class.

* Frame descriptor: the Fisher encoder's points of the frame (``ξ``, velocity, acceleration of every
  feature: :meth:`haul.encoders.fisher.FisherEncoder.universal_points`), plus their differences to
  the frames ``context`` away (clamped at the ends), standardised on the training frames, projected
  on their first ``pca`` principal axes, plus the frame's normalised time times ``time_scale``.
* Each class's training descriptors are condensed to ``centers`` k-means centres (fewer products
  at test time; ``null``: every training frame).
* Fused score: the SVM's one-against-rest scores minus ``beta`` times the class distances
  standardised over the classes of that sequence (``beta = 0``: the linear SVM alone).

Every value was chosen by leave-one-subject-out over MSR Action3D's training subjects only
(``experiments/msr_action3d_nbnn_fusion.py``).
"""
from __future__ import annotations

from typing import Dict, List, Optional, Sequence

import numpy as np

from haul.classifiers.linear import LinearSVMClassifier
from haul.schema import NBNNFusionConfig

#: the keyword defaults are the app's (``classifier=fv_nbnn``, :class:`haul.schema.NBNNFusionConfig`)
_DEFAULTS = NBNNFusionConfig()


def context_descriptors(points: np.ndarray, context: Sequence[int]) -> np.ndarray:
    """The points of every frame and their differences to the frames ``context`` away.

    Parameters
    ----------
    points : ndarray, shape (T, M)
    context : sequence of int
        Frame offsets; an offset past either end is clamped to the first or last frame.

    Returns
    -------
    ndarray, shape (T, M (1 + len(context))), the dtype of ``points``
    """
    points = np.asarray(points)
    T = points.shape[0]
    idx = np.arange(T)
    return np.concatenate([points] + [points[np.clip(idx + int(o), 0, T - 1)] - points for o in context], 1)


def _add_shifted(z: np.ndarray, y: np.ndarray, offset: int) -> None:
    """``z[t] += y[clip(t + offset, 0, T - 1)]`` for every frame ``t``, in place, by slices
    (:func:`context_descriptors`' clamping at the ends).

    z, y : ndarray, shape (T, P)
    """
    T = len(z)
    if offset >= 0:
        n = max(T - offset, 0)
        z[:n] += y[T - n:]
        z[n:] += y[T - 1]
    else:
        n = max(T + offset, 0)
        z[T - n:] += y[:n]
        z[:T - n] += y[0]


def standardise(values: np.ndarray) -> np.ndarray:
    """Per-class values standardised per sequence: minus their mean over the classes, over their
    standard deviation (plus 1e-9).

    Parameters
    ----------
    values : ndarray, shape (n, n_classes) or (n_classes,)

    Returns
    -------
    ndarray, the same shape, float64
    """
    d = np.asarray(values, np.float64)
    return (d - d.mean(-1, keepdims=True)) / (d.std(-1, keepdims=True) + 1e-9)


def fuse(svm_scores: np.ndarray, distances: np.ndarray, beta: float) -> np.ndarray:
    """SVM scores minus ``beta`` times the class distances standardised per sequence.

    Parameters
    ----------
    svm_scores, distances : ndarray, shape (n, n_classes) or (n_classes,)

    Returns
    -------
    ndarray, the shape of ``svm_scores``
    """
    return np.asarray(svm_scores, np.float64) - float(beta) * standardise(distances)


class FrameBank:
    """Per-class descriptors of training frames, and the NBNN distance of a sequence to each class.

    Parameters
    ----------
    context : sequence of int
        Frame offsets of :func:`context_descriptors`.
    pca : int or None
        Principal axes kept of the standardised descriptors (None: all).
    time_scale : float
        Weight of the frame's normalised time, appended to the projected descriptor.
    centers : int or None
        k-means centres per class (None: every training frame).
    random_state : int

    Attributes
    ----------
    proj_ : ndarray, shape (M (1 + len(context)), P), float32
        Standardisation and projection in one: ``z = d @ proj_ - offset_``.
    offset_ : ndarray, shape (P,), float32
    bank_ : ndarray, shape (n_descriptors, P + 1), float32
        The classes' descriptors (centres), class by class in ``classes`` order.
    starts_ : ndarray of int, shape (n_classes,)
        First row of each class in ``bank_``.
    """

    def __init__(self, context: Sequence[int] = tuple(_DEFAULTS.context), pca: Optional[int] = _DEFAULTS.pca,
                 time_scale: float = _DEFAULTS.time_scale, centers: Optional[int] = _DEFAULTS.centers,
                 random_state: int = 0) -> None:
        self.context = [int(o) for o in context]
        if pca is not None and int(pca) < 1:
            raise ValueError(f"pca must be >= 1 or null, got {pca}")
        if centers is not None and int(centers) < 1:
            raise ValueError(f"centers must be >= 1 or null, got {centers}")
        self.pca = None if pca is None else int(pca)
        self.time_scale = float(time_scale)
        self.centers = None if centers is None else int(centers)
        self.random_state = int(random_state)
        self.bank_: Optional[np.ndarray] = None

    def fit(self, frames: Sequence[np.ndarray], times: Sequence[np.ndarray], y: Sequence[str],
            classes: Sequence[str]) -> "FrameBank":
        """Fit on the frames of the training samples.

        Parameters
        ----------
        frames : sequence of ndarray, each shape (T_i, M)
            Points of every frame of sample ``i``.
        times : sequence of ndarray, each shape (T_i,)
            Normalised time of every frame.
        y : sequence of str
            Label of every sample.
        classes : sequence of str
            The classes, in the order of the distances :meth:`distances` returns.
        """
        raw = [context_descriptors(np.asarray(f, np.float64), self.context) for f in frames]
        self._fit_projection(np.concatenate(raw))
        return self._fit_bank(raw, times, y, classes)

    def _fit_projection(self, X: np.ndarray) -> None:
        """``proj_`` and ``offset_`` from the training descriptors ``X`` (N, M (1 + len(context)))."""
        mu, sd = X.mean(0), X.std(0) + 1e-6
        Z = (X - mu) / sd
        if self.pca is not None and self.pca < Z.shape[1]:
            ev, V = np.linalg.eigh(Z.T @ Z)  # principal axes, ascending
            V = V[:, ::-1][:, :self.pca]
        else:
            V = np.eye(Z.shape[1])
        self.proj_ = np.ascontiguousarray(V / sd[:, None], np.float32)
        self.offset_ = np.ascontiguousarray((mu / sd) @ V, np.float32)

    def _fit_bank(self, raw: Sequence[np.ndarray], times: Sequence[np.ndarray], y: Sequence[str],
                  classes: Sequence[str]) -> "FrameBank":
        """The classes' descriptors (k-means centres) through ``proj_``, from every training
        sample's context descriptors ``raw``."""
        from sklearn.cluster import KMeans

        y = np.asarray([str(v) for v in y])
        banks: List[np.ndarray] = []
        for c in classes:
            rows = [self._describe(r, t) for r, t, yi in zip(raw, times, y) if yi == str(c)]
            if not rows:
                raise ValueError(f"classifier 'fv_nbnn': class {c!r} has no training frames")
            x = np.concatenate(rows)
            if self.centers is not None and len(x) > self.centers:
                x = KMeans(self.centers, n_init=1, random_state=self.random_state).fit(x).cluster_centers_
            banks.append(np.asarray(x, np.float32))
        self.bank_ = np.ascontiguousarray(np.concatenate(banks))
        self.starts_ = np.cumsum([0] + [len(b) for b in banks[:-1]]).astype(np.int64)
        self._prepare()
        return self

    def _prepare(self) -> None:
        """Constants of :meth:`distances`: the projection split per context block and applied
        before the differences (it is linear: ``(x[t+o] - x[t]) P_o = x[t+o] P_o - x[t] P_o``),
        so the points are multiplied once by ``[P_0 - Σ P_o, P_o1, ...]``; and the bank as
        ``[-2 bankᵀ; |bank|²]``, so that one product with ``[q, 1]`` gives ``|b|² - 2 q·b``."""
        n_blocks = 1 + len(self.context)
        M = self.proj_.shape[0] // n_blocks
        blocks = [self.proj_[k * M:(k + 1) * M] for k in range(n_blocks)]
        first = blocks[0] - sum(blocks[1:], np.zeros_like(blocks[0]))
        self._proj_blocks = np.ascontiguousarray(np.concatenate([first] + blocks[1:], 1), np.float32)
        norms = (self.bank_.astype(np.float64) ** 2).sum(1)
        self._bank_t = np.ascontiguousarray(np.concatenate([-2.0 * self.bank_, norms[:, None]], 1).T, np.float32)

    def _describe(self, raw: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Projected descriptors with the time column, shape (T, P + 1), float32."""
        z = np.asarray(raw, np.float32) @ self.proj_ - self.offset_
        t = np.asarray(times, np.float32).reshape(-1, 1) * np.float32(self.time_scale)
        return np.concatenate([z, t], 1)

    def distances(self, points: np.ndarray, times: np.ndarray) -> np.ndarray:
        """NBNN distance of one sequence to every class.

        Parameters
        ----------
        points : ndarray, shape (T, M)
        times : ndarray, shape (T,)

        Returns
        -------
        ndarray, shape (n_classes,), float64
            Mean over the frames of the squared distance to the class's nearest descriptor.
        """
        return self.frame_distances(points, times).mean(0, dtype=np.float64)

    def frame_distances(self, points: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Squared distance of every frame to each class's nearest descriptor, shape (T, n_classes), float32."""
        if self.bank_ is None:
            raise RuntimeError("FrameBank.distances called before fit")
        x = np.asarray(points, np.float32)
        T = x.shape[0]
        P = self.proj_.shape[1]
        Y = x @ self._proj_blocks  # (T, P (1 + len(context)))
        q = np.empty((T, P + 2), np.float32)  # [z, time, 1]
        z = q[:, :P]
        np.subtract(Y[:, :P], self.offset_, out=z)
        for k, o in enumerate(self.context, 1):
            _add_shifted(z, Y[:, k * P:(k + 1) * P], o)
        q[:, P] = np.asarray(times, np.float32) * np.float32(self.time_scale)
        q[:, P + 1] = 1.0
        d2 = q @ self._bank_t  # |b|² - 2 q·b; + |q|², the same for every class: added below
        m = np.minimum.reduceat(d2, self.starts_, axis=1)  # (T, n_classes)
        qq = np.einsum("tp,tp->t", q[:, :P + 1], q[:, :P + 1])
        m += qq[:, None]
        return np.maximum(m, 0.0, out=m)

    def state_dict(self) -> Dict:
        return {"context": list(self.context), "pca": self.pca, "time_scale": self.time_scale, "centers": self.centers,
                "random_state": self.random_state, "proj": self.proj_, "offset": self.offset_, "bank": self.bank_,
                "starts": self.starts_}

    @classmethod
    def from_state_dict(cls, d: Dict) -> "FrameBank":
        self = cls(d["context"], d["pca"], d["time_scale"], d["centers"], d.get("random_state", 0))
        self.proj_, self.offset_, self.bank_ = (np.ascontiguousarray(d[k], np.float32) for k in ("proj", "offset", "bank"))
        self.starts_ = np.asarray(d["starts"], np.int64)
        n, P = self.bank_.shape
        if self.proj_.ndim != 2 or self.proj_.shape[1] != P - 1 or self.offset_.shape != (P - 1,) or \
                self.starts_.ndim != 1 or len(self.starts_) == 0 or self.starts_[0] != 0 or \
                np.any(np.diff(self.starts_) <= 0) or self.starts_[-1] >= n:
            raise ValueError("classifier 'fv_nbnn': inconsistent frame bank shapes")
        if self.proj_.shape[0] % (1 + len(self.context)):
            raise ValueError("classifier 'fv_nbnn': the projection does not match the frame context")
        self._prepare()
        return self


class NBNNFusionClassifier(LinearSVMClassifier):
    """The linear SVM on representation vectors, fused with NBNN over the samples' frames.

    Parameters
    ----------
    C, max_iter, random_state
        Of the linear SVM (:class:`haul.classifiers.linear.LinearSVMClassifier`).
    beta : float
        Weight of the standardised NBNN distances against the SVM scores (0: the SVM alone).
    context, pca, time_scale, centers
        Of the frame descriptors (:class:`FrameBank`).

    Attributes
    ----------
    frames_ : FrameBank
    """

    name = "fv_nbnn"
    #: :meth:`fit` and :meth:`decision_function` take the samples' frame points
    needs_frames = True

    def __init__(self, C: float = _DEFAULTS.C, *, beta: float = _DEFAULTS.beta,
                 context: Sequence[int] = tuple(_DEFAULTS.context), pca: Optional[int] = _DEFAULTS.pca,
                 time_scale: float = _DEFAULTS.time_scale, centers: Optional[int] = _DEFAULTS.centers,
                 max_iter: int = _DEFAULTS.max_iter, random_state: int = 0) -> None:
        super().__init__(C, max_iter=max_iter, random_state=random_state)
        self.beta = _beta(beta)
        self.frames_ = FrameBank(context, pca, time_scale, centers, random_state)

    def fit(self, X: np.ndarray, y: Sequence[str], groups: Optional[Sequence[str]] = None, *,
            frames: Optional[Sequence[np.ndarray]] = None,
            times: Optional[Sequence[np.ndarray]] = None) -> "NBNNFusionClassifier":
        """Fit the SVM on ``X`` and the frame bank on ``frames``.

        Parameters
        ----------
        X : ndarray, shape (n_samples, R)
        y : sequence of str, length n_samples
        groups : ignored
        frames : sequence of ndarray, each shape (T_i, M)
            The encoder's points of every frame of sample ``i``.
        times : sequence of ndarray, each shape (T_i,)
            Normalised time of every frame of sample ``i``.
        """
        self._check_frames(frames, times, len(X))
        super().fit(X, y)
        self.frames_.fit(frames, times, y, [str(c) for c in self.classes_])
        self.best_params_ = {"C": self.C, "beta": self.beta}
        return self

    def _check_frames(self, frames, times, n: int) -> None:
        if frames is None or times is None:
            raise ValueError("classifier 'fv_nbnn' needs the samples' frames (encoder=fisher); none were given")
        if len(frames) != n or len(times) != n:
            raise ValueError(f"classifier 'fv_nbnn': {n} samples but {len(frames)} frame sequences, {len(times)} times")

    def distances(self, frames: Sequence[np.ndarray], times: Sequence[np.ndarray]) -> np.ndarray:
        """NBNN class distances, shape (n_samples, n_classes)."""
        return np.stack([self.frames_.distances(f, t) for f, t in zip(frames, times)]) if len(frames) else \
            np.zeros((0, len(self.classes_)))

    def decision_function(self, X: np.ndarray, *, frames: Optional[Sequence[np.ndarray]] = None,
                          times: Optional[Sequence[np.ndarray]] = None) -> np.ndarray:
        """Fused scores, shape (n_samples, n_classes)."""
        self._check_frames(frames, times, len(X))
        return fuse(super().decision_function(X), self.distances(frames, times), self.beta)

    def predict(self, X: np.ndarray, *, frames: Optional[Sequence[np.ndarray]] = None,
                times: Optional[Sequence[np.ndarray]] = None) -> np.ndarray:
        """Labels, shape (n_samples,)."""
        return self.classes_[self.decision_function(X, frames=frames, times=times).argmax(1)]

    def to_plain(self) -> Dict:
        return dict(super().to_plain(), beta=self.beta, frames=self.frames_.state_dict())

    @classmethod
    def from_plain(cls, d: Dict) -> "NBNNFusionClassifier":
        self = super().from_plain(d)  # C, the classes and the SVM's weights
        self.beta = _beta(d["beta"])
        self.frames_ = FrameBank.from_state_dict(d["frames"])
        if len(self.frames_.starts_) != len(self.classes_):
            raise ValueError("classifier 'fv_nbnn': the frame bank's classes do not match the SVM's")
        return self


def _beta(beta) -> float:
    if not float(beta) >= 0:
        raise ValueError(f"classifier 'fv_nbnn': beta must be >= 0, got {beta}")
    return float(beta)


def register(reg) -> None:
    reg.classifiers.add("fv_nbnn", NBNNFusionClassifier)
