"""``task=imitate``: learn each class's motion, generate it, draw it, perform it on the robot.

The stages of :data:`haul.pipeline.TASKS` ``["imitate"]``: load → preprocess (positions only)
→ trajectories → robot.  What each writes is in :mod:`haul.pipeline.trajectories` and
:mod:`haul.pipeline.robot`.
"""
from __future__ import annotations

from haul.pipeline.trajectories import learn_and_generate  # noqa: F401 (moved there)
from haul.tasks.context import RunContext


def run(ctx: RunContext) -> None:
    from haul.pipeline import run_task

    run_task(ctx, "imitate")
