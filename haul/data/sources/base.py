"""The interface every skeleton source implements, and the shared file-walking logic."""
from __future__ import annotations

import abc
import logging
from pathlib import Path
from typing import Iterable, List, Optional, Sequence

import numpy as np
from tqdm.auto import tqdm

from haul.data.gaps import clean_sequence, frame_validity, span_sequence
from haul.data.record import SkeletonRecord
from haul.data.sanity import MAX_COORD, check_bound
from haul.errors import ConfigError, DataFormatError, DatasetRootError

log = logging.getLogger(__name__)


class SkeletonSource(abc.ABC):
    """Reads one dataset format from a root folder into :class:`SkeletonRecord` s.

    Subclasses set :attr:`description` and implement :meth:`list_files` and :meth:`read_file`.

    Parameters
    ----------
    root : str or Path, optional
        Dataset folder (``dataset.root``).  Sources that generate data ignore it.
    min_frames : int
        A sequence with fewer usable frames after gap filling is dropped with a warning.
    max_gap : int
        Longest run of missing frames that is interpolated.
    progress : bool
        Show a tqdm bar while reading files.
    max_coord : float
        Largest plausible absolute coordinate in metres (after unit conversion); a file with a
        larger finite value is a :class:`~haul.errors.DataFormatError` (``dataset.max_coord``).
    **options
        Source-specific settings (``dataset.options``).
    """

    #: Registry name, set by subclasses.
    name: str = ""
    #: What the dataset is, shown when the root is missing.
    description: str = ""
    #: Whether the source needs ``dataset.root``.
    needs_root: bool = True
    #: Whether a file may hold several people, each a record of :meth:`read_bodies`.
    multi_body: bool = False

    def __init__(
        self,
        root: Optional[str | Path] = None,
        *,
        min_frames: int = 15,
        max_gap: int = 10,
        progress: bool = True,
        max_coord: float = MAX_COORD,
        **options,
    ) -> None:
        self.root = Path(root).expanduser() if root is not None else None
        self.min_frames = int(min_frames)
        self.max_gap = int(max_gap)
        self.progress = progress
        self.max_coord = float(max_coord)
        if not (np.isfinite(self.max_coord) and self.max_coord > 0):
            raise ConfigError("dataset.max_coord", f"{max_coord!r}; expected a positive number of metres")
        self.options = options
        #: Paths (or ids) of sequences dropped as too short, filled by :meth:`clean`.
        self.dropped: List[str] = []

    # -- to implement ----------------------------------------------------------------------
    @abc.abstractmethod
    def list_files(self) -> List[Path]:
        """The data files under :attr:`root`, sorted."""

    @abc.abstractmethod
    def read_file(self, path: Path) -> List[SkeletonRecord]:
        """All instances in one file (gaps filled; too-short ones dropped).

        Raises :class:`haul.errors.DataFormatError` naming file and line for malformed input.
        """

    def read_bodies(self, path: Path) -> List[SkeletonRecord]:
        """Every person of one file, a record each (``task=stream stream.bodies=true`` for a file).

        Only for a source with :attr:`multi_body`.  Each record is one person's whole part of the
        file, from the first frame it is seen in to its last (:meth:`clean_span`: short gaps
        filled, long ones frames without a skeleton; too short ones dropped), its ``meta`` with
        ``body`` (``"1"``, ``"2"``, ... in the order the people are first seen; a person dropped
        keeps its number from the others) and ``first_frame`` (the file's frame its frame 0 is).
        """
        raise NotImplementedError(f"the '{self.name}' source holds one person per file")

    # -- shared ----------------------------------------------------------------------------
    def check_root(self) -> Path:
        """The root folder, or a clear :class:`DatasetRootError` saying what belongs there."""
        if self.root is None or not self.root.is_dir():
            where = "not set" if self.root is None else f"'{self.root}' does not exist or is not a folder"
            raise DatasetRootError(
                f"dataset '{self.name}': dataset.root is {where}; expected {self.description}; "
                f"set it with dataset.root=PATH"
            )
        return self.root

    def clean(self, positions, *, path: Path, valid=None, line_of=None, file=None):
        """Bound check, then :func:`haul.data.gaps.clean_sequence` with this source's settings.

        Parameters
        ----------
        positions : ndarray, shape (T, J, 3)
            Metres, canonical frame, before any float32 cast.
        path : str or Path
            Name of the sequence in warnings (may carry a segment suffix).
        valid : ndarray of bool, shape (T,), optional
        line_of : callable, optional
            ``line_of(frame, joint)`` -> line of that value, for the bound error.
        file : str or Path, optional
            The file named in the bound error (default ``path``).

        Returns
        -------
        positions : ndarray, shape (T', J, 3), float32, or None when dropped (recorded in
            :attr:`dropped`)
        info : dict
        """
        check_bound(positions, path=file if file is not None else path, max_coord=self.max_coord, line_of=line_of)
        seg, info = clean_sequence(positions, path=str(path), max_gap=self.max_gap, min_frames=self.min_frames, valid=valid)
        if seg is None:
            self.dropped.append(str(path))
        return seg, info

    def clean_span(self, positions, *, path: Path, valid, line_of=None, file=None):
        """:meth:`clean` for one person of a stream (:meth:`read_bodies`): the frames from its
        first usable one to its last (:func:`haul.data.gaps.span_sequence`: gaps longer than
        ``max_gap`` stay frames without a skeleton, labelled ``untracked``), dropped with a warning
        below ``min_frames`` usable frames.

        Returns
        -------
        positions : ndarray, shape (T', J, 3), float32, or None when dropped
        info : dict
            ``frames_raw``, ``missing_frames`` (within the span), ``filled_frames``,
            ``untracked_frames`` (left without a skeleton) and ``first_frame``.
        """
        check_bound(positions, path=file if file is not None else path, max_coord=self.max_coord, line_of=line_of)
        seg, first, n_filled = span_sequence(positions, valid, self.max_gap)
        usable = int((np.asarray(valid, dtype=bool) & frame_validity(positions)).sum())
        info = {"frames_raw": int(len(positions)), "missing_frames": int(len(seg) - usable), "filled_frames": n_filled,
                "untracked_frames": int(len(seg) - usable - n_filled), "first_frame": first}
        if usable < self.min_frames:
            log.warning("%s: dropped, %d usable frames of %d; at least %d needed", path, usable, len(positions),
                        self.min_frames)
            self.dropped.append(str(path))
            return None, info
        return seg, info

    def load(self, files: Optional[Sequence[Path]] = None) -> List[SkeletonRecord]:
        """Read every file (or the given ones) and return the records in file order."""
        if files is None:
            if self.needs_root:
                self.check_root()
            files = self.list_files()
            if self.needs_root and not files:
                raise DatasetRootError(
                    f"dataset '{self.name}': no data files found under '{self.root}'; expected {self.description}"
                )
        records: List[SkeletonRecord] = []
        empty: List[str] = []
        for path in tqdm(files, desc=f"reading {self.name}", unit="file", disable=not self.progress, leave=False):
            recs = self.read_file(Path(path))
            if not recs:
                empty.append(str(path))
            records.extend(recs)
        if files and not records:
            raise DataFormatError(
                empty[0], None, f"no usable sequence in this file nor in the other {len(files) - 1} file(s) of "
                f"dataset '{self.name}' (too short, all frames missing, or unlabelled; see the warnings)"
            )
        if empty:
            log.warning(
                "dataset '%s': %d of %d file(s) gave no usable sequence (first: %s)", self.name, len(empty), len(files), empty[0]
            )
        return records


def sorted_glob(root: Path, patterns: Iterable[str]) -> List[Path]:
    """Files under ``root`` matching any of the glob ``patterns`` (recursive), sorted, unique."""
    out = set()
    for pat in patterns:
        out.update(p for p in root.rglob(pat) if p.is_file())
    return sorted(out)
