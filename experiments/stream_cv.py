"""The online recognizer's window, hop, smoothing and frame weighting, chosen by
leave-one-subject-out on the training subjects only (``stream_eval.py`` then reports the chosen
setting on the held-out test subjects).

For each training subject in turn: train the recognizer of ``stream_eval.py`` (``--classifier``,
default ``fv_nbnn``, the one ``+dataset=msr_action3d`` brings) on the other training subjects,
concatenate the held-out subject's recordings in a seeded random order into one unsegmented
stream, and label it as :class:`haul.stream.OnlineRecognizer` does for every setting of the grid.
The raw scores of every window start (hop 1) are computed once per window length with the fast
path (:meth:`haul.fast.FastRecognizer.score_positions`); a hop, a smoothing and a weighting are
then the same arithmetic as ``OnlineRecognizer`` on them (checked against
:func:`haul.stream.label_stream` for the packaged setting on every fold, to 1e-9 in the scores).

* ``window``, ``hop``, ``smooth``: ``stream.window``, ``stream.hop``, ``stream.smooth``.
* ``weight``: how a window's (smoothed) scores count for the frames it covers when the frames'
  labels are made: ``flat`` (every frame alike, the packaged rule) or ``triangle`` (in proportion
  to the distance from the window's nearer end, + 1: a frame near a window's edge is more often
  in the next or the previous action than one at its centre) or ``tail`` (in proportion to the
  distance from the window's start, + 1: for a model trained to name the action a window ends
  in, ``--train-transitions``).

* ``switch``: the frames' labels are the best path under a cost per change of class
  (:func:`haul.stream.switch_path`), ``0``: each frame its best class; a number: the cost in
  score x frames; ``"Ns"``: N seconds at the stream's rate of the stream's median lead of the
  best class over the second (``stream.switch``: the same for any score scale and rate).

Measured 2026-12-24, ``--classifier fv_nbnn``, one run (pooled frame-wise accuracy over the
held-out training subjects' streams: MSR Action3D 1, 3, 5, 7, 9, 11 277 frames; synthetic 1-4,
24 791 frames; 6 x 2 x 2 x 2 x 14 = 672 settings; columns window hop smooth weight switch):

    MSR Action3D                             synthetic
    30 5 1 flat     0       74.68 (packaged) 30 5 1 flat     0       83.83 (packaged)
    40 5 1 triangle 0.5s    78.49 (best)     30 5 1 flat     30      93.27 (best)
    40 5 1 triangle 0.35s   78.37            30 5 1 flat     0.75s   93.27
    40 5 1 triangle 3       78.21            30 5 1 flat     1.0s    93.27
    30 5 1 flat     0.5s    76.63            30 5 1 flat     0.5s    92.44
    30 5 1 flat     0.75s   75.87            30 5 1 flat     1.5s    93.03
    window 20 / 30 / 40 / 50 / 60 / 75, best of each:
    72.85 / 77.49 / 78.49 / 76.00 / 70.69 / 62.90   93.15 / 93.27 / 92.82 / 91.35 / 88.75 / 81.73

Ranked by the mean of the two datasets, the best rows are 30 2 1 flat 0.75s and 30 5 1
triangle 0.75s (84.78 %), then 30 5 1 flat 0.75s (84.57 %) and 0.5s (84.54 %), against 79.26 %
for the packaged row.  What carries it is the switch cost (+1.2 and +9.4 points at the packaged
window, hop, smoothing and weight); the window, hop and weight that are best for one dataset
are not for the other (MSR Action3D 40 frames and the triangle, synthetic 30 and flat), so they
stay as they were, and ``stream.switch`` is 0.75 s.  On the held-out test subjects
(``stream_eval.py --classifier fv_nbnn``, once): MSR Action3D 77.7 % (76.2 % with
``--switch 0``), synthetic 94.0 % (85.6 %).

``--live`` scores instead the labels as seen live: the label on screen at each frame is that of
the last window printed by then, a window printed as its last frame comes (:func:`live_correct`,
checked against :func:`haul.stream.label_stream`'s live windows and
:func:`haul.stream.live_labels` for the two settings below on every fold).  Measured 2026-12-24,
one run, pooled over the same streams (window hop smooth):

    MSR Action3D                        synthetic
    30 5 1   45.11 (printed before)     30 5 1   67.49 (printed before)
    20 1 1   50.07 (best)               15 1 1   76.11 (best)
    20 2 1   49.46                      15 1 2   75.95
    20 1 2   49.38                      20 1 1   74.99
    30 1 1   49.05                      10 1 1   75.29
    15 1 1   47.18
    hop 5, smooth 1, window 10 / 15 / 20 / 30 / 40:
    40.55 / 44.84 / 47.08 / 45.11 / 37.34    74.76 / 74.96 / 73.33 / 67.49 / 59.64

Ranked by the mean of the two datasets, 20 1 1 is best (62.53 %; 15 1 1: 61.65 %), against 56.30 %
for the windows printed before: so ``stream.live_window`` is 20 and ``stream.live_hop`` 1 (the
frame labels keep window 30, hop 5: with window 20 they lose 4.6 points on MSR Action3D, above).
On the held-out test subjects (``stream_eval.py --classifier fv_nbnn``, once): 51.9 % (45.6 %
before) and 74.6 % (65.6 %).

Why the live labels trail the frame labels, and what a causal decoder does about it (measured
2026-12-24, ``--live``, one run each, models trained on whole recordings, pooled as above).  Of
the frames shown live with the packaged live window (20 1 1), those whose window lies inside one
recording are labelled right for 74.08 % (MSR Action3D; 51.6 % of the frames) and 91.94 %
(synthetic; 77.2 %); those whose window still holds the end of the recording before, for 24.52 %
and 17.43 %.  A window that straddles a change speaks mostly of the action before: on streams
that change action every 2.6 s, that lag, not the classifier, is most of what the live labels
lose.  The label on screen also changes 106.9 times a minute on MSR Action3D and 96.1 on the
synthetic streams, where the truth changes 23.0 and 21.6 times.  ``live_switch`` (the 4th
column, :class:`haul.stream.LiveSwitch`: the class the best path over the live windows so far
ends in, a change costing that many seconds of the median lead) makes it steadier but later
(window 20 hop 1 smooth 1, live_switch 0 / 0.1 / 0.2 / 0.35 / 0.5 / 1.0 / 2.0):

    MSR Action3D  accuracy           50.07 / 49.00 / 48.19 / 46.71 / 45.37 / 41.34 / 35.14
                  changes a minute   106.9 /  65.1 /  58.9 /  52.8 /  50.5 /  40.6 /  32.1
    synthetic     accuracy           74.99 / 73.10 / 71.53 / 69.40 / 67.57 / 60.94 / 45.38
                  changes a minute    96.1 /  54.3 /  45.7 /  38.7 /  33.4 /  23.7 /  21.4

No window and live_switch beats live_switch 0 on the mean of the two datasets (the best rows
with it: MSR Action3D window 20, 0.1: 49.00 %; synthetic window 10, 0.1: 76.80 %, against
76.11 % for window 15 without); with ``--train-windows 20,30``, MSR Action3D 54.14 % without and
52.85 % with 0.1.  So ``stream.live_switch`` stays 0 (each live window its own best class), and
is the option for a display or a robot that reacts to the label, where a change every second is
worse than a label half a second late: 0.1 s takes 39 % (MSR Action3D) and 44 % (synthetic) of
the changes away for 1.1 and 1.9 points.

A stream's windows are parts of actions, and the models above are trained on whole recordings.
``--train-windows 20,30`` trains every fold's model with ``mode.train_windows=[20,30]``
(:meth:`haul.recognition.Recognizer.window_samples`: windows of 20 and 30 frames of every
training sample, one every 5 frames, their features cut out, as training samples of its class);
``--crops`` adds such windows as records instead (their positions cut out, so their features are
computed on the window alone, as a stream's are).  ``--both`` scores the frame labels and the
labels as seen live of the same models.  Measured 2026-12-24, one run each, pooled as above
(``--both`` without and with ``--train-windows 20,30``; the packaged rows: frame labels 30 5 1
flat 0.75s, live 20 1 1):

    MSR Action3D                      whole recordings   + train windows 20, 30
      frame labels                    75.87              77.50
      as seen live                    50.07              54.14
    synthetic
      frame labels                    93.27              94.36
      as seen live                    74.99              80.54

Per held-out subject, the live labels gain on all nine (MSR Action3D 1, 3, 5, 7, 9: +5.3, +1.5,
+4.1, +3.4, +6.0; synthetic 1-4: +4.8, +5.1, +6.8, +5.5); the frame labels on seven of nine
(MSR Action3D +9.4, -4.1, -8.4, +4.8, +3.2; synthetic +0.5, +1.4, +1.2, +1.2).  With windows of 20
only, the live labels on MSR Action3D: 54.31 % (``--live --train-windows 20``), and 55.29 % with
those windows as records (``--live --crops 20``).  So ``mode.train_windows=[20,30]`` is what the
README advises for a model that labels streams (the frame labels and the live ones from one
model, one run of the recognizer's own option).  With ``--window-stride 10`` (half the
windows), one run each: MSR Action3D frame labels 77.74 %, as seen live 54.90 %; synthetic
94.40 %, 80.49 % (measured after the test streams were read with a stride of 5, which stays the
default).  On the held-out test subjects
(``stream_eval.py --classifier fv_nbnn --train-windows 20,30``, once): as seen live 55.7 % (51.9 %
without) and 79.8 % (74.6 %); frame labels 77.9 % (77.7 %) and 94.2 % (94.0 %).

A live window just after a change of action holds the end of the one before, and names it
(24.5 % right above).  ``--transitions 20`` adds, as records, windows of 20 frames across the
change from one of a subject's training recordings to the next, in a seeded random order of
them, of the class they *end* in (:func:`transition_windows`: at least ``--transition-min``, 0.3,
of the window in the new recording, one every ``--transition-stride``, 2, frames), so the
classifier learns to speak of a window's last part; ``--train-transitions 20`` has the
recognizer make them itself (``mode.train_transitions``, :meth:`haul.recognition.Recognizer.transition_samples`:
from the samples' features, the same fraction and stride).  ``--multi 10,20`` scores besides the
live label of the mean scores of the windows of 10 and 20 frames that end at each frame.
Measured 2026-12-24, one run each, pooled as above (as seen live, window 20 hop 1; in brackets
the frames whose window lies inside one recording / holds the end of the one before):

    MSR Action3D                               as seen live            frame labels (30 5 1 flat 0.75s)
      --crops 20                               55.29 (80.24 / 28.72)
      --crops 20 --multi 10,20                 55.65
      --crops 20 --transitions 20              57.40 (76.03 / 37.59)
      --crops 20 --transitions 20 --multi      55.46
      --train-windows 20,30 (the README's)     54.14                   77.50
      --train-windows 20,30 --train-transitions 20
                                               55.80 (74.80 / 35.59)   74.44
    synthetic
      --train-windows 20,30                    80.54                   94.36
      --train-windows 20,30 --train-transitions 20
                                               81.61 (96.97 / 29.46)   93.83

Per held-out subject (MSR Action3D 1, 3, 5, 7, 9), the live labels of ``--train-transitions 20``
against ``--train-windows 20,30`` alone: +1.2, -2.6, +1.9, +5.0, +2.6.  The windows across a
change are named right half again as often, and those inside one recording a little less, so the
live labels gain 1.7 (MSR Action3D) and 1.1 points (synthetic); the frame labels, which spread a
window's scores over all its frames, lose 3.1 and 0.5.  So ``mode.train_transitions=[20]`` is an
option for a display or a robot that acts on the live label, not part of the README's model for
streams; the test subjects were not read for it.  The mean of two window lengths does not help.

The frame labels of such a model with the ``tail`` weight (``stream.weight=tail``;
``--train-windows 20,30 --train-transitions 20``, frame labels only, one run each,
2026-12-24; ``flat`` gave 74.44 % and 93.83 % again), at the packaged window 30, hop 5,
smoothing 1 and switch 0.75 s:

    weight     MSR Action3D   synthetic
    flat       74.44          93.83      (77.50 / 94.36 for --train-windows 20,30 alone)
    tail       77.57          92.61
    triangle   76.92          93.43

with hop 2, tail 78.59 % and 92.45 %; the best rows of the grids, 30 2 2 triangle 1.0 s
(78.87 %) and 20 5 2 flat 0.75 s (95.13 %).  The tail weight recovers the frame labels of a
transitions model on MSR Action3D, not on the synthetic data, so ``stream.weight`` stays
``flat`` by default; ``mode.train_windows=[20,30]`` alone keeps the best frame labels on both.
The test subjects were not read for it.

``--lag`` scores the labels shown a lag behind the frame they label
(:meth:`haul.stream.OnlineRecognizer.lagged_label`, ``stream.live_lag``): each frame's label from
the windows (every frame) that cover it and have ended by the lag, against its own truth
(:func:`lagged_shown`; lag 0 checked against the live labels, the longest against the frame
labels of hop 1, and 0.5 s of window 20 against :func:`haul.stream.label_stream`'s
``lagged_labels``, on every fold).  Measured 2026-12-24, one run each, pooled over the same
streams, lag in seconds 0 / 0.1 / 0.2 / 0.35 / 0.5 / 0.75 / 1.0 / 1.5:

    MSR Action3D, whole recordings      window 20: 50.07 51.77 52.53 54.31 57.32 60.46 64.27 67.02
                                        window 30: 49.05 51.47 52.67 54.89 58.31 61.55 65.82 72.61
                                        window 40: 41.48 43.73 44.81 47.03 50.47 54.08 58.76 66.89
    MSR Action3D, --train-windows 20,30 window 20: 54.14 56.08 57.17 59.09 62.63 66.12 69.93 71.98
                                        window 30: 52.48 54.92 56.07 58.38 61.87 65.16 69.38 75.14
                                        window 40: 44.99 47.22 48.27 50.54 53.92 57.17 61.54 68.66
    synthetic, whole recordings         window 20: 74.99 76.26 77.41 78.92 80.91 82.57 82.57 82.57
                                        window 30: 69.24 71.07 72.73 74.86 77.53 81.10 84.20 84.20
                                        window 40: 61.72 63.54 65.45 68.06 71.27 75.74 80.39 84.78
    synthetic, --train-windows 20,30    window 20: 80.54 82.25 83.86 85.84 88.17 89.79 89.79 89.79
                                        window 30: 73.39 75.29 77.25 80.00 83.28 87.26 89.98 89.98
                                        window 40: 64.85 66.77 68.79 71.58 75.08 79.84 84.50 88.42

With ``--train-windows 20,30`` (the README's model for streams), the packaged live window (20)
is the best or within 0.2 points of it at every lag up to 1 s, so the lag is the one knob there;
trained on whole recordings, 30 frames do 1.0 to 1.6 points better on MSR Action3D from 0.5 s
on.  Half a second buys 5.9 (synthetic, whole recordings) to 8.5 points; beyond 1 s a longer
window gains (MSR Action3D, window 30 at 1.5 s: 75.14 %).

Usage::

    /work/bin/hpy experiments/stream_cv.py [--data msr_action3d|synthetic] [--classifier fv_nbnn] [--live | --both]
        [--train-windows 20,30 [--window-stride 5]] [--crops 20 [--crop-stride 5]]
        [--transitions 20 [--transition-min 0.3]] [--train-transitions 20] [--multi 10,20] [--lag]
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import sys
import time
import zlib
from pathlib import Path
from typing import Dict, Optional

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from stream_eval import CFG, datasets, fit_fast  # noqa: E402

from haul.estimators._config import group_config  # noqa: E402
from haul.registry import build_registries  # noqa: E402
from haul.stream import (WEIGHTS, LiveSwitch, label_stream, live_labels, switch_path, switch_penalty,  # noqa: E402
                         window_profile, window_starts)

WINDOWS = (20, 30, 40, 50, 60, 75)
HOPS = (2, 5)
SMOOTHS = (1, 2)
#: switch penalties of the Viterbi decoding (0: each frame its argmax), in score x frames
SWITCH = (0.0, 1.0, 3.0, 10.0, 30.0, 100.0)
#: the same in seconds at the stream's rate of the stream's median top-two margin: a penalty of
#: ``s * fps * median(top1 - top2)``, the same for any score scale and frame rate
SWITCH_S = (0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.5, 2.0)


def window_scores(fast, pos, skeleton, w: int, cache: Optional[Dict[int, np.ndarray]] = None) -> np.ndarray:
    """Raw scores of the window of ``w`` frames starting at every frame of ``pos``, shape
    (T - w + 1, n_classes) (one window for a stream shorter than ``w``); kept in ``cache`` (window
    length to scores, for this stream and model) when given, so ``--both`` scores each length once."""
    if cache is not None and w in cache:
        return cache[w]
    raw = np.stack([fast.score_positions(pos[s:s + w], skeleton) for s in range(max(len(pos) - w, 0) + 1)])
    if cache is not None:
        cache[w] = raw
    return raw


def frame_scores(raw: np.ndarray, T: int, window: int, hop: int, smooth: int, weight: str) -> np.ndarray:
    """Scores of every frame of a fully tracked stream of ``T`` frames, shape (T, n_classes): the
    weighted mean of the (smoothed) scores of the windows that cover it, from ``raw``, shape
    (T - window + 1, n_classes): the raw scores of the window starting at each frame.  Its
    argmax is :meth:`haul.stream.OnlineRecognizer.frame_labels` (``stream.weight``)."""
    starts = window_starts(T, window, hop)
    acc, wsum = np.zeros((T, raw.shape[1])), np.zeros(T)
    for k, s in enumerate(starts):
        sc = raw[starts[max(0, k - smooth + 1):k + 1]].mean(0)
        e = min(s + window, T)
        p = window_profile(weight, e - s)
        acc[s:e] += p[:, None] * sc
        wsum[s:e] += p
    return acc / wsum[:, None]


def fold_rows(fast, pos, skeleton, truth, classes, cache=None):
    """Frame accuracy of every setting of the grid on one stream."""
    T = len(pos)
    idx = np.array([classes.index(t) for t in truth])
    out = {}
    for w in WINDOWS:
        raw = window_scores(fast, pos, skeleton, w, cache)
        for hop, sm, wt in itertools.product(HOPS, SMOOTHS, WEIGHTS):
            sc = frame_scores(raw, T, w, hop, sm, wt)
            for lam in SWITCH:
                out[(w, hop, sm, wt, lam)] = switch_path(sc, lam) == idx
            for sec in SWITCH_S:
                out[(w, hop, sm, wt, f"{sec}s")] = switch_path(sc, switch_penalty(sc, sec, fast.fps)) == idx
    return out


#: the grid of ``--live``: window, hop, smoothing of the label printed when a window completes
LIVE_WINDOWS = (10, 15, 20, 30, 40)
LIVE_HOPS = (1, 2, 5)
LIVE_SMOOTHS = (1, 2, 3)
#: ``stream.live_switch`` (seconds; :class:`haul.stream.LiveSwitch`), tried with smoothing 1 and hops 1 and 2
LIVE_SWITCH_S = (0.0, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.5, 2.0)


def live_shown(raw: np.ndarray, T: int, window: int, hop: int, smooth: int, switch: float = 0.0,
               fps: float = 15.0) -> np.ndarray:
    """As seen live: the class index on screen at each frame of a fully tracked stream of ``T``
    frames, shape (T,), -1 before the first window's last frame (nothing is shown then:
    :func:`haul.stream.live_labels`, which ``stream_eval.py`` uses, skips those frames too).  The
    label on screen is that of the last window printed, each window printed with its last frame,
    its label the argmax of the mean raw scores of it and the ``smooth - 1`` windows before, or
    with ``switch`` > 0 (``stream.live_switch``, seconds) the class :class:`haul.stream.LiveSwitch`
    shows after it, at ``fps / hop`` windows per second (``raw``: the raw scores of the window
    starting at each frame, shape (T - window + 1, n_classes))."""
    starts = window_starts(T, window, hop)
    shown = np.full(T, -1)
    dec = LiveSwitch(switch, fps / hop)
    for k, s0 in enumerate(starts):
        lab = dec.step(raw[starts[max(0, k - smooth + 1):k + 1]].mean(0))
        shown[min(s0 + window, T) - 1:] = lab  # from its last frame on, until the next window's
    return shown


def live_correct(shown: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Whether each frame shown (:func:`live_shown`) has its true class ``idx``, shape (T',)."""
    seen = shown >= 0
    return shown[seen] == idx[seen]


