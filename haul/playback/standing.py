"""A free-standing robot in DART: floating base, box feet on a ground plane, balance monitoring.

* :func:`build_world` -- a floating-base skeleton plus a ground plane (a welded box whose top is
  ``z = 0``), box feet with collision and friction, DART's own collision detector, gravity.
* :func:`place_on_ground` -- set the floating base so that the stance foot is level and the lowest
  foot corner touches the ground.
* :class:`BalanceMonitor` -- per frame: torso tilt from the vertical, pelvis height, foot slip;
  the fall test (tilt beyond ``fall_tilt_deg`` or the pelvis below ``fall_height_ratio`` of its
  start height).
* :data:`NEUTRAL_STANCE` -- the posture the robot stands in before a motion (knees bent, hip,
  knee and ankle pitch summing to 0 so that the torso is upright with flat feet; arms down).

Foot slip is the horizontal distance a foot travels between consecutive frames while it lies flat
on the ground (all four sole corners within ``contact_height`` of it), summed over the playback (a
path length: back-and-forth jitter adds up); foot drift is the distance between where a foot
first and last lay flat.
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from haul.playback.skeleton import dart

__all__ = ["NEUTRAL_STANCE", "FOOT_LINKS", "FOOT_BOX", "build_world", "place_on_ground", "BalanceMonitor",
           "stance_vector"]

#: Posture before a motion (radians; hands: opening), haul's choice after NAOqi's "StandInit".
NEUTRAL_STANCE: Dict[str, float] = {
    "HeadYaw": 0.0, "HeadPitch": 0.0,
    "LShoulderPitch": 1.4, "LShoulderRoll": 0.2, "LElbowYaw": -1.2, "LElbowRoll": -0.5, "LWristYaw": 0.0, "LHand": 0.3,
    "RShoulderPitch": 1.4, "RShoulderRoll": -0.2, "RElbowYaw": 1.2, "RElbowRoll": 0.5, "RWristYaw": 0.0, "RHand": 0.3,
    "LHipYawPitch": 0.0, "LHipRoll": 0.0, "LHipPitch": -0.45, "LKneePitch": 0.7, "LAnklePitch": -0.25,
    "LAnkleRoll": 0.0,
    "RHipYawPitch": 0.0, "RHipRoll": 0.0, "RHipPitch": -0.45, "RKneePitch": 0.7, "RAnklePitch": -0.25,
    "RAnkleRoll": 0.0,
}
#: Links that carry the feet (NAO: the ankle-roll links).
FOOT_LINKS: Tuple[str, str] = ("l_ankle", "r_ankle")
#: Foot box: size (x, y, z) and centre in the ankle link's frame, metres.  The bottom face is the
#: sole (``DIMENSIONS["sole"]``, 45.11 mm below the ankle); 160 x 88 mm, 20 mm forward of the ankle.
FOOT_BOX: Tuple[Tuple[float, float, float], Tuple[float, float, float]] = ((0.16, 0.088, 0.02), (0.02, 0.0, -0.03511))
#: Links whose mean height is the pelvis height.
PELVIS_LINKS: Tuple[str, str] = ("LPelvis", "RPelvis")


def stance_vector(init: np.ndarray, didx: Dict[str, int], stance: Optional[Dict[str, float]] = None) -> np.ndarray:
    """``init`` (n_dofs,) with the stance's joints set (default :data:`NEUTRAL_STANCE`)."""
    q = np.array(init, dtype=np.float64)
    for nm, v in (NEUTRAL_STANCE if stance is None else stance).items():
        if nm in didx:
            q[didx[nm]] = float(v)
    return q


def _shape(body, shape, centre: Sequence[float], friction: float) -> None:
    dp = dart()
    sn = body.createShapeNode(shape)
    tf = dp.math.Isometry3()
    tf.set_translation(np.asarray(centre, dtype=np.float64))
    sn.setRelativeTransform(tf)
    sn.createVisualAspect()
    sn.createCollisionAspect()
    sn.createDynamicsAspect().setFrictionCoeff(float(friction))


def build_world(skel, *, friction: float = 0.8, gravity: bool = True):
    """A world with ``skel`` (floating base), box feet and a ground plane at ``z = 0``.

    Returns
    -------
    dartpy.simulation.World
    """
    dp = dart()
    size, centre = FOOT_BOX
    for link in FOOT_LINKS:
        body = skel.getBodyNode(link)
        if body is None:
            raise ValueError(f"standing playback: the robot has no foot link {link!r}")
        _shape(body, dp.dynamics.BoxShape(np.array(size)), centre, friction)
    ground = dp.dynamics.Skeleton("ground")
    _, gbody = ground.createWeldJointAndBodyNodePair()
    _shape(gbody, dp.dynamics.BoxShape(np.array([10.0, 10.0, 0.1])), (0.0, 0.0, -0.05), friction)
    world = dp.simulation.World()
    world.setGravity(np.array([0.0, 0.0, -9.81 if gravity else 0.0]))
    world.addSkeleton(skel)
    world.addSkeleton(ground)
    world.getConstraintSolver().setCollisionDetector(dp.collision.DARTCollisionDetector())
    return world


def _corners(body) -> np.ndarray:
    """World positions (4, 3) of a foot box's bottom corners."""
    (sx, sy, sz), (cx, cy, cz) = FOOT_BOX
    local = np.array([[cx + a * sx / 2, cy + b * sy / 2, cz - sz / 2, 1.0] for a in (-1, 1) for b in (-1, 1)])
    return (np.asarray(body.getWorldTransform().matrix()) @ local.T).T[:, :3]


