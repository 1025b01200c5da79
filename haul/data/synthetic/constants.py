"""The synthetic generator: layouts, sensor defaults and the activity pairs."""
from __future__ import annotations

from typing import Dict, Tuple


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
