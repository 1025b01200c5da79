"""Stage ``predict``: label every input recording with the fitted recognizer (``task=classify``).

Inputs: ``state.recognizer``, ``state.dataset``.  Outputs: metrics ``predictions`` (path,
subject, take, file label, predicted label per recording), ``classes``, ``accuracy`` (over the
recordings whose file label is a known class); one console line per recording.
"""
from __future__ import annotations

from haul.pipeline.state import State
from haul.progress import busy

REQUIRES = ("recognizer", "dataset")
PROVIDES = ()


def run(ctx, state: State) -> None:
    rec, records = state.recognizer, state.dataset.records
    with ctx.timer("classify"), busy(ctx, "classify"):
        labels = rec.predict_records(records)
    rows = [{"path": r.path, "subject": r.subject, "take": r.take, "file_label": r.label, "predicted": p}
            for r, p in zip(records, labels)]
    ctx.metrics.update({"task": "classify", "model": str(ctx.cfg.model), "input": str(ctx.cfg.input),
                        "predictions": rows, "classes": rec.classes_})
    known = [r for r in rows if r["file_label"] in rec.classes_]
    if known:
        ctx.metrics["accuracy"] = sum(r["file_label"] == r["predicted"] for r in known) / len(known)
    for r in rows:
        ctx.echo(f"{r['path']}: {r['predicted']}")
