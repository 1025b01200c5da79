"""Entry point of the haul-csv plugin (group ``haul.plugins``)."""
from __future__ import annotations


def register(reg) -> None:
    """Add the ``csv`` skeleton source; called by haul when it builds its registries."""
    from haul_csv.source import CsvSource

    reg.sources.add("csv", CsvSource)
