"""Entry point of the haul-dmp plugin (group ``haul.plugins``)."""
from __future__ import annotations


def register(reg) -> None:
    """Add the ``dmp`` encoder; called by haul when it builds its registries."""
    from haul_dmp.dmp import DMPEncoder

    reg.encoders.add("dmp", DMPEncoder)
