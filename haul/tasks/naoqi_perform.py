"""``task=perform input=RUN_DIR_OR_FILE perform.address=tcp://IP:9559``: play exported motions on a NAO.

Reads ``robot/*_naoqi.json`` of a run folder (or one file; ``action=NAME`` picks one class), refuses
them all if any breaks a NAO limit, and plays them through qi's ``ALMotion`` (wake up, stiffness
check, ``angleInterpolation``, rest): :func:`haul.naoqi.client.perform`.  ``perform.dry_run=true``
only checks.  Without a robot: ``python -m haul.naoqi.sim_server`` prints an address to use.
"""
from __future__ import annotations

from haul.errors import ConfigError
from haul.tasks.context import RunContext


def run(ctx: RunContext) -> None:
    from haul.naoqi.client import find_motions, perform

    cfg = ctx.cfg
    if not cfg.input:
        raise ConfigError("input", "task=perform needs input=RUN_DIR or input=FILE_naoqi.json")
    p = cfg.perform
    files = find_motions(cfg.input, cfg.get("action"))
    report = perform(files, address=p.address, dry_run=p.dry_run, min_stiffness=p.min_stiffness,
                     max_acceleration=p.max_acceleration, rest=p.rest, timeout=p.timeout, echo=ctx.echo)
    ctx.metrics.update({"task": "perform", "input": str(cfg.input), "perform": report})
