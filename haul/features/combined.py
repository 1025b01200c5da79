"""Limb differences ξ plus joint vectors: one extractor, one ``(B, T, N, 3)`` stack.

:class:`CombinedFeatures` concatenates, along the feature axis and in this order,

1. the limb-difference vectors ξ of the paper's Eq. (1) (:class:`~haul.features.limb_diff.LimbDifference`,
   default :data:`~haul.features.limb_diff.DEFAULT_PAIRS`, 10 vectors);
2. relative joint positions ``p_b - p_a`` (:class:`~haul.features.joints.JointVectors`,
   default :data:`~haul.features.joints.POSITION_VECTORS`: head, elbows, wrists, knees and
   ankles relative to the root, 9 vectors);
3. hand-to-hand vectors (default :data:`~haul.features.joints.HAND_VECTORS`, 1 vector);
4. per-frame velocities of relative joint positions (:class:`~haul.features.joints.JointVelocities`,
   default :data:`~haul.features.joints.ARM_VELOCITY_VECTORS`: elbows and wrists relative to
   the neck, 4 vectors);
5. unit directions of joint pairs (default :data:`~haul.features.joints.BONE_DIRECTIONS`: the
   moving bones and the trunk axis, 10 vectors).

Every block is a set of 3-D vectors per frame, so the GMM encoder fits one GMM over
``(t, vector)`` per feature exactly as for ξ alone.  The ξ block carries the local limb
configuration (translation invariant, as in the paper); the root-relative positions in the
normalised body frame carry where the limbs are relative to the body, which the limb
differences do not (e.g. a hand raised above the head versus in front of the chest with the
same elbow angle); the velocities carry the direction of motion; the bone directions carry
the limb orientations independently of the limb lengths.

Default: 10 + 9 + 1 + 4 + 10 = 34 features.  This set was chosen on MSR Action3D by
``experiments/msr_action3d_cv.py`` (leave-one-subject-out cross-validation over the training
subjects 1, 3, 5, 7, 9 only; GMM ``representation=[means, priors, covariances]``,
``reg_covar=0.01``, ``K=10``).
"""
from __future__ import annotations

from typing import List, Optional, Sequence, Union

import numpy as np
import torch

from haul.features.joints import (
    ARM_POSITION_VECTORS,
    ARM_VELOCITY_VECTORS,
    BONE_DIRECTIONS,
    HAND_VECTORS,
    POSITION_VECTORS,
    JointVectors,
    JointVelocities,
    _check_positions,
)
from haul.features.limb_diff import LimbDifference
from haul.mixture.kernels import as_dtype as _dtype

__all__ = ["CombinedArmsFeatures", "CombinedFeatures", "register"]

ArrayLike = Union[torch.Tensor, np.ndarray]
Pairs = Optional[Union[str, Sequence[Sequence[str]]]]


def _empty(x) -> bool:
    return x is not None and not isinstance(x, str) and len(x) == 0


