"""The synthetic generator: degrees of freedom."""
from __future__ import annotations

from typing import Dict, Mapping, Tuple

import numpy as np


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
