"""Linear SVM (one-against-rest, :class:`sklearn.svm.LinearSVC`) for long, normalised vectors
such as Fisher vectors; its decision function is kept as plain arrays for the fast path."""
from __future__ import annotations

from typing import Dict, Optional, Sequence

import numpy as np
from sklearn.svm import LinearSVC


class LinearSVMClassifier:
    """One-against-rest linear SVM (squared hinge), no input scaling.

    Parameters
    ----------
    C : float
        Regularisation strength.
    max_iter : int
        Iterations of the dual coordinate descent at most.
    random_state : int

    Attributes
    ----------
    coef_ : ndarray, shape (n_classes, R)
    intercept_ : ndarray, shape (n_classes,)
    classes_ : ndarray of str, shape (n_classes,)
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

    def fit(self, X: np.ndarray, y: Sequence[str], groups: Optional[Sequence[str]] = None) -> "LinearSVMClassifier":
        """Fit on representation vectors.

        Parameters
        ----------
        X : ndarray, shape (n_samples, R)
        y : sequence of str, length n_samples
        groups : ignored (the interface of :class:`haul.classifiers.svm.SVMClassifier`)
        """
        y = np.asarray(y)
        m = LinearSVC(C=self.C, max_iter=self.max_iter, random_state=self.random_state).fit(np.asarray(X, np.float64), y)
        self.classes_ = np.asarray(m.classes_)
        coef, b = m.coef_, m.intercept_
        if len(self.classes_) == 2:  # one decision function: class 1 positive
            coef, b = np.vstack([-coef, coef]), np.concatenate([-b, b])
        self.coef_, self.intercept_ = coef.astype(np.float64), b.astype(np.float64)
        self.best_params_ = {"C": self.C}
        return self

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
