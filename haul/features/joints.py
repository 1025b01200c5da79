"""Joint-vector features on the shared skeleton: relative positions, directions and velocities.

These extractors return the same ``(B, T, N, 3)`` layout of 3-D vectors as the limb-difference
features ξ (:mod:`haul.features.limb_diff`), so every downstream stage (one GMM per feature
over ``(t, vector)``, DTW alignment in batch mode, the SVM) applies unchanged.

A *joint vector* is named by two shared-skeleton joints ``(a, b)`` and is ``p_b - p_a``, the
position of ``b`` relative to ``a``:

* :class:`JointVectors` — the relative positions themselves, e.g. ``(root, wrist_r)`` (the
  right wrist in the root-centred body frame) or ``(wrist_r, wrist_l)`` (hand to hand); with
  ``unit=True`` the unit directions ``(p_b - p_a) / |p_b - p_a|`` (bone directions);
* :class:`JointVelocities` — their per-frame temporal derivative, a central difference
  ``v_t = (x_{t+1} - x_{t-1}) / 2`` with the end frames replicated (``x_{-1} = x_0``,
  ``x_T = x_{T-1}``), times ``scale``.

Properties: all are invariant to a translation of the whole body; relative positions and
velocities scale with it (``s * X`` gives ``s * x``), directions do not.  Computed on
shared-skeleton positions normally after :func:`haul.skeleton.shared.normalise` (root-centred,
height 1, body heading), relative positions are expressed in that body frame.

Padding: :func:`haul.preprocess.features_of` pads shorter sequences by repeating their last
frame.  With end-frame replication the velocity of every valid frame is then the same as for
the unpadded sequence (the last valid frame sees ``x_T = x_{T-1}`` either way).
"""
from __future__ import annotations

from typing import List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.mixture.kernels import as_dtype as _dtype
from haul.skeleton.models import SHARED

__all__ = [
    "POSITION_VECTORS",
    "HAND_VECTORS",
    "ARM_VELOCITY_VECTORS",
    "BONE_DIRECTIONS",
    "JointVectors",
    "JointVelocities",
    "central_difference",
    "register",
]

#: Root-relative positions of the head, elbows, wrists, knees and ankles (9 vectors).
POSITION_VECTORS: Tuple[Tuple[str, str], ...] = (
    ("root", "head"),
    ("root", "elbow_l"),
    ("root", "wrist_l"),
    ("root", "elbow_r"),
    ("root", "wrist_r"),
    ("root", "knee_l"),
    ("root", "ankle_l"),
    ("root", "knee_r"),
    ("root", "ankle_r"),
)

#: :data:`POSITION_VECTORS` plus both wrists relative to the neck and to the head, and both
#: shoulders relative to the root (15 vectors): the ``combined_arms`` set.
ARM_POSITION_VECTORS: Tuple[Tuple[str, str], ...] = POSITION_VECTORS + (
    ("neck", "wrist_l"),
    ("neck", "wrist_r"),
    ("head", "wrist_l"),
    ("head", "wrist_r"),
    ("root", "shoulder_l"),
    ("root", "shoulder_r"),
)

#: Hand-to-hand vector (right wrist to left wrist).
HAND_VECTORS: Tuple[Tuple[str, str], ...] = (("wrist_r", "wrist_l"),)

#: Elbows and wrists relative to the neck: the arm motion without trunk sway (4 vectors).
ARM_VELOCITY_VECTORS: Tuple[Tuple[str, str], ...] = (
    ("neck", "elbow_l"),
    ("neck", "wrist_l"),
    ("neck", "elbow_r"),
    ("neck", "wrist_r"),
)

#: The moving bones of the shared skeleton and the trunk axis (10 directions, ``unit=True``).
BONE_DIRECTIONS: Tuple[Tuple[str, str], ...] = (
    ("neck", "head"),
    ("shoulder_l", "elbow_l"),
    ("elbow_l", "wrist_l"),
    ("shoulder_r", "elbow_r"),
    ("elbow_r", "wrist_r"),
    ("hip_l", "knee_l"),
    ("knee_l", "ankle_l"),
    ("hip_r", "knee_r"),
    ("knee_r", "ankle_r"),
    ("root", "neck"),
)

_NAMED = {
    "positions": POSITION_VECTORS,
    "hands": HAND_VECTORS,
    "arms": ARM_VELOCITY_VECTORS,
    "bones": BONE_DIRECTIONS,
}

ArrayLike = Union[torch.Tensor, np.ndarray]


