"""Feature extractors that are linear in the joint positions, written as one matrix.

Limb differences ξ (Eq. 1: ``2 p2 - p1 - p3``), relative joint positions ``p_b - p_a`` and
their velocities are linear combinations of the shared-skeleton joints, so a whole feature
set is one ``(N, 16)`` matrix applied to every frame (plus a central difference in time for
the velocity rows).  Unit bone directions ``(p_b - p_a) / |p_b - p_a|`` are such a row scaled
to length 1 in every frame (``unit`` rows): not linear, but a function of the row's own value,
and independent of the body's scale.  :mod:`haul.fast` folds that matrix with the skeleton
mapping and the normalisation into a single product per sequence.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

__all__ = ["LinearMap", "linear_map_of", "stack"]


@dataclass(frozen=True)
class LinearMap:
    """``features[t, n] = Σ_j A[n, j] x[t, j]`` (then a central difference in time where ``diff[n]``).

    Attributes
    ----------
    A : ndarray, shape (N, 16), float64
        Coefficients on the shared-skeleton joints (velocity scale included).
    diff : ndarray, shape (N,), bool
        Rows whose values are differentiated in time: ``(x_{t+1} - x_{t-1}) / 2``, end frames
        replicated (:func:`haul.features.joints.central_difference`).
    fix : ndarray, shape (N,), bool
        Rows with the Fig. 4 singularity fix: the linear value is exact unless its norm is
        below ``eps`` in some frame (the caller then uses the extractor itself).
    eps : float
    unit : ndarray, shape (N,), bool, optional
        Rows scaled to unit length in every frame after the product (bone directions; zero
        vectors stay zero).  None: no such row.
    """

    A: np.ndarray
    diff: np.ndarray
    fix: np.ndarray
    eps: float = 0.0
    unit: Optional[np.ndarray] = None

    @property
    def unit_rows(self) -> np.ndarray:
        """:attr:`unit`, shape (N,), bool (all False when None)."""
        return np.zeros(len(self.A), bool) if self.unit is None else np.asarray(self.unit, bool)

    @property
    def translation_invariant(self) -> bool:
        """Every row's coefficients sum to zero (a translation of the body changes nothing)."""
        return bool(np.allclose(self.A.sum(1), 0.0))


def linear_map_of(extractor) -> Optional[LinearMap]:
    """``extractor.linear_map()`` when the extractor has one, else None."""
    fn = getattr(extractor, "linear_map", None)
    return fn() if callable(fn) else None


def stack(maps: Sequence[Optional[LinearMap]]) -> Optional[LinearMap]:
    """The maps of consecutive blocks as one (None when any block has none)."""
    if any(m is None for m in maps) or not maps:
        return None
    return LinearMap(np.concatenate([m.A for m in maps]), np.concatenate([m.diff for m in maps]),
                     np.concatenate([m.fix for m in maps]), max(m.eps for m in maps),
                     np.concatenate([m.unit_rows for m in maps]))


def pair_rows(index: np.ndarray, coefficients: Sequence[float], n_joints: int) -> np.ndarray:
    """``(N, n_joints)`` rows with ``coefficients[i]`` on joint ``index[n, i]``."""
    index = np.asarray(index)
    A = np.zeros((len(index), n_joints))
    for i, c in enumerate(coefficients):
        np.add.at(A, (np.arange(len(index)), index[:, i]), c)
    return A
