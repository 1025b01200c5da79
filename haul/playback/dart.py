"""Joint-trajectory playback in DART (dartpy 6.x): registry ``playback``, name ``dart``.

:class:`DartPlayback` loads a robot's URDF (``robot.urdf``) with ``dartpy.utils.DartLoader`` and
replays a joint trajectory ``q`` of shape ``(T, n_joints)`` at ``fps`` frames per second in one of
three modes:

``standing`` (default)
    A free-standing robot: floating base, box feet on a ground plane, gravity, contact through
    DART's collision detector (:mod:`haul.playback.standing`).  The robot stands in
    :data:`~haul.playback.standing.NEUTRAL_STANCE` for ``settle`` seconds, moves to the first
    frame in ``lead_in`` seconds (as NAOqi does before the first keyframe of
    ``angleInterpolation``), then plays the motion with force-limited velocity servos
    (:mod:`haul.playback.servo`).  The report says whether it fell (torso tilt beyond
    ``fall_tilt_deg`` or the pelvis below ``fall_height_ratio`` of its start height), the largest
    torso tilt, foot slip and joint tracking error.
``fixed``
    The torso welded to the world; the same servos step a World (gravity on the limbs only).
``kinematic``
    ``skel.setPositions`` per frame (no dynamics): what a position-controlled robot would show if
    it tracked perfectly (clipped into the joint limits when ``enforce_limits`` is on).

The joint positions reached are read back once per frame and mapped from DART's dof order to the
robot's joint names BY NAME (:mod:`haul.playback.skeleton`).  :class:`PlaybackResult` holds the
commanded and reached trajectories and ``metrics`` (:mod:`haul.playback.metrics`): tracking
error, joint-limit violations of the reached and of the commanded trajectory, velocities above
the URDF limits, the coupling error, a check of DART's forward kinematics against the robot's
own, the balance report (``standing``) and timing.  With ``render`` and a ``gif_path``, the
reached motion is drawn as a GIF (:mod:`haul.playback.viewer`).

dartpy is imported inside the methods: importing this module has no side effect.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from haul.playback import metrics as _m
from haul.playback.servo import Servo
from haul.playback.skeleton import (URDFError, Targets, as_float64, dart, first_nonfinite,
                                    load_skeleton, prepare)
from haul.playback.standing import BalanceMonitor, build_world, place_on_ground, stance_vector

__all__ = ["DartPlayback", "PlaybackResult", "URDFError", "MODES", "ACTUATORS", "COUPLINGS", "load_skeleton"]

PathLike = Union[str, Path]

#: Playback modes.
MODES: Tuple[str, ...] = ("standing", "fixed", "kinematic")
#: Actuators of the simulated modes (DART actuator types).
ACTUATORS: Tuple[str, ...] = ("servo", "velocity")
#: How a coupled (URDF ``<mimic>``) joint is driven in the simulated modes.
COUPLINGS: Tuple[str, ...] = ("command", "mimic")


@dataclass
class PlaybackResult:
    """One playback.

    Attributes
    ----------
    mode : str
        ``standing``, ``fixed`` or ``kinematic``.
    joint_names : list of str
        Columns of :attr:`commanded` and :attr:`reached` (the robot's ``joint_names``).
    fps : float
    times : ndarray, shape (T,)
        Seconds, ``k / fps`` (the motion's first frame at 0; the lead-in comes before).
    commanded : ndarray, shape (T, n_joints)
        The trajectory given to :meth:`DartPlayback.play` (coupling applied).
    reached : ndarray, shape (T, n_joints)
        Joint positions DART reached at each frame time (after a fall that stopped the
        simulation: the last reached positions).
    metrics : dict
        JSON-serialisable report (see :meth:`DartPlayback.play`).
    gif : Path, optional
        The animation, when one was rendered.
    base : ndarray, shape (T, 6), optional
        ``standing``: the floating base's dofs (rotation vector, translation) per frame.
    """

    mode: str
    joint_names: List[str]
    fps: float
    times: np.ndarray
    commanded: np.ndarray
    reached: np.ndarray
    metrics: Dict[str, Any] = field(default_factory=dict)
    gif: Optional[Path] = None
    base: Optional[np.ndarray] = None

    @property
    def error(self) -> np.ndarray:
        """``|reached - commanded|``, shape (T, n_joints), radians."""
        return np.abs(self.reached - self.commanded)

    def to_dict(self) -> Dict[str, Any]:
        """The metrics (a JSON round-trippable copy), for ``metrics.json`` under ``robot``."""
        return json.loads(json.dumps(self.metrics))


def _number(key: str, value, *, low: float = 0.0, strict: bool = False, high: float = math.inf) -> float:
    """``value`` as a float in ``(low, high]`` (``strict``) or ``[low, high]``; ValueError naming ``key``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{key}: expected a number, got {value!r}") from None
    ok = (v > low if strict else v >= low) and v <= high and math.isfinite(v)
    if not ok:
        raise ValueError(f"{key}: expected a number {'>' if strict else '>='} {low:g}"
                         + (f" and <= {high:g}" if math.isfinite(high) else "") + f", got {value!r}")
    return v


def _choice(key: str, value, options: Sequence[str]) -> str:
    if value == "velocity" and key == "mode":
        raise ValueError("mode: 'velocity' is now called 'fixed' (torso welded); the default 'standing' "
                         "simulates a free-standing robot")
    if value not in options:
        raise ValueError(f"{key}: expected one of {', '.join(options)}, got {value!r}")
    return str(value)


def _smooth_lerp(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """``n`` frames (n, d) from ``a`` towards ``b`` (exclusive), with zero velocity at both ends."""
    s = np.arange(n) / max(n, 1)
    s = s * s * (3 - 2 * s)
    return a[None] + s[:, None] * (b - a)[None]


class DartPlayback:
    """Replay robot joint trajectories in DART and report how well they were tracked.

    Parameters
    ----------
    mode : {"standing", "fixed", "kinematic"}
        See the module docstring.
    time_step : float
        Simulation step upper bound (seconds): the step used is ``1 / (fps * ceil(1 / (fps *
        time_step)))`` (a whole number of steps per frame).
    actuator : {"servo", "velocity"}
        DART actuator of the simulated modes: ``servo`` (force-limited velocity servo, position
        limits as constraints) or ``velocity`` (ideal velocity source; haul clamps the commands
        into the position limits).
    gain : float, optional
        Position-error gain (1/s) of the velocity command.  ``None``: ``1 / step``.
    gravity : bool
        Gravity (-9.81 m/s^2 along the world's z) in the simulated modes.
    enforce_limits : bool
        Keep every joint within its limits.
    limit_tolerance : float
        A reached position counts as a limit violation beyond this many radians.
    coupling : {"command", "mimic"}
        Joints that the URDF couples with ``<mimic>`` (NAO: RHipYawPitch follows LHipYawPitch).
        ``command``: drive the follower towards its leader's target.  ``mimic``: keep DART's mimic
        constraint (with dartpy 6.20.0 the follower lags by about 2.5 simulation steps).
    friction : float
        ``standing``: Coulomb friction coefficient of the feet and the ground.
    settle : float
        ``standing``: seconds the robot stands still in the neutral stance first.
    lead_in : float
        ``standing``: seconds to move from the stance to the first frame (haul's exported files
        give NAOqi 1 s for it).
    fall_tilt_deg, fall_height_ratio : float
        ``standing``: a fall is a torso tilt beyond ``fall_tilt_deg`` degrees or the pelvis below
        ``fall_height_ratio`` of its start height.
    contact_height : float
        ``standing``: metres above the ground within which a sole corner counts as touching it
        (foot slip is measured while a foot lies flat).
    stop_on_fall : bool
        ``standing``: stop simulating at a fall (the rest of the motion is not reported).
    render : bool
        Draw a GIF when :meth:`play` is given ``gif_path``.
    render_size : sequence of 2 int
        Viewer window width, height (pixels).
    max_frames : int
        Most frames in the GIF.
    viewer_timeout : float
        Seconds the viewer's child process may take before matplotlib is used instead.
    name : str, optional
        Must be ``"dart"`` when given.
    device, dtype, random_state
        Accepted and ignored (the registry may pass them to every component).

    Raises
    ------
    ValueError
        For an unknown option value or a number out of range, naming the option.
    """

    def __init__(self, mode: str = "standing", time_step: float = 0.005, actuator: str = "servo",
                 gain: Optional[float] = None, gravity: bool = True, enforce_limits: bool = True,
                 limit_tolerance: float = 1e-3, coupling: str = "command", friction: float = 0.8,
                 settle: float = 0.25, lead_in: float = 1.0, fall_tilt_deg: float = 45.0,
                 fall_height_ratio: float = 0.5, contact_height: float = 0.003, stop_on_fall: bool = True,
                 render: bool = False, render_size: Sequence[int] = (480, 480), max_frames: int = 60,
                 viewer_timeout: float = 120.0, *, name: Optional[str] = None, device: Any = None,
                 dtype: Any = None, random_state: Any = None) -> None:
        if name is not None and name != "dart":
            raise ValueError(f"name: DartPlayback is the 'dart' player, got {name!r}")
        self.mode = _choice("mode", mode, MODES)
        self.actuator = _choice("actuator", actuator, ACTUATORS)
        self.coupling = _choice("coupling", coupling, COUPLINGS)
        self.time_step = _number("time_step", time_step, strict=True)
        self.gain = None if gain is None else _number("gain", gain)
        self.limit_tolerance = _number("limit_tolerance", limit_tolerance)
        self.friction = _number("friction", friction)
        self.settle = _number("settle", settle)
        self.lead_in = _number("lead_in", lead_in)
        self.fall_tilt_deg = _number("fall_tilt_deg", fall_tilt_deg, strict=True, high=180.0)
        self.fall_height_ratio = _number("fall_height_ratio", fall_height_ratio, high=1.0)
        self.contact_height = _number("contact_height", contact_height, strict=True)
        self.gravity, self.enforce_limits = bool(gravity), bool(enforce_limits)
        self.stop_on_fall, self.render = bool(stop_on_fall), bool(render)
        try:
            w, h = (int(v) for v in render_size)
        except (TypeError, ValueError):
            raise ValueError(f"render_size: expected [width, height] in pixels, got {render_size!r}") from None
        if w < 16 or h < 16:
            raise ValueError(f"render_size: at least 16 x 16 pixels, got {render_size!r}")
        self.render_size = (w, h)
        self.max_frames = int(_number("max_frames", max_frames, low=1))
        self.viewer_timeout = _number("viewer_timeout", viewer_timeout, strict=True)

    @property
    def fixed_torso(self) -> bool:
        """Whether the torso is welded to the world (every mode but ``standing``)."""
        return self.mode != "standing"

    def __repr__(self) -> str:
        return (f"DartPlayback(mode={self.mode!r}, time_step={self.time_step}, actuator={self.actuator!r}, "
                f"render={self.render})")

    def config(self) -> Dict[str, Any]:
        """The options, as the config keys (JSON-serialisable)."""
        keys = ("mode", "time_step", "actuator", "gain", "gravity", "enforce_limits", "limit_tolerance", "coupling",
                "friction", "settle", "lead_in", "fall_tilt_deg", "fall_height_ratio", "contact_height",
                "stop_on_fall", "render", "max_frames", "viewer_timeout")
        return {"name": "dart", **{k: getattr(self, k) for k in keys}, "render_size": list(self.render_size)}

    # --------------------------------------------------------------------------------------------
    def play(self, robot, q, fps: float, *, gif_path: Optional[PathLike] = None, human_positions=None,
             title: str = "", start_pose: Optional[Mapping[str, float]] = None,
             lead_in: Optional[float] = None) -> PlaybackResult:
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
        start_pose : mapping, optional
            ``standing``: joint -> angle of the posture before the motion (default
            :data:`haul.playback.standing.NEUTRAL_STANCE`).
        lead_in : float, optional
            ``standing``: seconds from ``start_pose`` to the first frame (default: the option).

        Returns
        -------
        PlaybackResult
            ``metrics`` keys: ``engine``, ``dartpy``, ``mode``, ``actuator``, ``gravity``,
            ``frames``, ``fps``, ``duration_s``, ``time_step``, ``steps``, ``tracking_error``
            (``mean_rad``, ``max_rad``, ``rms_rad``, ``worst_joint``, ``worst_frame``,
            ``per_joint``), ``limit_violations`` (reached trajectory), ``commanded_limit_violations``,
            ``velocity_limits`` (commanded frame-to-frame speeds above the URDF limits),
            ``coupling``, ``fk_check`` (``max_m``), ``timing``, ``render``; ``standing`` adds
            ``fell``, ``max_torso_tilt_deg``, ``foot_slip_m`` and ``balance`` (the full report of
            :class:`haul.playback.standing.BalanceMonitor`, plus ``simulated_frames``).

        Raises
        ------
        ValueError
            ``q`` of the wrong shape, NaN/inf in ``q`` (naming the frame and joint), a
            non-positive ``fps``, or a robot joint that the URDF lacks.
        URDFError
            The URDF does not parse.
        """
        t_start = time.perf_counter()
        qa, fps = self._check(robot, q, fps)
        t0 = time.perf_counter()
        skel = load_skeleton(robot.urdf, fixed_torso=self.fixed_torso)
        tg = prepare(robot, qa, skel, use_mimic=self.coupling == "mimic")
        load_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        if self.mode == "kinematic":
            run = self._kinematic(skel, tg)
        elif self.mode == "fixed":
            run = self._fixed(skel, tg, fps)
        else:
            run = self._standing(skel, tg, fps, start_pose,
                                 self.lead_in if lead_in is None else _number("lead_in", lead_in))
        play_s = time.perf_counter() - t0
        result = self._result(robot, skel, tg, run, fps)
        timing = result.metrics["timing"]
        timing.update(load_s=load_s, play_s=play_s,
                      step_us=(play_s / run["steps"] * 1e6) if run["steps"] else None,
                      realtime_factor=(run["simulated_s"] / play_s) if play_s > 0 and run["simulated_s"] > 0 else None)
        if self.render and gif_path is not None:
            from haul.playback.viewer import render_gif

            t0 = time.perf_counter()
            result.metrics["render"] = render_gif(gif_path, robot, result, max_frames=self.max_frames,
                                                  size=self.render_size, timeout=self.viewer_timeout,
                                                  human_positions=human_positions, title=title)
            timing["render_s"] = time.perf_counter() - t0
            result.gif = Path(gif_path)
        elif self.render:
            result.metrics["render"] = {"renderer": None, "reason": "no gif_path given"}
        timing["total_s"] = time.perf_counter() - t_start
        return result

    @staticmethod
    def _check(robot, q, fps) -> Tuple[np.ndarray, float]:
        names = list(robot.joint_names)
        qa = as_float64(q)
        if qa.ndim != 2 or qa.shape[1] != len(names) or qa.shape[0] < 1:
            raise ValueError(f"q must have shape (T >= 1, {len(names)}) (robot.joint_names), got {tuple(qa.shape)}")
        msg = first_nonfinite(qa, names)
        if msg:
            raise ValueError(msg)
        return qa, _number("fps", fps, strict=True)

    def _steps(self, fps: float) -> Tuple[int, float, float]:
        """Steps per frame, the step (s) and the servo gain (1/s)."""
        m = max(1, int(math.ceil(1.0 / (fps * self.time_step) - 1e-9)))
        step = 1.0 / (fps * m)
        return m, step, (1.0 / step if self.gain is None else self.gain)

    def _servo(self, world, skel, tg: Targets, fps: float) -> Tuple[Servo, int, float]:
        m, step, gain = self._steps(fps)
        servo = Servo(world, skel, tg, step=step, gain=gain, actuator=self.actuator,
                      enforce_limits=self.enforce_limits, use_mimic=self.coupling == "mimic")
        return servo, m, step

    def _clip(self, tg: Targets, x: np.ndarray) -> np.ndarray:
        return np.clip(x, tg.lo, tg.hi) if self.enforce_limits else x

    def _kinematic(self, skel, tg: Targets) -> Dict[str, Any]:
        R = np.empty_like(tg.D)
        for t in range(tg.D.shape[0]):
            skel.setPositions(self._clip(tg, tg.D[t]))
            R[t] = np.asarray(skel.getPositions(), dtype=np.float64)
        return {"R": R, "steps": 0, "step": None, "m": None, "saturated": 0, "simulated_s": 0.0}

    def _fixed(self, skel, tg: Targets, fps: float) -> Dict[str, Any]:
        world = dart().simulation.World()
        world.setGravity(np.array([0.0, 0.0, -9.81 if self.gravity else 0.0]))
        world.addSkeleton(skel)
        servo, m, step = self._servo(world, skel, tg, fps)
        D = tg.D
        skel.setPositions(self._clip(tg, D[0]))
        skel.setVelocities(np.zeros(len(tg.dofs)))
        R = np.empty_like(D)
        R[0] = servo.positions()
        for t in range(D.shape[0] - 1):
            servo.segment(D[t], D[t + 1], m, fps)
            R[t + 1] = servo.positions()
        return {"R": R, "steps": servo.steps, "step": step, "m": m, "saturated": servo.saturated,
                "simulated_s": (D.shape[0] - 1) / fps}

    def _standing(self, skel, tg: Targets, fps: float, start_pose, lead_in: float) -> Dict[str, Any]:
        world = build_world(skel, friction=self.friction, gravity=self.gravity)
        servo, m, step = self._servo(world, skel, tg, fps)
        D = tg.D
        stance = self._clip(tg, stance_vector(D[0], tg.didx, None if start_pose is None else dict(start_pose)))
        stance = place_on_ground(skel, stance)
        skel.setVelocities(np.zeros(len(tg.dofs)))
        n_settle, n_lead = int(round(self.settle * fps)), int(round(lead_in * fps))
        S = np.concatenate([np.repeat(stance[None], n_settle, axis=0), _smooth_lerp(stance, D[0], n_lead), D])
        P = n_settle + n_lead  # S[P] is the motion's first frame
        mon = BalanceMonitor(skel, fall_tilt_deg=self.fall_tilt_deg, fall_height_ratio=self.fall_height_ratio,
                             contact_height=self.contact_height)
        T = D.shape[0]
        R = np.repeat(servo.positions()[None], T, axis=0)
        done = 0
        if P == 0:
            mon.update(0)
            done = 1
        for i in range(1, S.shape[0]):
            servo.segment(S[i - 1], S[i], m, fps)
            fell = mon.update(i)
            if i >= P:
                R[i - P] = servo.positions()
                done = i - P + 1
            if fell and self.stop_on_fall:
                break
        if 0 < done < T:
            R[done:] = R[done - 1]  # stopped at a fall: hold the last state
        balance = {**mon.report(fps, P), "simulated_frames": int(done), "settle_s": n_settle / fps,
                   "lead_in_s": n_lead / fps, "friction": self.friction}
        return {"R": R, "steps": servo.steps, "step": step, "m": m, "saturated": servo.saturated,
                "simulated_s": servo.steps * step, "balance": balance, "simulated": done}

    def _result(self, robot, skel, tg: Targets, run: Dict[str, Any], fps: float) -> PlaybackResult:
        """The :class:`PlaybackResult` and its metrics from a run's reached dofs ``run["R"]``."""
        names, commanded, R = tg.names, tg.commanded, run["R"]
        T, n = commanded.shape
        reached = R[:, tg.cols]
        k = int(run.get("simulated", T)) or 1  # frames that were simulated (all but after a fall)
        t0 = time.perf_counter()
        fk = _m.fk_check(skel, robot, R, reached)
        fk_s = time.perf_counter() - t0
        sim = self.mode != "kinematic"
        dp = dart()
        metrics: Dict[str, Any] = {
            "engine": "dart", "dartpy": str(getattr(dp, "__version__", "")), "mode": self.mode,
            "actuator": self.actuator if sim else None, "fixed_torso": self.fixed_torso,
            "gravity": self.gravity if sim else False, "enforce_limits": self.enforce_limits,
            "frames": int(T), "joints": int(n), "fps": fps, "duration_s": (T - 1) / fps,
            "time_step": run["step"], "steps_per_frame": run["m"], "steps": int(run["steps"]),
            "gain": self._steps(fps)[2] if sim else None, "saturated_commands": int(run["saturated"]),
            "tracking_error": _m.error_stats(np.abs(reached[:k] - commanded[:k]), names),
            "limit_violations": _m.limit_violations(reached[:k], tg.lo_r, tg.hi_r, names, self.limit_tolerance),
            "commanded_limit_violations": _m.limit_violations(commanded, tg.lo_r, tg.hi_r, names, 1e-6),
            "velocity_limits": _m.velocity_report(commanded, fps, tg.vmax[tg.cols], names),
            "coupling": _m.coupling_report(robot, R[:k], tg.didx, tg.mimic), "fk_check": fk,
            "coupling_mode": self.coupling,
            "dof_map": {"dart_dofs": int(len(tg.dofs)), "mapped_by_name": True, "mimic": sorted(tg.mimic)},
            "timing": {"fk_check_s": fk_s, "render_s": 0.0}, "render": None,
        }
        base = None
        if "balance" in run:
            bal = run["balance"]
            metrics.update(fell=bal["fell"], max_torso_tilt_deg=bal["max_torso_tilt_deg"],
                           foot_slip_m=bal["foot_slip_m"], balance=bal)
            base = R[:, :6].copy()
        return PlaybackResult(mode=self.mode, joint_names=names, fps=fps, times=np.arange(T) / fps,
                              commanded=commanded, reached=reached, metrics=metrics, base=base)

    def render_gif(self, path: PathLike, robot, result: PlaybackResult, *, human_positions=None,
                   title: str = "") -> Dict[str, Any]:
        """Animate ``result`` (see :func:`haul.playback.viewer.render_gif`) with this player's options."""
        from haul.playback.viewer import render_gif

        return render_gif(path, robot, result, max_frames=self.max_frames, size=self.render_size,
                          timeout=self.viewer_timeout, human_positions=human_positions, title=title)
