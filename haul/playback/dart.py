"""Joint-trajectory playback in DART (dartpy 6.x): registry ``playback``, name ``dart``.

:class:`DartPlayback` loads a robot's URDF (``robot.urdf``, written to a temporary file) with
``dartpy.utils.DartLoader``, welds the torso to the world (the loader's ``FIXED`` root joint
type) and replays a joint trajectory ``q`` of shape ``(T, n_joints)`` at ``fps`` frames per
second in one of two modes:

``kinematic``
    ``skel.setPositions`` per frame (no dynamics): what a position-controlled robot would show
    if it tracked perfectly.  The reached positions equal the commanded ones, clipped into the
    joint limits when ``enforce_limits`` is on.
``velocity``
    Velocity-commanded actuators stepping a :class:`dartpy.simulation.World` at ``time_step``
    (reduced so that a whole number of steps fits in one frame).  Every step commands, per
    joint, the trajectory's velocity (feed-forward, linear interpolation between frames) plus
    ``gain`` times the position error, clipped to the URDF's velocity limits.  With the default
    ``actuator: servo`` (DART's ``SERVO`` actuator: a velocity servo whose force is bounded by the
    URDF's effort limits, with DART's joint-limit constraints), the simulated joints also feel
    gravity (on by default).  A ``<mimic>`` follower (RHipYawPitch) is commanded towards its
    leader's target (``coupling: command``) or left to DART's ``MIMIC`` actuator
    (``coupling: mimic``, which lags by about 2.5 steps).  ``actuator: velocity`` uses DART's
    ``VELOCITY`` actuator, which sets joint velocities exactly but ignores DART's position
    limits (measured with dartpy 6.20.0), so haul clamps each command so that the next position
    stays within the limits.

The joint positions actually reached are read back (``skel.getPositions()``) once per frame and
mapped from DART's dof order to the robot's joint names BY NAME.  :class:`PlaybackResult`
holds the commanded and reached trajectories and ``metrics``: a JSON-serialisable dict (for
``metrics.json`` under ``robot``) with tracking error (mean/max/RMS radians, overall and per
joint), joint-limit violations of the reached and of the commanded trajectory, velocities
above the URDF limits, the coupling error, a check of DART's forward kinematics against the
robot's own (``robot.transforms``) and timing.

Rendering (``render: true`` and a GIF path given to :meth:`DartPlayback.play`): when a display
is available (``DISPLAY`` set, e.g. under ``xvfb-run``), DART's OpenSceneGraph viewer draws each
frame in a window that is grabbed with Pillow (the wheel's offscreen capture does not work); the
viewer runs in a child process so that a broken GL stack cannot take the run down.  Otherwise,
or when the viewer fails, :func:`haul.robots.plots.robot_gif` (matplotlib) draws the reached
trajectory.  ``metrics["render"]`` says which renderer made the file and why.

dartpy is imported inside the methods: importing this module has no side effect.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from haul.errors import HaulError

__all__ = ["DartPlayback", "PlaybackResult", "URDFError", "MODES", "ACTUATORS", "COUPLINGS", "load_skeleton"]

PathLike = Union[str, Path]

#: Playback modes.
MODES: Tuple[str, ...] = ("kinematic", "velocity")
#: Actuators of the ``velocity`` mode (DART actuator types).
ACTUATORS: Tuple[str, ...] = ("servo", "velocity")
#: How a coupled (URDF ``<mimic>``) joint is driven in the ``velocity`` mode.
COUPLINGS: Tuple[str, ...] = ("command", "mimic")
#: Links whose positions are compared between DART and the robot's own forward kinematics.
FK_CHECK_LINKS: Tuple[str, ...] = ("Head", "l_wrist", "r_wrist", "l_gripper", "r_gripper",
                                   "l_ankle", "r_ankle", "l_sole", "r_sole")


class URDFError(HaulError, ValueError):
    """The robot's URDF is not well-formed XML or DART cannot build a skeleton from it."""


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------
def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):  # torch tensor, without importing torch here
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _dart():
    try:
        import dartpy
    except ImportError as exc:  # pragma: no cover - dartpy is a dependency
        raise HaulError(f"playback 'dart' needs dartpy (DART 6.x Python bindings): {exc}") from exc
    return dartpy


def _check_urdf_xml(urdf: str) -> None:
    if not isinstance(urdf, str) or not urdf.strip():
        raise URDFError("robot URDF: empty (the robot has no 'urdf' text)")
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise URDFError(f"robot URDF is not well-formed XML: {exc}") from None
    if root.tag != "robot":
        raise URDFError(f"robot URDF: the root element is <{root.tag}>, expected <robot>")


