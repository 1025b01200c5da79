"""The one record type every skeleton source yields."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Dict, Optional

import numpy as np

from haul.data.resample import resample_even
from haul.data.sanity import check_times


@dataclass
class SkeletonRecord:
    """One labelled skeleton sequence (one instance).

    Attributes
    ----------
    positions : ndarray, shape (T, J, 3), float32
        Joint positions in metres, in the canonical right-handed world frame with z up.
    fps : float
        Frame rate in Hz.
    skeleton : str
        Name of the skeleton model (registry ``skeletons``) whose joint order ``positions`` follows.
    label : str
        Action class name (empty for unlabelled data).
    subject : str
        Subject id as a string (``"bd"``, ``"3"``, ``"unknown"``).
    take : str
        Take / repetition id, unique within (label, subject).
    path : str
        Source file the record came from.
    meta : dict
        Source-specific extras, e.g. ``missing_frames`` (frames interpolated) and ``segment``.
    times : ndarray, shape (T,), float64, optional
        Time of every frame in seconds from the first, strictly increasing, for sources whose
        frames are unevenly spaced (UTKinect with ``resample_fps: null``).  None means evenly
        spaced at ``fps``; :attr:`frame_times` gives the times in both cases.
    """

    positions: np.ndarray
    fps: float
    skeleton: str
    label: str
    subject: str
    take: str
    path: str
    meta: Dict[str, Any] = field(default_factory=dict)
    times: Optional[np.ndarray] = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float32)
        if pos.ndim != 3 or pos.shape[-1] != 3:
            raise ValueError(f"{self.path}: positions must have shape (T, J, 3), got {pos.shape}")
        self.positions = pos
        if self.times is not None:
            self.times = check_times(self.times, path=self.path, n_frames=pos.shape[0])
        self.subject = str(self.subject)
        self.take = str(self.take)

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.positions.shape[1])

    @property
    def uniform(self) -> bool:
        """Whether frames are evenly spaced at :attr:`fps` (no explicit :attr:`times`)."""
        return self.times is None

    @property
    def frame_times(self) -> np.ndarray:
        """Time of every frame in seconds from the first, shape (T,), float64."""
        if self.times is not None:
            return self.times
        return np.arange(self.n_frames, dtype=np.float64) / float(self.fps)

    def uniform_positions(self) -> np.ndarray:
        """Positions evenly spaced at :attr:`fps`, shape (T', J, 3), float32.

        :attr:`positions` itself when the record is :attr:`uniform`; otherwise the frames are
        linearly interpolated over :attr:`times` onto ``0, 1/fps, 2/fps, ...``.
        """
        if self.times is None:
            return self.positions
        return resample_even(self.times, self.positions, 1.0 / float(self.fps)).astype(np.float32)

    def at_fps(self, fps: Optional[float]) -> "SkeletonRecord":
        """The record at frame rate ``fps`` (Hz): itself when it is at that rate already, evenly
        spaced (or ``fps`` is None), else a copy whose frames are linearly interpolated over
        :attr:`frame_times` onto ``0, 1/fps, 2/fps, ...`` (``meta["resampled_from_fps"]``: the
        rate it had; a record with :attr:`times` at its own rate: :meth:`uniform_positions`).  A
        model labels recordings at the rate it was trained at
        (:attr:`haul.recognition.Recognizer.fps_`)."""
        if fps is None or (self.times is None and abs(float(fps) - float(self.fps)) <= 1e-6 * float(fps)):
            return self
        pos = resample_even(self.frame_times, self.positions, 1.0 / float(fps)).astype(np.float32)
        return replace(self, positions=pos, fps=float(fps), times=None, meta=dict(self.meta, resampled_from_fps=float(self.fps)))

    @property
    def key(self) -> str:
        """A readable unique id: ``label/subject/take``."""
        return f"{self.label}/{self.subject}/{self.take}"

    def with_positions(self, positions: np.ndarray, skeleton: str | None = None) -> "SkeletonRecord":
        """A copy holding other positions (and possibly another skeleton model).

        Explicit :attr:`times` are kept when the frame count is unchanged, dropped otherwise.
        """
        times = self.times if self.times is not None and len(positions) == self.n_frames else None
        return replace(self, positions=positions, skeleton=skeleton or self.skeleton, meta=dict(self.meta), times=times)


def median_fps(records) -> Optional[float]:
    """The median frame rate (Hz) of ``records``, or None for none: the rate a model trained on
    them expects (:attr:`haul.fast.FastRecognizer.fps`)."""
    rates = [float(r.fps) for r in records]
    return float(np.median(rates)) if rates else None
