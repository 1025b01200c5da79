"""The embedded synthetic skeleton dataset: a kinematic human performing daily and whole-body activities.

This is haul's default data, generated on the fly and fully deterministic.  A rigid-bone
human body (per-subject height 1.5-1.95 m and proportions varying by a few percent) is
animated by smooth joint-angle curves: minimum-jerk transitions between the key poses of
each activity plus smooth periodic components (waving, typing, marching, jumping jacks) and
a little postural sway.  Forward kinematics gives the joint positions of the 31-joint MoCap
(Acclaim ASF) layout ``mocap31`` or of the Kinect SDK 20-joint layout ``kinect20``.  The body
stands on the floor (z up): the pelvis height follows from the legs so that the lowest
foot point touches the floor, and planted feet stay flat and fixed (two-link leg inverse
kinematics) while the pelvis moves (sitting puts the pelvis on a virtual chair at knee height).

Each subject has a way of performing each activity (offsets and gains of the moving joints),
and per instance the speed (1.5-3 s), amplitude, timing of the key poses, small posture
offsets, the world position (within 3 m of the origin) and the heading (any) vary, all drawn
from :class:`numpy.random.Generator` s seeded by ``(seed, subject[, take, label])``; the
``variability`` option scales the style and posture spreads.  A sensor model adds Gaussian
noise (Kinect about 1 cm, MoCap about 2 mm) and, for Kinect, short bursts of dropped
(all-zero) frames that go through the same gap filling as real data
(:func:`haul.data.gaps.clean_sequence`).

Entry points: :data:`ACTIVITIES`, :func:`generate` for one instance and
:class:`SyntheticSource` (registry name ``synthetic``) for a whole dataset.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
from tqdm.auto import tqdm

from haul.data.gaps import clean_sequence
from haul.data.record import SkeletonRecord
from haul.data.sources.base import SkeletonSource
from haul.errors import ConfigError
from haul.skeleton.models import KINECT20, MOCAP31

#: Skeleton layouts the generator writes.
LAYOUTS: Tuple[str, ...] = ("kinect20", "mocap31")
#: Sensor noise (standard deviation per coordinate, metres) by layout.
DEFAULT_NOISE: Dict[str, float] = {"kinect20": 0.01, "mocap31": 0.002}
#: Fraction of dropped frames by layout (MoCap systems rarely lose whole frames).
DEFAULT_DROP_RATE: Dict[str, float] = {"kinect20": 0.02, "mocap31": 0.0}
#: Pairs of activities that differ only a little (the hard cases of the paper).
SIMILAR_PAIRS: Tuple[Tuple[str, str], ...] = (("drink", "call_cellphone"), ("write", "use_laptop"))
#: Activities that are the same poses in opposite time order.
REVERSAL_PAIRS: Tuple[Tuple[str, str], ...] = (("sit_down", "stand_up"),)

_SCHEME = "synthetic://"

# =============================================================================================
# degrees of freedom
# =============================================================================================
_SIDES = ("l", "r")
_SIGN = {"l": 1.0, "r": -1.0}  # +y is the body's left

#: Joint-angle curves driving the body, in degrees (``flight`` in metres, ``plant_*`` and ``flat_*``
#: 0..1 weights).
#:
#: Sign conventions (body frame x forward, y left, z up): ``*_pitch`` positive leans/looks
#: forward-down, ``*_roll`` positive bends to the left, ``*_yaw`` positive turns left;
#: ``sh_flex`` raises the arm forward, ``sh_abd`` sideways, ``sh_rot`` rotates it inwards;
#: ``elbow``/``knee`` flex; ``hip_flex`` lifts the thigh forward, ``hip_abd`` spreads the legs,
#: ``hip_rot`` turns the toes out; ``ankle`` is plantar flexion, used where ``flat`` < 1
#: (``flat`` = 1 keeps the foot level with its initial heading); ``plant`` = 1 keeps the ankle at
#: its initial place on the floor (leg inverse kinematics); ``flight`` lifts the body off the floor.
DOFS: Tuple[str, ...] = (
    "pelvis_pitch", "pelvis_roll", "pelvis_yaw", "flight",
    "spine_pitch", "spine_roll", "spine_yaw",
    "neck_pitch", "neck_roll", "neck_yaw",
) + tuple(
    f"{d}_{s}" for s in _SIDES for d in ("clav", "sh_flex", "sh_abd", "sh_rot", "elbow", "wrist")
) + tuple(
    f"{d}_{s}" for s in _SIDES for d in ("hip_flex", "hip_abd", "hip_rot", "knee", "ankle", "plant", "flat")
)
_DOF = {n: i for i, n in enumerate(DOFS)}
_NOT_ANGLES = ("flight", "plant_l", "plant_r", "flat_l", "flat_r")
_ANGLE_MASK = np.array([d not in _NOT_ANGLES for d in DOFS])


def _mirror(pose: Mapping[str, float]) -> Dict[str, float]:
    """The left-right mirror image of a pose (rolls and yaws change sign)."""
    out = {}
    for k, v in pose.items():
        if k.endswith("_l"):
            out[k[:-2] + "_r"] = v
        elif k.endswith("_r"):
            out[k[:-2] + "_l"] = v
        elif k.endswith("_roll") or k.endswith("_yaw"):
            out[k] = -v
        else:
            out[k] = v
    return out


def _both(**kw: float) -> Dict[str, float]:
    """The same value for the left and right DOF: ``_both(elbow=30)``."""
    return {f"{k}_{s}": v for k, v in kw.items() for s in _SIDES}


# =============================================================================================
# activities
# =============================================================================================
@dataclass(frozen=True)
class Osc:
    """A smooth periodic component added to some DOFs during a window between key poses.

    Parameters
    ----------
    dofs : mapping
        DOF name to amplitude (degrees, or metres for ``flight``).
    shape : {"sin", "cos01", "lift", "sinsq"}
        ``sin``: sin(phi) under a smooth on/off envelope; ``cos01``: (1 - cos phi) / 2;
        ``lift``: max(0, sin phi)^2; ``sinsq``: sin(phi)^2.  All but ``sin`` start and end at 0.
    start, end : int
        Key-pose indices bounding the window.
    freq : float, optional
        Frequency in Hz (for ``sin``); otherwise ``cycles`` whole cycles fill the window.
    cycles : tuple of int
        Range (inclusive) of whole cycles drawn per instance when ``freq`` is None.
    phase : float
        Phase offset in radians.
    """

    dofs: Mapping[str, float]
    shape: str = "sin"
    start: int = 0
    end: int = -1
    freq: Optional[float] = None
    cycles: Tuple[int, int] = (2, 2)
    phase: float = 0.0


@dataclass(frozen=True)
class Activity:
    """One activity: key poses (deltas from a base posture), timing and periodic parts.

    Parameters
    ----------
    name : str
    base : {"stand", "sit"}
        Base posture the key-pose deltas apply to.
    keys : tuple of (float, mapping)
        ``(weight, pose)``: the relative duration of the transition into the pose (for the
        first key: the hold before the motion starts) and the pose as DOF deltas.
    duration : float
        Nominal duration in seconds (the instance duration varies around it, 1.5-3 s).
    osc : tuple of Osc
    anchor : {"both", "l", "r", None}
        The foot (or the mean of both) whose horizontal place the pelvis moves around (the
        pelvis goes back in a squat so that the feet need not slide); None: the pelvis stays.
    amp : float
        Half-range of the per-instance amplitude factor (e.g. 0.15 for 0.85-1.15).
    doc : str
    """

    name: str
    base: str
    keys: Tuple[Tuple[float, Mapping[str, float]], ...]
    duration: float = 2.4
    osc: Tuple[Osc, ...] = ()
    anchor: Optional[str] = "both"
    amp: float = 0.15
    doc: str = ""

    def reversed(self, name: str, doc: str = "") -> "Activity":
        """The same poses in opposite time order (transition weights reversed with them)."""
        weights = [w for w, _ in self.keys]
        poses = [p for _, p in self.keys][::-1]
        # the transition into pose k of the reversed list is the old transition out of it
        new_w = [weights[0]] + weights[1:][::-1]
        return Activity(name, self.base, tuple(zip(new_w, poses)), self.duration, (), self.anchor, self.amp, doc)


_BASES: Dict[str, Dict[str, float]] = {
    "stand": {**_both(sh_abd=7.0, elbow=12.0, sh_rot=5.0, hip_abd=3.0, hip_rot=6.0, knee=3.0, plant=1.0, flat=1.0)},
}
_BASES["sit"] = {
    **_BASES["stand"],
    "pelvis_pitch": 4.0,
    **_both(hip_flex=88.0, knee=88.0, hip_abd=6.0, sh_flex=18.0, elbow=50.0, sh_rot=20.0),
}
# the seated pose of sit_down / stand_up as a delta from standing
_SEATED = {k: v - _BASES["stand"].get(k, 0.0) for k, v in _BASES["sit"].items()}
_SIT_LEAN = {"pelvis_pitch": 38.0, "spine_pitch": 10.0, "neck_pitch": -12.0,
             **_both(hip_flex=48.0, knee=62.0, sh_flex=50.0, elbow=18.0)}

_DRINK = {"sh_flex_r": 48.0, "sh_abd_r": -12.0, "sh_rot_r": 34.0, "elbow_r": 118.0, "wrist_r": 10.0,
          "neck_pitch": -4.0}
_SIP = {**_DRINK, "neck_pitch": -20.0, "sh_flex_r": 58.0, "elbow_r": 122.0, "wrist_r": 25.0}
_PHONE = {"sh_flex_r": 64.0, "sh_abd_r": 20.0, "sh_rot_r": -2.0, "elbow_r": 128.0, "wrist_r": -5.0,
          "neck_roll": -7.0}
# seated at a table (deltas from the seated base, whose hands rest on the thighs)
_WRITE = {"spine_pitch": 17.0, "neck_pitch": 34.0,
          "sh_flex_r": -5.0, "sh_rot_r": -8.0, "elbow_r": -4.0, "wrist_r": 10.0,
          "sh_flex_l": -17.0, "sh_abd_l": 3.0, "sh_rot_l": -23.0, "elbow_l": 4.0}
_WRITE_END = {**_WRITE, "sh_rot_r": -20.0, "sh_abd_r": 2.0}
_LAPTOP = {"spine_pitch": 8.0, "neck_pitch": 17.0, **_both(sh_flex=-11.0, sh_abd=-1.0, sh_rot=-15.0, elbow=-6.0,
                                                            wrist=-5.0)}
_WAVE_R = {"sh_flex_r": 12.0, "sh_abd_r": 78.0, "sh_rot_r": -85.0, "elbow_r": 78.0, "clav_r": 6.0,
           "spine_roll": 3.0}
_CHEER = {"neck_pitch": -12.0, "spine_pitch": -4.0, **_both(sh_flex=150.0, sh_abd=22.0, elbow=10.0, clav=12.0)}
_GUARD = {"spine_pitch": 4.0, **_both(sh_flex=40.0, sh_abd=12.0, sh_rot=30.0, elbow=110.0, knee=10.0, hip_flex=6.0)}
_PUNCH_R = {**_GUARD, "sh_flex_r": 82.0, "sh_abd_r": 2.0, "sh_rot_r": 40.0, "elbow_r": 2.0, "spine_yaw": 22.0}
_PUNCH_L = _mirror(_PUNCH_R)
_SQUAT = {"pelvis_pitch": 32.0, "spine_pitch": 8.0, "neck_pitch": -22.0,
          **_both(hip_flex=96.0, knee=112.0, hip_abd=5.0, sh_flex=118.0, sh_abd=-2.0, elbow=-6.0)}
_CHAMBER = {"hip_flex_r": 62.0, "knee_r": 88.0, "ankle_r": 15.0, "plant_r": -1.0, "knee_l": 10.0,
            "spine_pitch": -5.0, **_both(sh_abd=14.0, elbow=25.0)}
_KICK = {**_CHAMBER, "hip_flex_r": 82.0, "knee_r": 6.0, "ankle_r": 30.0, "flat_r": -1.0, "pelvis_pitch": -6.0}
_BEND = {"pelvis_pitch": 52.0, "spine_pitch": 26.0, "neck_pitch": -12.0,
         **_both(hip_flex=38.0, knee=72.0), "sh_flex_r": 92.0, "sh_flex_l": 70.0, "elbow_r": -4.0,
         "sh_rot_r": 10.0}
_LIFTED = {"sh_flex_r": 30.0, "elbow_r": 72.0, "sh_rot_r": 25.0, "spine_pitch": 3.0}

_ACTIVITY_LIST: List[Activity] = [
    Activity("drink", "stand", ((0.10, {}), (0.30, _DRINK), (0.22, _SIP), (0.10, _SIP), (0.30, {})), 2.4,
             amp=0.08, doc="right hand brings a cup to the mouth, head tilts back, hand goes down"),
    Activity("call_cellphone", "stand", ((0.10, {}), (0.30, _PHONE), (0.45, {**_PHONE, "neck_roll": -10.0}),
             (0.30, {})), 2.6, amp=0.08, doc="right hand to the right ear, held, and down"),
    Activity("write", "sit", ((0.10, _WRITE), (0.35, _WRITE_END), (0.12, _WRITE), (0.35, _WRITE_END)), 2.6,
             osc=(Osc({"elbow_r": 3.0, "wrist_r": 8.0}, "sin", 0, 3, freq=3.5),), anchor="both", amp=0.10,
             doc="seated at a table: right hand writes lines, left hand holds the paper, head down"),
    Activity("use_laptop", "sit", ((0.10, _LAPTOP), (0.40, {**_LAPTOP, "sh_rot_r": -28.0}), (0.40, _LAPTOP)), 2.6,
             osc=(Osc({"elbow_l": 3.0, "wrist_l": 6.0}, "sin", 0, 2, freq=4.2),
                  Osc({"elbow_r": 3.0, "wrist_r": 6.0}, "sin", 0, 2, freq=4.2, phase=np.pi)),
             anchor="both", amp=0.10, doc="seated: both hands type on a keyboard, head looks at the screen"),
    Activity("wave_right", "stand", ((0.08, {}), (0.28, _WAVE_R), (0.55, _WAVE_R), (0.28, {})), 2.6,
             osc=(Osc({"elbow_r": 24.0}, "sin", 1, 2, freq=2.3),), doc="right hand raised, waves side to side"),
    Activity("wave_left", "stand", ((0.08, {}), (0.28, _mirror(_WAVE_R)), (0.55, _mirror(_WAVE_R)), (0.28, {})),
             2.6, osc=(Osc({"elbow_l": 24.0}, "sin", 1, 2, freq=2.3),), doc="left hand raised, waves side to side"),
    Activity("cheer_up", "stand", ((0.08, {}), (0.30, _CHEER), (0.40, _CHEER), (0.30, {})), 2.4,
             osc=(Osc(_both(sh_abd=9.0), "sin", 1, 2, freq=2.0),), doc="both arms thrown up in a V and shaken"),
    Activity("punch", "stand", ((0.08, {}), (0.25, _GUARD), (0.12, _PUNCH_R), (0.16, _GUARD), (0.12, _PUNCH_L),
             (0.16, _GUARD), (0.25, {})), 2.4, doc="guard, right punch, guard, left punch, guard, rest"),
    Activity("squat", "stand", ((0.08, {}), (0.45, _SQUAT), (0.10, _SQUAT), (0.45, {})), 2.6, amp=0.08,
             doc="deep squat with arms forward, feet flat"),
    Activity("kick_front", "stand", ((0.08, {}), (0.30, _CHAMBER), (0.12, _KICK), (0.15, _CHAMBER), (0.30, {})),
             2.2, anchor="l", doc="right front kick: chamber, extend, chamber, down"),
    Activity("bend_pick_up", "stand", ((0.06, {}), (0.40, _BEND), (0.14, {**_BEND, "wrist_r": 20.0}),
             (0.40, _LIFTED)), 2.8, amp=0.08, doc="bend forward, pick something up from the floor with the right hand"),
    Activity("jumping_jack", "stand", ((0.06, _both(plant=-1.0)), (1.0, _both(plant=-1.0))), 2.6,
             osc=(Osc({**_both(sh_abd=145.0, clav=10.0, hip_abd=14.0)}, "cos01", 0, 1, cycles=(2, 3)),
                  Osc({"flight": 0.05, **_both(knee=10.0)}, "sinsq", 0, 1, cycles=(2, 3))),
             anchor=None, amp=0.12, doc="jumping jacks: arms and legs spread and closed while hopping"),
    Activity("walk_in_place", "stand", ((0.06, {}), (1.0, {})), 2.6,
             osc=(Osc({"hip_flex_l": 42.0, "knee_l": 70.0, "pelvis_roll": 3.0, "plant_l": -1.0}, "lift", 0, 1,
                     cycles=(2, 3)),
                 Osc({"hip_flex_r": 42.0, "knee_r": 70.0, "pelvis_roll": -3.0, "plant_r": -1.0}, "lift", 0, 1,
                     cycles=(2, 3), phase=np.pi),
                 Osc({"sh_flex_l": -22.0, "sh_flex_r": 22.0, "spine_yaw": 5.0}, "sin", 0, 1, cycles=(2, 3))),
             anchor=None, doc="marching on the spot with arm swing"),
]
_SIT_DOWN = Activity("sit_down", "stand", ((0.10, {}), (0.38, _SIT_LEAN), (0.38, _SEATED)), 2.6, amp=0.06,
                     doc="sit down on a chair behind: lean forward, bend the knees, sit upright")
_ACTIVITY_LIST += [_SIT_DOWN, _SIT_DOWN.reversed("stand_up", "stand up from a chair: sit_down in reverse")]

#: Activity definitions by name.
ACTIVITY_SPECS: Dict[str, Activity] = {a.name: a for a in _ACTIVITY_LIST}
#: Names of the activities the generator performs.
ACTIVITIES: Tuple[str, ...] = tuple(ACTIVITY_SPECS)

# DOFs with postural sway, and with per-subject / per-instance posture offsets
_SWAY_DOFS = ("spine_pitch", "spine_roll", "neck_pitch", "neck_yaw", "sh_abd_l", "sh_abd_r",
              "elbow_l", "elbow_r", "pelvis_yaw")
_POSTURE_DOFS = ("spine_pitch", "neck_pitch", "neck_yaw", "neck_roll", "sh_flex_l", "sh_flex_r", "sh_abd_l",
                 "sh_abd_r", "sh_rot_l", "sh_rot_r", "elbow_l", "elbow_r", "knee_l", "knee_r", "hip_rot_l",
                 "hip_rot_r", "pelvis_pitch")
# leg DOFs whose offsets and amplitude factors are the same on both sides, so that both
# planted feet reach the floor
_SYMMETRIC = tuple((f"{d}_l", f"{d}_r") for d in ("hip_flex", "hip_abd", "knee", "ankle"))


def _symmetrise(v: np.ndarray) -> np.ndarray:
    for a, b in _SYMMETRIC:
        v[_DOF[b]] = v[_DOF[a]]
    return v


# =============================================================================================
# the body
# =============================================================================================
#: Segment lengths as fractions of body height (after Drillis & Contini / Winter).
_PROPORTIONS: Dict[str, float] = {
    "ankle_h": 0.039, "shin": 0.246, "thigh": 0.245, "hip_drop": 0.030, "hip_w": 0.052,
    "lowerback": 0.040, "upperback": 0.080, "thorax": 0.135, "lowerneck": 0.025, "upperneck": 0.040,
    "head": 0.060, "clav_w": 0.118, "clav_back": 0.012, "clav_drop": 0.010,
    "upper_arm": 0.186, "forearm": 0.146, "wrist": 0.020, "hand": 0.045, "fingers": 0.045, "thumb": 0.050,
    "heel": 0.040, "ball": 0.090, "toes": 0.028,
}


@dataclass(frozen=True)
class Body:
    """Bone lengths of one subject, in metres (keys of ``_PROPORTIONS``) and the posture style.

    Attributes
    ----------
    height : float
        Nominal standing height (floor to top of head), 1.5-1.95 m.
    lengths : dict
        Segment name to length in metres.
    style : ndarray, shape (len(DOFS),)
        The subject's constant posture offsets in degrees.
    speed, amp : float
        The subject's tempo and amplitude preferences (factors near 1).
    """

    height: float
    lengths: Dict[str, float]
    style: np.ndarray = field(repr=False)
    speed: float = 1.0
    amp: float = 1.0


def _int_id(x: Union[int, str]) -> int:
    """A non-negative integer for a seed or id: itself if it is one, else a stable hash."""
    s = str(x).strip()
    if s.isdigit():
        return int(s)
    if s.startswith("-") and s[1:].isdigit():
        return int(s) % (1 << 63)
    return zlib.crc32(s.encode()) & 0x7FFFFFFF


def subject_body(subject: Union[int, str], seed: int = 0) -> Body:
    """The body of one subject: height, bone lengths and style, fixed by ``(seed, subject)``.

    Parameters
    ----------
    subject : int or str
    seed : int

    Returns
    -------
    Body
    """
    rng = np.random.default_rng([_int_id(seed), 0x5B, _int_id(subject)])
    height = float(rng.uniform(1.5, 1.95))
    scale = np.clip(1.0 + rng.normal(0.0, 0.03, len(_PROPORTIONS)), 0.92, 1.08)
    lengths = {k: height * f * s for (k, f), s in zip(_PROPORTIONS.items(), scale)}
    style = np.zeros(len(DOFS))
    for d in _POSTURE_DOFS:
        style[_DOF[d]] = rng.normal(0.0, 2.0)
    _symmetrise(style)
    return Body(height, lengths, style, speed=float(rng.uniform(0.9, 1.1)), amp=float(rng.uniform(0.94, 1.06)))


# =============================================================================================
# joint-angle curves
# =============================================================================================
#: Joint ranges (degrees) that the angle curves are smoothly saturated to.
_LIMITS: Dict[str, Tuple[float, float]] = {
    "pelvis_pitch": (-20.0, 75.0), "spine_pitch": (-25.0, 40.0), "neck_pitch": (-45.0, 50.0),
    **{f"{d}_{s}": r for s in _SIDES for d, r in (
        ("sh_flex", (-50.0, 175.0)), ("sh_abd", (-20.0, 175.0)), ("elbow", (-5.0, 150.0)),
        ("hip_flex", (-25.0, 118.0)), ("hip_abd", (-10.0, 40.0)), ("knee", (-3.0, 135.0)))},
}


def _soft_clip(x: np.ndarray, lo: float, hi: float, width: float = 3.0) -> np.ndarray:
    """Smooth (C-infinity) saturation of ``x`` into ``[lo, hi]``; identity well inside the range."""
    x = hi - width * np.logaddexp(0.0, (hi - x) / width) + width * np.log1p(np.exp(-(hi - lo) / width))
    return lo + width * np.logaddexp(0.0, (x - lo) / width)


def _minjerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _shape(shape: str, phi: np.ndarray) -> np.ndarray:
    if shape == "sin":
        return np.sin(phi)
    if shape == "cos01":
        return 0.5 * (1.0 - np.cos(phi))
    if shape == "lift":
        return np.maximum(np.sin(phi), 0.0) ** 2
    if shape == "sinsq":
        return np.sin(phi) ** 2
    raise ValueError(f"unknown oscillation shape {shape!r}")


def _pose_vector(delta: Mapping[str, float]) -> np.ndarray:
    v = np.zeros(len(DOFS))
    for k, x in delta.items():
        v[_DOF[k]] = x
    return v


def _active_spread(act: Activity) -> np.ndarray:
    """Per DOF: the largest key-pose delta of the activity in absolute value, shape (len(DOFS),)."""
    spread = np.zeros(len(DOFS))
    for _, pose in act.keys:
        spread = np.maximum(spread, np.abs(_pose_vector(pose)))
    spread[~_ANGLE_MASK] = 0.0
    return spread


def activity_style(
    act: Activity, subject: Union[int, str], seed: int = 0, variability: float = 1.0
) -> Tuple[np.ndarray, np.ndarray]:
    """How one subject performs one activity: offsets and gains of the moving DOFs.

    Parameters
    ----------
    act : Activity
    subject : int or str
    seed : int
    variability : float
        Scale of the spreads (0: every subject moves the same way).

    Returns
    -------
    offset : ndarray, shape (len(DOFS),)
        Degrees added to the DOFs the activity moves, in its non-rest key poses.
    gain : ndarray, shape (len(DOFS),)
        Factors on the key-pose deltas.
    """
    rng = np.random.default_rng([_int_id(seed), 0x57, _int_id(subject), zlib.crc32(act.name.encode())])
    spread = _active_spread(act)
    moving = spread > 0
    offset = np.where(moving, rng.normal(0.0, 1.0, len(DOFS)) * (STYLE_DEG + STYLE_FRAC * spread), 0.0)
    offset *= _VARIABILITY * variability
    gain = np.where(_ANGLE_MASK, 1.0 + variability * rng.normal(0.0, STYLE_GAIN, len(DOFS)), 1.0)
    return _symmetrise(offset), _symmetrise(gain)


#: Weight of the style and instance offsets per DOF: legs vary less, and together (through the
#: amplitude factor), so that feet stay on the floor and squats stay balanced.
_VARIABILITY = np.array([0.35 if d.startswith(("hip_", "knee", "ankle")) else
                         0.6 if d.startswith("pelvis") else 1.0 for d in DOFS])

#: Spread of the per-subject activity style: degrees, fraction of the motion, gain.
STYLE_DEG, STYLE_FRAC, STYLE_GAIN = 3.0, 0.06, 0.05
#: Spread of the per-instance variation of the moving DOFs: degrees and fraction of the motion.
INSTANCE_DEG, INSTANCE_FRAC = 2.5, 0.05


def joint_angles(
    act: Activity,
    body: Body,
    rng: np.random.Generator,
    fps: float,
    style: Optional[Tuple[np.ndarray, np.ndarray]] = None,
    variability: float = 1.0,
) -> Tuple[np.ndarray, np.ndarray]:
    """Sample one instance's joint-angle curves.

    Parameters
    ----------
    act : Activity
    body : Body
    rng : numpy.random.Generator
        The instance's generator (speed, amplitude, timing, posture, sway).
    fps : float
    style : (offset, gain), optional
        The subject's way of performing the activity (:func:`activity_style`); none when omitted.
    variability : float
        Scale of the per-instance posture, amplitude-per-DOF and key-pose spreads.

    Returns
    -------
    t : ndarray, shape (T,)
        Frame times in seconds.
    angles : ndarray, shape (T, len(DOFS))
        Degrees (``flight`` in metres, ``plant_*`` and ``flat_*`` in 0..1), in the order of
        :data:`DOFS`.
    """
    duration = float(np.clip(act.duration * body.speed * rng.uniform(0.85, 1.18), 1.5, 3.0))
    T = int(round(duration * fps)) + 1
    t = np.arange(T) / fps
    duration = t[-1]

    # knot times: hold, transitions (jittered), hold
    w = np.array([k[0] for k in act.keys], dtype=float)
    w = w * rng.uniform(0.8, 1.25, len(w))
    w[0] *= rng.uniform(0.3, 1.5)  # the hold before the motion starts
    lead_out = rng.uniform(0.03, 0.12) * max(w[1:].sum(), 1e-9)
    knots = np.cumsum(w)
    knots = knots / (knots[-1] + lead_out) * duration

    # key poses = base + subject style + instance posture + amplitude * delta
    amp = body.amp * rng.uniform(1.0 - act.amp, 1.0 + act.amp)
    dof_amp = amp * (1.0 + variability * rng.normal(0.0, 0.04, len(DOFS)))
    dof_amp[~_ANGLE_MASK] = 1.0
    dof_amp[_DOF["flight"]] = amp
    posture = np.zeros(len(DOFS))
    for d in _POSTURE_DOFS:
        posture[_DOF[d]] = variability * rng.normal(0.0, 2.5)
    _symmetrise(dof_amp)
    _symmetrise(posture)
    base = _pose_vector(_BASES[act.base]) + body.style + posture
    spread = _active_spread(act)
    offset = np.where(spread > 0, rng.normal(0.0, 1.0, len(DOFS)) * (INSTANCE_DEG + INSTANCE_FRAC * spread), 0.0)
    offset *= _VARIABILITY * variability
    gain = np.ones(len(DOFS))
    if style is not None:
        offset = offset + style[0]
        gain = style[1]
    _symmetrise(offset)
    keys = np.stack([base + gain * dof_amp * _pose_vector(p) + (offset if p else 0.0) for _, p in act.keys])

    # minimum-jerk interpolation between consecutive key poses
    if len(knots) > 1:
        seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
        tau = (t - knots[seg]) / np.maximum(knots[seg + 1] - knots[seg], 1e-9)
        s = _minjerk(tau)[:, None]
        angles = keys[seg] + s * (keys[seg + 1] - keys[seg])
    else:
        angles = np.repeat(keys[:1], T, axis=0)

    # periodic parts; oscillations of one activity that share a cycle range share the draw
    cycles_drawn: Dict[Tuple[int, int], int] = {}
    freq_factor = rng.uniform(0.9, 1.1)
    for osc in act.osc:
        ta, tb = knots[osc.start], knots[osc.end]
        if tb <= ta:
            continue
        inside = (t >= ta) & (t <= tb)
        if osc.freq is None:
            if osc.cycles not in cycles_drawn:
                cycles_drawn[osc.cycles] = int(rng.integers(osc.cycles[0], osc.cycles[1] + 1))
            freq = cycles_drawn[osc.cycles] / (tb - ta)
        else:
            freq = osc.freq * freq_factor
        phi = 2.0 * np.pi * freq * (t - ta) + osc.phase
        wave = _shape(osc.shape, phi) * inside
        if osc.shape == "sin":
            ramp = min(0.2, 0.25 * (tb - ta))
            wave = wave * _minjerk((t - ta) / ramp) * _minjerk((tb - t) / ramp)
        for d, a in osc.dofs.items():
            angles[:, _DOF[d]] += a * (amp if _ANGLE_MASK[_DOF[d]] or d == "flight" else 1.0) * wave

    # postural sway: slow sums of sinusoids of about a degree
    for d in _SWAY_DOFS:
        for _ in range(2):
            angles[:, _DOF[d]] += rng.normal(0.0, 1.0) * np.sin(
                2.0 * np.pi * rng.uniform(0.15, 0.7) * t + rng.uniform(0.0, 2.0 * np.pi)
            )
    for s in _SIDES:
        for d in (f"plant_{s}", f"flat_{s}"):
            angles[:, _DOF[d]] = np.clip(angles[:, _DOF[d]], 0.0, 1.0)
    for d, (lo, hi) in _LIMITS.items():
        angles[:, _DOF[d]] = _soft_clip(angles[:, _DOF[d]], lo, hi)
    return t, angles


# =============================================================================================
# forward kinematics
# =============================================================================================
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
    L = body.lengths
    T = angles.shape[0]
    a = np.deg2rad(angles)
    A = lambda name: a[:, _DOF[name]]  # noqa: E731
    up = np.array([0.0, 0.0, 1.0])
    down = -up
    J: Dict[str, np.ndarray] = {}
    feet: Dict[str, Dict[str, np.ndarray]] = {}  # foot points relative to the ankle
    bend: Dict[str, np.ndarray] = {}

    # trunk: pelvis -> (lower back, upper back: rigid with the pelvis) -> bend at the upper back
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

    for s in _SIDES:
        sg = _SIGN[s]
        # clavicle: elevation about the forward axis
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

        # leg: thigh orientation relative to the upright body, hip joint on the pelvis
        J[f"hip_{s}"] = _apply(R_p, [0.0, sg * L["hip_w"], -L["hip_drop"]])
        R_th = _ry(-A(f"hip_flex_{s}")) @ _rx(sg * A(f"hip_abd_{s}")) @ _rz(sg * A(f"hip_rot_{s}"))
        J[f"knee_{s}"] = J[f"hip_{s}"] + _apply(R_th, L["thigh"] * down)
        R_sh = R_th @ _ry(A(f"knee_{s}"))
        J[f"ankle_{s}"] = J[f"knee_{s}"] + _apply(R_sh, L["shin"] * down)
        bend[s] = _apply(R_th, [1.0, 0.0, 0.0])  # the way the knee bends
        # a flat foot is level with its initial heading; a free one follows the shin and the
        # ankle angle; in between, the rotations are interpolated
        level = np.arctan2(R_sh[0, 2, 0], R_sh[0, 2, 2])  # plantar flexion making the foot level
        fwd = R_sh[0] @ _ry(np.array(level)) @ np.array([1.0, 0.0, 0.0])
        R_level = _rz(np.array(np.arctan2(fwd[1], fwd[0])))
        R_free = R_sh @ _ry(A(f"ankle_{s}"))
        w = angles[:, _DOF[f"flat_{s}"]]
        R_f = R_free @ _rot_exp(w[:, None] * _rot_log(np.swapaxes(R_free, 1, 2) @ R_level))
        feet[s] = {
            "heel": _apply(R_f, [-L["heel"], 0.0, -L["ankle_h"]]),
            "ball": _apply(R_f, [L["ball"], 0.0, -L["ankle_h"]]),
        }
        feet[s]["toe"] = feet[s]["ball"] + _apply(R_f, [L["toes"], 0.0, 0.006 * body.height])

    # place the pelvis: lowest foot point on the floor, anchor foot fixed horizontally
    lowest = {s: np.min([J[f"ankle_{s}"][:, 2] + p[:, 2] for p in feet[s].values()], axis=0) for s in _SIDES}
    offset = np.zeros((T, 3))
    offset[:, 2] = -np.minimum(lowest["l"], lowest["r"]) + angles[:, _DOF["flight"]]
    if anchor is not None:
        sides = _SIDES if anchor == "both" else (anchor,)
        foot = np.mean([J[f"ankle_{s}"][:, :2] for s in sides], axis=0)
        offset[:, :2] = foot[:1] - foot
    J = {k: v + offset for k, v in J.items()}

    # planted legs: two-link inverse kinematics that keeps the ankle where it stood at the start
    for s in _SIDES:
        w = angles[:, _DOF[f"plant_{s}"]][:, None]
        hip, knee, ankle = J[f"hip_{s}"], J[f"knee_{s}"], J[f"ankle_{s}"]
        if w.max() > 0:
            fixed = ankle[0].copy()
            fixed[2] -= lowest[s][0] + offset[0, 2]  # this foot's lowest point on the floor
            target = w * fixed + (1.0 - w) * ankle
            knee, ankle = _two_link(hip, target, knee - hip + 1e-3 * bend[s], L["thigh"], L["shin"])
            J[f"knee_{s}"], J[f"ankle_{s}"] = knee, ankle
        for p, off in feet[s].items():
            J[f"{p}_{s}"] = ankle + off
    return J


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


# =============================================================================================
# one instance
# =============================================================================================
CleanFn = Callable[..., Tuple[Optional[np.ndarray], dict]]


def virtual_path(label: str, subject: Union[int, str], take: Union[int, str], layout: str = "kinect20") -> str:
    """The virtual path of one instance: ``synthetic://<layout>/<label>/s<subject>/e<take>``."""
    return f"{_SCHEME}{layout}/{label}/s{subject}/e{take}"


