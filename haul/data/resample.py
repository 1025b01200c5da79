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
    return interp_frames(t[0] + step * np.arange(n), t, positions)


def interp_frames(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """:func:`numpy.interp` of every coordinate of the frames ``fp`` at once: the same values,
    with its arithmetic in float64, as interpolating each coordinate apart (for finite ``fp``).

    Parameters
    ----------
    x : ndarray, shape (n,)
        Query times.
    xp : ndarray, shape (T,), strictly increasing
        Sample times.
    fp : ndarray, shape (T, ...)
        The frames at ``xp``.

    Returns
    -------
    ndarray, shape (n, ...), float64
        Clamped to the first and last frame outside ``[xp[0], xp[-1]]``.
    """
    x, xp = np.asarray(x, np.float64), np.asarray(xp, np.float64)
    f = np.asarray(fp, np.float64).reshape(len(xp), -1)
    if len(xp) == 1:
        return np.repeat(f, len(x), 0).reshape((len(x),) + np.shape(fp)[1:])
    j = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, len(xp) - 2)  # xp[j] <= x < xp[j + 1]
    slope = (f[j + 1] - f[j]) / (xp[j + 1] - xp[j])[:, None]
    out = slope * (x - xp[j])[:, None] + f[j]  # f[j] itself at x == xp[j]
    out[x <= xp[0]] = f[0]
    out[x >= xp[-1]] = f[-1]
    return out.reshape((len(x),) + np.shape(fp)[1:])
