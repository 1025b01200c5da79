"""Make an IK joint trajectory something a real, standing NAO can do, and check that it is.

:func:`make_feasible` runs, on joint angles from the IK and the human motion they follow:

1. **balance** (:func:`haul.robots.balance.plant`): feet planted, CoM over the support, a kick
   on the stance foot; jumps, hops and lying get a documented adaptation and a flag;
2. **self-collision** (:class:`haul.robots.collision.SelfCollision`): colliding frames corrected
   (arms and head; a lifted leg against the stance leg), counted with FCL before and after;
3. **speed** (:func:`haul.robots.timing.retime`): toppra retiming under the URDF velocity limits
   and the acceleration limits of :func:`haul.robots.timing.acceleration_limits`, never faster
   than ``speed`` times the original, starting and ending at rest, resampled;
4. **the gate**: the exported keyframes are checked again -- positions against the limits
   (and the reference URDF's when given, to 1e-6 rad), velocity, acceleration, frame-to-frame
   jumps, self-collision (FCL) and the CoM margin.  What still fails is corrected once more
   (collisions) and, if it still fails, flagged: ``report["ok"]`` is false and every flag names
   the check and the reason.  Nothing is dropped silently.

The report (a dict, for ``metrics.json`` ``robot.classes[<class>].feasibility`` and the
exported file's metadata) holds the counts before (``None`` with ``report_before: false``) and after, the keypoint error of the IK
before and after the constraints, the durations and the flags.
"""
from __future__ import annotations

import math
import os
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np
import torch

from haul.robots import balance as _balance
from haul.robots import timing as _timing
from haul.robots.collision import SelfCollision

#: Options (``robot.feasibility`` in the config) with their defaults.
DEFAULTS: Dict[str, Any] = {
    "enabled": True,  # false: export the IK as it is (the gate still reports)
    "balance": True,  # feet planted, CoM over the support
    "collision": True,  # correct self-collisions
    "retime": True,  # retime under velocity/acceleration limits
    "com_margin_m": 0.01,  # the CoM projection keeps this distance to the support polygon's edges
    "collision_margin_m": 0.01,  # clearance the collision correction aims for
    "accel_fraction": _timing.ACCEL_FRACTION,  # a_max = fraction * effort / I_max
    "max_tilt_deg": _balance.MAX_TILT_DEG,  # torso tilt played with the feet planted
    "smooth_frames": 1.5,  # Gaussian low-pass (sigma, frames) of the IK angles before the constraints (0: none)
    # class names that say the feet leave the ground (a hop in place looks like a squat in
    # root-centred data): both feet stay planted, with a flag
    "airborne_classes": ["hop", "jump"],
    "report_before": True,  # also check the IK output as it came (the "before" counts of the report)
    "reference_urdf": "",  # limits to check against (default: $HAUL_SHARED/reference/nao/nao_V50_core_nomesh.urdf if present)
}


def check_options(opts: Optional[Mapping[str, Any]], key: str = "feasibility") -> Dict[str, Any]:
    """``opts`` merged over :data:`DEFAULTS`; unknown keys raise ``ValueError`` naming them."""
    out = dict(DEFAULTS)
    for k, v in dict(opts or {}).items():
        if k not in DEFAULTS:
            raise ValueError(f"{key}.{k}: unknown option; known: {', '.join(DEFAULTS)}")
        out[k] = v
    for k in ("com_margin_m", "collision_margin_m", "accel_fraction", "max_tilt_deg", "smooth_frames"):
        try:
            out[k] = float(out[k])
        except (TypeError, ValueError):
            raise ValueError(f"{key}.{k}: expected a number, got {out[k]!r}") from None
        if not out[k] >= 0 or not math.isfinite(out[k]):
            raise ValueError(f"{key}.{k}: must be >= 0, got {out[k]!r}")
    return out


