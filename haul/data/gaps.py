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


def longest_run(valid: np.ndarray, max_gap: int) -> Optional[Tuple[int, int]]:
    """The frames ``[lo, hi]`` (both included) of the longest run of ``valid`` frames whose
    interior gaps are at most ``max_gap`` frames, the first on a tie; None when no frame is valid.

    Parameters
    ----------
    valid : ndarray of bool, shape (T,)
    max_gap : int
    """
    idx = np.flatnonzero(np.asarray(valid, dtype=bool))
    if not len(idx):
        return None
    # split wherever the gap between consecutive valid frames exceeds max_gap
    breaks = np.flatnonzero(np.diff(idx) > max_gap + 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(idx) - 1]])
    best = int(np.argmax(idx[ends] - idx[starts]))
    return int(idx[starts[best]]), int(idx[ends[best]])


def fill_gaps(positions: np.ndarray, valid: np.ndarray, max_gap: int) -> Tuple[np.ndarray, int]:
    """Interpolate interior gaps of at most ``max_gap`` frames; keep the longest run left.

    Leading and trailing invalid frames are cut.  Interior gaps longer than ``max_gap`` split
    the sequence, and the longest contiguous part is kept (:func:`longest_run`).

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
    seg, n_filled, _ = _fill_longest(positions, valid, max_gap)
    return seg, n_filled


def _fill_longest(positions: np.ndarray, valid: np.ndarray, max_gap: int) -> Tuple[np.ndarray, int, int]:
    """:func:`fill_gaps`, and the frame of ``positions`` the kept run starts at (0 when none)."""
    valid = np.asarray(valid, dtype=bool) & frame_validity(positions)  # never cast an invalid value
    positions = np.where(valid[:, None, None], positions, 0.0).astype(np.float32)
    run = longest_run(valid, max_gap) if positions.shape[0] else None
    if run is None:
        return positions[:0], 0, 0
    lo, hi = run
    seg = positions[lo : hi + 1].copy()
    seg_valid = valid[lo : hi + 1]
    n_filled = int((~seg_valid).sum())
    if n_filled:
        t = np.arange(seg.shape[0])
        seg[~seg_valid] = interp_frames(t[~seg_valid], t[seg_valid], seg[seg_valid])
    return seg, n_filled, lo


def span_sequence(positions: np.ndarray, valid: np.ndarray, max_gap: int) -> Tuple[np.ndarray, int, int]:
    """A person's frames from the first valid one to the last, for a stream: interior gaps of at
    most ``max_gap`` frames interpolated, longer ones left all zero (frames without a skeleton,
    which :class:`haul.stream.OnlineRecognizer` labels ``untracked``).

    Parameters
    ----------
    positions : ndarray, shape (T, J, 3)
    valid : ndarray of bool, shape (T,)
    max_gap : int

    Returns
    -------
    positions : ndarray, shape (T', J, 3), float32
        T' = 0 when no frame is valid.
    first : int
        The frame of ``positions`` that the first one kept is.
    n_filled : int
        Frames interpolated (the frames left zero are ``T' - n_filled - valid frames``).
    """
    valid = np.asarray(valid, dtype=bool) & frame_validity(positions)
    positions = np.where(valid[:, None, None], positions, 0.0).astype(np.float32)
    idx = np.flatnonzero(valid)
    if not len(idx):
        return positions[:0], 0, 0
    lo, hi = int(idx[0]), int(idx[-1])
    seg, ok = positions[lo : hi + 1].copy(), valid[lo : hi + 1]
    # each missing frame's gap: the valid frames before and after it are (next - prev - 1) apart
    t = np.arange(len(seg))
    prev = np.maximum.accumulate(np.where(ok, t, -1))
    nxt = np.minimum.accumulate(np.where(ok, t, len(seg))[::-1])[::-1]
    fill = ~ok & (nxt - prev - 1 <= max_gap)
    if fill.any():
        seg[fill] = interp_frames(t[fill], t[ok], seg[ok])
    return seg, lo, int(fill.sum())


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
        ``frames_raw``, ``missing_frames`` (invalid frames in the raw file), ``filled_frames``,
        ``trimmed_frames`` and ``first_frame`` (the raw frame the kept one 0 is; 0 when none is kept).
    """
    if valid is None:
        valid = frame_validity(positions)
    seg, n_filled, first = _fill_longest(positions, valid, max_gap)
    info = {
        "frames_raw": int(positions.shape[0]),
        "missing_frames": int((~valid).sum()),
        "filled_frames": n_filled,
        "trimmed_frames": int(positions.shape[0] - seg.shape[0]),
        "first_frame": first,
    }
    if seg.shape[0] < min_frames:
        log.warning(
            "%s: dropped, %d usable frames left of %d (%d missing); at least %d needed",
            path, seg.shape[0], positions.shape[0], info["missing_frames"], min_frames,
        )
        return None, info
    return seg, info
