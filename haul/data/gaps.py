"""Missing-frame handling shared by every source: interpolate short gaps, keep the longest usable run."""
from __future__ import annotations

import logging
from typing import Optional, Tuple

import numpy as np

from haul.data.resample import interp_frames

log = logging.getLogger(__name__)


def frame_validity(positions: np.ndarray) -> np.ndarray:
    """Frames that hold a usable skeleton.

    Parameters
    ----------
    positions : ndarray, shape (T, J, 3)

    Returns
    -------
    valid : ndarray of bool, shape (T,)
        False for frames with any NaN/inf, any value that float32 cannot hold (it would become
        inf in the float32 records), or whose joints are all (near) zero.
    """
    positions = np.asarray(positions)
    with np.errstate(invalid="ignore"):
        finite = (np.abs(positions) <= np.finfo(np.float32).max).all(axis=(1, 2))  # NaN compares False
    nonzero = np.abs(np.nan_to_num(positions)).sum(axis=(1, 2)) > 1e-9
    return finite & nonzero


def fill_gaps(positions: np.ndarray, valid: np.ndarray, max_gap: int) -> Tuple[np.ndarray, int]:
    """Interpolate interior gaps of at most ``max_gap`` frames; keep the longest run left.

    Leading and trailing invalid frames are cut.  Interior gaps longer than ``max_gap`` split
    the sequence, and the longest contiguous part is kept.

    Parameters
    ----------
    positions : ndarray, shape (T, J, 3)
    valid : ndarray of bool, shape (T,)
    max_gap : int
        Longest run of invalid frames that is interpolated linearly.

    Returns
    -------
    positions : ndarray, shape (T', J, 3), float32
        T' = 0 when no frame is valid.
    n_filled : int
        Number of frames that were interpolated.
    """
    valid = np.asarray(valid, dtype=bool) & frame_validity(positions)  # never cast an invalid value
    positions = np.where(valid[:, None, None], positions, 0.0).astype(np.float32)
    T = positions.shape[0]
    if T == 0 or not valid.any():
        return positions[:0], 0
    idx = np.flatnonzero(valid)
    # split wherever the gap between consecutive valid frames exceeds max_gap
    breaks = np.flatnonzero(np.diff(idx) > max_gap + 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(idx) - 1]])
    lengths = idx[ends] - idx[starts]
    best = int(np.argmax(lengths))
    lo, hi = idx[starts[best]], idx[ends[best]]
    seg = positions[lo : hi + 1].copy()
    seg_valid = valid[lo : hi + 1]
    n_filled = int((~seg_valid).sum())
    if n_filled:
        t = np.arange(seg.shape[0])
        seg[~seg_valid] = interp_frames(t[~seg_valid], t[seg_valid], seg[seg_valid])
    return seg, n_filled


def clean_sequence(
    positions: np.ndarray,
    *,
    path: str,
    max_gap: int,
    min_frames: int,
    valid: Optional[np.ndarray] = None,
) -> Tuple[Optional[np.ndarray], dict]:
    """Validity test + :func:`fill_gaps` + minimum-length check, with a warning naming the file.

    Returns
    -------
    positions : ndarray, shape (T', J, 3), or None when the sequence is dropped
    info : dict
        ``frames_raw``, ``missing_frames`` (invalid frames in the raw file), ``filled_frames``
        and ``trimmed_frames``.
    """
    if valid is None:
        valid = frame_validity(positions)
    seg, n_filled = fill_gaps(positions, valid, max_gap)
    info = {
        "frames_raw": int(positions.shape[0]),
        "missing_frames": int((~valid).sum()),
        "filled_frames": n_filled,
        "trimmed_frames": int(positions.shape[0] - seg.shape[0]),
    }
    if seg.shape[0] < min_frames:
        log.warning(
            "%s: dropped, %d usable frames left of %d (%d missing); at least %d needed",
            path, seg.shape[0], positions.shape[0], info["missing_frames"], min_frames,
        )
        return None, info
    return seg, info
