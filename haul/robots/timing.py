"""Speed and acceleration limits of joint trajectories, and retiming with toppra.

* :func:`velocity_limits` -- the URDF ``velocity`` of each joint (rad/s; the reference
  ``nao_V50_core_nomesh.urdf`` values, mirrored in :mod:`haul.robots.nao_description`).
* :func:`acceleration_limits` -- chosen from effort and inertia:
  ``a_max = fraction * effort / I_max`` (default fraction 0.5: half the joint's rated torque is
  left for gravity and disturbances).  ``I_max`` is the largest moment of inertia the joint has
  to turn about its axis, from haul's published link masses and centres of mass at the
  stretched zero pose (parallel-axis theorem, plus each link's own box/cylinder/sphere inertia):
  the links beyond the joint (torso held), and for leg joints also the body above the joint
  shared by the two legs (a standing robot turns its body with its legs).  Capped at
  ``velocity / 0.1 s`` (:data:`RISE_TIME_S`) for light links.
* :func:`check` -- position, velocity and acceleration violations and frame-to-frame jumps of
  keyframes at their exported timing (finite differences; the robot starts and ends at rest).
* :func:`retime` -- time-parameterisation under velocity and acceleration limits with toppra
  (``TOPPRA``, a monotone PCHIP path through the keyframes so the path never overshoots a
  keyframe, hence never a joint limit), never faster than ``speed`` times the original timing,
  starting and ending at rest; then resampled at a rate fine enough that every frame-to-frame
  change stays within ``velocity limit * dt``.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from haul.robots import nao_description as desc

#: Fraction of the rated effort used for acceleration (the rest is left for gravity/disturbances).
ACCEL_FRACTION = 0.5
#: No joint reaches its full speed from rest in less than this (caps the acceleration of light
#: links whose inertia about the axis is tiny at the stretched pose: ElbowYaw, WristYaw, HeadYaw).
RISE_TIME_S = 0.1


def velocity_limits(joint_names: Sequence[str]) -> np.ndarray:
    """Velocity limit (rad/s; hands: openings/s) of each joint, shape (n,)."""
    specs = desc.joint_specs()
    return np.array([specs[n].velocity for n in joint_names], dtype=np.float64)


def _inertia_about(links: Sequence[str], origin: np.ndarray, axis: np.ndarray) -> float:
    pos = desc.zero_pose_positions()  # every rotation is the identity at the zero pose
    total = 0.0
    for link in links:
        m, c, I = desc.link_mass_properties(link)
        if m == 0.0:
            continue
        r = np.asarray(pos[link]) + c - origin
        r_perp = r - (r @ axis) * axis
        total += m * float(r_perp @ r_perp) + float(axis ** 2 @ I)
    return total


def acceleration_limits(joint_names: Sequence[str], *, fraction: float = ACCEL_FRACTION) -> np.ndarray:
    """Acceleration limit of each joint (rad/s^2), ``fraction * effort / I_max``, shape (n,).

    See the module docstring for ``I_max``.  The hands (no inertia model) get
    ``fraction * velocity / 0.05 s``.
    """
    specs = desc.joint_specs()
    links = desc.link_names()
    pos = desc.zero_pose_positions()
    out = []
    for n in joint_names:
        j = specs[n]
        axis = np.asarray(j.axis, dtype=float)
        axis = axis / np.linalg.norm(axis)
        origin = np.asarray(pos[j.child])
        distal = [lk for lk in links if n in desc.ancestor_joints(lk) or lk == j.child]
        I = _inertia_about(distal, origin, axis)
        if "Hip" in n or "Knee" in n or "Ankle" in n:
            body = [lk for lk in links if lk not in distal and not lk.startswith(("R", "r_") if n[0] == "L" else ("L", "l_"))]
            I = max(I, 0.5 * _inertia_about(body, origin, axis))
        cap = j.velocity / RISE_TIME_S
        out.append(cap if (n.endswith("Hand") or I <= 0) else min(fraction * j.effort / I, cap))
    return np.array(out, dtype=np.float64)


@dataclass
class TimingReport:
    """Limit checks of keyframes ``q`` (T, n) at times ``t`` (T,).

    Counts are keyframe values (frames x joints) beyond a limit by more than the tolerance;
    ``jumps`` counts frame-to-frame changes above ``velocity limit * dt``.
    """

    frames: int
    duration_s: float
    position_violations: int
    velocity_violations: int
    acceleration_violations: int
    jumps: int
    max_velocity_ratio: float  # max |v| / v_max over joints and frames
    max_acceleration_ratio: float  # max |a| / a_max
    worst_velocity_joint: Optional[str] = None
    worst_acceleration_joint: Optional[str] = None

    def ok(self) -> bool:
        return not (self.position_violations or self.velocity_violations or self.acceleration_violations or self.jumps)

    def to_dict(self) -> Dict[str, object]:
        return asdict(self)


def check(
    joint_names: Sequence[str],
    q: np.ndarray,
    times: np.ndarray,
    *,
    lower: np.ndarray,
    upper: np.ndarray,
    vmax: Optional[np.ndarray] = None,
    amax: Optional[np.ndarray] = None,
    tol: float = 1e-6,
    rest: bool = True,
) -> TimingReport:
    """Check keyframes against position, velocity and acceleration limits.

    Parameters
    ----------
    joint_names : sequence of str, length n
    q : ndarray, shape (T, n)
    times : ndarray, shape (T,)
        Strictly increasing seconds.
    lower, upper : ndarray, shape (n,)
    vmax, amax : ndarray, shape (n,), optional
        Default :func:`velocity_limits` / :func:`acceleration_limits`.
    tol : float
        Radians beyond a position limit that still count as inside; velocities and
        accelerations get a relative tolerance of 1e-6.
    rest : bool
        The robot is at rest before the first and after the last keyframe (adds the
        accelerations from and to rest).

    Returns
    -------
    TimingReport
    """
    q = np.asarray(q, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    names = list(joint_names)
    vmax = velocity_limits(names) if vmax is None else np.asarray(vmax, dtype=np.float64)
    amax = acceleration_limits(names) if amax is None else np.asarray(amax, dtype=np.float64)
    pos = int(((q < lower[None] - tol) | (q > upper[None] + tol)).sum())
    T = q.shape[0]
    vel = acc = jumps = 0
    vr = ar = 0.0
    wv = wa = None
    if T >= 2:
        dt = np.diff(t)[:, None]
        v = np.diff(q, axis=0) / dt  # (T-1, n), velocity over each interval
        ratio = np.abs(v) / vmax[None]
        vel = int((ratio > 1 + 1e-6).sum())
        jumps = int((np.abs(np.diff(q, axis=0)) > vmax[None] * dt * (1 + 1e-6) + 1e-9).sum())
        vr = float(ratio.max())
        wv = names[int(np.argmax(ratio.max(axis=0)))]
        if rest:
            v = np.concatenate([np.zeros((1, v.shape[1])), v, np.zeros((1, v.shape[1]))])
            mid = np.concatenate([[t[1] - t[0]], 0.5 * (t[2:] - t[:-2]), [t[-1] - t[-2]]])[:, None]
        else:
            mid = 0.5 * (t[2:] - t[:-2])[:, None]
        if v.shape[0] >= 2:
            a = np.diff(v, axis=0) / mid
            aratio = np.abs(a) / amax[None]
            acc = int((aratio > 1 + 1e-6).sum())
            ar = float(aratio.max())
            wa = names[int(np.argmax(aratio.max(axis=0)))]
    return TimingReport(frames=T, duration_s=float(t[-1] - t[0]) if T else 0.0, position_violations=pos,
                        velocity_violations=vel, acceleration_violations=acc, jumps=jumps,
                        max_velocity_ratio=vr, max_acceleration_ratio=ar,
                        worst_velocity_joint=wv, worst_acceleration_joint=wa)


class _PchipPath:
    """A toppra geometric path through keyframes, monotone between them (PCHIP); one extra
    coordinate is the original time itself, so a velocity limit on it bounds the playback rate."""

    def __init__(self, s: np.ndarray, q: np.ndarray) -> None:
        from scipy.interpolate import PchipInterpolator

        self._s = s
        self._p = PchipInterpolator(s, q, axis=0)
        self._d = self._p.derivative(1)
        self._dd = self._p.derivative(2)
        self._n = q.shape[1]

    # the toppra AbstractGeometricPath interface
    def __call__(self, ss, order: int = 0):
        ss = np.asarray(ss, dtype=np.float64)
        f = (self._p, self._d, self._dd)[order](ss)
        if order == 0:
            extra = ss[..., None] if ss.ndim else np.asarray([ss])
        else:
            extra = np.full(ss.shape + (1,), 1.0 if order == 1 else 0.0)
        return np.concatenate([f, extra], axis=-1)

    @property
    def dof(self) -> int:
        return self._n + 1

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([self._s[0], self._s[-1]])

    @property
    def waypoints(self):
        return self._s, self(self._s)


@dataclass
class RetimeReport:
    """What :func:`retime` did."""

    original_duration_s: float
    retimed_duration_s: float
    speed: float
    retimed: bool
    frames_in: int
    frames_out: int
    fps_out: float
    method: str = "toppra.TOPPRA (PCHIP path, ParametrizeConstAccel)"
    notes: List[str] = field(default_factory=list)
    #: for every output keyframe, the input keyframe (float index) it plays
    source_frames: Optional[np.ndarray] = None

    def to_dict(self) -> Dict[str, object]:
        d = asdict(self)
        d.pop("source_frames")
        return d


def retime(
    joint_names: Sequence[str],
    q: np.ndarray,
    fps: float,
    *,
    speed: float = 1.0,
    vmax: Optional[np.ndarray] = None,
    amax: Optional[np.ndarray] = None,
    lower: Optional[np.ndarray] = None,
    upper: Optional[np.ndarray] = None,
    safety: float = 0.85,
) -> Tuple[np.ndarray, float, RetimeReport]:
    """Retime keyframes so velocity and acceleration stay within limits; resample them.

    Parameters
    ----------
    joint_names : sequence of str, length n
    q : ndarray, shape (T, n)
        Keyframes at ``fps`` (the original timing).
    fps : float
    speed : float
        At most this fraction of the original speed anywhere (1: never faster than the
        original; 0.5: everything at least twice as slow).
    vmax, amax : ndarray, shape (n,), optional
        Limits (default :func:`velocity_limits`, :func:`acceleration_limits`).
    lower, upper : ndarray, shape (n,), optional
        Position limits the resampled keyframes are clipped into (the path stays within the
        keyframes' range anyway; this removes float round-off).
    safety : float
        toppra plans with ``safety * limits``, so the finite-difference check of the resampled
        keyframes at the full limits passes.

    Returns
    -------
    q_out : ndarray, shape (T', n)
        Keyframes at ``fps_out``, starting and ending at rest.
    fps_out : float
        Equal to ``fps`` unless a finer rate was needed for the jump bound.
    report : RetimeReport
    """
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    if not (speed > 0 and math.isfinite(speed)):
        raise ValueError(f"robot.speed: must be a positive number (1: original speed, 0.5: half), got {speed!r}")
    q = np.asarray(q, dtype=np.float64)
    names = list(joint_names)
    T, n = q.shape
    vmax = velocity_limits(names) if vmax is None else np.asarray(vmax, dtype=np.float64)
    amax = acceleration_limits(names) if amax is None else np.asarray(amax, dtype=np.float64)
    orig = (T - 1) / fps
    if T < 2 or float(np.abs(np.diff(q, axis=0)).max(initial=0.0)) == 0.0:
        rep = RetimeReport(orig, orig, speed, False, T, T, float(fps), method="none (no motion)",
                           source_frames=np.arange(T, dtype=float))
        return q.copy(), float(fps), rep
    s = np.arange(T, dtype=np.float64) / fps
    path = _PchipPath(s, q)
    log = logging.getLogger("toppra")
    level = log.level
    log.setLevel(logging.ERROR)  # a failed grid is retried below and reported in the notes
    try:
        return _retime(path, s, q, names, T, n, fps, orig, speed, vmax, amax, lower, upper, safety)
    finally:
        log.setLevel(level)


def _retime(path, s, q, names, T, n, fps, orig, speed, vmax, amax, lower, upper, safety):
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    v = np.concatenate([safety * vmax, [speed]])
    a = np.concatenate([safety * amax, [1e6]])
    h = np.diff(s)
    # gridpoints just inside both ends of every keyframe interval and at its middle: the PCHIP
    # path's second derivative jumps at keyframes, so both sides are constrained.  toppra's
    # seidel solver sometimes reports a badly conditioned instance; coarser grids are tried next
    grids = [np.unique(np.concatenate([s[:1], s[-1:], s[:-1] + 0.02 * h, s[:-1] + 0.5 * h, s[1:] - 0.02 * h])),
             np.unique(np.concatenate([s, s[:-1] + 0.5 * h])), s]
    lo = None if lower is None else np.asarray(lower, dtype=np.float64)
    hi = None if upper is None else np.asarray(upper, dtype=np.float64)
    notes: List[str] = []
    method = "toppra.TOPPRA (PCHIP path, ParametrizeConstAccel)"
    for attempt in range(6):
        v = np.concatenate([safety * vmax, [speed]])
        a = np.concatenate([safety * amax, [100.0]])
        pc_v = constraint.JointVelocityConstraint(np.stack([-v, v], axis=1))
        pc_a = constraint.JointAccelerationConstraint(np.stack([-a, a], axis=1))
        traj = None
        for g, grid in enumerate(grids):
            inst = algo.TOPPRA([pc_v, pc_a], path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
            traj = inst.compute_trajectory(0.0, 0.0)
            if traj is not None:
                if g:
                    notes.append(f"toppra failed on the finer grid; solved on grid {g + 1} ({len(grid)} points)")
                break
        if traj is None:
            raise ValueError("retiming failed: toppra found no parameterisation within the velocity and "
                             "acceleration limits")
        Q, fps_out, dur, src = _resample(traj, q, n, float(fps), lo, hi)
        # the keyframes are checked as exported (finite differences); between toppra's gridpoints
        # the sampled acceleration can exceed the plan, so plan tighter until the check passes
        chk = check(names, Q, np.arange(len(Q)) / fps_out, lower=lo if lo is not None else Q.min(0),
                    upper=hi if hi is not None else Q.max(0), vmax=vmax, amax=amax)
        if chk.ok():
            break
        ratio = max(chk.max_velocity_ratio, chk.max_acceleration_ratio, 1.0)
        notes.append(f"attempt {attempt + 1}: planned at {safety:.3g} x limits, sampled peak {ratio:.3g} x limit; tightened")
        safety = safety / (1.05 * ratio)
    rep = RetimeReport(orig, float((len(Q) - 1) / fps_out), speed, True, T, len(Q), fps_out, method=method, notes=notes,
                       source_frames=np.clip(src * fps, 0, T - 1))
    return Q, fps_out, rep


def _resample(traj, q: np.ndarray, n: int, fps: float, lo, hi) -> Tuple[np.ndarray, float, float]:
    dur = float(traj.duration)
    K = max(int(math.ceil(dur * fps)), 1) + 1
    tt = np.linspace(0.0, dur, K)
    X = traj(tt)
    Q, src = X[:, :n], X[:, n]  # the extra coordinate is the original time
    Q[0], Q[-1] = q[0], q[-1]
    if lo is not None and hi is not None:
        Q = np.clip(Q, lo[None], hi[None])
    return Q, float((K - 1) / dur) if dur > 0 else fps, dur, src