def parse_virtual_path(path: Union[str, Path]) -> Tuple[str, str, str, str]:
    """``(layout, label, subject, take)`` of a :func:`virtual_path` (also after ``Path()`` folded ``//``)."""
    s = str(path).replace("\\", "/")
    for prefix in (_SCHEME, "synthetic:/"):
        if s.startswith(prefix):
            parts = s[len(prefix):].strip("/").split("/")
            if len(parts) == 4 and parts[2][:1] == "s" and parts[3][:1] == "e":
                return parts[0], parts[1], parts[2][1:], parts[3][1:]
    raise ValueError(f"{path}: not a synthetic path; expected {_SCHEME}<layout>/<label>/s<subject>/e<take>")


def _check(label: str, layout: str) -> None:
    if label not in ACTIVITY_SPECS:
        raise ValueError(f"unknown synthetic activity {label!r}; known: {', '.join(ACTIVITIES)}")
    if layout not in LAYOUTS:
        raise ValueError(f"unknown synthetic layout {layout!r}; known: {', '.join(LAYOUTS)}")


def simulate(
    label: str,
    subject: Union[int, str],
    take: Union[int, str],
    *,
    layout: str = "kinect20",
    fps: float = 30.0,
    seed: int = 0,
    noise: Optional[float] = None,
    drop_rate: Optional[float] = None,
    variability: float = 1.0,
) -> Tuple[np.ndarray, dict]:
    """Raw sensor output of one instance, before gap filling.

    Parameters
    ----------
    label, subject, take, layout, fps, seed, noise, drop_rate, variability
        See :func:`generate`.

    Returns
    -------
    positions : ndarray, shape (T, J, 3), float64
        World-frame positions (z up, metres); dropped frames are all zero.
    meta : dict
        ``synthetic``, ``layout``, ``seed``, ``noise``, ``drop_rate``, ``dropped_frames``,
        ``height`` (subject height), ``duration``, ``heading`` (radians) and ``origin`` (x, y).
    """
    _check(label, layout)
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    noise = DEFAULT_NOISE[layout] if noise is None else float(noise)
    drop_rate = DEFAULT_DROP_RATE[layout] if drop_rate is None else float(drop_rate)
    if noise < 0 or not 0.0 <= drop_rate < 1.0 or variability < 0:
        raise ValueError(
            f"noise and variability must be >= 0 and drop_rate in [0, 1), got {noise}, {variability}, {drop_rate}"
        )
    act = ACTIVITY_SPECS[label]
    body = subject_body(subject, seed)
    ids = [_int_id(seed), _int_id(subject), _int_id(take), zlib.crc32(label.encode())]
    rng = np.random.default_rng([ids[0], 0x1A] + ids[1:])
    style = activity_style(act, subject, seed, variability)
    t, angles = joint_angles(act, body, rng, fps, style, variability)
    J = forward_kinematics(body, angles, act.anchor)
    pos = _layout_positions(J, layout)

    # world placement: heading about z, position on the floor
    heading = rng.uniform(0.0, 2.0 * np.pi)
    r, phi = 3.0 * np.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * np.pi)
    origin = np.array([r * np.cos(phi), r * np.sin(phi), 0.0])
    c, s = np.cos(heading), np.sin(heading)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pos = pos @ Rz.T + origin

    # sensor: Gaussian noise and bursts of dropped frames
    srng = np.random.default_rng([ids[0], 0x5E] + ids[1:] + [LAYOUTS.index(layout)])
    if noise > 0:
        pos = pos + srng.normal(0.0, noise, pos.shape)
    T = pos.shape[0]
    dropped = np.zeros(T, dtype=bool)
    drng = np.random.default_rng([ids[0], 0xD0] + ids[1:] + [LAYOUTS.index(layout)])
    if drop_rate > 0:
        mean_burst = 2.5
        for _ in range(int(drng.poisson(drop_rate * T / mean_burst))):
            n = int(drng.integers(1, 5))
            start = int(drng.integers(0, max(T - n, 1)))
            dropped[start : start + n] = True
        pos[dropped] = 0.0
    meta = {
        "synthetic": True, "layout": layout, "seed": int(seed), "noise": noise, "drop_rate": drop_rate,
        "variability": float(variability),
        "dropped_frames": int(dropped.sum()), "height": body.height, "duration": float(t[-1]),
        "heading": float(heading), "origin": (float(origin[0]), float(origin[1])),
    }
    return pos, meta


