"""Mapping any skeleton model onto the shared skeleton, and position/size/view normalisation."""
from __future__ import annotations

from typing import Tuple

import numpy as np

from haul.skeleton.models import SHARED, SkeletonModel

CENTER_MODES = ("frame", "first", "none")
SCALE_MODES = ("height", "none")
BODY_FRAMES = ("none", "heading", "first", "frame")


def shared_indices(model: SkeletonModel) -> Tuple[np.ndarray, np.ndarray]:
    """Gather matrix from ``model`` to the shared skeleton.

    Returns
    -------
    W : ndarray, shape (J_shared, J_model)
        Row ``i`` averages the source joints that make shared joint ``i``.
    order : ndarray of int, shape (J_shared,)
        ``arange(J_shared)``, for readability at call sites.
    """
    if model.name == SHARED.name:
        return np.eye(SHARED.n_joints, dtype=np.float32), np.arange(SHARED.n_joints)
    if not model.shared_map:
        raise KeyError(f"skeleton {model.name} has no mapping to the shared skeleton")
    W = np.zeros((SHARED.n_joints, model.n_joints), dtype=np.float32)
    for i, joint in enumerate(SHARED.joints):
        src = model.shared_map[joint]
        names = (src,) if isinstance(src, str) else tuple(src)
        for n in names:
            W[i, model.index(n)] = 1.0 / len(names)
    return W, np.arange(SHARED.n_joints)


def to_shared(positions: np.ndarray, model: SkeletonModel) -> np.ndarray:
    """Joint positions of ``model`` as shared-skeleton positions.

    Parameters
    ----------
    positions : ndarray, shape (T, J_model, 3)

    Returns
    -------
    ndarray, shape (T, 16, 3), float32
    """
    W = _gather_matrix(model)
    return np.matmul(W, np.asarray(positions, dtype=np.float32))  # (16, J) @ (T, J, 3) -> (T, 16, 3)


def shared_sources(model: SkeletonModel) -> np.ndarray:
    """Indices of the joints of ``model`` that make up the shared skeleton (the others, such as
    a Kinect v2's hand tips, are not used), ascending, shape (n,)."""
    return np.flatnonzero(_gather_matrix(model).any(0))


_GATHER: dict = {}


def _gather_matrix(model: SkeletonModel) -> np.ndarray:
    """:func:`shared_indices`' ``W`` of ``model``, built once per model (read-only)."""
    key = (model.name, tuple(model.joints),
           tuple((k, v if isinstance(v, str) else tuple(v)) for k, v in (model.shared_map or {}).items()))
    W = _GATHER.get(key)
    if W is None:
        W, _ = shared_indices(model)
        W.setflags(write=False)
        if len(_GATHER) > 64:
            _GATHER.clear()
        _GATHER[key] = W
    return W


def body_height(shared: np.ndarray) -> float:
    """Body size of a shared-skeleton sequence: median over frames of the ankle-to-head chain.

    The chain is ankle-knee-hip-root-spine-neck-head (mean of both legs), which is independent
    of pose, unlike a bounding box.

    Parameters
    ----------
    shared : ndarray, shape (T, 16, 3)
    """
    j = SHARED.index

    def seg(a: str, b: str) -> np.ndarray:
        return np.linalg.norm(shared[:, j(a)] - shared[:, j(b)], axis=-1)

    legs = 0.5 * (
        seg("ankle_l", "knee_l") + seg("knee_l", "hip_l") + seg("hip_l", "root")
        + seg("ankle_r", "knee_r") + seg("knee_r", "hip_r") + seg("hip_r", "root")
    )
    trunk = seg("root", "spine") + seg("spine", "neck") + seg("neck", "head")
    h = float(np.median(legs + trunk))
    return h if h > 1e-6 else 1.0


def body_axes(shared: np.ndarray) -> np.ndarray:
    """Body frame per frame: x forward, y left (right hip to left hip), z up (root to neck).

    Parameters
    ----------
    shared : ndarray, shape (T, 16, 3)

    Returns
    -------
    R : ndarray, shape (T, 3, 3)
        Columns are the body axes in world coordinates (a rotation matrix per frame).
    """
    j = SHARED.index
    left = shared[:, j("hip_l")] - shared[:, j("hip_r")]
    left = left + (shared[:, j("shoulder_l")] - shared[:, j("shoulder_r")])
    up = shared[:, j("neck")] - shared[:, j("root")]
    up = up / np.maximum(np.sqrt((up * up).sum(-1, keepdims=True)), 1e-9)
    left = left - (left * up).sum(-1, keepdims=True) * up
    left = left / np.maximum(np.sqrt((left * left).sum(-1, keepdims=True)), 1e-9)
    fwd = np.empty_like(left)  # left × up, written out (np.cross is slow on small arrays)
    fwd[..., 0] = left[..., 1] * up[..., 2] - left[..., 2] * up[..., 1]
    fwd[..., 1] = left[..., 2] * up[..., 0] - left[..., 0] * up[..., 2]
    fwd[..., 2] = left[..., 0] * up[..., 1] - left[..., 1] * up[..., 0]
    return np.stack([fwd, left, up], axis=-1)


