"""Entry point of the haul-urdf-humanoid plugin (group ``haul.plugins``)."""
from __future__ import annotations


def register(reg) -> None:
    """Add the ``urdf_humanoid`` robot; called by haul when it builds its registries."""
    from haul_urdf_humanoid.robot import UrdfHumanoid

    reg.robots.add("urdf_humanoid", UrdfHumanoid)
