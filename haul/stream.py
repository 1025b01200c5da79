"""Online recognition: label a long, unsegmented recording window by window.

:func:`label_stream` slides a window of ``window`` frames with step ``hop`` over the raw
positions, labels each window with a :class:`haul.fast.FastRecognizer` (normalisation,
features, Fisher vector and linear classifier of that window alone), and gives every frame the
class with the highest summed score over the windows covering it (the last ``smooth`` windows'
scores are averaged first, so isolated flips are damped).  :func:`timeline_png` draws the
per-frame labels (and the truth, when known) as coloured bands.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from haul.errors import ConfigError

__all__ = ["label_stream", "frame_accuracy", "timeline_png", "window_starts"]


def window_starts(T: int, window: int, hop: int) -> List[int]:
    """Start frames of the windows over ``T`` frames (the last window ends at ``T``)."""
    if window < 2:
        raise ConfigError("stream.window", f"must be >= 2 frames, got {window}")
    if hop < 1:
        raise ConfigError("stream.hop", f"must be >= 1 frame, got {hop}")
    if T <= window:
        return [0]
    starts = list(range(0, T - window + 1, hop))
    if starts[-1] != T - window:
        starts.append(T - window)
    return starts


def label_stream(fast, positions: np.ndarray, skeleton: str, *, window: int, hop: int, smooth: int = 1) -> Dict:
    """Per-window and per-frame labels of one long recording.

    Parameters
    ----------
    fast : haul.fast.FastRecognizer
    positions : ndarray, shape (T, J, 3)
        Raw joint positions of skeleton model ``skeleton``.
    window, hop : int
        Frames per window and between window starts.
    smooth : int
        Average the scores of this many consecutive windows (1: none).

    Returns
    -------
    dict
        ``frame_labels`` (list of T str), ``windows`` (list of {start, end, label}),
        ``ms_per_window`` (list of float: wall milliseconds of each window's labelling).
    """
    T = int(positions.shape[0])
    if T == 0:
        raise ConfigError("input", "the recording has no frame")
    if smooth < 1:
        raise ConfigError("stream.smooth", f"must be >= 1, got {smooth}")
    starts = window_starts(T, int(window), int(hop))
    scores, ms = [], []
    for s in starts:
        t0 = time.perf_counter()
        scores.append(fast.score_positions(positions[s:s + window], skeleton))
        ms.append(1000.0 * (time.perf_counter() - t0))
    S = np.asarray(scores, np.float64)  # (W, C)
    if smooth > 1:
        c = np.cumsum(np.vstack([np.zeros((1, S.shape[1])), S]), 0)
        lo = np.maximum(np.arange(len(S)) - smooth + 1, 0)
        S = (c[np.arange(len(S)) + 1] - c[lo]) / (np.arange(len(S)) + 1 - lo)[:, None]
    acc = np.zeros((T, S.shape[1]))
    for s, sc in zip(starts, S):
        acc[s:s + window] += sc
    classes = fast.classes
    frame_labels = [classes[i] for i in acc.argmax(1)]
    windows = [{"start": int(s), "end": int(min(s + window, T)), "label": classes[int(np.argmax(sc))]}
               for s, sc in zip(starts, S)]
    return {"frame_labels": frame_labels, "windows": windows, "ms_per_window": ms}


def frame_accuracy(pred: Sequence[str], truth: Sequence[str]) -> float:
    """Fraction of frames whose label is right (frames with an empty truth are skipped)."""
    pairs = [(p, t) for p, t in zip(pred, truth) if t]
    return float(np.mean([p == t for p, t in pairs])) if pairs else float("nan")


def timeline_png(path: Path, frame_labels: Sequence[str], classes: Sequence[str], *,
                 truth: Optional[Sequence[str]] = None, fps: float = 0.0, title: str = "") -> Path:
    """Per-frame labels as coloured bands (one row, two with ``truth``), legend by class."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    classes = list(classes)
    idx = {c: i for i, c in enumerate(classes)}
    cmap = ListedColormap(plt.get_cmap("tab20")(np.linspace(0, 1, max(len(classes), 2))))
    rows = [("predicted", frame_labels)] + ([("truth", truth)] if truth is not None else [])
    fig, axes = plt.subplots(len(rows), 1, figsize=(11, 1.0 + 0.8 * len(rows)), squeeze=False, sharex=True)
    T = len(frame_labels)
    x_end = T / fps if fps > 0 else T
    for ax, (name, labs) in zip(axes[:, 0], rows):
        ax.imshow(np.array([[idx.get(l, -1) for l in labs]], float), aspect="auto", cmap=cmap, vmin=0,
                  vmax=max(len(classes) - 1, 1), extent=(0, x_end, 0, 1), interpolation="nearest")
        ax.set_yticks([])
        ax.set_ylabel(name, rotation=0, ha="right", va="center")
    axes[-1, 0].set_xlabel("seconds" if fps > 0 else "frame")
    present = [c for c in classes if c in set(frame_labels) | set(truth or [])]
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(idx[c])) for c in present]
    fig.legend(handles, present, loc="lower center", ncol=min(len(present), 6), fontsize=7, frameon=False)
    if title:
        axes[0, 0].set_title(title, fontsize=9)
    fig.tight_layout(rect=(0, 0.12 + 0.03 * (len(present) // 6), 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
