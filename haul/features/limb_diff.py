"""Limb-difference features ξ of the paper's Eq. (1) on the shared skeleton.

For three joints ``p1, p2, p3`` that form two adjacent limbs ``p1 -> p2`` (the *preceding*
limb, e.g. the upper arm) and ``p2 -> p3`` (the *subsequent* limb, e.g. the forearm), the
feature is the first limb vector minus the second::

    u1 = p2 - p1            # preceding limb, pointing away from the root
    u2 = p3 - p2            # subsequent limb, pointing away from the root
    xi = u1 - u2 = 2 p2 - p1 - p3

Sign convention
---------------
The paper writes Eq. (1) as ``xi = vec(p2p1) - vec(p3p2)`` and calls ``vec(p2p1)`` "the bone
vector of the upper left arm" and ``vec(p3p2)`` "the bone vector of the lower arm"; Fig. 4
draws both bone vectors (red, blue) in the same proximal-to-distal sense and ξ (green) as
their subtraction, anchored at ``p2``.  haul reads the arrows as *the vector of the limb
named by the two joints*, oriented away from the root, i.e. ``xi = (p2 - p1) - (p3 - p2)``.
(Reading ``vec(AB)`` literally as ``A - B`` gives ``-xi``; every downstream model in haul is
equivariant to this global sign, and the singularity fix below uses the same orientation, so
the choice only fixes the direction the vectors are drawn.)

Singularity fix (Fig. 4)
------------------------
When the two limbs point the same way and have the same length, ``xi`` is zero and carries no
information about the limb direction.  Where ``|xi| < eps`` the feature is replaced by a vector
along the preceding limb with the length of the subsequent limb::

    xi = |u2| * u1 / |u1|

(a preceding limb of zero length leaves ``xi`` unchanged).

Properties: ξ is invariant to translation of the whole body and scales with it
(positions ``s * X`` give ``s * xi``, up to the absolute ``eps`` of the singularity test);
it is computed on shared-skeleton positions (:mod:`haul.skeleton.shared`), normally after
:func:`haul.skeleton.shared.normalise`.
"""
from __future__ import annotations

from typing import List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.mixture.kernels import as_dtype
from haul.skeleton.models import SHARED

__all__ = ["DEFAULT_PAIRS", "CROSS_BODY_PAIRS", "EXTENDED_PAIRS", "LimbDifference", "register"]

#: The ten default limb pairs: trunk (2), arms (2 + 2) and legs (2 + 2).  Each arm and leg
#: contributes the girdle-to-proximal-limb pair (clavicle/upper arm, pelvis/thigh) and the
#: proximal-to-distal pair (upper arm/forearm, thigh/shank).
DEFAULT_PAIRS: Tuple[Tuple[str, str, str], ...] = (
    ("root", "spine", "neck"),
    ("spine", "neck", "head"),
    ("neck", "shoulder_l", "elbow_l"),
    ("shoulder_l", "elbow_l", "wrist_l"),
    ("neck", "shoulder_r", "elbow_r"),
    ("shoulder_r", "elbow_r", "wrist_r"),
    ("root", "hip_l", "knee_l"),
    ("hip_l", "knee_l", "ankle_l"),
    ("root", "hip_r", "knee_r"),
    ("hip_r", "knee_r", "ankle_r"),
)

#: Cross-body pairs (trunk/clavicle).  Not in the default: on MSR Action3D (cross-subject
#: split, odd subjects train, ξ resampled to 20 frames, RBF SVM as a quick proxy) adding them
#: changed accuracy from 51.8 / 56.9 % to 51.1 / 56.2 % (C = 1 / 10), i.e. no gain, while
#: their temporal spread (~0.03 body heights) is like that of the other pairs.
CROSS_BODY_PAIRS: Tuple[Tuple[str, str, str], ...] = (
    ("spine", "neck", "shoulder_l"),
    ("spine", "neck", "shoulder_r"),
)

#: :data:`DEFAULT_PAIRS` followed by :data:`CROSS_BODY_PAIRS`; ``pairs="extended"``.
EXTENDED_PAIRS: Tuple[Tuple[str, str, str], ...] = DEFAULT_PAIRS + CROSS_BODY_PAIRS

_NAMED_PAIRS = {"default": DEFAULT_PAIRS, "extended": EXTENDED_PAIRS}

ArrayLike = Union[torch.Tensor, np.ndarray]


def _validate_pairs(pairs) -> Tuple[Tuple[str, str, str], ...]:
    if pairs is None:
        return DEFAULT_PAIRS
    if isinstance(pairs, str):
        if pairs not in _NAMED_PAIRS:
            raise ValueError(f"limb_diff: pairs must be a list of joint triples or one of {sorted(_NAMED_PAIRS)}, got {pairs!r}")
        return _NAMED_PAIRS[pairs]
    out = []
    valid = SHARED.joints
    for n, triple in enumerate(pairs):
        if isinstance(triple, str) or len(triple) != 3:
            raise ValueError(f"limb_diff: pair {n} must be three joint names [p1, p2, p3], got {triple!r}")
        triple = tuple(str(t) for t in triple)
        bad = [t for t in triple if t not in valid]
        if bad:
            raise ValueError(
                f"limb_diff: pair {n} {list(triple)} names unknown joint(s) {bad}; "
                f"valid shared-skeleton joints: {', '.join(valid)}"
            )
        if len(set(triple)) != 3:
            raise ValueError(f"limb_diff: pair {n} {list(triple)} must name three different joints")
        out.append(triple)
    if not out:
        raise ValueError("limb_diff: pairs must hold at least one joint triple")
    return tuple(out)