def live_changes(shown: np.ndarray) -> int:
    """How often the label on screen changes (:func:`live_shown`)."""
    s = shown[shown >= 0]
    return int((s[1:] != s[:-1]).sum())


def live_rows(fast, pos, skeleton, truth, classes, cache=None):
    """Live frame accuracy (:func:`live_correct`) of every setting of the ``--live`` grid on one
    stream, keyed (window, hop, smooth, live_switch), and the number of changes of the label on
    screen of each (:func:`live_changes`)."""
    T = len(pos)
    idx = np.array([classes.index(t) for t in truth])
    out, changes = {}, {}
    for w in LIVE_WINDOWS:
        raw = window_scores(fast, pos, skeleton, w, cache)
        for hop, sm in itertools.product(LIVE_HOPS, LIVE_SMOOTHS):
            for sw in LIVE_SWITCH_S if sm == 1 and hop <= 2 else (0.0,):
                shown = live_shown(raw, T, w, hop, sm, sw, float(fast.fps))
                out[(w, hop, sm, sw)], changes[(w, hop, sm, sw)] = live_correct(shown, idx), live_changes(shown)
    return out, changes


#: ``--lag``: windows (hop 1) and lags (seconds at the stream's rate) of the labels shown a lag behind
LAG_WINDOWS = (20, 30, 40)
LAG_S = (0.0, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.5)