def _record(
    label: str, subject, take, *, layout: str, fps: float, seed: int, noise, drop_rate, variability: float = 1.0,
    clean: Optional[CleanFn] = None, max_gap: int = 10, min_frames: int = 15,
) -> Optional[SkeletonRecord]:
    raw, meta = simulate(label, subject, take, layout=layout, fps=fps, seed=seed, noise=noise, drop_rate=drop_rate,
                         variability=variability)
    path = virtual_path(label, subject, take, layout)
    if clean is None:
        positions, info = clean_sequence(raw, path=path, max_gap=max_gap, min_frames=min_frames)
    else:
        positions, info = clean(raw, path=path)
    if positions is None:
        return None
    meta.update(info)
    return SkeletonRecord(positions, float(fps), layout, label, str(subject), str(take), path, meta)


def generate(
    label: str,
    subject: Union[int, str] = 1,
    take: Union[int, str] = 1,
    *,
    layout: str = "kinect20",
    fps: float = 30.0,
    seed: int = 0,
    noise: Optional[float] = None,
    drop_rate: Optional[float] = None,
    variability: float = 1.0,
    max_gap: int = 10,
    min_frames: int = 15,
) -> SkeletonRecord:
    """One synthetic instance as a cleaned :class:`SkeletonRecord`.

    Parameters
    ----------
    label : str
        One of :data:`ACTIVITIES`.
    subject, take : int or str
        Subject and repetition ids; the body depends on ``(seed, subject)``, the motion on
        ``(seed, subject, take, label)``.
    layout : {"kinect20", "mocap31"}
        Skeleton model of the positions (20 or 31 joints).
    fps : float
        Frame rate in Hz.
    seed : int
        Dataset seed.
    noise : float, optional
        Sensor noise, standard deviation per coordinate in metres (default 0.01 for Kinect,
        0.002 for MoCap; 0 for exact rigid bones).
    drop_rate : float, optional
        Expected fraction of dropped frames, in bursts of 1-4 frames (default 0.02 for Kinect,
        0 for MoCap).  Dropped frames are interpolated by :func:`haul.data.gaps.clean_sequence`.
    variability : float
        Scale of how differently subjects and takes perform an activity (posture offsets,
        key-pose and amplitude spreads; not speed, timing, sway or placement).  1 is the
        default difficulty; larger values make the similar classes overlap more.
    max_gap, min_frames : int
        Gap-filling settings.

    Returns
    -------
    SkeletonRecord
        ``positions`` of shape (T, J, 3), float32, world frame with z up; T is 1.5-3 s of frames.
        ``meta`` holds the :func:`simulate` entries and the gap-filling counts
        (``missing_frames``, ``filled_frames``, ``trimmed_frames``, ``frames_raw``).

    Raises
    ------
    ValueError
        For an unknown label or layout, or when gap filling leaves fewer than ``min_frames``.
    """
    rec = _record(label, subject, take, layout=layout, fps=fps, seed=seed, noise=noise, drop_rate=drop_rate,
                  variability=variability, max_gap=max_gap, min_frames=min_frames)
    if rec is None:
        raise ValueError(f"{virtual_path(label, subject, take, layout)}: too few frames left after gap filling")
    return rec