def load_skeleton(urdf: str, *, fixed_torso: bool = True):
    """Build a DART skeleton from URDF text.

    Parameters
    ----------
    urdf : str
        URDF text (written to a temporary file that DART's loader reads).
    fixed_torso : bool
        Weld the base link (the torso) to the world (``DartLoader.RootJointType.FIXED``);
        otherwise the base gets DART's default floating (6-dof free) joint.

    Returns
    -------
    dartpy.dynamics.Skeleton
        Joint positions at DART's initial values (the middle of a joint's range when 0 is
        outside it).

    Raises
    ------
    URDFError
        When the text is not well-formed XML, has no ``<robot>`` root, or DART's loader returns
        no skeleton (its own diagnostics go to the process's stderr).
    """
    _check_urdf_xml(urdf)
    dart = _dart()
    loader = dart.utils.DartLoader()
    opts = loader.getOptions()
    rjt = dart.utils.DartLoader.RootJointType
    opts.mDefaultRootJointType = rjt.FIXED if fixed_torso else rjt.FLOATING
    loader.setOptions(opts)
    with tempfile.TemporaryDirectory(prefix="haul-dart-") as d:
        path = Path(d) / "robot.urdf"
        path.write_text(urdf, encoding="utf-8")
        skel = loader.parseSkeleton(str(path))
    if skel is None:
        raise URDFError("DART could not build a skeleton from the robot's URDF (see DART's messages on stderr)")
    if skel.getNumDofs() == 0:
        raise URDFError("the robot's URDF has no movable joint")
    return skel


def _dof_names(skel) -> List[str]:
    return [skel.getDof(i).getName() for i in range(skel.getNumDofs())]


def _robot_limits(robot, names: Sequence[str]) -> Tuple[np.ndarray, np.ndarray]:
    """Lower/upper limits of ``names`` (coupling-intersected ``robot.lower/upper`` when present)."""
    lo = hi = None
    if hasattr(robot, "lower") and hasattr(robot, "upper") and list(names) == list(robot.joint_names):
        lo, hi = _np(robot.lower).reshape(-1), _np(robot.upper).reshape(-1)
        if lo.shape != (len(names),) or hi.shape != (len(names),):
            lo = hi = None
    if lo is None:
        lims = getattr(robot, "limits", {}) or {}
        lo = np.array([float(lims[n][0]) if n in lims else -np.inf for n in names])
        hi = np.array([float(lims[n][1]) if n in lims else np.inf for n in names])
    return lo, hi


def _full_targets(robot, q: np.ndarray) -> Tuple[List[str], np.ndarray]:
    """Joint vectors -> (names, values) of every joint the robot knows (coupling applied)."""
    joints = list(robot.joint_names)
    if hasattr(robot, "to_params") and hasattr(robot, "param_names"):
        names = list(robot.param_names)
        P = _np(robot.to_params(q))
        col = {nm: k for k, nm in enumerate(names)}
        P[:, [col[j] for j in joints]] = q  # keep the caller's float64 values
    else:
        names, P = joints, q.copy()
        col = {nm: k for k, nm in enumerate(names)}
    for f, lead in dict(getattr(robot, "coupling", {}) or {}).items():
        if f in col and lead in col:
            P[:, col[f]] = P[:, col[lead]]
    return names, P


def _first_nonfinite(q: np.ndarray, names: Sequence[str]) -> Optional[str]:
    bad = ~np.isfinite(q)
    if not bad.any():
        return None
    t, j = (int(v) for v in np.argwhere(bad)[0])
    return (f"q: non-finite value {q[t, j]} at frame {t} (of {q.shape[0]}), joint {names[j]!r} (column {j}); "
            f"{int(bad.sum())} non-finite value(s) in all")


def _stats(err: np.ndarray, names: Sequence[str]) -> Dict[str, Any]:
    """Absolute error (T, n) -> mean/max/RMS overall, per joint, worst frame and joint."""
    if err.size == 0:
        return {"mean_rad": 0.0, "max_rad": 0.0, "rms_rad": 0.0, "worst_joint": None, "worst_frame": None, "per_joint": {}}
    t, j = np.unravel_index(int(np.argmax(err)), err.shape)
    return {
        "mean_rad": float(err.mean()),
        "max_rad": float(err.max()),
        "rms_rad": float(np.sqrt(np.mean(err ** 2))),
        "worst_joint": str(names[j]),
        "worst_frame": int(t),
        "per_joint": {str(n): {"mean_rad": float(err[:, k].mean()), "max_rad": float(err[:, k].max())}
                      for k, n in enumerate(names)},
    }