def lagged_shown(raw: np.ndarray, T: int, window: int, lag: int) -> np.ndarray:
    """The class index shown for each frame ``lag`` frames after it, shape (T,), -1 for a frame
    that no window has covered by then: the argmax of the mean raw scores of the windows (hop 1)
    that cover the frame and have ended by then, ``raw`` the raw scores of the window starting at
    each frame, shape (T - window + 1, n_classes).  ``lag`` 0 is the live label of windows of
    ``window`` frames every frame; ``lag`` >= ``window - 1`` every window over the frame, the
    frame labels of hop 1 without smoothing or switch cost."""
    n = raw.shape[0]
    prefix = np.vstack([np.zeros((1, raw.shape[1])), np.cumsum(raw, 0)])
    f = np.arange(T)
    lo = np.maximum(f - window + 1, 0)
    hi = np.minimum(f + min(lag, window - 1) - window + 1, n - 1)  # the starts s with lo <= s <= hi
    shown = np.full(T, -1)
    ok = hi >= lo
    shown[ok] = ((prefix[hi[ok] + 1] - prefix[lo[ok]]) / (hi[ok] - lo[ok] + 1)[:, None]).argmax(1)
    return shown


def lag_rows(fast, pos, skeleton, truth, classes, cache=None):
    """Frame accuracy of the labels shown a lag behind (:func:`lagged_shown`) for every window of
    ``LAG_WINDOWS`` and lag of ``LAG_S``, keyed (window, seconds): each frame against its own truth."""
    T = len(pos)
    idx = np.array([classes.index(t) for t in truth])
    out = {}
    for w in LAG_WINDOWS:
        raw = window_scores(fast, pos, skeleton, w, cache)
        for sec in LAG_S:
            shown = lagged_shown(raw, T, w, int(round(sec * float(fast.fps))))
            out[(w, sec)] = live_correct(shown, idx)
    return out


