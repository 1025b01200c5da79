"""Forward kinematics of an Acclaim skeleton animated by a motion, vectorised over frames."""
from __future__ import annotations

from typing import Dict, Optional, Sequence

import numpy as np

from haul.data.formats.acclaim.amc import AmcMotion
from haul.data.formats.acclaim.asf import _ROT_DOFS, _TRANS_DOFS, AsfSkeleton
from haul.data.formats.acclaim.rotations import axis_rotation, euler_matrix
from haul.errors import DataFormatError
from haul.skeleton.models import MOCAP31

#: y-up ASF world to haul's z-up world: p_canon = (x, -z, y), a proper rotation (det +1).
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _motion_rotation(vals: np.ndarray, dofs: Sequence[str], angle: float) -> Optional[np.ndarray]:
    """Rotation (T, 3, 3) of the rotational dofs applied in listed order, or None for none."""
    R = None
    for c, d in enumerate(dofs):
        d = d.lower()
        if d in _ROT_DOFS:
            r = axis_rotation(_ROT_DOFS[d], vals[:, c] * angle)
            R = r if R is None else r @ R
    return R


def forward_kinematics(
    asf: AsfSkeleton,
    motion: AmcMotion,
    joints: Optional[Sequence[str]] = None,
    *,
    z_up: bool = True,
) -> np.ndarray:
    """Joint positions of every frame, vectorised over frames.

    Parameters
    ----------
    asf : AsfSkeleton
    motion : AmcMotion
        Values for ``root`` and every animated bone, shape (T, n_dof) each.
    joints : sequence of str, optional
        Output joint order: ``"root"`` and bone names (a bone's joint is its end point).
        Defaults to the ``mocap31`` order.
    z_up : bool
        Convert ASF's y-up frame to haul's z-up frame, ``(x, y, z) -> (x, -z, y)``.

    Returns
    -------
    positions : ndarray, shape (T, J, 3), float64
        Metres; J = 31 for the default ``joints``.  NaN values in the motion give NaN positions
        for the affected bones and their descendants.

    Raises
    ------
    DataFormatError
        When the skeleton lacks a requested joint or the motion lacks an animated bone.
    """
    joints = tuple(MOCAP31.joints if joints is None else joints)
    missing = [j for j in joints if j != "root" and j not in asf.bones]
    if missing:
        raise DataFormatError(asf.path, None, f"skeleton has no bone(s) {', '.join(missing)}; expected bones {', '.join(joints[1:])}")
    T = motion.n_frames
    deg = np.pi / 180.0 if motion.degrees else 1.0
    s = asf.scale

    # root
    rv = motion["root"]
    order = asf.root.order
    trans = np.tile(asf.root.position * s, (T, 1))
    for c, e in enumerate(order):
        if e.startswith("T"):
            trans[:, "XYZ".index(e[1])] += rv[:, c] * s
    M = _motion_rotation(rv, [e.lower() for e in order], deg)
    C = euler_matrix(asf.root.orientation, asf.root.axis)
    L_root = np.broadcast_to(C @ C.T, (T, 3, 3)) if M is None else C @ M @ C.T
    glob: Dict[str, np.ndarray] = {"root": L_root}
    pos: Dict[str, np.ndarray] = {"root": trans}

    for name in asf.order():
        bone = asf.bones[name]
        parent = asf.parents[name]
        Lp = glob[parent]
        M, length, local_t = _bone_motion(bone, motion, T, deg)
        Cb = bone.C
        L = Lp if M is None else Lp @ (Cb @ M @ Cb.T)
        glob[name] = L
        if length is None:
            off = L @ (bone.direction * (bone.length * s))  # (T, 3)
        else:  # a length dof: per-frame offset
            off = np.einsum("tij,tj->ti", L, bone.direction[None, :] * (length * s)[:, None])
        p = pos[parent] + off
        if local_t is not None:  # translation dofs, in the bone's axis frame, not turned by its own motion
            p = p + np.einsum("tij,tj->ti", Lp @ Cb, local_t * s)
        pos[name] = p

    out = np.stack([pos[j] for j in joints], axis=1)
    if z_up:
        out = out @ Y_UP_TO_Z_UP.T
    return out


def _bone_motion(bone, motion: AmcMotion, T: int, deg: float):
    """``(rotation (T, 3, 3) or None, per-frame length (T,) or None, translation (T, 3) or None)``
    of one bone's dofs in ``motion``."""
    name = bone.name
    length = None
    local_t = None
    if not bone.dof:
        return None, None, None
    if name not in motion:
        raise DataFormatError(motion.path, None, f"no values for bone {name!r}; expected a line per frame")
    vals = motion[name]
    M = _motion_rotation(vals, bone.dof, deg)
    for c, d in enumerate(bone.dof):
        if d == "l":
            length = bone.length + vals[:, c]
        elif d in _TRANS_DOFS:
            if local_t is None:
                local_t = np.zeros((T, 3))
            local_t[:, _TRANS_DOFS[d]] = vals[:, c]
    return M, length, local_t