def _violations(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, names: Sequence[str], tol: float) -> Dict[str, Any]:
    excess = np.maximum(lo[None] - q, q - hi[None])  # > 0 outside
    bad = excess > tol
    out: Dict[str, Any] = {"count": int(bad.sum()), "worst_rad": float(max(0.0, excess.max())) if excess.size else 0.0,
                           "worst_joint": None, "worst_frame": None, "tolerance_rad": float(tol)}
    if bad.any():
        t, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
        out["worst_joint"], out["worst_frame"] = str(names[j]), int(t)
        out["per_joint"] = {str(n): int(bad[:, k].sum()) for k, n in enumerate(names) if bad[:, k].any()}
    return out


# ------------------------------------------------------------------------------------------------
# result
# ------------------------------------------------------------------------------------------------
@dataclass
class PlaybackResult:
    """One playback.

    Attributes
    ----------
    mode : str
        ``kinematic`` or ``velocity``.
    joint_names : list of str
        Columns of :attr:`commanded` and :attr:`reached` (the robot's ``joint_names``).
    fps : float
    times : ndarray, shape (T,)
        Seconds, ``k / fps``.
    commanded : ndarray, shape (T, n_joints)
        The trajectory given to :meth:`DartPlayback.play` (coupling applied).
    reached : ndarray, shape (T, n_joints)
        Joint positions DART reached at each frame time.
    metrics : dict
        JSON-serialisable report (see :meth:`DartPlayback.play`).
    gif : Path, optional
        The animation, when one was rendered.
    """

    mode: str
    joint_names: List[str]
    fps: float
    times: np.ndarray
    commanded: np.ndarray
    reached: np.ndarray
    metrics: Dict[str, Any] = field(default_factory=dict)
    gif: Optional[Path] = None

    @property
    def error(self) -> np.ndarray:
        """``|reached - commanded|``, shape (T, n_joints), radians."""
        return np.abs(self.reached - self.commanded)

    def to_dict(self) -> Dict[str, Any]:
        """The metrics (a JSON round-trippable copy), for ``metrics.json`` under ``robot``."""
        return json.loads(json.dumps(self.metrics))


