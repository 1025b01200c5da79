"""A simulated NAO: a local qi session serving ``ALMotion``, backed by haul's DART standing simulation.

::

    python -m haul.naoqi.sim_server            # prints: haul simulated NAO: ALMotion at tcp://127.0.0.1:PORT
    python -m haul -m ... task=perform input=RUN_DIR perform.address=tcp://127.0.0.1:PORT

:class:`SimulatedMotion` implements the part of NAOqi's ``ALMotion`` that haul's client uses:
``wakeUp``, ``rest``, ``robotIsWakeUp``, ``getStiffnesses``, ``setStiffnesses``, ``getAngles``,
``getBodyNames`` and ``angleInterpolation``; ``haulLog`` returns (as JSON text) what it played.
Every ``angleInterpolation`` call is checked by :func:`haul.naoqi.validate.check_call` (joint
names, position, velocity and acceleration limits and timing, the first segment from the robot's
current posture included) and refused with an error the caller receives when it breaks one; the
robot must be awake (stiff).  An accepted call is resampled onto a uniform grid (each joint
linearly between its keyframes, the others held) and played by
:class:`haul.playback.dart.DartPlayback` in ``standing`` mode from the current posture; the log
records whether the robot fell, its largest tilt, foot slip and tracking error.  Each call starts
a fresh standing simulation from the posture the previous call ended in; after a fall the robot
is (as if picked up) standing in the neutral stance again, and ``fallen`` stays true.

:class:`SimServer` listens on loopback only (``tcp://127.0.0.1:0``: a free port) unless told
otherwise.
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from haul.naoqi.validate import JointLimits, check_call, nao_limits, normalize_call

__all__ = ["SimulatedMotion", "SimServer", "CHAINS", "main"]

#: NAOqi chain names -> joints (``"Body"``: all, in NAOqi's order).
CHAINS: Dict[str, Sequence[str]] = {}


def _chains() -> Dict[str, Sequence[str]]:
    if not CHAINS:
        from haul.robots.nao_description import NAOQI_ORDER

        body = list(NAOQI_ORDER)
        CHAINS.update({"Body": body, "JointActuators": body, "Joints": body, "Head": body[0:2],
                       "LArm": body[2:8], "LLeg": body[8:14], "RLeg": body[14:20], "RArm": body[20:26]})
    return CHAINS


class SimulatedMotion:
    """The ``ALMotion`` service of a simulated NAO (see the module docstring).

    Parameters
    ----------
    physics : bool
        Play accepted calls in DART (``False``: check and record only).
    rate : float
        Frames per second of the resampled trajectory given to DART.
    limits : JointLimits, optional
        Default :func:`haul.naoqi.validate.nao_limits`.
    player_options : dict, optional
        Options of :class:`haul.playback.dart.DartPlayback` (``mode`` is always ``standing``).
    """

    def __init__(self, *, physics: bool = True, rate: float = 50.0, limits: Optional[JointLimits] = None,
                 player_options: Optional[Dict[str, Any]] = None) -> None:
        from haul.playback.standing import NEUTRAL_STANCE

        self.physics, self.rate = bool(physics), float(rate)
        self.limits = nao_limits() if limits is None else limits
        self.body = list(_chains()["Body"])
        self._neutral: Dict[str, float] = {n: float(NEUTRAL_STANCE.get(n, 0.0)) for n in self.body}
        self.angles: Dict[str, float] = dict(self._neutral)
        self._before: Dict[str, float] = dict(self._neutral)
        self.stiffness: Dict[str, float] = {n: 0.0 for n in self.body}
        self.log: List[Dict[str, Any]] = []
        self.fallen = False
        self._opts = {**(player_options or {}), "mode": "standing"}
        self._robot = self._player = None
        self._lock = threading.Lock()

    # --- names ----------------------------------------------------------------------------------
    def _names(self, names) -> List[str]:
        names = [names] if isinstance(names, str) else list(names)
        out: List[str] = []
        for n in names:
            if n in _chains():
                out += list(_chains()[n])
            elif n in self.angles:
                out.append(n)
            else:
                raise ValueError(f"ALMotion (haul simulated NAO): unknown joint or chain {n!r}")
        return out

    # --- the ALMotion methods haul uses --------------------------------------------------------
    def wakeUp(self) -> None:
        """Stiffen every joint (the robot stands in its neutral stance)."""
        self.stiffness = {n: 1.0 for n in self.body}
        self.log.append({"call": "wakeUp", "time": time.time()})

    def rest(self) -> None:
        """Relax every joint."""
        self.stiffness = {n: 0.0 for n in self.body}
        self.log.append({"call": "rest", "time": time.time()})

    def robotIsWakeUp(self) -> bool:
        return all(v > 0 for v in self.stiffness.values())

    def getStiffnesses(self, names) -> List[float]:
        return [self.stiffness[n] for n in self._names(names)]

    def setStiffnesses(self, names, stiffnesses) -> None:
        names = self._names(names)
        vals = [float(stiffnesses)] * len(names) if isinstance(stiffnesses, (int, float)) else list(stiffnesses)
        if len(vals) != len(names) or not all(0.0 <= float(v) <= 1.0 for v in vals):
            raise ValueError("ALMotion (haul simulated NAO): setStiffnesses needs one value in [0, 1] per joint")
        self.stiffness.update({n: float(v) for n, v in zip(names, vals)})

    def getAngles(self, names, useSensors=True) -> List[float]:
        return [self.angles[n] for n in self._names(names)]

    def getBodyNames(self, name) -> List[str]:
        return self._names(name)

    def haulLog(self) -> str:
        """What the simulated robot did, as JSON text (a list of records)."""
        return json.dumps(self.log)

    def angleInterpolation(self, names, angleLists, timeLists, isAbsolute) -> None:
        """Check, simulate and record one call; raises (to the caller) when the motion is refused."""
        with self._lock:
            rec: Dict[str, Any] = {"call": "angleInterpolation", "time": time.time()}
            try:
                names, A, T = self._accept(names, angleLists, timeLists, isAbsolute)
            except ValueError as exc:
                rec.update(accepted=False, reason=str(exc))
                self.log.append(rec)
                raise
            self._before = dict(self.angles)
            rec.update(accepted=True, names=names, keyframes=max(len(a) for a in A),
                       duration_s=max(t[-1] for t in T))
            self.angles.update({n: a[-1] for n, a in zip(names, A)})
            if self.physics:
                start = dict(self._before)
                rec.update(self._simulate(names, A, T, start))
                if rec.get("fell"):  # picked up and stood in the neutral stance again
                    self.fallen = True
                    self.angles = dict(self._neutral)
            self.log.append(rec)

    # --- internals ------------------------------------------------------------------------------
    def _accept(self, names, angleLists, timeLists, isAbsolute):
        if isAbsolute is not True:
            raise ValueError("ALMotion (haul simulated NAO): only absolute angles (isAbsolute=True) are simulated")
        names, A, T = normalize_call(names, angleLists, timeLists, "angleInterpolation")
        slack = [n for n in names if n in self.stiffness and self.stiffness[n] <= 0.0]
        if slack:
            raise ValueError(f"angleInterpolation: joints without stiffness (call wakeUp first): {', '.join(slack[:5])}")
        check_call(names, A, T, limits=self.limits, start=self.angles, where="angleInterpolation")
        return names, A, T

    def _resample(self, names, A, T, start: Dict[str, float]) -> np.ndarray:
        """The call on a uniform grid from t = 0 (posture ``start``), shape (F, 26), NAOqi body order."""
        end = max(t[-1] for t in T)
        grid = np.arange(int(np.ceil(end * self.rate - 1e-9)) + 1) / self.rate
        q = np.array([[start[n] for n in self.body]] * len(grid))
        col = {n: k for k, n in enumerate(self.body)}
        for n, a, t in zip(names, A, T):
            q[:, col[n]] = np.interp(grid, [0.0] + list(t), [start[n]] + list(a))
        return q

    def _simulate(self, names, A, T, start: Dict[str, float]) -> Dict[str, Any]:
        from haul.playback.dart import DartPlayback
        from haul.robots.nao import NaoRobot

        if self._robot is None:
            self._robot, self._player = NaoRobot(joints=self.body), DartPlayback(**self._opts)
        t0 = time.perf_counter()
        m = self._player.play(self._robot, self._resample(names, A, T, start), self.rate, start_pose=start,
                              lead_in=0.0).metrics
        return {"fell": bool(m["fell"]), "fall_reason": m["balance"]["fall_reason"],
                "max_torso_tilt_deg": m["max_torso_tilt_deg"], "foot_slip_m": m["foot_slip_m"],
                "tracking_error_max_rad": m["tracking_error"]["max_rad"],
                "tracking_error_mean_rad": m["tracking_error"]["mean_rad"], "wall_s": time.perf_counter() - t0}


class SimServer:
    """A standalone qi session with a :class:`SimulatedMotion` registered as ``ALMotion``.

    Parameters
    ----------
    listen : str
        qi URL to listen on (default loopback, a free port).
    **motion_options
        Passed to :class:`SimulatedMotion`.

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, listen: str = "tcp://127.0.0.1:0", **motion_options) -> None:
        import qi

        self.motion = SimulatedMotion(**motion_options)
        self.session = qi.Session()
        self.session.listenStandalone(listen)
        self.service_id = self.session.registerService("ALMotion", self.motion)

    @property
    def endpoint(self) -> str:
        """The URL a client connects to (``tcp://127.0.0.1:PORT``)."""
        eps = [str(e) for e in self.session.endpoints()]
        return next((e for e in eps if e.startswith("tcp://127.0.0.1")), eps[0])

    def close(self) -> None:
        try:
            self.session.unregisterService(self.service_id)
        finally:
            self.session.close()

    def __enter__(self) -> "SimServer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m haul.naoqi.sim_server [--listen URL] [--no-physics]``: serve until Ctrl-C."""
    ap = argparse.ArgumentParser(prog="python -m haul.naoqi.sim_server",
                                 description="A simulated NAO (ALMotion over qi, backed by haul's DART standing "
                                             "simulation) for trying task=perform without a robot.")
    ap.add_argument("--listen", default="tcp://127.0.0.1:0", help="qi URL to listen on (default: loopback, free port)")
    ap.add_argument("--no-physics", action="store_true", help="check and record calls without simulating them")
    args = ap.parse_args(argv)
    import signal

    import qi

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    qi.logging.setLevel(qi.logging.WARNING)
    server = SimServer(args.listen, physics=not args.no_physics)
    print(f"haul simulated NAO: ALMotion at {server.endpoint}", flush=True)
    print(f"try it: python -m haul task=perform input=RUN_DIR perform.address={server.endpoint}", flush=True)
    try:
        while True:
            time.sleep(0.5)
    except (KeyboardInterrupt, SystemExit):
        pass
    finally:
        played = [r for r in server.motion.log if r.get("call") == "angleInterpolation"]
        print(f"haul simulated NAO: {len(played)} angleInterpolation call(s), "
              f"{sum(bool(r.get('fell')) for r in played)} fall(s)", file=sys.stderr)
        server.close()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
