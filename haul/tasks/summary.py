"""``task=summary``: load a dataset and print its summary table (also in metrics.json)."""
from __future__ import annotations

from haul.data.dataset import load_dataset
from haul.data.summary import format_summary, summarise
from haul.tasks.context import RunContext


def load_and_summarise(ctx: RunContext):
    """Load ``dataset`` (timed as stage ``load``) and record/print its summary."""
    with ctx.timer("load"):
        ds = load_dataset(ctx.cfg.dataset, ctx.registries, progress=ctx.progress)
    summary = summarise(ds)
    ctx.metrics["dataset_summary"] = summary
    ctx.echo(format_summary(summary))
    return ds


def run(ctx: RunContext) -> None:
    load_and_summarise(ctx)
    ctx.metrics["dataset"] = ctx.cfg.dataset.name
