"""Helpers shared by haul's animated GIFs (:func:`haul.trajectory.plots.skeleton_gif`,
:func:`haul.robots.plots.robot_gif`): array conversion, the choice of frames and
the 3-D axes.

Imports only NumPy (matplotlib comes with the figure passed in); importing this module has no
side effects.
"""
from __future__ import annotations

from typing import Tuple

import numpy as np

__all__ = ["as_float_array", "cube_axes", "sample_frames"]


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


def cube_axes(fig, pos: Tuple[int, int, int], centre, half: float, elev: float, azim: float):
    """A 3-D subplot ``fig.add_subplot(*pos)`` showing the cube ``centre ± half`` (equal aspect),
    viewed from ``elev``/``azim``, with small x/y/z labels and tick labels."""
    ax = fig.add_subplot(*pos, projection="3d")
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    try:
        ax.set_box_aspect((1, 1, 1))
    except AttributeError:  # very old matplotlib
        pass
    ax.view_init(elev=elev, azim=azim)
    for set_label, a in ((ax.set_xlabel, "x"), (ax.set_ylabel, "y"), (ax.set_zlabel, "z")):
        set_label(a, fontsize=7)
    ax.tick_params(labelsize=6)
    return ax
