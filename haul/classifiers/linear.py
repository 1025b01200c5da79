"""Linear SVM (one-against-rest, the problem of :class:`sklearn.svm.LinearSVC`) for long,
normalised vectors such as Fisher vectors; its decision function is kept as plain arrays for the
fast path.

With fewer samples than dimensions (Fisher vectors: hundreds of sequences, tens of thousands of
values) the problem is solved in the span of the samples, on their Gram matrix, by Newton's
method (:func:`squared_hinge_ovr`): on MSR Action3D (291 × 51 840) many times faster than
liblinear's coordinate descent (``benchmarks/bench_classify.py`` times both), and to the exact
optimum rather than to liblinear's tolerance.
"""
from __future__ import annotations

import logging
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

log = logging.getLogger(__name__)

#: the Gram-matrix solver is used when there are fewer samples ``n`` than dimensions ``R`` and
#: ``n² <= GRAM_RATIO R``; else liblinear's dual coordinate descent.  A Newton step costs about
#: ``n³ / 3`` per class, a liblinear pass ``2 n R``, and they take about 6 and 200 of them (MSR
#: Action3D: 4-6 steps against 191 passes): the estimated costs are equal near ``n² = 200 R``, so
#: at this ratio the Gram solver is several times cheaper (MSR Action3D: n = 291, R = 51 840,
#: about 140 times faster as measured, the Gram matrix included)
GRAM_RATIO = 30


def squared_hinge_ovr(K: np.ndarray, Y: np.ndarray, C: float, *, max_iter: int = 100,
                      tol: float = 1e-10) -> Tuple[np.ndarray, np.ndarray, bool]:
    """Coefficients of L2-regularised squared-hinge SVMs in the span of the samples.

    For every column ``y`` of ``Y`` it minimises LinearSVC's primal (``intercept_scaling=1``: the
    bias is one more regularised weight on a constant 1)::

        ½ ‖w‖² + C Σ_i max(0, 1 - y_i wᵀx̃_i)²,   x̃_i = [x_i, 1],   w = Σ_i β_i x̃_i

    over ``β``, by Newton's method on the active set (Chapelle, *Training a support vector
    machine in the primal*, 2007): with ``A`` the samples inside the margin,
    ``β_A = (K̃_AA + I / 2C)⁻¹ y_A`` and ``β = 0`` elsewhere, then an exact line search on the
    piecewise-quadratic objective; it stops when ``β = 2C y ⊙ max(0, 1 - y ⊙ K̃β)`` (the
    optimality condition) holds to ``tol`` relative.

    Parameters
    ----------
    K : ndarray, shape (n, n), float64
        ``K̃ = X Xᵀ + 1``, the Gram matrix of the samples with the bias feature.
    Y : ndarray, shape (n, c), float64
        Targets ±1, one column per binary problem.
    C : float

    Returns
    -------
    beta : ndarray, shape (n, c)
    n_iter : ndarray of int, shape (c,)
        Newton steps taken per problem.
    converged : bool
    """
    n, c = Y.shape
    B = np.zeros((n, c))
    n_iter = np.zeros(c, np.int64)
    ok = True
    scale = 2.0 * C
    for j in range(c):
        y, b, o = Y[:, j], np.zeros(n), np.zeros(n)
        done = False
        for it in range(max_iter):
            act = y * o < 1.0
            target = np.zeros(n)
            ia = np.flatnonzero(act)
            if len(ia):
                M = K[np.ix_(ia, ia)]
                M[np.diag_indices_from(M)] += 1.0 / scale
                target[ia] = np.linalg.solve(M, y[ia])
            d = target - b
            Kd = K @ d
            # exact line search: φ(t) = f(b + t d) is convex and piecewise quadratic in t
            bKd, dKd, t = float(b @ Kd), float(d @ Kd), 1.0
            for _ in range(50):
                m = 1.0 - y * (o + t * Kd)
                v = m > 0
                g1 = bKd + t * dKd - scale * float((m[v] * y[v]) @ Kd[v])
                g2 = dKd + scale * float(Kd[v] @ Kd[v])
                if g2 <= 0:
                    break
                step = g1 / g2
                t -= step
                if abs(step) <= 1e-12 * max(1.0, abs(t)):
                    break
            b = b + t * d
            o = o + t * Kd
            r = b - scale * y * np.maximum(0.0, 1.0 - y * o)
            if np.abs(r).max() <= tol * max(1.0, np.abs(b).max()):
                done = True
                break
        ok &= done
        B[:, j], n_iter[j] = b, it + 1
    return B, n_iter, ok


