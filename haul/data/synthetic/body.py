"""The synthetic generator: the body."""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Dict, Union

import numpy as np

from haul.data.synthetic.dofs import DOFS, _DOF
from haul.data.synthetic.activities import _POSTURE_DOFS, _symmetrise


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