def reference_limits(path: Optional[str] = None) -> Optional[Dict[str, Tuple[float, float, float]]]:
    """Joint -> (lower, upper, velocity) from a URDF (parsed as XML, nothing executed).

    ``path`` empty: ``$HAUL_SHARED/reference/nao/nao_V50_core_nomesh.urdf`` when it exists, else
    None.
    """
    if not path:
        shared = os.environ.get("HAUL_SHARED")
        if not shared:
            return None
        p = Path(shared) / "reference" / "nao" / "nao_V50_core_nomesh.urdf"
        if not p.is_file():
            return None
    else:
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"robot.feasibility.reference_urdf: no such file {str(p)!r}")
    out = {}
    for j in ET.parse(p).getroot().iter("joint"):
        lim = j.find("limit")
        if lim is not None and j.get("type") == "revolute":
            out[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")), float(lim.get("velocity", "inf")))
    return out


def _stance_at(support, x: float) -> str:
    """Planned support at fractional keyframe ``x``: single support only where both neighbours
    are (between phases the swing foot is still planted)."""
    a, b = support[int(math.floor(x))], support[min(int(math.ceil(x)), len(support) - 1)]
    return a if a == b else "double" if "double" in (a, b) else a


class Feasibility:
    """The feasibility stage of one robot (models built once, reused for every class).

    Parameters
    ----------
    robot : NaoRobot
    options : mapping, optional
        See :data:`DEFAULTS`.
    speed : float
        ``robot.speed``: at most this fraction of the original speed (1: never faster; 0.5: half).
    """

    def __init__(self, robot, options: Optional[Mapping[str, Any]] = None, speed: float = 1.0) -> None:
        self.robot = robot
        self.options = check_options(options)
        self.speed = float(speed)
        if not (self.speed > 0 and math.isfinite(self.speed)):
            raise ValueError(f"speed: must be a positive number (1: original speed, 0.5: half), got {speed!r}")
        names = robot.joint_names
        self.names = list(names)
        self.lower = robot.lower.double().cpu().numpy()
        self.upper = robot.upper.double().cpu().numpy()
        self.vmax = _timing.velocity_limits(names)
        self.amax = _timing.acceleration_limits(names, fraction=self.options["accel_fraction"])
        self.mass = _balance.MassModel(robot)
        self.collision = SelfCollision(robot, margin=self.options["collision_margin_m"])
        ref = reference_limits(self.options["reference_urdf"])
        self.reference = ref
        if ref is not None:
            # check against the tighter of the robot's and the reference's limits
            self.ref_lower = np.array([ref[n][0] if n in ref else lo for n, lo in zip(names, self.lower)])
            self.ref_upper = np.array([ref[n][1] if n in ref else hi for n, hi in zip(names, self.upper)])
            self.vmax = np.array([min(v, ref[n][2]) if n in ref else v for n, v in zip(names, self.vmax)])
            # never command beyond either source (the reference rounds to 6 digits)
            self.lower = np.maximum(self.lower, self.ref_lower)
            self.upper = np.minimum(self.upper, self.ref_upper)

    # ------------------------------------------------------------------------------------------
    def gate(self, q: np.ndarray, fps: float, stance=None) -> Dict[str, Any]:
        """Every check on keyframes ``q`` (T, n) at ``fps`` (times ``k / fps``); ``stance`` as
        for :func:`haul.robots.balance.support_check`."""
        t = np.arange(q.shape[0]) / fps
        chk = _timing.check(self.names, q, t, lower=self.lower, upper=self.upper, vmax=self.vmax, amax=self.amax)
        col = self.collision.check(torch.as_tensor(q, dtype=self.robot.dtype))
        sup = _balance.support_check(self.robot, torch.as_tensor(q, dtype=self.robot.dtype), mass=self.mass, stance=stance)
        out = {**chk.to_dict(), "colliding_frames": col.colliding_frames, "colliding_pairs": col.pairs,
               **sup.summary()}
        out["com_margin_violations"] = int((sup.margin < self.options["com_margin_m"]).sum())
        if self.reference is not None:
            out["position_violations_reference_urdf"] = int(
                ((q < self.ref_lower[None] - 1e-6) | (q > self.ref_upper[None] + 1e-6)).sum())
        return out

    def _ok(self, g: Dict[str, Any]) -> bool:
        keys = ("position_violations", "velocity_violations", "acceleration_violations", "jumps", "colliding_frames",
                "com_margin_violations", "position_violations_reference_urdf")
        return not any(g.get(k) for k in keys)

    def run(self, q_ik, positions, fps: float, label: Optional[str] = None) -> Tuple[np.ndarray, float, Dict[str, Any]]:
        """Adapt the IK trajectory ``q_ik`` (T, n) of ``positions`` (T, 16, 3) at ``fps``.

        ``label`` (the class name) is matched against ``airborne_classes``.

        Returns
        -------
        q : ndarray, shape (T', n)
            The keyframes to export (float64).
        fps_out : float
            Their rate (keyframe ``k`` at ``k / fps_out`` after the start).
        report : dict
        """
        t0 = time.perf_counter()
        o = self.options
        robot = self.robot
        q_ik = robot._as_tensor(q_ik).detach()
        fps = float(fps)
        flags = []
        err0 = robot.keypoint_error(q_ik, positions)
        before = self.gate(q_ik.double().cpu().numpy(), fps) if o["report_before"] else None
        q = q_ik
        if o["enabled"] and o["smooth_frames"] > 0:
            sm = _balance._lowpass(q.double().cpu().numpy(), o["smooth_frames"])
            q = robot.clamp(torch.as_tensor(sm, dtype=robot.dtype))
        q, support, adaptation = self._plant(q, positions, label, flags)
        if o["enabled"] and o["collision"]:
            q = self._correct_collisions(q, support)
        q = robot.clamp(q)
        err1 = robot.keypoint_error(q, positions)
        Q = np.clip(q.double().cpu().numpy(), self.lower, self.upper)
        retime = None
        fps_out = fps
        stance = list(support) if o["enabled"] and o["balance"] else None
        if o["enabled"] and o["retime"]:
            Q, fps_out, rep = _timing.retime(self.names, Q, fps, speed=self.speed, vmax=self.vmax, amax=self.amax,
                                             lower=self.lower, upper=self.upper)
            retime = rep.to_dict()
            if stance is not None:  # the planned support of the keyframe each output frame plays
                src = rep.source_frames
                stance = [_stance_at(support, x) for x in src]
        after = self.gate(Q, fps_out, stance)
        Q, fps_out, stance, after = self._correct_exported(Q, fps_out, stance, after, retime)
        ok = self._ok(after)
        if not ok:
            bad = [k for k in ("position_violations", "velocity_violations", "acceleration_violations", "jumps",
                               "colliding_frames", "com_margin_violations", "position_violations_reference_urdf")
                   if after.get(k)]
            flags.append({"check": "gate", "reason": "still violated after adaptation: " + ", ".join(
                f"{k}={after[k]}" for k in bad) + "; do not play this file on a robot"})
        report = {
            "ok": ok,
            "adaptation": adaptation,
            "support_exported": {"double": sum(s == "double" for s in stance), "left": stance.count("left"),
                                 "right": stance.count("right")} if stance is not None else None,
            "flags": flags,
            "before": before,
            "after": after,
            "keypoint_error_before_m": {"mean": float(err0.mean()), "max": float(err0.max())},
            "keypoint_error_after_m": {"mean": float(err1.mean()), "max": float(err1.max())},
            "duration_original_s": (q_ik.shape[0] - 1) / fps,
            "duration_retimed_s": (Q.shape[0] - 1) / fps_out,
            "speed": self.speed,
            "retime": retime,
            "limits": self._limits_report(),
            "seconds": time.perf_counter() - t0,
        }
        return Q, fps_out, report

    def _plant(self, q, positions, label: Optional[str], flags: List[Dict[str, str]]):
        """Balance (:func:`haul.robots.balance.plant`) when enabled; airborne classes keep both feet
        planted.  Appends to ``flags``; returns ``q``, the planned support per frame, the adaptation."""
        o = self.options
        support = ["double"] * q.shape[0]
        adaptation = "none"
        airborne = [p for p in (o["airborne_classes"] or []) if label and str(p).lower() in str(label).lower()]
        if airborne and o["enabled"] and o["balance"]:
            flags.append({"check": "balance", "reason": f"the class name says {airborne[0]!r}: both feet leave the ground, "
                          "which NAO must not do; played with both feet planted (upper body and knee bends only)"})
        if o["enabled"] and o["balance"]:
            res = _balance.plant(self.robot, q, positions, max_tilt_deg=o["max_tilt_deg"], mass=self.mass,
                                 single_support=not airborne)
            q, support, adaptation = res.q, res.support, res.adaptation
            flags += res.flags
        return q, support, adaptation

    def _correct_collisions(self, q, support: List[str]):
        """Self-collision correction of the keyframes ``q`` (T, n); ``support`` per frame."""
        hit, _ = self.collision.colliding(q)
        if hit.any():
            q = self.collision.correct(q, hit)
            hit, per = self.collision.colliding(q)
            if hit.any():  # stuck between two links (e.g. a hand between torso and thigh): more steps
                q = self.collision.correct(q, hit, iterations=300, lr=0.03)
                hit, per = self.collision.colliding(q)
            # a lifted leg against the stance leg: move the lifted leg
            for side in ("left", "right"):
                swing = "R" if side == "left" else "L"
                frames = hit & np.array([s == side for s in support])
                if frames.any():
                    legs = [swing + j for j in ("HipRoll", "HipPitch", "KneePitch")]
                    q = self.collision.correct(q, frames, movable=[n for n in legs if n in self.names], dilate=0)
        return q

    def _correct_exported(self, Q: np.ndarray, fps_out: float, stance, after: Dict[str, Any], retime):
        """Interpolation between corrected keyframes may graze: correct the exported frames ``Q``,
        then retime those (at the speed they have) so the correction keeps within the limits; kept
        only when it lowers the colliding frames (twice at most).  Returns Q, fps_out, stance, after."""
        o = self.options
        for _ in range(2):
            if not (after["colliding_frames"] and o["enabled"] and o["collision"]):
                break
            Qt = torch.as_tensor(Q, dtype=self.robot.dtype)
            hit, _ = self.collision.colliding(Qt)
            Q2 = np.clip(self.collision.correct(Qt, hit, iterations=200).double().cpu().numpy(), self.lower, self.upper)
            st2 = stance
            if o["retime"]:
                Q2, fps2, rep2 = _timing.retime(self.names, Q2, fps_out, vmax=self.vmax, amax=self.amax,
                                                lower=self.lower, upper=self.upper)
                if stance is not None:
                    st2 = [_stance_at(stance, x) for x in rep2.source_frames]
            else:
                fps2 = fps_out
            g2 = self.gate(Q2, fps2, st2)
            if g2["colliding_frames"] >= after["colliding_frames"]:
                break
            Q, fps_out, stance, after = Q2, fps2, st2, g2
            if retime is not None:
                retime.setdefault("notes", []).append("collision correction of the retimed frames, retimed again")
        return Q, fps_out, stance, after

    def _limits_report(self) -> Dict[str, Any]:
        """The limits the gate checks against, for the report."""
        o = self.options
        return {"velocity": "URDF velocity (rad/s)", "acceleration": (
            f"{o['accel_fraction']:g} x effort / I_max, capped at velocity / {_timing.RISE_TIME_S:g} s "
            "(haul.robots.timing.acceleration_limits)"),
            "acceleration_rad_s2": {n: float(a) for n, a in zip(self.names, self.amax)},
            "position_reference": "reference URDF" if self.reference is not None else "haul's published limits"}