# ------------------------------------------------------------------------------------------------
# the player
# ------------------------------------------------------------------------------------------------
class DartPlayback:
    """Replay robot joint trajectories in DART and report how well they were tracked.

    Parameters
    ----------
    mode : {"velocity", "kinematic"}
        ``kinematic``: ``setPositions`` per frame; ``velocity``: velocity-commanded actuators
        stepping a ``World`` (see the module docstring).
    time_step : float
        Simulation step (seconds) of the ``velocity`` mode, an upper bound: the step used is
        ``1 / (fps * ceil(1 / (fps * time_step)))`` (a whole number of steps per frame).
    fixed_torso : bool
        Weld the torso to the world.  ``False`` leaves DART's floating base (a free joint that
        is neither commanded nor reported; with gravity the robot falls).
    actuator : {"servo", "velocity"}
        DART actuator of the ``velocity`` mode: ``servo`` (force-limited velocity servo,
        position limits as constraints) or ``velocity`` (ideal velocity source; haul clamps the
        commands into the position limits).
    gain : float, optional
        Position-error gain (1/s) of the velocity command.  ``None``: ``1 / step`` (the command
        reaches the interpolated target at the end of each step, when nothing limits it).
    gravity : bool
        Gravity (-9.81 m/s^2 along the torso's z) in the ``velocity`` mode.
    enforce_limits : bool
        Keep every joint within its limits (DART's joint-limit constraints in the ``servo``
        mode, command clamping in the ``velocity`` actuator, clipping in ``kinematic``).
    limit_tolerance : float
        A reached position counts as a limit violation beyond this many radians.
    coupling : {"command", "mimic"}
        ``velocity`` mode, joints that the URDF couples with ``<mimic>`` (NAO: RHipYawPitch
        follows LHipYawPitch; DART gives them its ``MIMIC`` actuator).  ``command``: drive the
        follower like any joint, towards its leader's target (the two stay equal, as on the
        real robot's single motor).  ``mimic``: keep DART's mimic constraint (with dartpy
        6.20.0 the follower lags its leader by about 2.5 simulation steps of motion).
    render : bool
        Draw a GIF when :meth:`play` is given ``gif_path`` (DART's viewer under a display,
        else matplotlib).
    render_size : sequence of 2 int
        Viewer window width, height (pixels).
    max_frames : int
        Most frames in the GIF (sampled evenly).
    viewer_timeout : float
        Seconds the viewer's child process may take before matplotlib is used instead.
    name : str, optional
        Must be ``"dart"`` when given.
    device, dtype, random_state
        Accepted and ignored (the registry may pass them to every component).

    Raises
    ------
    ValueError
        For an unknown mode or actuator, or a non-positive step, naming the option.
    """

    def __init__(
        self,
        mode: str = "velocity",
        time_step: float = 0.005,
        fixed_torso: bool = True,
        actuator: str = "servo",
        gain: Optional[float] = None,
        gravity: bool = True,
        enforce_limits: bool = True,
        limit_tolerance: float = 1e-3,
        coupling: str = "command",
        render: bool = False,
        render_size: Sequence[int] = (480, 480),
        max_frames: int = 60,
        viewer_timeout: float = 120.0,
        *,
        name: Optional[str] = None,
        device: Any = None,
        dtype: Any = None,
        random_state: Any = None,
    ) -> None:
        if name is not None and name != "dart":
            raise ValueError(f"name: DartPlayback is the 'dart' player, got {name!r}")
        if mode not in MODES:
            raise ValueError(f"mode: expected one of {', '.join(MODES)}, got {mode!r}")
        if actuator not in ACTUATORS:
            raise ValueError(f"actuator: expected one of {', '.join(ACTUATORS)}, got {actuator!r}")
        try:
            time_step = float(time_step)
        except (TypeError, ValueError):
            raise ValueError(f"time_step: expected seconds, got {time_step!r}") from None
        if not (time_step > 0 and math.isfinite(time_step)):
            raise ValueError(f"time_step: must be a positive number of seconds, got {time_step!r}")
        if coupling not in COUPLINGS:
            raise ValueError(f"coupling: expected one of {', '.join(COUPLINGS)}, got {coupling!r}")
        if gain is not None:
            gain = float(gain)
            if not gain >= 0:
                raise ValueError(f"gain: must be >= 0 (1/s) or null, got {gain!r}")
        limit_tolerance = float(limit_tolerance)
        if not limit_tolerance >= 0:
            raise ValueError(f"limit_tolerance: must be >= 0 radians, got {limit_tolerance!r}")
        try:
            w, h = (int(v) for v in render_size)
        except (TypeError, ValueError):
            raise ValueError(f"render_size: expected [width, height] in pixels, got {render_size!r}") from None
        if w < 16 or h < 16:
            raise ValueError(f"render_size: at least 16 x 16 pixels, got {render_size!r}")
        if int(max_frames) < 1:
            raise ValueError(f"max_frames: must be >= 1, got {max_frames!r}")
        self.mode = mode
        self.time_step = time_step
        self.fixed_torso = bool(fixed_torso)
        self.actuator = actuator
        self.gain = gain
        self.gravity = bool(gravity)
        self.enforce_limits = bool(enforce_limits)
        self.limit_tolerance = limit_tolerance
        self.coupling = coupling
        self.render = bool(render)
        self.render_size = (w, h)
        self.max_frames = int(max_frames)
        self.viewer_timeout = float(viewer_timeout)

    def __repr__(self) -> str:
        return (f"DartPlayback(mode={self.mode!r}, time_step={self.time_step}, actuator={self.actuator!r}, "
                f"fixed_torso={self.fixed_torso}, render={self.render})")

    def config(self) -> Dict[str, Any]:
        """The options, as the config keys (JSON-serialisable)."""
        return {"name": "dart", "mode": self.mode, "time_step": self.time_step, "fixed_torso": self.fixed_torso,
                "actuator": self.actuator, "gain": self.gain, "gravity": self.gravity,
                "enforce_limits": self.enforce_limits, "limit_tolerance": self.limit_tolerance,
                "coupling": self.coupling,
                "render": self.render, "render_size": list(self.render_size), "max_frames": self.max_frames,
                "viewer_timeout": self.viewer_timeout}

    # --------------------------------------------------------------------------------------------
    def play(
        self,
        robot,
        q,
        fps: float,
        *,
        gif_path: Optional[PathLike] = None,
        human_positions=None,
        title: str = "",
    ) -> PlaybackResult:
        """Replay ``q`` on ``robot`` in DART.

        Parameters
        ----------
        robot : NaoRobot or similar
            Needs ``urdf`` (str), ``joint_names`` and ``limits``; uses ``to_params`` /
            ``param_names`` (joints held at their defaults, coupling), ``lower`` / ``upper``
            and ``transforms`` when present.
        q : array-like or Tensor, shape (T, n_joints)
            Joint angles (radians) in ``robot.joint_names`` order, one row per frame.
        fps : float
            Frame rate of ``q``.
        gif_path : str or Path, optional
            With ``render``: the GIF to write.
        human_positions : array-like, shape (T, 16, 3), optional
            Drawn beside the robot by the matplotlib renderer.
        title : str

        Returns
        -------
        PlaybackResult
            ``metrics`` keys: ``engine``, ``dartpy``, ``mode``, ``actuator``, ``fixed_torso``,
            ``gravity``, ``frames``, ``fps``, ``duration_s``, ``time_step``, ``steps``,
            ``tracking_error`` (``mean_rad``, ``max_rad``, ``rms_rad``, ``worst_joint``,
            ``worst_frame``, ``per_joint``), ``limit_violations`` (reached trajectory: ``count``,
            ``worst_rad``, ...), ``commanded_limit_violations``, ``velocity_limits`` (commanded
            frame-to-frame velocities above the URDF limits), ``coupling``, ``fk_check``
            (``max_m``: largest distance between DART's and the robot's link positions),
            ``timing`` (``load_s``, ``play_s``, ``fk_check_s``, ``render_s``, ``total_s``,
            ``realtime_factor``), ``render``.

        Raises
        ------
        ValueError
            ``q`` of the wrong shape, NaN/inf in ``q`` (naming the frame and joint), a
            non-positive ``fps``, or a robot joint that the URDF lacks.
        URDFError
            The URDF does not parse.
        """
        t_start = time.perf_counter()
        names = list(robot.joint_names)
        qa = _np(q)
        if qa.ndim != 2 or qa.shape[1] != len(names) or qa.shape[0] < 1:
            raise ValueError(f"q must have shape (T >= 1, {len(names)}) (robot.joint_names), got {tuple(qa.shape)}")
        msg = _first_nonfinite(qa, names)
        if msg:
            raise ValueError(msg)
        try:
            fps = float(fps)
        except (TypeError, ValueError):
            raise ValueError(f"fps: expected frames per second, got {fps!r}") from None
        if not (fps > 0 and math.isfinite(fps)):
            raise ValueError(f"fps: must be positive, got {fps!r}")
        T, n = qa.shape
        dart = _dart()

        # --- skeleton --------------------------------------------------------------------------
        t0 = time.perf_counter()
        skel = load_skeleton(robot.urdf, fixed_torso=self.fixed_torso)
        dofs = _dof_names(skel)
        didx = {d: i for i, d in enumerate(dofs)}
        missing = [j for j in names if j not in didx]
        if missing:
            raise ValueError(f"robot joints not in the URDF's dofs: {', '.join(missing)}; URDF dofs: {', '.join(dofs)}")
        full_names, P = _full_targets(robot, qa)  # (T, n_full)
        col = {nm: k for k, nm in enumerate(full_names)}
        cols = [col[j] for j in names]
        commanded = P[:, cols]  # coupling applied, robot joint order
        # targets in DART's dof order; dofs the robot does not know keep DART's initial value
        init = np.asarray(skel.getPositions(), dtype=np.float64)
        known = [(didx[nm], k) for nm, k in col.items() if nm in didx]
        D = np.repeat(init[None], T, axis=0)
        for di, k in known:
            D[:, di] = P[:, k]
        # limits: the robot's (config overrides) onto DART's dofs, by name
        lo_d = np.asarray(skel.getPositionLowerLimits(), dtype=np.float64)
        hi_d = np.asarray(skel.getPositionUpperLimits(), dtype=np.float64)
        lo_r, hi_r = _robot_limits(robot, names)
        lims = getattr(robot, "limits", {}) or {}
        for nm, (a, b) in ((k, v) for k, v in lims.items() if k in didx):
            lo_d[didx[nm]], hi_d[didx[nm]] = float(a), float(b)
        for k, nm in enumerate(names):
            lo_d[didx[nm]], hi_d[didx[nm]] = lo_r[k], hi_r[k]
        skel.setPositionLowerLimits(lo_d)
        skel.setPositionUpperLimits(hi_d)
        vmax = np.abs(np.asarray(skel.getVelocityUpperLimits(), dtype=np.float64))
        vmax[~np.isfinite(vmax) | (vmax <= 0)] = np.inf
        load_s = time.perf_counter() - t0

        # which dofs are driven: the robot's joints, minus DART MIMIC followers
        AT = dart.dynamics.ActuatorType
        mimic = set()
        for i in range(skel.getNumJoints()):
            j = skel.getJoint(i)
            if j.getNumDofs() and j.getActuatorType() == AT.MIMIC:
                for k in range(j.getNumDofs()):
                    mimic.add(dofs[j.getIndexInSkeleton(k)])
        use_mimic = self.coupling == "mimic"
        driven = np.zeros(len(dofs), dtype=bool)
        for nm, k in col.items():
            if nm in didx and not (use_mimic and nm in mimic):
                driven[didx[nm]] = True

        # --- play ------------------------------------------------------------------------------
        t0 = time.perf_counter()
        m = 1
        if self.mode == "kinematic":
            step = 1.0 / fps
            R = np.empty_like(D)
            for t in range(T):
                target = np.clip(D[t], lo_d, hi_d) if self.enforce_limits else D[t]
                skel.setPositions(target)
                R[t] = np.asarray(skel.getPositions(), dtype=np.float64)
            steps = 0
        else:
            m = max(1, int(math.ceil(1.0 / (fps * self.time_step) - 1e-9)))
            step = 1.0 / (fps * m)
            gain = 1.0 / step if self.gain is None else self.gain
            world = dart.simulation.World()
            world.setTimeStep(step)
            world.setGravity(np.array([0.0, 0.0, -9.81 if self.gravity else 0.0]))
            world.addSkeleton(skel)
            act = AT.SERVO if self.actuator == "servo" else AT.VELOCITY
            for i in range(skel.getNumJoints()):
                j = skel.getJoint(i)
                if j.getNumDofs() == 0 or (use_mimic and j.getActuatorType() == AT.MIMIC):
                    if j.getNumDofs():
                        j.setLimitEnforcement(self.enforce_limits)
                    continue
                if all(driven[j.getIndexInSkeleton(k)] for k in range(j.getNumDofs())):
                    j.setActuatorType(act)
                j.setLimitEnforcement(self.enforce_limits)
            start = np.clip(D[0], lo_d, hi_d) if self.enforce_limits else D[0]
            skel.setPositions(start)
            skel.setVelocities(np.zeros(len(dofs)))
            R = np.empty_like(D)
            R[0] = np.asarray(skel.getPositions(), dtype=np.float64)
            cmd = np.zeros(len(dofs))
            clamp = self.enforce_limits and self.actuator == "velocity"
            saturated = 0
            for t in range(T - 1):
                a, b = D[t], D[t + 1]
                v_ff = (b - a) * fps
                for s in range(m):
                    ref = a + (s / m) * (b - a)
                    cur = np.asarray(skel.getPositions(), dtype=np.float64)
                    c = v_ff + gain * (ref - cur)
                    cc = np.clip(c, -vmax, vmax)
                    if clamp:
                        cc = np.clip(cc, (lo_d - cur) / step, (hi_d - cur) / step)
                    saturated += int((np.abs(cc - c) > 1e-12)[driven].sum())
                    cmd[driven] = cc[driven]
                    skel.setCommands(cmd)
                    world.step()
                R[t + 1] = np.asarray(skel.getPositions(), dtype=np.float64)
            steps = (T - 1) * m
        play_s = time.perf_counter() - t0
        reached = R[:, [didx[j] for j in names]]

        # --- metrics ---------------------------------------------------------------------------
        tol = self.limit_tolerance
        err = np.abs(reached - commanded)
        vel = np.abs(np.diff(commanded, axis=0)) * fps if T > 1 else np.zeros((0, n))
        vlim = vmax[[didx[j] for j in names]]
        over = vel > vlim[None] + 1e-9
        vel_report: Dict[str, Any] = {"count": int(over.sum()), "max_required_rad_s": float(vel.max()) if vel.size else 0.0}
        if vel.size:
            t_, j_ = np.unravel_index(int(np.argmax(vel / vlim[None])), vel.shape)
            vel_report.update(worst_joint=str(names[j_]), worst_frame=int(t_), worst_ratio=float(vel[t_, j_] / vlim[j_]))
        coupling = {}
        for f, lead in dict(getattr(robot, "coupling", {}) or {}).items():
            if f in didx and lead in didx:
                coupling[f] = {"leader": lead, "max_diff_rad": float(np.abs(R[:, didx[f]] - R[:, didx[lead]]).max()),
                               "dart_mimic": f in mimic}
        t0 = time.perf_counter()
        fk = self._fk_check(skel, robot, R, reached)
        fk_s = time.perf_counter() - t0
        duration = (T - 1) / fps
        metrics: Dict[str, Any] = {
            "engine": "dart",
            "dartpy": str(getattr(dart, "__version__", "")),
            "mode": self.mode,
            "actuator": self.actuator if self.mode == "velocity" else None,
            "fixed_torso": self.fixed_torso,
            "gravity": self.gravity if self.mode == "velocity" else False,
            "enforce_limits": self.enforce_limits,
            "frames": int(T),
            "joints": int(n),
            "fps": fps,
            "duration_s": duration,
            "time_step": step if self.mode == "velocity" else None,
            "steps_per_frame": m if self.mode == "velocity" else None,
            "steps": int(steps),
            "gain": (1.0 / step if self.gain is None else self.gain) if self.mode == "velocity" else None,
            "saturated_commands": int(saturated) if self.mode == "velocity" else 0,
            "tracking_error": _stats(err, names),
            "limit_violations": _violations(reached, lo_r, hi_r, names, tol),
            "commanded_limit_violations": _violations(commanded, lo_r, hi_r, names, 1e-6),
            "velocity_limits": vel_report,
            "coupling": coupling,
            "fk_check": fk,
            "coupling_mode": self.coupling,
            "dof_map": {"dart_dofs": int(len(dofs)), "mapped_by_name": True, "mimic": sorted(mimic)},
            "timing": {"load_s": load_s, "play_s": play_s, "fk_check_s": fk_s, "render_s": 0.0,
                       "step_us": (play_s / steps * 1e6) if steps else None,
                       "realtime_factor": (duration / play_s) if play_s > 0 and duration > 0 else None},
            "render": None,
        }
        result = PlaybackResult(mode=self.mode, joint_names=names, fps=fps, times=np.arange(T) / fps,
                                commanded=commanded, reached=reached, metrics=metrics)
        if self.render and gif_path is not None:
            t0 = time.perf_counter()
            info = self.render_gif(gif_path, robot, result, human_positions=human_positions, title=title)
            metrics["timing"]["render_s"] = time.perf_counter() - t0
            metrics["render"] = info
            result.gif = Path(gif_path)
        elif self.render:
            metrics["render"] = {"renderer": None, "reason": "no gif_path given"}
        metrics["timing"]["total_s"] = time.perf_counter() - t_start
        return result

    # --------------------------------------------------------------------------------------------
    @staticmethod
    def _fk_check(skel, robot, R_full: np.ndarray, reached: np.ndarray) -> Dict[str, Any]:
        """Largest distance (m) between DART's and the robot's positions of a few links."""
        if not hasattr(robot, "transforms"):
            return {"max_m": None, "links": [], "reason": "the robot has no transforms()"}
        links = [l for l in FK_CHECK_LINKS if skel.getBodyNode(l) is not None]
        try:
            tf = robot.transforms(reached)
        except Exception as exc:  # noqa: BLE001 - a report, not a failure
            return {"max_m": None, "links": [], "reason": f"robot.transforms failed: {exc}"}
        links = [l for l in links if l in tf]
        if not links:
            return {"max_m": None, "links": [], "reason": "no common link"}
        root = skel.getRootBodyNode()
        worst = 0.0
        for t in range(R_full.shape[0]):
            skel.setPositions(R_full[t])
            base = np.asarray(root.getWorldTransform().matrix())
            inv = np.linalg.inv(base)
            for l in links:
                p = np.asarray(skel.getBodyNode(l).getWorldTransform().translation())
                p = inv[:3, :3] @ p + inv[:3, 3]  # torso frame (identity for a welded torso)
                worst = max(worst, float(np.linalg.norm(p - _np(tf[l][t, :3, 3]))))
        return {"max_m": worst, "links": links}

    # --------------------------------------------------------------------------------------------
    def render_gif(self, path: PathLike, robot, result: PlaybackResult, *, human_positions=None,
                   title: str = "") -> Dict[str, Any]:
        """Animate ``result.reached``: DART's viewer under a display, else matplotlib.

        Parameters
        ----------
        path : str or Path
            GIF to write.
        robot : NaoRobot or similar
        result : PlaybackResult
        human_positions : array-like, shape (T, 16, 3), optional
            Drawn beside the robot (matplotlib renderer only).
        title : str

        Returns
        -------
        dict
            ``renderer`` (``"dart-viewer"`` or ``"matplotlib"``), ``frames``, ``path`` and, when
            the viewer was not used, ``reason``.
        """
        path = Path(path)
        reason = None
        if not os.environ.get("DISPLAY"):
            reason = "no display (DISPLAY unset): run under xvfb-run for DART's viewer"
        else:
            try:
                n = self._viewer_gif(path, robot, result)
                return {"renderer": "dart-viewer", "frames": n, "path": str(path)}
            except Exception as exc:  # noqa: BLE001 - fall back, and say why
                reason = f"DART viewer failed: {exc}"
                warnings.warn(f"playback render: {reason}; drawing with matplotlib instead", RuntimeWarning)
        from haul.robots.plots import robot_gif

        robot_gif(path, robot, result.reached, human_positions, result.fps, title or "robot (DART playback)",
                  max_frames=self.max_frames)
        n = min(self.max_frames, result.reached.shape[0])
        return {"renderer": "matplotlib", "frames": n, "path": str(path), "reason": reason}

    def _viewer_gif(self, path: Path, robot, result: PlaybackResult) -> int:
        """Render frames with DART's viewer in a child process; write the GIF here."""
        T = result.reached.shape[0]
        idx = np.unique(np.round(np.linspace(0, T - 1, max(1, min(self.max_frames, T)))).astype(int))
        full_names, P = _full_targets(robot, result.reached[idx])
        with tempfile.TemporaryDirectory(prefix="haul-viewer-") as d:
            d = Path(d)
            (d / "robot.urdf").write_text(robot.urdf, encoding="utf-8")
            np.save(d / "q.npy", P)
            job = {"urdf": str(d / "robot.urdf"), "q": str(d / "q.npy"), "names": full_names,
                   "out": str(d), "size": list(self.render_size), "fixed_torso": self.fixed_torso}
            (d / "job.json").write_text(json.dumps(job), encoding="utf-8")
            code = "import sys; from haul.playback.dart import _viewer_main; sys.exit(_viewer_main(sys.argv[1]))"
            try:
                p = subprocess.run([sys.executable, "-c", code, str(d / "job.json")], capture_output=True, text=True,
                                   timeout=self.viewer_timeout, env=dict(os.environ))
            except subprocess.TimeoutExpired:
                raise RuntimeError(f"the viewer took over {self.viewer_timeout:g} s") from None
            frames = sorted(d.glob("frame_*.png"))
            if p.returncode != 0 or len(frames) != len(idx):
                lines = [ln.strip() for ln in (p.stderr or p.stdout or "").splitlines() if ln.strip()]
                raise RuntimeError(f"viewer process exited {p.returncode} with {len(frames)}/{len(idx)} frames"
                                   + (f": {lines[-1]}" if lines else ""))
            from PIL import Image

            imgs = [Image.open(f).convert("RGB") for f in frames]
            gif_fps = max(0.5, result.fps * (len(idx) - 1) / (T - 1)) if T > 1 and len(idx) > 1 else result.fps
            pal = imgs[0].quantize(colors=64, method=Image.Quantize.MEDIANCUT)
            q = [pal] + [im.quantize(palette=pal, dither=Image.Dither.NONE) for im in imgs[1:]]
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.tmp.gif")
            q[0].save(tmp, save_all=True, append_images=q[1:], duration=int(1000 / gif_fps), loop=0)
            os.replace(tmp, path)
        return len(idx)


