"""Entry point of the haul-hmm plugin (group ``haul.plugins``)."""
from __future__ import annotations


def register(reg) -> None:
    """Add the ``hmm`` encoder; called by haul when it builds its registries."""
    from haul_hmm.hmm import HMMEncoder

    reg.encoders.add("hmm", HMMEncoder)
