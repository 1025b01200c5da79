"""Reports of a playback: tracking error, limit and velocity violations, coupling, FK agreement.

Every function returns a JSON-serialisable dict (for ``metrics.json`` under ``robot``).
"""
from __future__ import annotations

from typing import Any, Dict, Sequence

import numpy as np

from haul.playback.skeleton import as_float64

__all__ = ["error_stats", "limit_violations", "velocity_report", "coupling_report", "fk_check", "FK_CHECK_LINKS"]

#: Links whose positions are compared between DART and the robot's own forward kinematics.
FK_CHECK_LINKS = ("Head", "l_wrist", "r_wrist", "l_gripper", "r_gripper", "l_ankle", "r_ankle", "l_sole", "r_sole")


def error_stats(err: np.ndarray, names: Sequence[str]) -> Dict[str, Any]:
    """Absolute error (T, n) -> mean/max/RMS overall, per joint, worst frame and joint."""
    if err.size == 0:
        return {"mean_rad": 0.0, "max_rad": 0.0, "rms_rad": 0.0, "worst_joint": None, "worst_frame": None,
                "per_joint": {}}
    t, j = np.unravel_index(int(np.argmax(err)), err.shape)
    return {
        "mean_rad": float(err.mean()),
        "max_rad": float(err.max()),
        "rms_rad": float(np.sqrt(np.mean(err ** 2))),
        "worst_joint": str(names[j]),
        "worst_frame": int(t),
        "per_joint": {str(n): {"mean_rad": float(err[:, k].mean()), "max_rad": float(err[:, k].max())}
                      for k, n in enumerate(names)},
    }


def limit_violations(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, names: Sequence[str], tol: float) -> Dict[str, Any]:
    """Angles of ``q`` (T, n) beyond ``[lo, hi]`` by more than ``tol`` radians."""
    excess = np.maximum(lo[None] - q, q - hi[None])  # > 0 outside
    bad = excess > tol
    out: Dict[str, Any] = {"count": int(bad.sum()), "worst_rad": float(max(0.0, excess.max())) if excess.size else 0.0,
                           "worst_joint": None, "worst_frame": None, "tolerance_rad": float(tol)}
    if bad.any():
        t, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
        out["worst_joint"], out["worst_frame"] = str(names[j]), int(t)
        out["per_joint"] = {str(n): int(bad[:, k].sum()) for k, n in enumerate(names) if bad[:, k].any()}
    return out


def velocity_report(commanded: np.ndarray, fps: float, vlim: np.ndarray, names: Sequence[str]) -> Dict[str, Any]:
    """Frame-to-frame speeds of ``commanded`` (T, n) above the velocity limits ``vlim`` (n,)."""
    T = commanded.shape[0]
    vel = np.abs(np.diff(commanded, axis=0)) * fps if T > 1 else np.zeros((0, commanded.shape[1]))
    over = vel > vlim[None] + 1e-9
    out: Dict[str, Any] = {"count": int(over.sum()), "max_required_rad_s": float(vel.max()) if vel.size else 0.0}
    if vel.size:
        t_, j_ = np.unravel_index(int(np.argmax(vel / vlim[None])), vel.shape)
        out.update(worst_joint=str(names[j_]), worst_frame=int(t_), worst_ratio=float(vel[t_, j_] / vlim[j_]))
    return out


def coupling_report(robot, R: np.ndarray, didx: Dict[str, int], mimic) -> Dict[str, Any]:
    """Largest difference between each coupled follower and its leader in the reached dofs ``R``."""
    out = {}
    for f, lead in dict(getattr(robot, "coupling", {}) or {}).items():
        if f in didx and lead in didx:
            out[f] = {"leader": lead, "max_diff_rad": float(np.abs(R[:, didx[f]] - R[:, didx[lead]]).max()),
                      "dart_mimic": f in mimic}
    return out


def fk_check(skel, robot, R_full: np.ndarray, reached: np.ndarray, max_frames: int = 25) -> Dict[str, Any]:
    """Largest distance (m) between DART's and the robot's positions of a few links (torso frame).

    At most ``max_frames`` frames, evenly spaced, are compared (it checks the model, not the motion).
    """
    if not hasattr(robot, "transforms"):
        return {"max_m": None, "links": [], "reason": "the robot has no transforms()"}
    idx = np.unique(np.round(np.linspace(0, R_full.shape[0] - 1, min(max_frames, R_full.shape[0]))).astype(int))
    R_full, reached = R_full[idx], reached[idx]
    links = [l for l in FK_CHECK_LINKS if skel.getBodyNode(l) is not None]
    try:
        tf = robot.transforms(reached)
    except Exception as exc:  # noqa: BLE001 - a report, not a failure
        return {"max_m": None, "links": [], "reason": f"robot.transforms failed: {exc}"}
    links = [l for l in links if l in tf]
    if not links:
        return {"max_m": None, "links": [], "reason": "no common link"}
    root = skel.getRootBodyNode()
    worst = 0.0
    for t in range(R_full.shape[0]):
        skel.setPositions(R_full[t])
        inv = np.linalg.inv(np.asarray(root.getWorldTransform().matrix()))
        for l in links:
            p = np.asarray(skel.getBodyNode(l).getWorldTransform().translation())
            p = inv[:3, :3] @ p + inv[:3, 3]  # torso frame (identity for a welded torso)
            worst = max(worst, float(np.linalg.norm(p - as_float64(tf[l][t, :3, 3]))))
    return {"max_m": worst, "links": links, "frames": int(len(idx))}
