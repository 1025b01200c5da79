"""``task=stream model=PATH input=FILE``: label a long, unsegmented recording window by window.

Needs a model.pt from a run with ``encoder=fisher classifier=linear_svm`` (its fast path).
Writes ``frame_labels.csv`` (frame, label), ``stream.json`` (windows and timings) and
``timeline.png``; the window and hop are ``stream.window`` / ``stream.hop`` (frames).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from haul.data.dataset import make_source
from haul.errors import ConfigError
from haul.fast import FastRecognizer
from haul.model_io import load_model
from haul.stream import frame_accuracy, label_stream, timeline_png
from haul.tasks.context import RunContext


def load_fast(path: Path, registries) -> FastRecognizer:
    """The fast recognizer stored in a model file (``fast`` entry of the payload)."""
    payload = load_model(path)
    if not payload.get("fast"):
        raise ConfigError("model", f"{path} has no fast path; train it with encoder=fisher classifier=linear_svm")
    return FastRecognizer.from_plain(payload["fast"], registries)


def run(ctx: RunContext) -> None:
    cfg = ctx.cfg
    if not cfg.model:
        raise ConfigError("model", "task=stream needs model=PATH (a model.pt of an encoder=fisher run)")
    if not cfg.input:
        raise ConfigError("input", "task=stream needs input=FILE (one long recording in the format of dataset.source)")
    inp = Path(cfg.input)
    if not inp.is_file():
        raise ConfigError("input", f"{inp} is not a file")
    with ctx.timer("load_model"):
        fast = load_fast(Path(cfg.model), ctx.registries)
    dcfg = OmegaConf.merge(cfg.dataset, {"root": str(inp.parent)})
    with ctx.timer("load"):
        records = make_source(dcfg, ctx.registries, progress=False).read_file(inp)
    if not records:
        raise ConfigError("input", f"no usable recording in {inp} for source '{cfg.dataset.source}'")
    s = cfg.stream
    rows, windows, ms, labels = [], [], [], []
    from threadpoolctl import threadpool_limits

    with ctx.timer("stream"), threadpool_limits(max(1, int(cfg.threads))):  # NumPy's BLAS as torch: cfg.threads
        for r in records:  # a file with several segments is streamed segment after segment
            out = label_stream(fast, r.positions, r.skeleton, window=int(s.window), hop=int(s.hop), smooth=int(s.smooth))
            base = len(labels)
            labels += out["frame_labels"]
            windows += [dict(w, start=w["start"] + base, end=w["end"] + base) for w in out["windows"]]
            ms += out["ms_per_window"]
    ctx.outputs.write_text("frame_labels.csv", "frame,label\n" + "".join(f"{i},{l}\n" for i, l in enumerate(labels)))
    timeline_png(ctx.outputs.path("timeline.png"), labels, fast.classes, fps=float(records[0].fps),
                 title=f"{inp.name}: {len(windows)} windows of {s.window} frames, hop {s.hop}")
    ctx.outputs.write_json("stream.json", {"windows": windows, "ms_per_window": ms})
    ctx.metrics.update({"task": "stream", "model": str(cfg.model), "input": str(inp), "frames": len(labels),
                        "windows": len(windows), "window": int(s.window), "hop": int(s.hop),
                        "ms_per_window_median": float(np.median(ms)), "classes": fast.classes})
    truth = [r.label for r in records for _ in range(r.n_frames)]
    if all(t in fast.classes for t in truth):  # a labelled file: frame-wise accuracy against its label
        ctx.metrics["frame_accuracy"] = frame_accuracy(labels, truth)
    ctx.echo(f"{inp}: {len(labels)} frames, {len(windows)} windows, {np.median(ms):.2f} ms per window (median); "
             f"labels in {ctx.outputs.path('frame_labels.csv').name}, timeline in timeline.png")
