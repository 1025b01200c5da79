"""The synthetic generator: forward kinematics."""
from __future__ import annotations

from typing import Dict, Mapping, Optional, Tuple

import numpy as np

from haul.skeleton.models import KINECT20, MOCAP31
from haul.data.synthetic.dofs import _DOF, _SIDES, _SIGN
from haul.data.synthetic.body import Body


def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(a.shape + (3, 3))


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(a.shape + (3, 3))


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(a.shape + (3, 3))


def _rot_log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices, (T,3,3) -> (T,3) (angles below pi)."""
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    axis = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1)
    sin = np.sin(theta)
    scale = np.where(sin > 1e-8, theta / (2.0 * np.maximum(sin, 1e-8)), 0.5)
    return axis * scale[:, None]


def _rot_exp(v: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors (Rodrigues), (T,3) -> (T,3,3)."""
    theta = np.linalg.norm(v, axis=-1)
    k = v / np.maximum(theta, 1e-12)[:, None]
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _apply(R: np.ndarray, v) -> np.ndarray:
    """R (T,3,3) times a fixed vector (3,) or per-frame vectors (T,3)."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        return R @ v
    return np.einsum("tij,tj->ti", R, v)


def forward_kinematics(body: Body, angles: np.ndarray, anchor: Optional[str] = "both") -> Dict[str, np.ndarray]:
    """Joint positions of the internal body model from joint-angle curves.

    The body frame has x forward, y left and z up; the floor is z = 0.  The pelvis height is
    set so that the lowest foot point touches the floor (plus ``flight``), and horizontally
    so that the ``anchor`` foot (or the mean of both) keeps its initial place; planted legs
    (``plant_*``) then reach, by inverse kinematics, for the spot their ankle started on.

    Parameters
    ----------
    body : Body
    angles : ndarray, shape (T, len(DOFS))
        As returned by :func:`joint_angles`.
    anchor : {"both", "l", "r", None}

    Returns
    -------
    joints : dict of str to ndarray, shape (T, 3)
        ``root, lowerback, upperback, thorax, lowerneck, upperneck, headc, headtop`` and per
        side ``s`` in ``l, r``: ``hip_s, knee_s, ankle_s, heel_s, ball_s, toe_s, shoulder_s,
        elbow_s, wrist_s, handbase_s, hand_s, fingers_s, thumb_s``.
    """
    T = angles.shape[0]
    a = np.deg2rad(angles)
    A = lambda name: a[:, _DOF[name]]  # noqa: E731
    J: Dict[str, np.ndarray] = {}
    feet: Dict[str, Dict[str, np.ndarray]] = {}  # foot points relative to the ankle
    bend: Dict[str, np.ndarray] = {}
    R_p, R_t = _trunk(J, body.lengths, A, T)
    for s in _SIDES:
        _arm(J, body.lengths, A, s, R_t)
        feet[s], bend[s] = _leg(J, body, A, angles, s, R_p)
    J, lowest, offset = _place_on_floor(J, feet, angles, anchor)
    for s in _SIDES:
        _plant(J, body.lengths, angles, s, feet[s], bend[s], lowest[s][0] + offset[0, 2])
    return J


_UP = np.array([0.0, 0.0, 1.0])


def _trunk(J: Dict[str, np.ndarray], L, A, T: int):
    """Pelvis -> (lower back, upper back: rigid with the pelvis) -> bend at the upper back -> neck, head.

    Fills ``J`` in place; returns the pelvis and thorax rotations, shape (T, 3, 3) each.
    """
    up = _UP
    R_p = _rz(A("pelvis_yaw")) @ _ry(A("pelvis_pitch")) @ _rx(-A("pelvis_roll"))
    J["root"] = np.zeros((T, 3))
    J["lowerback"] = _apply(R_p, L["lowerback"] * up)
    J["upperback"] = J["lowerback"] + _apply(R_p, L["upperback"] * up)
    R_t = R_p @ _rz(A("spine_yaw")) @ _ry(A("spine_pitch")) @ _rx(-A("spine_roll"))
    J["thorax"] = J["upperback"] + _apply(R_t, L["thorax"] * up)
    # neck and head: one rotation at the thorax (rigid above it)
    R_n = R_t @ _rz(A("neck_yaw")) @ _ry(A("neck_pitch")) @ _rx(-A("neck_roll"))
    J["lowerneck"] = J["thorax"] + _apply(R_n, L["lowerneck"] * up)
    J["upperneck"] = J["lowerneck"] + _apply(R_n, L["upperneck"] * up)
    J["headc"] = J["upperneck"] + _apply(R_n, L["head"] * up)
    J["headtop"] = J["upperneck"] + _apply(R_n, 2.0 * L["head"] * up)
    return R_p, R_t


def _arm(J: Dict[str, np.ndarray], L, A, s: str, R_t: np.ndarray) -> None:
    """Clavicle (elevation about the forward axis), shoulder, elbow, wrist, hand of side ``s``, in place."""
    sg, down = _SIGN[s], -_UP
    R_c = R_t @ _rx(sg * A(f"clav_{s}"))
    J[f"shoulder_{s}"] = J["thorax"] + _apply(R_c, [-L["clav_back"], sg * L["clav_w"], -L["clav_drop"]])
    R_ua = R_t @ _ry(-A(f"sh_flex_{s}")) @ _rx(sg * A(f"sh_abd_{s}")) @ _rz(-sg * A(f"sh_rot_{s}"))
    J[f"elbow_{s}"] = J[f"shoulder_{s}"] + _apply(R_ua, L["upper_arm"] * down)
    R_fa = R_ua @ _ry(-A(f"elbow_{s}"))
    J[f"wrist_{s}"] = J[f"elbow_{s}"] + _apply(R_fa, L["forearm"] * down)
    R_h = R_fa @ _ry(-A(f"wrist_{s}"))
    J[f"handbase_{s}"] = J[f"wrist_{s}"] + _apply(R_h, L["wrist"] * down)
    J[f"hand_{s}"] = J[f"handbase_{s}"] + _apply(R_h, L["hand"] * down)
    J[f"fingers_{s}"] = J[f"hand_{s}"] + _apply(R_h, L["fingers"] * np.array([0.2, 0.0, -0.98]))
    J[f"thumb_{s}"] = J[f"handbase_{s}"] + _apply(R_h, L["thumb"] * np.array([0.6, -0.1 * sg, -0.79]))


def _leg(J: Dict[str, np.ndarray], body: Body, A, angles: np.ndarray, s: str, R_p: np.ndarray):
    """Hip, knee, ankle of side ``s`` (in place); returns its foot points relative to the ankle and
    the way the knee bends, shape (T, 3)."""
    L, sg, down = body.lengths, _SIGN[s], -_UP
    # thigh orientation relative to the upright body, hip joint on the pelvis
    J[f"hip_{s}"] = _apply(R_p, [0.0, sg * L["hip_w"], -L["hip_drop"]])
    R_th = _ry(-A(f"hip_flex_{s}")) @ _rx(sg * A(f"hip_abd_{s}")) @ _rz(sg * A(f"hip_rot_{s}"))
    J[f"knee_{s}"] = J[f"hip_{s}"] + _apply(R_th, L["thigh"] * down)
    R_sh = R_th @ _ry(A(f"knee_{s}"))
    J[f"ankle_{s}"] = J[f"knee_{s}"] + _apply(R_sh, L["shin"] * down)
    bend = _apply(R_th, [1.0, 0.0, 0.0])
    # a flat foot is level with its initial heading; a free one follows the shin and the
    # ankle angle; in between, the rotations are interpolated
    level = np.arctan2(R_sh[0, 2, 0], R_sh[0, 2, 2])  # plantar flexion making the foot level
    fwd = R_sh[0] @ _ry(np.array(level)) @ np.array([1.0, 0.0, 0.0])
    R_level = _rz(np.array(np.arctan2(fwd[1], fwd[0])))
    R_free = R_sh @ _ry(A(f"ankle_{s}"))
    w = angles[:, _DOF[f"flat_{s}"]]
    R_f = R_free @ _rot_exp(w[:, None] * _rot_log(np.swapaxes(R_free, 1, 2) @ R_level))
    foot = {"heel": _apply(R_f, [-L["heel"], 0.0, -L["ankle_h"]]), "ball": _apply(R_f, [L["ball"], 0.0, -L["ankle_h"]])}
    foot["toe"] = foot["ball"] + _apply(R_f, [L["toes"], 0.0, 0.006 * body.height])
    return foot, bend


def _place_on_floor(J: Dict[str, np.ndarray], feet, angles: np.ndarray, anchor: Optional[str]):
    """Move the body so that its lowest foot point is on the floor and the anchor foot keeps its place.

    Returns the moved joints, the lowest foot point per side before the move, shape (T,), and
    the offset, shape (T, 3).
    """
    T = angles.shape[0]
    lowest = {s: np.min([J[f"ankle_{s}"][:, 2] + p[:, 2] for p in feet[s].values()], axis=0) for s in _SIDES}
    offset = np.zeros((T, 3))
    offset[:, 2] = -np.minimum(lowest["l"], lowest["r"]) + angles[:, _DOF["flight"]]
    if anchor is not None:
        sides = _SIDES if anchor == "both" else (anchor,)
        foot = np.mean([J[f"ankle_{s}"][:, :2] for s in sides], axis=0)
        offset[:, :2] = foot[:1] - foot
    return {k: v + offset for k, v in J.items()}, lowest, offset


def _plant(J: Dict[str, np.ndarray], L, angles: np.ndarray, s: str, foot, bend: np.ndarray, drop: float) -> None:
    """Planted leg of side ``s``: two-link inverse kinematics keeping the ankle where it stood at
    the start (its lowest point ``drop`` above the floor then); foot points follow the ankle, in place."""
    w = angles[:, _DOF[f"plant_{s}"]][:, None]
    hip, knee, ankle = J[f"hip_{s}"], J[f"knee_{s}"], J[f"ankle_{s}"]
    if w.max() > 0:
        fixed = ankle[0].copy()
        fixed[2] -= drop  # this foot's lowest point on the floor
        target = w * fixed + (1.0 - w) * ankle
        knee, ankle = _two_link(hip, target, knee - hip + 1e-3 * bend, L["thigh"], L["shin"])
        J[f"knee_{s}"], J[f"ankle_{s}"] = knee, ankle
    for p, off in foot.items():
        J[f"{p}_{s}"] = ankle + off


def _two_link(hip: np.ndarray, target: np.ndarray, pole: np.ndarray, l1: float, l2: float):
    """Knee and ankle of a thigh-shin chain from ``hip`` reaching for ``target``.

    Parameters
    ----------
    hip, target : ndarray, shape (T, 3)
    pole : ndarray, shape (T, 3)
        Direction (from the hip) the knee points to, e.g. the forward-kinematics knee.
    l1, l2 : float
        Thigh and shin lengths.

    Returns
    -------
    knee, ankle : ndarray, shape (T, 3)
        Bone lengths exactly ``l1`` and ``l2``; an out-of-reach target is approached along the
        hip-target line.
    """
    v = target - hip
    d = np.linalg.norm(v, axis=-1, keepdims=True)
    u = v / np.maximum(d, 1e-12)
    d = np.clip(d, abs(l1 - l2) + 1e-9, l1 + l2)
    x = (l1 * l1 - l2 * l2 + d * d) / (2.0 * d)
    y = np.sqrt(np.maximum(l1 * l1 - x * x, 0.0))
    n = pole - (pole * u).sum(-1, keepdims=True) * u
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    knee = hip + x * u + y * n
    ankle = hip + d * u
    return knee, ankle


#: Internal joint for each joint of the output layouts.
_LAYOUT_JOINTS: Dict[str, Tuple[str, ...]] = {
    "mocap31": tuple(
        {
            "root": "root", "lowerback": "lowerback", "upperback": "upperback", "thorax": "thorax",
            "lowerneck": "lowerneck", "upperneck": "upperneck", "head": "headtop",
            **{f"{s}{n}": f"{m}_{s}" for s in _SIDES for n, m in (
                ("hipjoint", "hip"), ("femur", "knee"), ("tibia", "ankle"), ("foot", "ball"), ("toes", "toe"),
                ("clavicle", "shoulder"), ("humerus", "elbow"), ("radius", "wrist"), ("wrist", "handbase"),
                ("hand", "hand"), ("fingers", "fingers"), ("thumb", "thumb"))},
        }[j]
        for j in MOCAP31.joints
    ),
    "kinect20": tuple(
        {
            "hip_center": "root", "spine": "upperback", "shoulder_center": "thorax", "head": "headc",
            **{f"{n}_{side}": f"{m}_{s}" for s, side in (("l", "left"), ("r", "right")) for n, m in (
                ("shoulder", "shoulder"), ("elbow", "elbow"), ("wrist", "wrist"), ("hand", "hand"),
                ("hip", "hip"), ("knee", "knee"), ("ankle", "ankle"), ("foot", "ball"))},
        }[j]
        for j in KINECT20.joints
    ),
}


def _layout_positions(J: Mapping[str, np.ndarray], layout: str) -> np.ndarray:
    return np.stack([J[n] for n in _LAYOUT_JOINTS[layout]], axis=1)
