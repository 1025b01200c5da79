"""Whether a motion may be sent to a NAO: the checks every ``angleInterpolation`` call passes first.

Both the client (:mod:`haul.naoqi.client`) and the simulated robot (:mod:`haul.naoqi.sim_server`)
use :func:`check_call`, so a file the simulator accepts is a file the client sends, and the other
way round.  A call is refused (:class:`MotionRefused`, one line naming the joint, keyframe and
limit) when

* a joint name is not a NAO joint, or is listed twice;
* the lists do not match (one angle list and one time list per name, of equal, non-zero length),
  hold a non-finite number, or the times do not start above 0 and increase strictly;
* an angle lies outside its joint's position limits (by more than ``tolerance`` radians);
* the speed between consecutive keyframes (|delta angle| / delta time), or from the robot's current
  posture to the first keyframe when it is known, exceeds the joint's velocity limit;
* the acceleration at a keyframe (change of the neighbouring segment speeds over the mean of the
  two segment durations) exceeds the joint's acceleration limit, when acceleration limits are known.

Position and velocity limits are haul's NAO H25 V5 description
(:func:`haul.robots.nao_description.joint_specs`, the ``<limit>`` values of its URDF).  Acceleration
limits are the robot stage's (:func:`haul.robots.timing.acceleration_limits`: a fraction of
effort / the largest inertia a joint turns, capped at velocity / 0.1 s).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from haul.errors import HaulError

__all__ = ["MotionRefused", "JointLimits", "nao_limits", "normalize_call", "check_call", "check_file"]


class MotionRefused(HaulError, ValueError):
    """A motion breaks a NAO limit or is malformed; nothing of it was (or may be) played."""


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits: ``position`` (lower, upper) rad, ``velocity`` rad/s, ``acceleration`` rad/s^2."""

    position: Mapping[str, Tuple[float, float]]
    velocity: Mapping[str, float]
    acceleration: Optional[Mapping[str, float]] = None

    @property
    def names(self) -> List[str]:
        return list(self.position)


def _robot_acceleration_limits() -> Optional[Dict[str, float]]:
    """Acceleration limits (rad/s^2) of every NAO joint: :func:`haul.robots.timing.acceleration_limits`."""
    from haul.robots import timing
    from haul.robots.nao_description import joint_specs

    names = list(joint_specs())
    return {n: float(a) for n, a in zip(names, timing.acceleration_limits(names))}


def nao_limits(acceleration: Optional[float] = None) -> JointLimits:
    """NAO H25 V5 limits from haul's robot description.

    Parameters
    ----------
    acceleration : float, optional
        rad/s^2 for every joint, used when ``haul.robots`` defines no ``ACCELERATION_LIMITS``.
    """
    from haul.robots.nao_description import joint_specs

    specs = joint_specs()
    acc = _robot_acceleration_limits()
    if acc is None and acceleration is not None:
        acc = {n: float(acceleration) for n in specs}
    return JointLimits(position={n: (float(s.lower), float(s.upper)) for n, s in specs.items()},
                       velocity={n: float(s.velocity) for n, s in specs.items()}, acceleration=acc)


def _refuse(where: str, msg: str) -> MotionRefused:
    return MotionRefused(f"{where}: {msg}" if where else msg)


def _float_list(x, where: str, what: str) -> List[float]:
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return [float(x)]
    if not isinstance(x, (list, tuple)) or not x:
        raise _refuse(where, f"{what}: expected a non-empty list of numbers, got {type(x).__name__}")
    try:
        return [float(v) for v in x]
    except (TypeError, ValueError):
        raise _refuse(where, f"{what}: expected numbers, got {x[:3]!r}...") from None


def normalize_call(names, angleLists, timeLists, where: str = "") -> Tuple[List[str], List[List[float]], List[List[float]]]:
    """NAOqi's accepted shapes (a name, one list for one joint, lists of lists) -> lists of lists."""
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, (list, tuple)) or not names or not all(isinstance(n, str) for n in names):
        raise _refuse(where, "names: expected a joint name or a non-empty list of joint names")
    names = list(names)
    if len(names) == 1 and not (isinstance(angleLists, (list, tuple)) and angleLists
                                and isinstance(angleLists[0], (list, tuple))):
        angleLists, timeLists = [angleLists], [timeLists]
    if not (isinstance(angleLists, (list, tuple)) and isinstance(timeLists, (list, tuple))
            and len(angleLists) == len(names) == len(timeLists)):
        raise _refuse(where, f"angleLists and timeLists need one list per name ({len(names)})")
    A = [_float_list(a, where, f"joint {n!r} angles") for n, a in zip(names, angleLists)]
    T = [_float_list(t, where, f"joint {n!r} times") for n, t in zip(names, timeLists)]
    return names, A, T