#: the live setting whose accuracy is split by where its windows lie (:func:`one_recording`)
LIVE_SPLIT = (20, 1, 1, 0.0)


def one_recording(order, window: int) -> np.ndarray:
    """For each frame shown live (from the first window's last frame on, as :func:`live_correct`),
    whether its live window of ``window`` frames (hop 1) lies inside one recording of the stream
    ``order`` (else it still holds the end of the recording before: what no live label can avoid)."""
    rid = np.concatenate([np.full(r.n_frames, i) for i, r in enumerate(order)])
    t = np.arange(min(window, len(rid)) - 1, len(rid))
    return rid[np.maximum(t - window + 1, 0)] == rid[t]


def training_windows(records, lengths, stride: int):
    """Windows of ``lengths`` frames (at each record's rate, every ``stride`` frames) of every
    record longer than the window, as records of the record's class and subject: training copies
    that look like the stream's windows (a window of 20 frames is a part of an action, seldom a
    whole one)."""
    out = []
    for r in records:
        r = r.at_fps(r.fps)  # evenly sampled, as the stream's frames
        for L in lengths:
            for s0 in range(0, r.n_frames - L, stride):
                out.append(dataclasses.replace(r.with_positions(r.positions[s0:s0 + L]), take=f"{r.take}@{s0}+{L}"))
    return out


