"""Helpers shared by haul's animated GIFs (:func:`haul.trajectory.plots.skeleton_gif`,
:func:`haul.robots.plots.robot_gif`): array conversion and the choice of frames.

Imports only NumPy; importing this module has no side effects.
"""
from __future__ import annotations

from typing import Tuple

import numpy as np

__all__ = ["as_float_array", "sample_frames"]


def as_float_array(x) -> np.ndarray:
    """``x`` (a Tensor, array or nested sequence) as a float64 NumPy array (on the CPU)."""
    if hasattr(x, "detach"):  # torch tensor, without importing torch here
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def sample_frames(T: int, max_frames: int, fps: float) -> Tuple[np.ndarray, float]:
    """At most ``max_frames`` of ``T`` frames, evenly spaced (first and last kept), and the
    GIF frame rate that keeps real time (at least 0.5 frames per second).

    Returns
    -------
    idx : ndarray of int, shape (n,)
        Indices of the frames drawn.
    gif_fps : float
    """
    n = max(1, min(int(max_frames), T))
    idx = np.unique(np.round(np.linspace(0, T - 1, n)).astype(int))
    gif_fps = float(fps) * (len(idx) - 1) / (T - 1) if T > 1 and len(idx) > 1 else float(fps)
    return idx, max(gif_fps, 0.5)