def _check_names(names: Sequence[str], limits: JointLimits, where: str) -> None:
    unknown = [n for n in names if n not in limits.position]
    if unknown:
        raise _refuse(where, f"unknown joint(s) {', '.join(map(repr, unknown))}; NAO joints: {', '.join(limits.names)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise _refuse(where, f"joint(s) listed twice: {', '.join(dup)}")


def _check_joint(n: str, a: np.ndarray, t: np.ndarray, limits: JointLimits, start: Optional[float],
                 tol: float, where: str) -> Dict[str, float]:
    """One joint's keyframes; returns its largest speed and acceleration ratios."""
    if len(a) != len(t):
        raise _refuse(where, f"joint {n!r}: {len(a)} angles but {len(t)} times")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(t))):
        raise _refuse(where, f"joint {n!r}: non-finite angle or time")
    if t[0] <= 0 or np.any(np.diff(t) <= 0):
        k = 0 if t[0] <= 0 else int(np.argmax(np.diff(t) <= 0)) + 1
        raise _refuse(where, f"joint {n!r} keyframe {k}: times must start above 0 s and increase strictly "
                             f"(got {t[k]:.6g} s)")
    lo, hi = limits.position[n]
    excess = np.maximum(lo - a, a - hi)
    if excess.max() > tol:
        k = int(np.argmax(excess))
        raise _refuse(where, f"joint {n!r} keyframe {k}: {a[k]:.6g} rad is outside its limits [{lo:.6g}, {hi:.6g}]")
    vmax = limits.velocity[n]
    seg_t = np.diff(np.concatenate([[0.0], t])) if start is not None else np.diff(t)
    seg_a = np.diff(np.concatenate([[start], a])) if start is not None else np.diff(a)
    v = seg_a / seg_t if seg_t.size else np.zeros(0)
    if v.size and np.abs(v).max() > vmax * (1 + 1e-9) + tol:
        k = int(np.argmax(np.abs(v)))
        span = (f"from the current posture ({start:.4g} rad) to keyframe 0" if start is not None and k == 0
                else f"keyframes {k - (start is not None)}->{k + 1 - (start is not None)}")
        raise _refuse(where, f"joint {n!r} {span}: {abs(v[k]):.4g} rad/s is above its velocity limit {vmax:.4g} rad/s")
    out = {"velocity_ratio": float(np.abs(v).max() / vmax) if v.size else 0.0, "acceleration_ratio": 0.0}
    amax = (limits.acceleration or {}).get(n)
    if amax is not None and v.size > 1:
        acc = np.diff(v) / ((seg_t[1:] + seg_t[:-1]) / 2)
        if np.abs(acc).max() > amax * (1 + 1e-9) + tol:
            k = int(np.argmax(np.abs(acc)))
            raise _refuse(where, f"joint {n!r} at keyframe {k + 1 - (start is not None)}: acceleration "
                                 f"{abs(acc[k]):.4g} rad/s^2 is above its limit {amax:.4g} rad/s^2")
        out["acceleration_ratio"] = float(np.abs(acc).max() / amax)
    return out


def check_call(names, angleLists, timeLists, *, limits: Optional[JointLimits] = None,
               start: Optional[Mapping[str, float]] = None, tolerance: float = 1e-6,
               where: str = "") -> Dict[str, Any]:
    """Check one ``angleInterpolation(names, angleLists, timeLists, True)`` call.

    Parameters
    ----------
    names : str or list of str
    angleLists, timeLists : list of list of float (or NAOqi's shorter forms for one joint)
        Absolute angles (rad; hands: opening 0..1) and their times (s).
    limits : JointLimits, optional
        Default :func:`nao_limits`.
    start : mapping, optional
        Joint -> the robot's current angle; the first segment's speed is then checked too.
    tolerance : float
        Radians (and rad/s) beyond a limit that are accepted.
    where : str
        Prefix of the refusal message (e.g. the file name).

    Returns
    -------
    dict
        ``joints``, ``keyframes`` (most of any joint), ``duration_s``, ``worst_velocity_ratio`` and
        ``worst_velocity_joint``, ``worst_acceleration_ratio``, ``acceleration_checked``.

    Raises
    ------
    MotionRefused
    """
    limits = nao_limits() if limits is None else limits
    names, A, T = normalize_call(names, angleLists, timeLists, where)
    _check_names(names, limits, where)
    ratios = {}
    for n, a, t in zip(names, A, T):
        s = None if start is None or n not in start else float(start[n])
        ratios[n] = _check_joint(n, np.asarray(a), np.asarray(t), limits, s, float(tolerance), where)
    worst = max(ratios, key=lambda n: ratios[n]["velocity_ratio"])
    return {"joints": len(names), "keyframes": max(len(a) for a in A), "duration_s": max(t[-1] for t in T),
            "worst_velocity_ratio": ratios[worst]["velocity_ratio"], "worst_velocity_joint": worst,
            "worst_acceleration_ratio": max(r["acceleration_ratio"] for r in ratios.values()),
            "acceleration_checked": bool(limits.acceleration)}


def check_file(path: Union[str, Path], *, limits: Optional[JointLimits] = None, tolerance: float = 1e-6) -> Dict[str, Any]:
    """Read an exported ``*_naoqi.json`` (:func:`haul.robots.export.load_naoqi_json`) and check it.

    Returns
    -------
    dict
        The file's data (``names``, ``angleLists``, ``timeLists``, ``isAbsolute`` ...) with the
        :func:`check_call` report under ``"check"``.

    Raises
    ------
    MotionRefused
        A limit is broken, or ``isAbsolute`` is false (haul only sends absolute angles).
    haul.errors.DataFormatError
        The file is not an angleInterpolation JSON.
    """
    from haul.robots.export import load_naoqi_json

    path = Path(path)
    data = load_naoqi_json(path)
    if data["isAbsolute"] is not True:
        raise _refuse(str(path), "isAbsolute must be true (haul sends absolute angles only)")
    data["check"] = check_call(data["names"], data["angleLists"], data["timeLists"], limits=limits,
                               tolerance=tolerance, where=str(path))
    return data
