"""``task=classify model=PATH input=FILE_OR_DIR``: label new recordings with a saved model.

The stages of :data:`haul.pipeline.TASKS` ``["classify"]``: model → inputs → predict.
"""
from __future__ import annotations

from haul.tasks.context import RunContext


def run(ctx: RunContext) -> None:
    from haul.pipeline import run_task

    run_task(ctx, "classify")