class LimbDifference:
    """Limb-difference features ξ (paper Eq. 1) with the Fig. 4 singularity fix.

    Parameters
    ----------
    pairs : sequence of (str, str, str), or {"default", "extended"}, optional
        Joint-name triples ``[p1, p2, p3]`` of the shared skeleton, two adjacent limbs
        ``p1 -> p2`` and ``p2 -> p3``.  ``None`` or ``"default"``: :data:`DEFAULT_PAIRS` (10);
        ``"extended"``: :data:`EXTENDED_PAIRS` (12, adds the cross-body pairs).
    eps : float
        Singularity threshold on ``|xi|`` (same unit as the positions).
    singularity_fix : bool
        Replace near-zero ξ by ``|u2| * u1 / |u1|`` (see the module docstring).
    dtype : torch.dtype
        Output dtype.
    device : str or torch.device
        Output device.

    Attributes
    ----------
    pairs : tuple of (str, str, str), length N
    index : LongTensor, shape (N, 3)
        Shared-skeleton joint indices of ``pairs``.

    Examples
    --------
    >>> f = LimbDifference()
    >>> xi = f(torch.zeros(2, 50, 16, 3))   # (B, T, J, 3) -> (B, T, N, 3)
    >>> xi.shape, f.n_features
    (torch.Size([2, 50, 10, 3]), 10)
    """

    def __init__(
        self,
        pairs: Optional[Union[str, Sequence[Sequence[str]]]] = None,
        *,
        eps: float = 1e-6,
        singularity_fix: bool = True,
        dtype: torch.dtype = torch.float32,
        device: Union[str, torch.device] = "cpu",
    ) -> None:
        self.pairs = _validate_pairs(pairs)
        if not eps >= 0:
            raise ValueError(f"limb_diff: eps must be >= 0, got {eps!r}")
        self.eps = float(eps)
        self.singularity_fix = bool(singularity_fix)
        self.dtype = as_dtype(dtype)
        self.device = torch.device(device)
        self.index = torch.tensor([[SHARED.index(j) for j in t] for t in self.pairs], dtype=torch.long, device=self.device)

    @property
    def names(self) -> List[str]:
        """Feature names ``"p1-p2-p3"``, length N."""
        return ["-".join(t) for t in self.pairs]

    @property
    def n_features(self) -> int:
        """Number N of ξ vectors per frame."""
        return len(self.pairs)

    def __repr__(self) -> str:
        return f"LimbDifference(n_features={self.n_features}, eps={self.eps}, singularity_fix={self.singularity_fix})"

    def linear_map(self):
        """ξ as :class:`~haul.features.linear_map.LinearMap`: ``2 p2 - p1 - p3`` per triple
        (the singularity fix flagged on every row when it is on)."""
        from haul.features.linear_map import LinearMap, pair_rows

        n = self.n_features
        return LinearMap(pair_rows(self.index.cpu().numpy(), (-1.0, 2.0, -1.0), SHARED.n_joints), np.zeros(n, bool),
                         np.full(n, self.singularity_fix), self.eps)

    def __call__(self, X: ArrayLike) -> torch.Tensor:
        """Compute ξ for every frame.

        Parameters
        ----------
        X : Tensor or ndarray, shape (B, T, J, 3) or (T, J, 3)
            Shared-skeleton joint positions, ``J = 16`` in the order of
            :data:`haul.skeleton.models.SHARED`.

        Returns
        -------
        xi : Tensor, shape (B, T, N, 3) or (T, N, 3)
            In :attr:`dtype` on :attr:`device`; NaN positions give NaN features.
        """
        X = torch.as_tensor(X).to(device=self.device, dtype=self.dtype)
        if X.dim() not in (3, 4) or X.shape[-1] != 3 or X.shape[-2] != SHARED.n_joints:
            raise ValueError(
                f"limb_diff: expected shared-skeleton positions of shape (B, T, {SHARED.n_joints}, 3) "
                f"or (T, {SHARED.n_joints}, 3), got {tuple(X.shape)}"
            )
        P = X[..., self.index, :]  # (..., N, 3, 3): joints p1, p2, p3
        p1, p2, p3 = P[..., 0, :], P[..., 1, :], P[..., 2, :]
        u1 = p2 - p1
        u2 = p3 - p2
        xi = u1 - u2
        if self.singularity_fix:
            n_xi = torch.linalg.vector_norm(xi, dim=-1, keepdim=True)
            n1 = torch.linalg.vector_norm(u1, dim=-1, keepdim=True)
            n2 = torch.linalg.vector_norm(u2, dim=-1, keepdim=True)
            fix = u1 * (n2 / n1.clamp_min(torch.finfo(xi.dtype).tiny))
            xi = torch.where((n_xi < self.eps) & (n1 > 0), fix, xi)
        return xi


def register(reg) -> None:
    """Add :class:`LimbDifference` to ``reg.features`` as ``limb_diff``."""
    reg.features.add("limb_diff", LimbDifference)