def transition_windows(records, lengths, stride: int, min_new: float, perms: int = 1):
    """Windows of ``lengths`` frames that straddle the change from one recording to the next in
    a seeded random order of each subject's ``records`` (``perms`` orders), as a live window does
    after a change, as records of the class of the recording the window *ends* in (the frame it
    is shown at): training copies that teach the classifier to speak of a window's last part.
    Only windows with at least ``min_new`` of their frames in the new recording (and at least one
    in the old), every ``stride`` frames of the new one."""
    out = []
    by_subject: Dict[str, list] = {}
    for r in records:
        by_subject.setdefault(r.subject, []).append(r.at_fps(r.fps))
    for subj, mine in sorted(by_subject.items()):
        rng = np.random.default_rng(zlib.crc32(f"transitions {subj}".encode()))
        for p in range(perms):
            order = [mine[i] for i in rng.permutation(len(mine))]
            for a, b in zip(order[:-1], order[1:]):
                if a.label == b.label:
                    continue
                pos = np.concatenate([a.positions, b.positions])
                for L in lengths:
                    for n_new in range(max(1, int(np.ceil(min_new * L))), L, stride):
                        s0 = a.n_frames + n_new - L
                        if s0 < 0 or n_new > b.n_frames:
                            continue
                        out.append(dataclasses.replace(b.with_positions(pos[s0:s0 + L]), take=f"{a.take}|{b.take}@{n_new}+{L}#{p}"))
    return out


