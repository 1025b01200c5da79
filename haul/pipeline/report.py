"""Stage ``report``: ``report.html``, the run's page, written last (:mod:`haul.report.run_page`).

Inputs: the metrics and files the earlier stages wrote (staged in ``ctx.outputs``).
Outputs: ``report.html`` beside them; metrics ``timings.report``.
"""
from __future__ import annotations

from haul.pipeline.state import State

REQUIRES = ()
PROVIDES = ()


def run(ctx, state: State) -> None:
    from haul.report.run_page import write_run_page

    write_run_page(ctx)