def _viewer_main(job_path: str) -> int:
    """Child process: draw each row of ``q.npy`` in DART's viewer window and grab it with Pillow."""
    job = json.loads(Path(job_path).read_text(encoding="utf-8"))
    dart = _dart()
    from PIL import ImageGrab

    skel = load_skeleton(Path(job["urdf"]).read_text(encoding="utf-8"), fixed_torso=bool(job["fixed_torso"]))
    dofs = _dof_names(skel)
    didx = {d: i for i, d in enumerate(dofs)}
    Q = np.load(job["q"])
    names = job["names"]
    world = dart.simulation.World()
    world.addSkeleton(skel)
    node = dart.gui.osg.WorldNode(world)
    viewer = dart.gui.osg.Viewer()
    viewer.addWorldNode(node)
    w, h = (int(v) for v in job["size"])
    viewer.setUpViewInWindow(0, 0, w, h)
    viewer.setUpwardsDirection(np.array([0.0, 0.0, 1.0]))
    viewer.setCameraHomePosition(np.array([0.9, -0.9, 0.25]), np.array([0.0, 0.0, -0.05]), np.array([0.0, 0.0, 1.0]))
    display = os.environ.get("DISPLAY")
    q0 = np.asarray(skel.getPositions(), dtype=np.float64)
    for _ in range(3):  # let the window map and the camera settle
        viewer.frame()
    for k in range(Q.shape[0]):
        q = q0.copy()
        for c, nm in enumerate(names):
            if nm in didx:
                q[didx[nm]] = Q[k, c]
        skel.setPositions(q)
        viewer.frame()
        viewer.frame()
        img = ImageGrab.grab(bbox=(0, 0, w, h), xdisplay=display)
        img.save(Path(job["out"]) / f"frame_{k:04d}.png")
    return 0