def _yaw_only(R: np.ndarray) -> np.ndarray:
    """Rotation about world z that turns the body's forward axis (projected) onto +x."""
    fwd = R[:, 0].copy()
    fwd[2] = 0.0
    n = np.linalg.norm(fwd)
    if n < 1e-6:  # lying or leaning: use the left axis instead
        left = R[:, 1].copy()
        left[2] = 0.0
        fwd = np.array([left[1], -left[0], 0.0])
        n = max(np.linalg.norm(fwd), 1e-9)
    c, s = fwd[0] / n, fwd[1] / n
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def body_rotation(reference: np.ndarray, body_frame: str = "heading") -> np.ndarray:
    """The one rotation of :func:`normalise` for ``body_frame`` ``heading`` or ``first``.

    Parameters
    ----------
    reference : ndarray, shape (R, 16, 3), float64
        The reference frames, centred as :func:`normalise` centres them.
    body_frame : {"heading", "first"}

    Returns
    -------
    ndarray, shape (3, 3)
        ``R`` with ``body = world @ R`` for row vectors: the nearest rotation to the mean body
        frame, reduced to a rotation about the vertical for ``heading``.
    """
    return nearest_rotation(body_axes(reference).mean(0), body_frame)


def nearest_rotation(Rm: np.ndarray, body_frame: str = "heading") -> np.ndarray:
    """The rotation nearest to a mean body frame ``Rm`` (3, 3), about the vertical only for
    ``heading`` (:func:`body_rotation`)."""
    u, _, vt = np.linalg.svd(Rm)  # nearest rotation to the mean
    Rm = u @ vt
    return _yaw_only(Rm) if body_frame == "heading" else Rm


def normalise(
    shared: np.ndarray,
    *,
    center: str = "frame",
    scale: str = "height",
    body_frame: str = "heading",
    reference_frames: int = 10,
) -> np.ndarray:
    """Make shared-skeleton positions independent of subject position, size and (optionally) view.

    Parameters
    ----------
    shared : ndarray, shape (T, 16, 3)
        World-frame positions, z up.
    center : {"frame", "first", "none"}
        Subtract the root of every frame, the root of the first frame (keeps the path
        travelled), or nothing.
    scale : {"height", "none"}
        Divide by :func:`body_height` so a body measures 1 from ankle to head.
    body_frame : {"none", "heading", "first", "frame"}
        Express positions in a body frame (origin at the root, axes from hips and spine):
        ``heading`` rotates about the vertical only, so that the subject initially faces +x;
        ``first`` uses the full body frame of the first frames; ``frame`` uses each frame's own.
    reference_frames : int
        Frames averaged to define the ``heading``/``first`` body frame.

    Returns
    -------
    ndarray, shape (T, 16, 3), float32
    """
    if center not in CENTER_MODES:
        raise ValueError(f"center must be one of {CENTER_MODES}, got {center!r}")
    if scale not in SCALE_MODES:
        raise ValueError(f"scale must be one of {SCALE_MODES}, got {scale!r}")
    if body_frame not in BODY_FRAMES:
        raise ValueError(f"body_frame must be one of {BODY_FRAMES}, got {body_frame!r}")
    x = np.asarray(shared, dtype=np.float64)
    root = x[:, SHARED.index("root")]
    if center == "frame":
        x = x - root[:, None]
    elif center == "first":
        x = x - root[:1, None]
    if body_frame != "none":
        if body_frame == "frame":
            R = body_axes(x)
            x = np.einsum("tij,tkj->tki", R.transpose(0, 2, 1), x)
        else:
            x = x @ body_rotation(x[:reference_frames], body_frame)  # row vectors: world -> body is R^T p
    if scale == "height":
        x = x / body_height(np.asarray(shared, dtype=np.float64))
    return x.astype(np.float32)
