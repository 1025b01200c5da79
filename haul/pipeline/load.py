"""Stage ``load``: read the configured dataset and record its summary.

Inputs: ``cfg.dataset``.  Outputs: ``state.dataset``, ``state.records_key``;
``metrics.dataset_summary`` (printed as a table).  When action labels are learned later, the
protocol's folds are checked here (:func:`haul.pipeline.labels.check_folds`), before any work.
"""
from __future__ import annotations

from haul.pipeline.cache import records_digest
from haul.pipeline.state import State
from haul.tasks.summary import load_and_summarise

REQUIRES = ()
PROVIDES = ("dataset", "records_key")


def run(ctx, state: State) -> None:
    state.dataset = load_and_summarise(ctx)
    state.records_key = records_digest(state.dataset.records)
    if "xi" in state.wanted:  # stage labels follows: a fold that cannot train is an error now
        from haul.pipeline.labels import check_folds

        check_folds(state.dataset, ctx.cfg.dataset)
    ctx.metrics.setdefault("dataset", state.dataset.name)
    ctx.metrics.setdefault("classes", state.dataset.classes)
