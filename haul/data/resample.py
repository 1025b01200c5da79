"""Linear resampling of unevenly sampled frames onto an even time grid."""
from __future__ import annotations

import numpy as np


def resample_even(times: np.ndarray, positions: np.ndarray, step: float) -> np.ndarray:
    """Linear interpolation of frames sampled at ``times`` onto ``times[0] + step * k``.

    Parameters
    ----------
    times : ndarray, shape (T,), strictly increasing
        Sample times (any unit, e.g. seconds or frame ids).
    positions : ndarray, shape (T, ...)
    step : float
        Grid spacing, in the unit of ``times``.

    Returns
    -------
    ndarray, shape (T', ...), float64
        ``T' = floor((times[-1] - times[0]) / step) + 1``; the grid starts at the first sample.
    """
    t = np.asarray(times, dtype=np.float64)
    n = int(np.floor((t[-1] - t[0]) / step + 1e-9)) + 1
    grid = t[0] + step * np.arange(n)
    flat = np.asarray(positions, dtype=np.float64).reshape(len(t), -1)
    out = np.empty((n, flat.shape[1]))
    for c in range(flat.shape[1]):
        out[:, c] = np.interp(grid, t, flat[:, c])
    return out.reshape((n,) + np.shape(positions)[1:])