# =============================================================================================
# the source
# =============================================================================================
class SyntheticSource(SkeletonSource):
    """The embedded synthetic dataset: every activity by every subject, ``n_reps`` times.

    Parameters
    ----------
    root : ignored
        The data is generated; no folder is read.
    layout : {"kinect20", "mocap31"}
        Skeleton model of the records.
    n_subjects : int
        Subjects ``"1"`` .. ``"n_subjects"``.
    n_reps : int
        Takes ``"1"`` .. ``"n_reps"`` per subject and activity.
    fps : float
        Frame rate in Hz.
    noise : float, optional
        Sensor noise in metres per coordinate (layout default when None).
    drop_rate : float, optional
        Fraction of dropped frames (layout default when None: 0.02 Kinect, 0 MoCap).
    seed : int
        Dataset seed: the same options always give identical data.
    variability : float
        How differently subjects and takes perform an activity (see :func:`generate`).
    classes : sequence of str, optional
        Subset of :data:`ACTIVITIES` (all when None).
    **kwargs
        ``min_frames``, ``max_gap``, ``progress`` of :class:`SkeletonSource`.
    """

    name = "synthetic"
    description = "nothing: the synthetic dataset is generated (options layout, n_subjects, n_reps, seed)"
    needs_root = False

    def __init__(
        self,
        root=None,
        *,
        layout: str = "kinect20",
        n_subjects: int = 6,
        n_reps: int = 5,
        fps: float = 30.0,
        noise: Optional[float] = None,
        drop_rate: Optional[float] = None,
        seed: int = 0,
        variability: float = 1.0,
        classes: Optional[Sequence[str]] = None,
        **kwargs,
    ) -> None:
        super().__init__(root, **kwargs)
        key = "dataset.options"
        if layout not in LAYOUTS:
            raise ConfigError(f"{key}.layout", f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
        if int(n_subjects) < 1 or int(n_reps) < 1:
            raise ConfigError(f"{key}.n_subjects", f"n_subjects and n_reps must be >= 1, got {n_subjects}, {n_reps}")
        if float(fps) <= 0:
            raise ConfigError(f"{key}.fps", f"must be positive, got {fps}")
        if noise is not None and float(noise) < 0:
            raise ConfigError(f"{key}.noise", f"must be >= 0, got {noise}")
        if drop_rate is not None and not 0.0 <= float(drop_rate) < 1.0:
            raise ConfigError(f"{key}.drop_rate", f"must be in [0, 1), got {drop_rate}")
        if float(variability) < 0:
            raise ConfigError(f"{key}.variability", f"must be >= 0, got {variability}")
        if isinstance(classes, str):
            classes = [classes]
        if classes is not None:
            unknown = [c for c in classes if c not in ACTIVITY_SPECS]
            if unknown:
                raise ConfigError(f"{key}.classes", f"unknown activities {unknown}; known: {', '.join(ACTIVITIES)}")
        self.layout = layout
        self.n_subjects = int(n_subjects)
        self.n_reps = int(n_reps)
        self.fps = float(fps)
        self.noise = None if noise is None else float(noise)
        self.drop_rate = None if drop_rate is None else float(drop_rate)
        self.seed = int(seed)
        self.variability = float(variability)
        self.classes = tuple(ACTIVITIES if classes is None else [c for c in ACTIVITIES if c in set(classes)])

    def list_files(self) -> List[str]:  # type: ignore[override]
        """Virtual paths of every instance, by activity, subject and take."""
        return [
            virtual_path(label, s, e, self.layout)
            for label in self.classes
            for s in range(1, self.n_subjects + 1)
            for e in range(1, self.n_reps + 1)
        ]

    def read_file(self, path) -> List[SkeletonRecord]:
        """The one instance a virtual path names (empty if gap filling dropped it)."""
        layout, label, subject, take = parse_virtual_path(path)
        try:
            _check(label, layout)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        rec = _record(label, subject, take, layout=layout, fps=self.fps, seed=self.seed, noise=self.noise,
                      drop_rate=self.drop_rate, variability=self.variability, clean=self.clean)
        return [] if rec is None else [rec]

    def load(self, files: Optional[Sequence] = None) -> List[SkeletonRecord]:
        """Generate every instance (or those of the given virtual paths), in path order."""
        files = self.list_files() if files is None else list(files)
        records: List[SkeletonRecord] = []
        for path in tqdm(files, desc=f"generating {self.name}", unit="take", disable=not self.progress, leave=False):
            records.extend(self.read_file(path))
        return records


def register(reg) -> None:
    """Add :class:`SyntheticSource` to ``reg.sources`` as ``synthetic``."""
    reg.sources.add("synthetic", SyntheticSource)
