"""The synthetic generator: joint-angle curves."""
from __future__ import annotations

import zlib
from typing import Dict, Mapping, Optional, Tuple, Union

import numpy as np

from haul.data.synthetic.dofs import DOFS, _ANGLE_MASK, _DOF, _SIDES
from haul.data.synthetic.activities import Activity, _BASES, _POSTURE_DOFS, _SWAY_DOFS, _symmetrise
from haul.data.synthetic.body import Body, _int_id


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
    t, knots = _knot_times(act, body, rng, fps)
    keys, amp = _key_poses(act, body, rng, style, variability)
    angles = _interpolate(keys, knots, t)
    _add_oscillations(angles, act, knots, t, rng, amp)
    _add_sway_and_limits(angles, t, rng)
    return t, angles


def _knot_times(act: Activity, body: Body, rng: np.random.Generator, fps: float) -> Tuple[np.ndarray, np.ndarray]:
    """Frame times (s) and the key poses' times: hold, transitions (jittered), hold."""
    duration = float(np.clip(act.duration * body.speed * rng.uniform(0.85, 1.18), 1.5, 3.0))
    T = int(round(duration * fps)) + 1
    t = np.arange(T) / fps
    duration = t[-1]
    w = np.array([k[0] for k in act.keys], dtype=float)
    w = w * rng.uniform(0.8, 1.25, len(w))
    w[0] *= rng.uniform(0.3, 1.5)  # the hold before the motion starts
    lead_out = rng.uniform(0.03, 0.12) * max(w[1:].sum(), 1e-9)
    knots = np.cumsum(w)
    return t, knots / (knots[-1] + lead_out) * duration


def _key_poses(act: Activity, body: Body, rng: np.random.Generator, style, variability: float):
    """Key poses = base + subject style + instance posture + amplitude * delta; and the amplitude."""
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
    return keys, amp


def _interpolate(keys: np.ndarray, knots: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Minimum-jerk interpolation between consecutive key poses: shape (T, len(DOFS))."""
    if len(knots) > 1:
        seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
        tau = (t - knots[seg]) / np.maximum(knots[seg + 1] - knots[seg], 1e-9)
        s = _minjerk(tau)[:, None]
        return keys[seg] + s * (keys[seg + 1] - keys[seg])
    return np.repeat(keys[:1], len(t), axis=0)


def _add_oscillations(angles: np.ndarray, act: Activity, knots, t, rng: np.random.Generator, amp: float) -> None:
    """Periodic parts, in place; oscillations of one activity that share a cycle range share the draw."""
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


def _add_sway_and_limits(angles: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> None:
    """Postural sway (slow sums of sinusoids of about a degree), then the joint limits, in place."""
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
