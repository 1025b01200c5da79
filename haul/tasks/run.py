"""``task=run``: the main job, extended by every stage that exists.

Stages so far: load + summary, subject split, shared skeleton + normalisation, features.
"""
from __future__ import annotations

from haul.data.dataset import split
from haul.preprocess import features_of, make_features, shared_positions
from haul.tasks.context import RunContext
from haul.tasks.summary import load_and_summarise


def run(ctx: RunContext) -> None:
    cfg = ctx.cfg
    ds = load_and_summarise(ctx)
    train, test = split(ds, cfg.dataset)
    ctx.metrics.update(
        {
            "dataset": ds.name,
            "mode": cfg.mode.name,
            "classes": ds.classes,
            "counts": {"total": len(ds), "train": len(train), "test": len(test)},
            "subjects": {"train": train.subjects, "test": test.subjects},
        }
    )
    with ctx.timer("normalise"):
        pos = shared_positions(ds.records, ctx.registries, cfg.skeleton)
    with ctx.timer("features"):
        extractor = make_features(cfg.features, ctx.registries, device=cfg.device)
        xi = features_of(extractor, pos)
    ctx.metrics["features"] = {"name": cfg.features.name, "n_features": int(xi[0].shape[1]) if xi else 0,
                               "names": list(getattr(extractor, "names", []))}
    ctx.echo(
        f"{ds.name}: {len(train)} train / {len(test)} test instances, {len(ds.classes)} classes; "
        f"features {cfg.features.name}: {ctx.metrics['features']['n_features']} x 3 per frame"
    )
