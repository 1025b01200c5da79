"""Robot embodiments (registry kind ``robots``, config group ``robot``).

* ``nao`` -- :class:`haul.robots.nao.NaoRobot`, the NAO H25 V5 humanoid: haul's own kinematic
  description (:mod:`haul.robots.nao_description`), forward kinematics with pytorch-kinematics
  and inverse kinematics from shared-skeleton joint positions (:mod:`haul.robots.ik`).

What a real, standing NAO can do (:mod:`haul.robots.feasibility`, run by the robot stage before
export): :mod:`haul.robots.balance` (CoM, support polygon, planted legs),
:mod:`haul.robots.collision` (self-collision with python-fcl) and :mod:`haul.robots.timing`
(velocity/acceleration limits, toppra retiming).

Importing this package has no side effect; :func:`register` adds the robots to a registry.
"""
from __future__ import annotations


def register(reg) -> None:
    """Add the robots to ``reg.robots`` (``nao``)."""
    from haul.robots.nao import NaoRobot

    reg.robots.add("nao", NaoRobot)
