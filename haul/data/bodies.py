"""Telling the people of one recording apart: frames that hold several skeletons without ids.

A sensor file with no tracking ids (MSR Daily Activity 3D's two-skeleton frames) gives each
frame's skeletons in no particular order.  :func:`track_bodies` follows each person from frame
to frame by where their joints are, so that every person of a file becomes a recording of its
own (:meth:`haul.data.sources.base.SkeletonSource.read_bodies`).
"""
from __future__ import annotations

from typing import List, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

#: Mean joint distance (metres) a person may move from one frame to the next and still be the
#: same person (a tenth of a second at a fast walk's 3 m/s; two people stand further apart).
MAX_STEP = 0.3
#: Metres a lost person may have moved per second away, on top of :data:`MAX_STEP`.
SPEED = 1.0


def track_bodies(frames: Sequence[np.ndarray], fps: float, *, max_step: float = MAX_STEP,
                 speed: float = SPEED) -> np.ndarray:
    """Which person each skeleton of each frame is.

    Rule: a person is a track, the skeleton last seen of it and when.  The skeletons of each frame
    are matched to the tracks by the least total mean joint distance (the Hungarian assignment),
    a pair counting only when its distance is at most ``max_step + speed * seconds since the
    track was last seen``; a skeleton left over starts a new track.  Tracks are numbered 0, 1, ...
    in the order they start (in a frame, by the skeletons' order).

    Parameters
    ----------
    frames : sequence of ndarray, each shape (K_t, J, 3)
        The usable skeletons of each frame (K_t may be 0), metres.
    fps : float
        The frames' rate.
    max_step, speed : float
        As above (metres; metres per second).

    Returns
    -------
    ndarray of int, shape (T, K_max)
        ``out[t, k]``: the track of skeleton ``k`` of frame ``t``; -1 past the frame's ``K_t``.
    """
    T = len(frames)
    k_max = max((len(f) for f in frames), default=0)
    out = np.full((T, k_max), -1, dtype=int)
    last: List[np.ndarray] = []  # per track: the joints last seen
    when: List[int] = []  # per track: the frame last seen
    for t, skel in enumerate(frames):
        if not len(skel):
            continue
        taken = np.zeros(len(skel), dtype=bool)
        if last:
            cost = np.linalg.norm(np.stack(last)[:, None] - skel[None], axis=-1).mean(axis=-1)  # (tracks, K_t)
            reach = max_step + speed * (t - np.array(when)) / float(fps)
            rows, cols = linear_sum_assignment(np.where(cost <= reach[:, None], cost, 1e9))
            for i, k in zip(rows, cols):
                if cost[i, k] <= reach[i]:
                    out[t, k], taken[k] = i, True
                    last[i], when[i] = skel[k], t
        for k in np.flatnonzero(~taken):
            out[t, k] = len(last)
            last.append(skel[k])
            when.append(t)
    return out
