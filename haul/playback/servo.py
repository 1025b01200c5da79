"""Velocity-commanded joint servos stepping a :class:`dartpy.simulation.World`.

Every simulation step commands, per driven joint, the trajectory's velocity (feed-forward, linear
interpolation between frames) plus ``gain`` times the position error, clipped to the URDF's
velocity limits.  With ``actuator="servo"`` (DART's ``SERVO`` actuator: a velocity servo whose
force is bounded by the URDF's effort limits, with DART's joint-limit constraints) the joints also
feel gravity and contact.  ``actuator="velocity"`` uses DART's ``VELOCITY`` actuator, which sets
joint velocities exactly but ignores DART's position limits (dartpy 6.20.0), so each command is
clamped so that the next position stays within the limits.
"""
from __future__ import annotations

import numpy as np

from haul.playback.skeleton import Targets, dart

__all__ = ["Servo"]


class Servo:
    """Drive ``tg.driven`` dofs of ``skel`` along targets, one frame at a time.

    Parameters
    ----------
    world : dartpy.simulation.World
        Holds ``skel``; its time step is set to ``step``.
    skel : dartpy.dynamics.Skeleton
    tg : Targets
        Limits, velocity limits and the driven dofs.
    step : float
        Simulation step, seconds.
    gain : float
        Position-error gain, 1/s.
    actuator : {"servo", "velocity"}
    enforce_limits : bool
    use_mimic : bool
        Leave DART's ``MIMIC`` followers to DART.
    """

    def __init__(self, world, skel, tg: Targets, *, step: float, gain: float, actuator: str = "servo",
                 enforce_limits: bool = True, use_mimic: bool = False) -> None:
        AT = dart().dynamics.ActuatorType
        self.skel, self.world, self.tg = skel, world, tg
        self.step, self.gain = float(step), float(gain)
        self.clamp = enforce_limits and actuator == "velocity"
        self.saturated = 0
        self.steps = 0
        world.setTimeStep(self.step)
        act = AT.SERVO if actuator == "servo" else AT.VELOCITY
        for i in range(skel.getNumJoints()):
            j = skel.getJoint(i)
            n = j.getNumDofs()
            if n == 0:
                continue
            idx = [j.getIndexInSkeleton(k) for k in range(n)]
            if not (use_mimic and j.getActuatorType() == AT.MIMIC) and all(tg.driven[k] for k in idx):
                j.setActuatorType(act)
            j.setLimitEnforcement(enforce_limits)
        self.cmd = np.zeros(len(tg.dofs))

    def positions(self) -> np.ndarray:
        """The skeleton's dof positions, shape (n_dofs,)."""
        return np.asarray(self.skel.getPositions(), dtype=np.float64)

    def segment(self, a: np.ndarray, b: np.ndarray, m: int, fps: float) -> None:
        """Step ``m`` times, tracking the straight line from ``a`` to ``b`` (n_dofs,) in ``1 / fps`` s."""
        v_ff = (b - a) * fps
        vmax, driven, tg = self.tg.vmax, self.tg.driven, self.tg
        for s in range(m):
            ref = a + (s / m) * (b - a)
            cur = self.positions()
            c = v_ff + self.gain * (ref - cur)
            cc = np.clip(c, -vmax, vmax)
            if self.clamp:
                cc = np.clip(cc, (tg.lo - cur) / self.step, (tg.hi - cur) / self.step)
            self.saturated += int((np.abs(cc - c) > 1e-12)[driven].sum())
            self.cmd[driven] = cc[driven]
            self.skel.setCommands(self.cmd)
            self.world.step()
        self.steps += m
