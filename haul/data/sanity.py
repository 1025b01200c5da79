"""Plausibility checks on loaded positions and frame times, shared by every file source."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional, Union

import numpy as np

from haul.errors import DataFormatError

#: Default bound on any coordinate, metres after unit conversion (``dataset.max_coord``).  The
#: real datasets stay within 4 m of the sensor or capture origin.
MAX_COORD = 10.0


def check_bound(
    positions: np.ndarray,
    *,
    path: Union[str, Path],
    max_coord: float = MAX_COORD,
    line_of: Optional[Callable[[int, int], Optional[int]]] = None,
) -> None:
    """Raise unless every finite coordinate lies within ``max_coord`` metres of the origin.

    Non-finite values are not judged here: they mark missing frames (see
    :func:`haul.data.gaps.frame_validity`).

    Parameters
    ----------
    positions : ndarray, shape (T, J, 3)
        Metres, after unit conversion, before any float32 cast.
    path : str or Path
        File named in the error.
    max_coord : float
        Largest plausible absolute coordinate, metres.
    line_of : callable, optional
        ``line_of(frame, joint)`` -> 1-based line number of that value in the file.

    Raises
    ------
    DataFormatError
        Naming the first offending frame and joint (and its line when ``line_of`` is given).
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.size == 0:
        return
    with np.errstate(invalid="ignore"):
        big = np.abs(pos) > max_coord  # NaN compares False
    if not big.any():
        return
    t, j, c = (int(v) for v in np.argwhere(big)[0])
    line = line_of(t, j) if line_of is not None else None
    raise DataFormatError(
        path, line,
        f"coordinate {'xyz'[c]} = {pos[t, j, c]:.4g} m at frame {t + 1}, joint {j + 1} is implausible; "
        f"expected |value| <= {max_coord:g} m (dataset.max_coord); wrong units or a corrupted value?",
    )


def check_times(times: np.ndarray, *, path: Union[str, Path], n_frames: int) -> np.ndarray:
    """Per-frame times as float64 seconds, checked finite and strictly increasing.

    Parameters
    ----------
    times : array-like, shape (T,)
    n_frames : int
        T expected.

    Returns
    -------
    ndarray, shape (T,), float64
    """
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if t.shape[0] != n_frames:
        raise ValueError(f"{path}: times has {t.shape[0]} entries for {n_frames} frames")
    if not np.isfinite(t).all() or (t.shape[0] > 1 and not (np.diff(t) > 0).all()):
        raise ValueError(f"{path}: frame times must be finite and strictly increasing")
    return t
