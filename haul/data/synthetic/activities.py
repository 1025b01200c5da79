"""The synthetic generator: activities."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Mapping, Optional, Tuple

import numpy as np

from haul.data.synthetic.dofs import _DOF, _both, _mirror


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
