"""RBF SVM on representation vectors: one-against-one SVC on standardised inputs."""
from __future__ import annotations

import logging
from typing import Optional, Sequence

import numpy as np

from haul.schema import SVMConfig

log = logging.getLogger(__name__)


def _gamma(g):
    """``"scale"``/``"auto"`` stay strings, anything else is a float."""
    if isinstance(g, str) and g in ("scale", "auto"):
        return g
    return float(g)


_DEFAULTS = SVMConfig()


class SVMClassifier:
    """RBF-kernel SVC (one-against-one) behind a StandardScaler.

    Parameters
    ----------
    C : float
        Regularisation strength.
    gamma : {"scale", "auto"} or float
        RBF kernel width.  ``scale`` is scikit-learn's ``1 / (R * var)`` of the standardised
        inputs and ``auto`` is ``1 / R``, both resolved at fit time and multiplied by
        ``gamma_factor``, so the width follows the representation length ``R``.
    gamma_factor : float
        Multiplies a ``scale``/``auto`` gamma (also every such entry of ``gamma_grid``).
    grid_search : bool
        Choose C and gamma from ``C_grid`` x ``gamma_grid`` by cross-validation grouped by
        subject (``groups`` in :meth:`fit`), so no subject is in both folds.
    C_grid, gamma_grid : sequence
        The grid.
    random_state : int
    """

    name = "svm"

    def __init__(
        self,
        C: float = _DEFAULTS.C,  # defaults: haul.schema.SVMConfig
        gamma=_DEFAULTS.gamma,
        *,
        gamma_factor: float = _DEFAULTS.gamma_factor,
        grid_search: bool = _DEFAULTS.grid_search,
        C_grid: Sequence[float] = tuple(_DEFAULTS.C_grid),
        gamma_grid: Sequence = tuple(_DEFAULTS.gamma_grid),
        random_state: int = 0,
        **options,
    ) -> None:
        if options.get("name", self.name) == self.name:
            options.pop("name", None)
        if options:
            raise TypeError(f"classifier {self.name!r}: unknown options {sorted(options)}")
        self.C = float(C)
        self.gamma = _gamma(gamma)
        self.gamma_factor = float(gamma_factor)
        self.grid_search = bool(grid_search)
        self.C_grid = [float(c) for c in C_grid]
        self.gamma_grid = [_gamma(g) for g in gamma_grid]
        self.random_state = random_state
        self.best_params_: dict = {}
        self.model_ = None

    def _pipeline(self, C: float, gamma) -> object:
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler
        from sklearn.svm import SVC

        svc = SVC(C=C, gamma=gamma, kernel="rbf", decision_function_shape="ovo", random_state=self.random_state)
        return make_pipeline(StandardScaler(), svc)

    def fit(self, X: np.ndarray, y: Sequence[str], groups: Optional[Sequence[str]] = None) -> "SVMClassifier":
        """Fit on representation vectors.

        Parameters
        ----------
        X : ndarray, shape (n_samples, R)
        y : sequence of str, length n_samples
        groups : sequence of str, optional
            Subject of each sample, for the grouped grid search.
        """
        X = np.asarray(X, dtype=np.float64)
        y = np.asarray(y)
        gamma, grid = self._resolve(self.gamma, X), [self._resolve(g, X) for g in self.gamma_grid]
        if self.grid_search:
            n_groups = len(set(groups)) if groups is not None else 0
            if n_groups >= 2:
                from sklearn.model_selection import GridSearchCV, GroupKFold

                cv = GroupKFold(n_splits=min(n_groups, 5))
                search = GridSearchCV(
                    self._pipeline(self.C, gamma),
                    {"svc__C": self.C_grid, "svc__gamma": grid},
                    cv=cv,
                    n_jobs=1,
                )
                search.fit(X, y, groups=np.asarray(groups))
                self.best_params_ = {"C": search.best_params_["svc__C"], "gamma": search.best_params_["svc__gamma"]}
                self.model_ = search.best_estimator_
                log.info("svm grid search: best %s (cv accuracy %.4f)", self.best_params_, search.best_score_)
                return self
            log.warning("svm grid search needs samples from at least 2 subjects; using C=%s gamma=%s", self.C, gamma)
        self.model_ = self._pipeline(self.C, gamma).fit(X, y)
        self.best_params_ = {"C": self.C, "gamma": gamma}
        return self

    def _resolve(self, gamma, X: np.ndarray) -> float:
        """A float gamma: ``scale``/``auto`` computed on the standardised ``X`` times ``gamma_factor``."""
        if not isinstance(gamma, str):
            return float(gamma)
        R = max(X.shape[1], 1)
        if gamma == "auto":
            return self.gamma_factor / R
        sd = X.std(0)
        Xs = (X - X.mean(0)) / np.where(sd > 0, sd, 1.0) if len(X) > 1 else X
        var = float(Xs.var())
        return self.gamma_factor / (R * var) if var > 0 else self.gamma_factor / R

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Labels, shape (n_samples,)."""
        if self.model_ is None:
            raise RuntimeError("SVMClassifier.predict called before fit")
        return self.model_.predict(np.asarray(X, dtype=np.float64))

    @property
    def classes_(self) -> np.ndarray:
        return self.model_.classes_


def register(reg) -> None:
    reg.classifiers.add("svm", SVMClassifier)
