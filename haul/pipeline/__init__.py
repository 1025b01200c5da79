"""The main job as one explicit list of stages, run by one orchestrator.

    load → preprocess → labels → trajectories → robot

A stage is a module with ``run(ctx, state)``, ``REQUIRES`` (the :class:`State` fields it reads)
and ``PROVIDES`` (those it fills); its docstring lists the config keys it reads and the files and
metrics it writes.  ``ctx`` is the :class:`haul.tasks.context.RunContext` (config, registries,
staged outputs, metrics, timer).  A task is a tuple of stages; to add a stage, write such a module
and put it into the tuples below (a report page stage goes last).

=================  ======================================================  ====================
stage              does                                                     cached by
=================  ======================================================  ====================
``load``           read ``dataset``, summary table                          —
``preprocess``     shared skeleton, normalisation, features                 records + config
``labels``         samples per mode, GMM encoding, SVM, evaluation          —
``trajectories``   per-class incremental GMMs, GMR, joints, pictures        records + config
``robot``          IK, export, playback, robot GIFs                         trajectories + config
=================  ======================================================  ====================

``task=imitate`` runs load → preprocess (positions only) → trajectories → robot, and
``task=classify`` runs model (``model.pt``) → inputs (``input=...``) → predict.
"""
from __future__ import annotations

from typing import Dict, Optional, Sequence, Tuple

from haul.pipeline import inputs, labels, load, model, predict, preprocess, report, robot, trajectories
from haul.pipeline.state import State

#: Stages of each task that is a pipeline.
TASKS: Dict[str, Tuple] = {
    "run": (load, preprocess, labels, trajectories, robot, report),
    "imitate": (load, preprocess, trajectories, robot, report),
    "classify": (model, inputs, predict),
}


def stage_name(stage) -> str:
    return stage.__name__.rsplit(".", 1)[-1]


def run_stages(ctx, stages: Sequence, state: Optional[State] = None) -> State:
    """Run ``stages`` in order on one :class:`State`.

    Before each stage, ``state.wanted`` holds the fields some later stage requires (so
    ``preprocess`` computes features only for a task that learns labels); a required field that
    no earlier stage provides is a programming error, reported before anything runs.
    """
    state = State() if state is None else state
    provided = set()
    for st in stages:
        missing = [f for f in st.REQUIRES if f not in provided]
        if missing:
            raise ValueError(f"stage {stage_name(st)!r} requires {missing}, which no earlier stage provides")
        provided |= set(st.PROVIDES)
    for i, st in enumerate(stages):
        state.wanted = {f for later in stages[i + 1:] for f in later.REQUIRES}
        st.run(ctx, state)
    return state


def run_task(ctx, name: str) -> State:
    """Run the stages of task ``name`` (a key of :data:`TASKS`)."""
    return run_stages(ctx, TASKS[name])
