"""``task=stream model=PATH input=FILE``: label a long, unsegmented recording window by window.

Needs a model.pt from a run with ``encoder=fisher classifier=linear_svm`` or ``classifier=fv_nbnn`` (its fast path).
Writes ``frame_labels.csv`` (frame, label), ``stream.json`` (windows and timings) and
``timeline.png``; the window and hop are ``stream.window`` / ``stream.hop`` (frames).

``input=-`` reads a live stream from standard input instead, one frame per line: the ``x y z``
of every joint of skeleton model ``stream.skeleton`` (default: the model's training skeleton),
in its joint order, separated by spaces or commas; blank lines and lines starting with ``#``
are skipped.  Each window's label is printed to standard output as soon as its last frame is
read (``start end label ms``), through :class:`haul.stream.OnlineRecognizer`; the files above
are written at the end of the stream.  For example, from a Kinect bridge::

    kinect_bridge | python -m haul task=stream model=outputs/.../model.pt input=- stream.fps=30

The frames are in the sensor's space, y up (``stream.up=y``: a Kinect's camera space, metres, as
every dataset file haul reads), and turned into haul's z-up frame as the sources turn files;
``stream.up=z`` takes frames already in haul's frame (a :class:`haul.data.record.SkeletonRecord`'s
``positions``).  A frame whose numbers are all zero, or hold a ``nan``, has no skeleton (the
sensor lost the person): short gaps are interpolated, and windows without enough tracked frames
are labelled ``untracked`` (``stream.max_gap``, ``stream.min_tracked``).  ``stream.fps`` is the
rate of the input (a file's own rate when null); each window is resampled to the rate the model
was trained at (``fps`` in ``metrics.json``), so that a 30 fps Kinect meets a model of 15 fps
recordings at the speeds it learnt.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Dict, Iterable, Iterator, List, Optional, Tuple

import numpy as np
from omegaconf import OmegaConf

from haul.data.dataset import make_source
from haul.data.sanity import MAX_COORD
from haul.data.sources.kinect import _to_canonical
from haul.errors import ConfigError, DataFormatError, HaulError
from haul.fast import FastRecognizer
from haul.model_io import load_model
from haul.registry import RegistryError
from haul.schema import StreamConfig
from haul.stream import UNTRACKED, OnlineRecognizer, frame_accuracy, label_stream, timeline_png
from haul.tasks.context import RunContext


def load_fast(path: Path, registries) -> Tuple[FastRecognizer, object]:
    """The fast recognizer stored in a model file (``fast`` entry of the payload), and the
    skeleton model its training records had (None when the file does not say)."""
    payload = load_model(path)
    if not payload.get("fast"):
        raise ConfigError("model", f"{path} has no fast path; train it with encoder=fisher classifier=linear_svm (or fv_nbnn)")
    try:
        return FastRecognizer.from_plain(payload["fast"], registries), payload.get("skeleton")
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise HaulError(f"{path}: damaged haul model file (fast path: {type(exc).__name__}: {exc})") from None


def stdin_frames(lines: Iterable[str], n_joints: int, name: str = "<stdin>", up: str = StreamConfig.up) -> Iterator[np.ndarray]:
    """Frames (n_joints, 3) in haul's z-up frame from text lines of ``3 n_joints`` numbers each
    (module docstring; ``up``: the lines' vertical axis, ``y`` or ``z``); a frame with a ``nan``
    is kept, untracked; a :class:`haul.errors.DataFormatError` naming the line for anything else."""
    if up not in ("y", "z"):
        raise ConfigError("stream.up", f"{up!r}; expected y (the sensor's camera space, y up) or z (haul's z-up frame)")
    want = 3 * n_joints
    for i, line in enumerate(lines, 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = text.replace(",", " ").split()
        if len(fields) != want:
            raise DataFormatError(name, i, f"{len(fields)} numbers; expected {want} (x y z of {n_joints} joints)")
        v = np.empty(want)
        for k, f in enumerate(fields):
            try:
                v[k] = float(f)
            except ValueError:
                raise DataFormatError(name, i, f"{f!r} is not a number; expected {want} numbers") from None
        if np.isinf(v).any() or (np.abs(np.nan_to_num(v)) > MAX_COORD).any():
            raise DataFormatError(name, i, f"a coordinate is infinite or beyond {MAX_COORD:g} m; expected {want} "
                                           "coordinates in metres (nan for an untracked frame)")
        p = v.reshape(n_joints, 3)
        yield _to_canonical(p) if up == "y" else p


def _live(ctx: RunContext, fast: FastRecognizer, trained_skeleton) -> None:
    """``input=-``: label the frames of standard input as they arrive."""
    cfg, s = ctx.cfg, ctx.cfg.stream
    name = s.skeleton or trained_skeleton
    if not name:
        raise ConfigError("stream.skeleton", "input=- needs the skeleton model of the frames (e.g. stream.skeleton=kinect20)")
    try:
        model = ctx.registries.skeletons.get(str(name))
    except RegistryError as exc:  # not a registered skeleton model
        raise ConfigError("stream.skeleton", str(exc)) from None
    online = OnlineRecognizer(fast, str(name), **_options(s, None))
    out = sys.stdout

    def show(w) -> None:
        if w is not None:
            out.write(f"{w['start']} {w['end']} {w['label']} {w['ms']:.2f}\n")
            out.flush()

    from threadpoolctl import threadpool_limits

    with ctx.timer("stream"), threadpool_limits(max(1, int(cfg.threads))):
        for frame in stdin_frames(sys.stdin, model.n_joints, up=str(s.up)):
            show(online.push(frame))
        show(online.finish())
    if not online.n_frames:
        raise ConfigError("input", "standard input held no frame")
    _write(ctx, fast, "<stdin>", online.frame_labels(), online.windows, [w["ms"] for w in online.windows],
           float(s.fps or fast.fps or 0.0))


def _options(s, file_fps: Optional[float]) -> Dict:
    """The :class:`haul.stream.OnlineRecognizer` keywords of ``cfg.stream`` (``fps``: the input's
    rate, ``stream.fps`` or else ``file_fps``)."""
    fps = s.fps if s.fps is not None else file_fps
    return {"window": int(s.window), "hop": int(s.hop), "smooth": int(s.smooth),
            "fps": None if fps is None else float(fps), "max_gap": int(s.max_gap), "min_tracked": float(s.min_tracked)}


def _write(ctx: RunContext, fast: FastRecognizer, name: str, labels: List[str], windows: List, ms: List[float],
           fps: float) -> None:
    """frame_labels.csv, timeline.png, stream.json and the metrics of a labelled stream."""
    s = ctx.cfg.stream
    ctx.outputs.write_text("frame_labels.csv", "frame,label\n" + "".join(f"{i},{l}\n" for i, l in enumerate(labels)))
    timeline_png(ctx.outputs.path("timeline.png"), labels, fast.classes, fps=fps,
                 title=f"{Path(name).name}: {len(windows)} windows of {s.window} frames, hop {s.hop}")
    ctx.outputs.write_json("stream.json", {"windows": windows, "ms_per_window": ms})
    ctx.metrics.update({"task": "stream", "model": str(ctx.cfg.model), "input": name, "frames": len(labels),
                        "windows": len(windows), "window": int(s.window), "hop": int(s.hop),
                        "ms_per_window_median": float(np.median(ms)), "classes": fast.classes,
                        "fps": fast.fps, "input_fps": fps or None,
                        "untracked_frames": sum(l == UNTRACKED for l in labels),
                        "untracked_windows": sum(w["label"] == UNTRACKED for w in windows)})


def run(ctx: RunContext) -> None:
    cfg = ctx.cfg
    if not cfg.model:
        raise ConfigError("model", "task=stream needs model=PATH (a model.pt of an encoder=fisher run)")
    if not cfg.input:
        raise ConfigError("input", "task=stream needs input=FILE (one long recording in the format of dataset.source) "
                                   "or input=- (frames on standard input)")
    if str(cfg.input) == "-":
        with ctx.timer("load_model"):
            fast, trained = load_fast(Path(cfg.model), ctx.registries)
        _live(ctx, fast, trained)
        ctx.echo(f"<stdin>: {ctx.metrics['frames']} frames, {ctx.metrics['windows']} windows, "
                 f"{ctx.metrics['ms_per_window_median']:.2f} ms per window (median)")
        return
    inp = Path(cfg.input)
    if not inp.is_file():
        raise ConfigError("input", f"{inp} is not a file")
    with ctx.timer("load_model"):
        fast, _ = load_fast(Path(cfg.model), ctx.registries)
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
            out = label_stream(fast, r.positions, r.skeleton, **_options(s, float(r.fps)))
            base = len(labels)
            labels += out["frame_labels"]
            windows += [dict(w, start=w["start"] + base, end=w["end"] + base) for w in out["windows"]]
            ms += out["ms_per_window"]
    _write(ctx, fast, str(inp), labels, windows, ms, float(s.fps or records[0].fps))
    truth = [r.label for r in records for _ in range(r.n_frames)]
    if all(t in fast.classes for t in truth):  # a labelled file: frame-wise accuracy against its label
        ctx.metrics["frame_accuracy"] = frame_accuracy(labels, truth)
    ctx.echo(f"{inp}: {len(labels)} frames, {len(windows)} windows, {np.median(ms):.2f} ms per window (median); "
             f"labels in {ctx.outputs.path('frame_labels.csv').name}, timeline in timeline.png")