def ovr_targets(y: np.ndarray, classes: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """The positive class of every binary problem, as LinearSVC poses them (one problem, class
    ``classes[1]`` positive, for two classes), and the targets ±1, shape (n_samples, problems)."""
    pos = classes[1:] if len(classes) == 2 else classes
    return pos, np.where(np.asarray(y)[:, None] == pos[None], 1.0, -1.0)


def squared_hinge_primal(coef: np.ndarray, intercept: np.ndarray, classes: np.ndarray, X: np.ndarray,
                         y: np.ndarray, C: float) -> float:
    """LinearSVC's primal objective summed over its binary problems (the bias regularised).

    ``coef`` (problems or n_classes, R) and ``intercept`` as LinearSVC or
    :class:`LinearSVMClassifier` hold them: for two classes the last row is the one problem."""
    pos, Y = ovr_targets(y, classes)
    W, b = np.asarray(coef)[-len(pos):], np.asarray(intercept)[-len(pos):]
    slack = np.maximum(0.0, 1.0 - Y * (X @ W.T + b))
    return float(0.5 * ((W ** 2).sum() + (b ** 2).sum()) + C * (slack ** 2).sum())


class LinearSVMClassifier:
    """One-against-rest linear SVM (squared hinge), no input scaling.

    Parameters
    ----------
    C : float
        Regularisation strength.
    max_iter : int
        Iterations of liblinear's dual coordinate descent at most (more samples than dimensions);
        Newton's method on the Gram matrix takes ``min(max_iter, 100)`` steps at most.
    random_state : int

    Attributes
    ----------
    coef_ : ndarray, shape (n_classes, R)
    intercept_ : ndarray, shape (n_classes,)
    classes_ : ndarray of str, shape (n_classes,)
    n_iter_ : ndarray of int
        Newton steps per binary problem (the Gram-matrix solver), or liblinear's iterations.
    """

    name = "linear_svm"

    def __init__(self, C: float = 10.0, *, max_iter: int = 5000, random_state: int = 0) -> None:
        if float(C) <= 0:
            raise ValueError(f"classifier 'linear_svm': C must be > 0, got {C}")
        self.C = float(C)
        self.max_iter = int(max_iter)
        self.random_state = random_state
        self.best_params_: dict = {}
        self.coef_: Optional[np.ndarray] = None
        self.n_iter_: Optional[np.ndarray] = None

    def fit(self, X: np.ndarray, y: Sequence[str], groups: Optional[Sequence[str]] = None) -> "LinearSVMClassifier":
        """Fit on representation vectors.

        Parameters
        ----------
        X : ndarray, shape (n_samples, R)
        y : sequence of str, length n_samples
        groups : ignored (the interface of :class:`haul.classifiers.svm.SVMClassifier`)
        """
        y = np.asarray(y)
        X = np.asarray(X, np.float64)
        n, R = X.shape
        fit = self._fit_gram(X, y) if n <= R and n * n <= GRAM_RATIO * R else None
        if fit is None:
            from sklearn.svm import LinearSVC  # scikit-learn is imported when it is needed

            m = LinearSVC(C=self.C, max_iter=self.max_iter, random_state=self.random_state).fit(X, y)
            fit, self.n_iter_ = (np.asarray(m.classes_), m.coef_, m.intercept_), np.atleast_1d(m.n_iter_)
        self.classes_, coef, b = fit
        if len(self.classes_) == 2:  # one decision function: class 1 positive
            coef, b = np.vstack([-coef, coef]), np.concatenate([-b, b])
        self.coef_, self.intercept_ = coef.astype(np.float64), b.astype(np.float64)
        self.best_params_ = {"C": self.C}
        return self

    def _fit_gram(self, X: np.ndarray, y: np.ndarray):
        """``(classes, coef, intercept)`` as LinearSVC gives them (one row for two classes), by
        :func:`squared_hinge_ovr` on the Gram matrix; None when Newton's method did not converge."""
        classes = np.unique(y)
        if len(classes) < 2:
            raise ValueError(f"classifier 'linear_svm' needs samples of at least 2 classes; got {len(classes)}")
        _, Y = ovr_targets(y, classes)
        K = X @ X.T
        K += 1.0
        beta, self.n_iter_, ok = squared_hinge_ovr(K, Y, self.C, max_iter=min(self.max_iter, 100))
        if not ok:
            log.info("linear_svm: Newton's method on the Gram matrix did not converge; using liblinear")
            return None
        return classes, beta.T @ X, beta.sum(0)

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """Scores, shape (n_samples, n_classes)."""
        if self.coef_ is None:
            raise RuntimeError("LinearSVMClassifier.predict called before fit")
        return np.asarray(X, np.float64) @ self.coef_.T + self.intercept_

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Labels, shape (n_samples,)."""
        return self.classes_[self.decision_function(X).argmax(1)]

    def to_plain(self) -> Dict:
        """Plain data (lists, numbers, strings) rebuilding it with :meth:`from_plain`."""
        return {"name": self.name, "C": self.C, "classes": [str(c) for c in self.classes_],
                "coef": self.coef_.tolist(), "intercept": self.intercept_.tolist()}

    @classmethod
    def from_plain(cls, d: Dict) -> "LinearSVMClassifier":
        self = cls(C=d["C"])
        self.classes_ = np.asarray(d["classes"])
        self.coef_ = np.asarray(d["coef"], np.float64)
        self.intercept_ = np.asarray(d["intercept"], np.float64)
        return self


    # the interface haul.model_io saves classifiers through (tensors and plain data only)
    def state_dict(self) -> Dict:
        return dict(self.to_plain(), max_iter=self.max_iter, random_state=self.random_state)

    @classmethod
    def from_state_dict(cls, d: Dict) -> "LinearSVMClassifier":
        self = cls.from_plain(d)
        self.max_iter, self.random_state = int(d.get("max_iter", self.max_iter)), d.get("random_state", 0)
        return self


def register(reg) -> None:
    reg.classifiers.add("linear_svm", LinearSVMClassifier)