class CombinedFeatures:
    """Limb differences ξ, relative joint positions, hand vectors, velocities and bone directions.

    Each block argument takes ``None`` (the block's default list), ``[]`` (leave the block
    out), a list of joint names (triples for ``pairs``, ``[a, b]`` pairs for the others) or a
    list name understood by the block's extractor.

    Parameters
    ----------
    pairs : optional
        Limb-difference triples ``[p1, p2, p3]`` (the ``features.pairs`` config key), as
        :class:`~haul.features.limb_diff.LimbDifference`; ``None``: the 10 default pairs.
    singularity_fix : bool
        The Fig. 4 fix of the ξ block.
    eps : float
        Singularity threshold of the ξ block.
    positions : optional
        Joint pairs ``[a, b]`` giving ``p_b - p_a``; ``None``: :data:`POSITION_VECTORS`.
    hands : optional
        More joint pairs, typically hand to hand; ``None``: :data:`HAND_VECTORS`.
    velocities : optional
        Joint pairs whose relative position is differentiated; ``None``:
        :data:`ARM_VELOCITY_VECTORS`.
    directions : optional
        Joint pairs whose unit direction is used; ``None``: :data:`BONE_DIRECTIONS`.
    velocity_scale : float
        Factor on the velocities (see :class:`~haul.features.joints.JointVelocities`).
    dtype : torch.dtype or str
    device : str or torch.device

    Attributes
    ----------
    blocks : list of (str, extractor)
        The non-empty blocks in output order.

    Examples
    --------
    >>> f = CombinedFeatures()
    >>> f(torch.zeros(2, 50, 16, 3)).shape, f.n_features
    (torch.Size([2, 50, 34, 3]), 34)
    >>> CombinedFeatures(positions=[], hands=[], velocities=[], directions=[]).n_features  # xi alone
    10
    """

    def __init__(
        self,
        pairs: Pairs = None,
        *,
        singularity_fix: bool = True,
        eps: float = 1e-6,
        positions: Pairs = None,
        hands: Pairs = None,
        velocities: Pairs = None,
        directions: Pairs = None,
        velocity_scale: float = 1.0,
        dtype: torch.dtype = torch.float32,
        device: Union[str, torch.device] = "cpu",
    ) -> None:
        self.dtype = _dtype(dtype)
        self.device = torch.device(device)
        kw = dict(dtype=self.dtype, device=self.device)
        blocks = []
        if not _empty(pairs):
            blocks.append(("limb_diff", LimbDifference(pairs, eps=eps, singularity_fix=singularity_fix, **kw)))
        if not _empty(positions):
            blocks.append(("positions", JointVectors(POSITION_VECTORS if positions is None else positions, **kw)))
        if not _empty(hands):
            blocks.append(("hands", JointVectors(HAND_VECTORS if hands is None else hands, **kw)))
        if not _empty(velocities):
            blocks.append(("velocities", JointVelocities(ARM_VELOCITY_VECTORS if velocities is None else velocities,
                                                         scale=velocity_scale, **kw)))
        if not _empty(directions):
            blocks.append(("directions", JointVectors(BONE_DIRECTIONS if directions is None else directions,
                                                      unit=True, **kw)))
        if not blocks:
            raise ValueError("combined: every block is empty; give at least one of pairs, positions, hands, "
                             "velocities, directions")
        self.blocks = blocks

    @property
    def names(self) -> List[str]:
        """Feature names of all blocks in output order, length N."""
        return [n for _, f in self.blocks for n in f.names]

    @property
    def n_features(self) -> int:
        """Number N of vectors per frame."""
        return sum(f.n_features for _, f in self.blocks)

    def __repr__(self) -> str:
        parts = ", ".join(f"{name}={f.n_features}" for name, f in self.blocks)
        return f"CombinedFeatures(n_features={self.n_features}: {parts})"

    def linear_map(self):
        """All blocks as one :class:`~haul.features.linear_map.LinearMap`, or None when a block
        is not linear (bone directions)."""
        from haul.features.linear_map import linear_map_of, stack

        return stack([linear_map_of(f) for _, f in self.blocks])

    def __call__(self, X: ArrayLike) -> torch.Tensor:
        """All blocks' features of every frame, concatenated on the feature axis.

        Parameters
        ----------
        X : Tensor or ndarray, shape (B, T, 16, 3) or (T, 16, 3)
            Shared-skeleton positions (normally normalised: root-centred, height 1, body heading).

        Returns
        -------
        Tensor, shape (B, T, N, 3) or (T, N, 3)
            In :attr:`dtype` on :attr:`device`.
        """
        X = torch.as_tensor(X).to(device=self.device, dtype=self.dtype)
        _check_positions(X, "combined")
        return torch.cat([f(X) for _, f in self.blocks], dim=-2)


class CombinedArmsFeatures(CombinedFeatures):
    """:class:`CombinedFeatures` with the ``combined_arms`` defaults: ``positions``
    :data:`~haul.features.joints.ARM_POSITION_VECTORS` (15 vectors) and no bone directions,
    10 + 15 + 1 + 4 = 30 features (chosen for ``encoder=fisher`` on MSR Action3D by
    ``experiments/msr_action3d_fisher_explore.py``, leave-one-subject-out on training subjects).
    Arguments as :class:`CombinedFeatures`; ``None`` means these defaults.

    Examples
    --------
    >>> CombinedArmsFeatures().n_features
    30
    """

    def __init__(self, pairs: Pairs = None, *, positions: Pairs = None, directions: Pairs = None, **kw) -> None:
        super().__init__(pairs, positions=ARM_POSITION_VECTORS if positions is None else positions,
                         directions=[] if directions is None else directions, **kw)


def register(reg) -> None:
    """Add :class:`CombinedFeatures` to ``reg.features`` as ``combined`` and
    :class:`CombinedArmsFeatures` as ``combined_arms``."""
    reg.features.add("combined", CombinedFeatures)
    reg.features.add("combined_arms", CombinedArmsFeatures)