def validate_vectors(vectors, what: str = "joints") -> Tuple[Tuple[str, str], ...]:
    """Joint-name pairs ``[[a, b], ...]`` (or a named list) checked against the shared skeleton.

    Parameters
    ----------
    vectors : sequence of (str, str), or one of ``"positions"``, ``"hands"``, ``"arms"``, ``"bones"``
    what : str
        Extractor name for the error messages.

    Returns
    -------
    tuple of (str, str)

    Raises
    ------
    ValueError
        On an unknown name, an unknown joint, a pair that is not two different joints, or an
        empty list.
    """
    if isinstance(vectors, str):
        if vectors not in _NAMED:
            raise ValueError(f"{what}: pairs must be a list of joint pairs or one of {sorted(_NAMED)}, got {vectors!r}")
        return _NAMED[vectors]
    out = []
    valid = SHARED.joints
    for n, pair in enumerate(vectors):
        if isinstance(pair, str) or len(pair) != 2:
            raise ValueError(f"{what}: pair {n} must be two joint names [a, b] (b relative to a), got {pair!r}")
        pair = tuple(str(p) for p in pair)
        bad = [p for p in pair if p not in valid]
        if bad:
            raise ValueError(
                f"{what}: pair {n} {list(pair)} names unknown joint(s) {bad}; "
                f"valid shared-skeleton joints: {', '.join(valid)}"
            )
        if pair[0] == pair[1]:
            raise ValueError(f"{what}: pair {n} {list(pair)} must name two different joints")
        out.append(pair)
    if not out:
        raise ValueError(f"{what}: pairs must hold at least one joint pair")
    return tuple(out)


def _check_positions(X: torch.Tensor, what: str) -> None:
    if X.dim() not in (3, 4) or X.shape[-1] != 3 or X.shape[-2] != SHARED.n_joints:
        raise ValueError(
            f"{what}: expected shared-skeleton positions of shape (B, T, {SHARED.n_joints}, 3) "
            f"or (T, {SHARED.n_joints}, 3), got {tuple(X.shape)}"
        )


def central_difference(x: torch.Tensor, dim: int = -3) -> torch.Tensor:
    """``(x_{t+1} - x_{t-1}) / 2`` along ``dim`` with the end frames replicated.

    Parameters
    ----------
    x : Tensor, shape (..., T, ...)
    dim : int
        The time dimension (default -3: ``(B, T, N, 3)`` or ``(T, N, 3)``).

    Returns
    -------
    Tensor, same shape as ``x`` (zeros for ``T = 1``)
    """
    T = x.shape[dim]
    if T < 2:
        return torch.zeros_like(x)
    nxt = torch.cat([x.narrow(dim, 1, T - 1), x.narrow(dim, T - 1, 1)], dim=dim)
    prv = torch.cat([x.narrow(dim, 0, 1), x.narrow(dim, 0, T - 1)], dim=dim)
    return 0.5 * (nxt - prv)


