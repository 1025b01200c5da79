"""Rotation matrices from axis angles and Euler angles, as the Acclaim formats use them."""
from __future__ import annotations

import numpy as np


def axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about one coordinate axis.

    Parameters
    ----------
    axis : {0, 1, 2}
        x, y or z.
    angle : ndarray, shape (...)
        Radians.

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
    """
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def euler_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Rotation from Euler angles applied in the order of ``order``'s letters.

    Parameters
    ----------
    angles : ndarray, shape (..., len(order))
        Radians; ``angles[..., k]`` is the rotation about axis ``order[k]``.
    order : str
        E.g. ``"XYZ"``, which gives ``Rz . Ry . Rx`` (X applied first).

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
    """
    angles = np.asarray(angles, dtype=np.float64)
    R = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for k, letter in enumerate(order.upper()):
        R = axis_rotation("XYZ".index(letter), angles[..., k]) @ R
    return R