def place_on_ground(skel, q: np.ndarray, clearance: float = 1e-4) -> np.ndarray:
    """Set ``q``'s floating-base dofs (the first 6) so that the stance foot is level on the ground.

    The stance foot is the lower one in the torso frame (the left one when both are level).

    Parameters
    ----------
    q : ndarray, shape (n_dofs,)
        Joint positions; the base dofs are overwritten.

    Returns
    -------
    ndarray, shape (n_dofs,)
    """
    dp = dart()
    q = np.array(q, dtype=np.float64)
    q[:6] = 0.0
    skel.setPositions(q)
    # the stance foot: the lower one in the torso frame (the left one when level)
    low_z = [_corners(skel.getBodyNode(l))[:, 2].min() for l in FOOT_LINKS]
    stance = FOOT_LINKS[1] if low_z[1] < low_z[0] - 1e-3 else FOOT_LINKS[0]
    foot = np.asarray(skel.getBodyNode(stance).getWorldTransform().rotation())
    tf = dp.math.Isometry3()
    tf.set_rotation(foot.T)  # torso orientation that makes the foot level
    q[:6] = dp.dynamics.FreeJoint.convertToPositions(tf)
    skel.setPositions(q)
    low = min(_corners(skel.getBodyNode(l))[:, 2].min() for l in FOOT_LINKS)
    q[5] -= low - clearance
    skel.setPositions(q)
    return q


class BalanceMonitor:
    """Watch a standing skeleton once per frame: torso tilt, pelvis height, foot slip, falls.

    Parameters
    ----------
    skel : dartpy.dynamics.Skeleton
        Floating base, placed on the ground.
    fall_tilt_deg : float
        A torso tilt (from the vertical) beyond this is a fall.
    fall_height_ratio : float
        A pelvis height below this fraction of its start height is a fall.
    contact_height : float
        Metres above the ground within which a sole corner touches it.
    """

    def __init__(self, skel, *, fall_tilt_deg: float = 45.0, fall_height_ratio: float = 0.5,
                 contact_height: float = 0.003) -> None:
        self.skel = skel
        self.torso = skel.getRootBodyNode()
        self.feet = [skel.getBodyNode(l) for l in FOOT_LINKS]
        self.pelvis = [skel.getBodyNode(l) for l in PELVIS_LINKS if skel.getBodyNode(l) is not None] or [self.torso]
        self.fall_tilt = math.radians(float(fall_tilt_deg))
        self.fall_ratio = float(fall_height_ratio)
        self.contact_height = float(contact_height)
        self.h0 = self._pelvis_height()
        self.max_tilt = 0.0
        self.min_height = self.h0
        self.slip = [0.0 for _ in self.feet]
        self._last: List[Optional[np.ndarray]] = [None for _ in self.feet]
        self._first_flat: List[Optional[np.ndarray]] = [None for _ in self.feet]
        self._last_flat: List[Optional[np.ndarray]] = [None for _ in self.feet]
        self.fell_at: Optional[int] = None
        self.reason: Optional[str] = None
        self.frames = 0

    def _pelvis_height(self) -> float:
        return float(np.mean([b.getWorldTransform().translation()[2] for b in self.pelvis]))

    def tilt(self) -> float:
        """Torso tilt from the vertical, radians."""
        R = np.asarray(self.torso.getWorldTransform().rotation())
        return float(math.acos(max(-1.0, min(1.0, R[2, 2]))))

    def update(self, frame: int) -> bool:
        """Record the skeleton's state as frame ``frame``; True when the robot has (now) fallen."""
        self.frames += 1
        tilt, h = self.tilt(), self._pelvis_height()
        self.max_tilt, self.min_height = max(self.max_tilt, tilt), min(self.min_height, h)
        for k, body in enumerate(self.feet):
            c = _corners(body)
            flat = bool(np.all(c[:, 2] < self.contact_height))
            xy = c[:, :2].mean(axis=0)
            if flat and self._last[k] is not None:
                self.slip[k] += float(np.linalg.norm(xy - self._last[k]))
            self._last[k] = xy if flat else None
            if flat:
                self._last_flat[k] = xy
                if self._first_flat[k] is None:
                    self._first_flat[k] = xy
        if self.fell_at is None:
            if tilt > self.fall_tilt:
                self.fell_at, self.reason = frame, f"torso tilt {math.degrees(tilt):.1f} deg > {math.degrees(self.fall_tilt):g}"
            elif h < self.fall_ratio * self.h0:
                self.fell_at, self.reason = frame, (f"pelvis height {h:.3f} m < {self.fall_ratio:g} x start "
                                                    f"{self.h0:.3f} m")
        return self.fell_at is not None

    def report(self, fps: float, first_motion_frame: int = 0) -> Dict[str, Any]:
        """JSON-serialisable summary; frames before ``first_motion_frame`` are settling and lead-in."""
        fell = self.fell_at is not None
        return {
            "fell": fell,
            "fall_reason": self.reason,
            "fall_time_s": (self.fell_at - first_motion_frame) / fps if fell else None,
            "fell_during_lead_in": bool(fell and self.fell_at < first_motion_frame),
            "max_torso_tilt_deg": math.degrees(self.max_tilt),
            "pelvis_height_start_m": self.h0,
            "pelvis_height_min_m": self.min_height,
            "foot_slip_m": max(self.slip),
            "foot_slip_per_foot_m": {l: s for l, s in zip(FOOT_LINKS, self.slip)},
            "foot_drift_m": max((float(np.linalg.norm(b - a)) for a, b in zip(self._first_flat, self._last_flat)
                                 if a is not None), default=0.0),
        }
