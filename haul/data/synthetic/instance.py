"""The synthetic generator: one instance."""
from __future__ import annotations

import zlib
from pathlib import Path
from typing import Callable, Optional, Tuple, Union

import numpy as np

from haul.data.gaps import clean_sequence
from haul.data.record import SkeletonRecord
from haul.data.synthetic.constants import DEFAULT_DROP_RATE, DEFAULT_NOISE, LAYOUTS, _SCHEME
from haul.data.synthetic.activities import ACTIVITIES, ACTIVITY_SPECS
from haul.data.synthetic.body import _int_id, subject_body
from haul.data.synthetic.angles import activity_style, joint_angles
from haul.data.synthetic.kinematics import _layout_positions, forward_kinematics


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
