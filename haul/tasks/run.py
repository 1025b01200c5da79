"""``task=run``: the main job, the stages of :data:`haul.pipeline.TASKS` ``["run"]``.

load → preprocess → labels → trajectories → robot (see :mod:`haul.pipeline`).
"""
from __future__ import annotations

from haul.pipeline.labels import PROTOCOLS, bic_per_k, classify_ms, folds, learn_labels  # noqa: F401 (moved there)
from haul.tasks.context import RunContext


def run(ctx: RunContext) -> None:
    from haul.pipeline import run_task

    run_task(ctx, "run")