class JointVectors:
    """Relative joint positions ``p_b - p_a`` (or their unit directions).

    Parameters
    ----------
    pairs : sequence of (str, str), or {"positions", "hands", "arms", "bones"}, optional
        Joint pairs ``[a, b]`` (the ``features.pairs`` config key); default
        :data:`POSITION_VECTORS` (``None``).
    unit : bool
        Return unit directions ``(p_b - p_a) / |p_b - p_a|`` (zero vectors stay zero).
    singularity_fix : bool, optional
        Accepted because the ``features`` config schema has it; unused (no singularity here).
    dtype : torch.dtype or str
    device : str or torch.device

    Attributes
    ----------
    vectors : tuple of (str, str), length N
    index : LongTensor, shape (N, 2)

    Examples
    --------
    >>> f = JointVectors()
    >>> f(torch.zeros(2, 50, 16, 3)).shape, f.n_features
    (torch.Size([2, 50, 9, 3]), 9)
    """

    what = "joints"

    def __init__(
        self,
        pairs: Optional[Union[str, Sequence[Sequence[str]]]] = None,
        *,
        unit: bool = False,
        singularity_fix: Optional[bool] = None,
        dtype: torch.dtype = torch.float32,
        device: Union[str, torch.device] = "cpu",
    ) -> None:
        self.vectors = POSITION_VECTORS if pairs is None else validate_vectors(pairs, self.what)
        self.unit = bool(unit)
        self.dtype = _dtype(dtype)
        self.device = torch.device(device)
        self.index = torch.tensor([[SHARED.index(j) for j in v] for v in self.vectors], dtype=torch.long,
                                  device=self.device)

    @property
    def names(self) -> List[str]:
        """``"a->b"`` (``"dir(a->b)"`` for unit directions), length N."""
        return [f"dir({a}->{b})" if self.unit else f"{a}->{b}" for a, b in self.vectors]

    @property
    def n_features(self) -> int:
        return len(self.vectors)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_features={self.n_features}, unit={self.unit})"

    def linear_map(self):
        """``p_b - p_a`` as :class:`~haul.features.linear_map.LinearMap` (``unit`` rows for unit
        directions)."""
        from haul.features.linear_map import LinearMap, pair_rows

        n = self.n_features
        return LinearMap(pair_rows(self.index.cpu().numpy(), (-1.0, 1.0), SHARED.n_joints), np.zeros(n, bool),
                         np.zeros(n, bool), unit=np.full(n, self.unit))

    def relative(self, X: ArrayLike) -> torch.Tensor:
        """``p_b - p_a`` for every pair: ``(B, T, 16, 3) -> (B, T, N, 3)``."""
        X = torch.as_tensor(X).to(device=self.device, dtype=self.dtype)
        _check_positions(X, self.what)
        return X[..., self.index[:, 1], :] - X[..., self.index[:, 0], :]

    def __call__(self, X: ArrayLike) -> torch.Tensor:
        """Relative positions (or directions) of every frame.

        Parameters
        ----------
        X : Tensor or ndarray, shape (B, T, 16, 3) or (T, 16, 3)
            Shared-skeleton positions.

        Returns
        -------
        Tensor, shape (B, T, N, 3) or (T, N, 3)
            In :attr:`dtype` on :attr:`device`; NaN positions give NaN features.
        """
        v = self.relative(X)
        if self.unit:
            n = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
            v = v / n.clamp_min(torch.finfo(v.dtype).tiny)
        return v


class JointVelocities(JointVectors):
    """Per-frame velocities of relative joint positions (:func:`central_difference`).

    Parameters
    ----------
    pairs : sequence of (str, str), or a named list, optional
        Joint pairs ``[a, b]``; default :data:`ARM_VELOCITY_VECTORS` (elbows and wrists
        relative to the neck).
    scale : float
        Factor on the velocities (positions per frame).  The GMM encoder's ``reg_covar`` is
        in data units shared with the normalised time, so the scale sets how strongly the
        velocity covariances are regularised.
    singularity_fix, dtype, device
        As :class:`JointVectors`.

    Examples
    --------
    >>> f = JointVelocities()
    >>> f(torch.zeros(2, 50, 16, 3)).shape, f.names[0]
    (torch.Size([2, 50, 4, 3]), 'd(neck->elbow_l)')
    """

    what = "joint_velocity"

    def __init__(
        self,
        pairs: Optional[Union[str, Sequence[Sequence[str]]]] = None,
        *,
        scale: float = 1.0,
        singularity_fix: Optional[bool] = None,
        dtype: torch.dtype = torch.float32,
        device: Union[str, torch.device] = "cpu",
    ) -> None:
        super().__init__(ARM_VELOCITY_VECTORS if pairs is None else pairs, dtype=dtype, device=device)
        if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
            raise ValueError(f"{self.what}: scale must be a positive number, got {scale!r}")
        self.scale = float(scale)

    @property
    def names(self) -> List[str]:
        """``"d(a->b)"``, length N."""
        return [f"d({a}->{b})" for a, b in self.vectors]

    def __repr__(self) -> str:
        return f"JointVelocities(n_features={self.n_features}, scale={self.scale})"

    def linear_map(self):
        """``scale * d(p_b - p_a)/dt`` as :class:`~haul.features.linear_map.LinearMap` (every row differentiated)."""
        m = super().linear_map()
        return type(m)(self.scale * m.A, np.ones(len(m.A), bool), m.fix, unit=m.unit)

    def __call__(self, X: ArrayLike) -> torch.Tensor:
        """Velocities of every frame.

        Parameters
        ----------
        X : Tensor or ndarray, shape (B, T, 16, 3) or (T, 16, 3)

        Returns
        -------
        Tensor, shape (B, T, N, 3) or (T, N, 3)
        """
        return self.scale * central_difference(self.relative(X), dim=-3)


def register(reg) -> None:
    """Add :class:`JointVectors` as ``joints`` and :class:`JointVelocities` as ``joint_velocity``."""
    reg.features.add("joints", JointVectors)
    reg.features.add("joint_velocity", JointVelocities)