def multi_scores(fast, pos, skeleton, lengths, cache=None) -> np.ndarray:
    """For every frame ``t`` from ``max(lengths) - 1`` on, the mean raw scores of the windows of
    ``lengths`` frames that end at ``t``, shape (T - max(lengths) + 1, n_classes), indexed as
    :func:`window_scores` of the longest window (by start ``t - max + 1``)."""
    W = max(lengths)
    T = len(pos)
    acc = None
    for L in lengths:
        raw = window_scores(fast, pos, skeleton, L, cache)[W - L:]  # windows ending at W-1, W, ...
        raw = raw[:max(T - W, 0) + 1]
        acc = raw if acc is None else acc + raw
    return acc / len(lengths)


def pooled_accuracy(rows: Dict, path: Path) -> Dict:
    """The accuracy of every setting over the folds' frames pooled (``rows``: setting to the
    folds' arrays of right/wrong frames), also written to ``path`` as JSON."""
    acc = {k: float(np.concatenate(v).mean()) for k, v in rows.items()}
    path.write_text(json.dumps({"|".join(map(str, k)): v for k, v in acc.items()}, indent=0))
    return acc


def check(emulated: np.ndarray, library: np.ndarray, what: str) -> None:
    """The emulation agrees with the library's labels (:func:`haul.stream.label_stream`) on every
    frame but a near tie's: at most 0.2 % of the frames may differ (printed)."""
    diff = int((emulated != library).sum())
    assert diff <= 0.002 * len(library), f"{what}: the emulation differs from label_stream on {diff} frames"
    if diff:
        print(f"  {what}: the emulation differs from label_stream on {diff} of {len(library)} frames (near ties)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=None, help="one dataset only (msr_action3d or synthetic)")
    ap.add_argument("--classifier", default="fv_nbnn", choices=["linear_svm", "fv_nbnn"])
    ap.add_argument("--out", default="/tmp/haul_stream_cv", help="folder of the pooled accuracies (JSON)")
    ap.add_argument("--live", action="store_true",
                    help="the labels as seen live (the last one printed at each frame), grid LIVE_*, instead")
    ap.add_argument("--both", action="store_true", help="the frame labels' grid and the live one (--live), "
                    "from the same models")
    ap.add_argument("--crops", default="", help="window lengths (frames at the model's rate, comma-separated): the "
                    "training records' windows of these lengths are added as training copies of their class")
    ap.add_argument("--crop-stride", type=int, default=5, help="frames between the training windows' starts")
    ap.add_argument("--train-windows", default="", help="mode.train_windows (comma-separated): the windows the "
                    "recognizer itself adds, cut from the training samples' features")
    ap.add_argument("--window-stride", type=int, default=5, help="mode.window_stride")
    ap.add_argument("--train-transitions", default="", help="mode.train_transitions (comma-separated): the windows "
                    "across changes of action the recognizer itself adds")
    ap.add_argument("--transition-min-app", type=float, default=0.3, help="mode.transition_min")
    ap.add_argument("--transition-stride-app", type=int, default=2, help="mode.transition_stride")
    ap.add_argument("--transitions", default="", help="window lengths (comma-separated): windows straddling the "
                    "change between two of a subject's training recordings, as copies of the class they end in")
    ap.add_argument("--transition-min", type=float, default=0.3, help="--transitions: at least this fraction of a "
                    "window in the recording it ends in")
    ap.add_argument("--transition-stride", type=int, default=2, help="--transitions: frames between such windows")
    ap.add_argument("--transition-perms", type=int, default=1, help="--transitions: random orders per subject")
    ap.add_argument("--lag", action="store_true", help="only the labels shown a lag behind the frame they label "
                    "(grid LAG_*; windows every frame, each frame scored against its own truth)")
    ap.add_argument("--multi", default="", help="--live: also the live label of the mean scores of the windows of "
                    "these lengths (comma-separated) that end at each frame (key ('multi', lengths))")
    args = ap.parse_args(argv)
    transitions = [int(c) for c in args.transitions.split(",") if c]
    multi = [int(c) for c in args.multi.split(",") if c]
    crops = [int(c) for c in args.crops.split(",") if c]
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(1)
    cfg = {**CFG, "classifier": group_config("classifier", args.classifier),
           "mode": {"name": "individual", "train_windows": [int(c) for c in args.train_windows.split(",") if c],
                    "window_stride": args.window_stride,
                    "train_transitions": [int(c) for c in args.train_transitions.split(",") if c],
                    "transition_min": args.transition_min_app, "transition_stride": args.transition_stride_app}}
    reg = build_registries()
    shared = Path(os.environ.get("HAUL_SHARED", Path(__file__).resolve().parents[2] / "shared"))
    for name, recs, train_subj, _test in datasets(shared):
        if args.data and name != args.data:
            continue
        pooled, live_pooled, inside, live_changed, orders, lag_pooled = {}, {}, [], {}, [], {}
        for h in sorted(train_subj, key=int):
            t0 = time.perf_counter()
            train = [r for r in recs if r.subject in train_subj and r.subject != h]
            train = (train + training_windows(train, crops, args.crop_stride)
                     + transition_windows(train, transitions, args.transition_stride, args.transition_min,
                                          args.transition_perms))
            fast = fit_fast(cfg, reg, train)
            mine = [r.at_fps(fast.fps) for r in recs if r.subject == h]
            order = [mine[i] for i in np.random.default_rng(int(h)).permutation(len(mine))]
            pos = np.concatenate([r.positions for r in order]).astype(np.float64)
            truth = [r.label for r in order for _ in range(r.n_frames)]
            cache: Dict[int, np.ndarray] = {}  # window length -> raw scores of this fold's stream
            if args.lag:
                rows = lag_rows(fast, pos, order[0].skeleton, truth, list(fast.classes), cache)
                idx = np.array([list(fast.classes).index(t) for t in truth])
                for w in LAG_WINDOWS:  # lag 0: the live label of such windows; the longest: hop 1's frame labels
                    np.testing.assert_array_equal(rows[(w, 0.0)], live_correct(live_shown(cache[w], len(pos), w, 1, 1), idx))
                    flat = switch_path(frame_scores(cache[w], len(pos), w, 1, 1, "flat"), 0.0) == idx
                    assert (lagged_shown(cache[w], len(pos), w, w - 1) == -1).sum() == 0
                    check(live_correct(lagged_shown(cache[w], len(pos), w, w - 1), idx), flat, f"subject {h}: lag {w - 1}")
                ref = label_stream(fast, pos, order[0].skeleton, window=30, hop=5, live_window=20, live_hop=1,
                                   live_lag=0.5)["lagged_labels"]  # through the app: stream.live_lag=0.5
                lag = int(round(0.5 * float(fast.fps)))  # the last frames: the stream ends before their lag
                lib = np.array([-1 if l is None else list(fast.classes).index(l) for l in ref])
                assert (lib[len(pos) - lag:] == -1).all()
                check(lagged_shown(cache[20], len(pos), 20, lag)[:len(pos) - lag], lib[:len(pos) - lag],
                      f"subject {h}: lag 0.5 s")
                for key, ok in rows.items():
                    lag_pooled.setdefault(key, []).append(ok)
                print(f"{name} held-out subject {h}: {len(pos)} frames, lag 0 / 0.5 s / 1.0 s (window 20): "
                      + " / ".join(f"{100 * rows[(20, sec)].mean():.1f}" for sec in (0.0, 0.5, 1.0))
                      + f" % ({time.perf_counter() - t0:.0f} s)", flush=True)
                continue
            if args.live or args.both:
                rows, changes = live_rows(fast, pos, order[0].skeleton, truth, list(fast.classes), cache)
                if multi:
                    idx = np.array([list(fast.classes).index(t) for t in truth])
                    shown = live_shown(multi_scores(fast, pos, order[0].skeleton, multi, cache), len(pos), max(multi), 1, 1)
                    rows[("multi", tuple(multi), 1, 0.0)] = live_correct(shown, idx)
                    changes[("multi", tuple(multi), 1, 0.0)] = live_changes(shown)
                for key, n in changes.items():
                    live_changed[key] = live_changed.get(key, 0) + n
                for key in ((30, 5, 1, 0.0), (20, 1, 1, 0.0), (20, 1, 1, 0.5)):  # before stream.live_window, with it, and live_switch
                    ref = label_stream(fast, pos, order[0].skeleton, window=30, hop=5, live_window=key[0], live_hop=key[1],
                                       live_switch=key[3])
                    shown = np.array(live_labels(ref["live_windows"], len(pos)), object)
                    seen = shown != None  # noqa: E711 (elementwise)
                    check(rows[key], shown[seen] == np.array(truth, object)[seen], f"subject {h}: live {key}")
                for key, ok in rows.items():
                    live_pooled.setdefault(key, []).append(ok)
                inside.append(one_recording(order, LIVE_SPLIT[0]))
                orders.append(order)
                print(f"{name} held-out subject {h}: {len(pos)} frames, live (30, 5, 1) before "
                      f"{100 * rows[(30, 5, 1, 0.0)].mean():.1f} %, (20, 1, 1) {100 * rows[(20, 1, 1, 0.0)].mean():.1f} %, "
                      f"best {100 * max(v.mean() for v in rows.values()):.1f} % ({time.perf_counter() - t0:.0f} s)",
                      flush=True)
            if args.live and not args.both:
                continue
            rows = fold_rows(fast, pos, order[0].skeleton, truth, list(fast.classes), cache)
            for key, sw in (((30, 5, 1, "flat", 0.0), 0.0), ((30, 5, 1, "flat", "0.75s"), 0.75),
                            ((30, 5, 1, "tail", "0.75s"), 0.75)):  # through the app
                ref = label_stream(fast, pos, order[0].skeleton, window=30, hop=5, switch=sw, weight=key[3])
                lib = np.array(ref["frame_labels"]) == np.array(truth)
                check(rows[key], lib, f"subject {h}: {key}")
                if sw == 0.0:
                    base = lib
                elif key[3] == "flat":
                    packaged = lib
            for key, ok in rows.items():
                pooled.setdefault(key, []).append(ok)
            print(f"{name} held-out subject {h}: {len(order)} recordings, {len(pos)} frames, each frame its best "
                  f"class {100 * base.mean():.1f} %, stream.switch 0.75 {100 * packaged.mean():.1f} %, best {100 * max(v.mean() for v in rows.values()):.1f} % "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        if lag_pooled:
            acc = pooled_accuracy(lag_pooled, out / f"{name}_lag.json")
            print(f"\n{name}: pooled LOSO frame accuracy of the labels shown a lag behind (windows every frame); "
                  "lag s: " + ", ".join(f"{sec:g}" for sec in LAG_S))
            for w in LAG_WINDOWS:
                print(f"  window {w:2d}: " + ", ".join(f"{100 * acc[(w, sec)]:.2f}" for sec in LAG_S))
            continue
        if live_pooled:
            acc = pooled_accuracy(live_pooled, out / f"{name}_live.json")
            print(f"\n{name}: pooled LOSO frame accuracy as seen live, window hop smooth live_switch")
            for key in sorted(acc, key=acc.get, reverse=True)[:15]:
                print(f"  {key[0]!s:>3} {key[1]!s:>2} {key[2]:2d} {key[3]:4} {100 * acc[key]:.2f} %")
            print(f"  printed before stream.live_window (30, 5, 1): {100 * acc[(30, 5, 1, 0.0)]:.2f} %; (20, 1, 1): "
                  f"{100 * acc[(20, 1, 1, 0.0)]:.2f} %; hop 5 smooth 1 by window: "
                  + ", ".join(f"{w}: {100 * acc[(w, 5, 1, 0.0)]:.2f}" for w in LIVE_WINDOWS))
            if multi:
                print(f"  multi {multi}: {100 * acc[('multi', tuple(multi), 1, 0.0)]:.2f} %")
            ok, ins = np.concatenate(live_pooled[LIVE_SPLIT]), np.concatenate(inside)
            print(f"  {LIVE_SPLIT}: the frames whose live window lies inside one recording ({100 * ins.mean():.1f} % of "
                  f"them): {100 * ok[ins].mean():.2f} %; those whose window holds the end of the recording before: "
                  f"{100 * ok[~ins].mean():.2f} %")
            minutes = ok.size / float(fast.fps) / 60.0
            print(f"  changes of the label on screen per minute (the truth's: "
                  f"{sum(len(o) - 1 for o in orders) / minutes:.1f}), window 20 hop 1 smooth 1, live_switch "
                  + ", ".join(f"{sw}: {live_changed[(20, 1, 1, sw)] / minutes:.1f}" for sw in LIVE_SWITCH_S))
            for w in LIVE_WINDOWS:
                print(f"  window {w} hop 1 smooth 1, live_switch " + ", ".join(
                    f"{sw}: {100 * acc[(w, 1, 1, sw)]:.2f}" for sw in LIVE_SWITCH_S))
        if pooled:
            acc = pooled_accuracy(pooled, out / f"{name}.json")
            print(f"\n{name}: pooled LOSO frame accuracy, window hop smooth weight switch")
            for key in sorted(acc, key=acc.get, reverse=True)[:20]:
                print(f"  {key[0]:3d} {key[1]:2d} {key[2]:2d} {key[3]:9s} {key[4]!s:>5} {100 * acc[key]:.2f} %")
            print(f"  before (30, 5, 1, flat, 0): {100 * acc[(30, 5, 1, 'flat', 0.0)]:.2f} %; packaged (30, 5, 1, flat, 0.75s): "
                  f"{100 * acc[(30, 5, 1, 'flat', '0.75s')]:.2f} %")
            for w in WINDOWS:
                print(f"  window {w}: best {100 * max(v for k, v in acc.items() if k[0] == w):.2f} %; hop 5 smooth 1 flat, "
                      "switch " + ", ".join(f"{lam}: {100 * acc[(w, 5, 1, 'flat', lam)]:.2f}"
                                            for lam in SWITCH + tuple(f"{x}s" for x in SWITCH_S)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
