"""Acclaim motion files (``.amc``): :class:`AmcMotion` and :func:`parse_amc`."""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Tuple

import numpy as np

from haul.data.formats.acclaim.asf import AsfSkeleton, PathLike, _read_lines, _strip_comment
from haul.data.textio import numeric_rows, quote
from haul.errors import DataFormatError

log = logging.getLogger(__name__)


@dataclass
class AmcMotion:
    """A parsed AMC motion: per-bone values as written in the file.

    Attributes
    ----------
    path : str
    values : dict of str to ndarray, shape (T, n_dof)
        ``"root"`` (columns in ``asf.root.order``) and every animated bone (columns in the
        bone's ``dof`` order), float64, angles in the file's unit.
    degrees : bool
        Angles are in degrees (``:DEGREES``, or the ASF's unit when the file says nothing).
    frames : ndarray of int, shape (T,)
        The frame numbers written in the file.
    fully_specified : bool
        Whether the file said ``:FULLY-SPECIFIED``.
    lines : ndarray of int, shape (T,), optional
        1-based line of every frame number in the file.
    """

    path: str
    values: Dict[str, np.ndarray]
    degrees: bool
    frames: np.ndarray
    fully_specified: bool = True
    lines: Optional[np.ndarray] = None

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    def __getitem__(self, bone: str) -> np.ndarray:
        return self.values[bone]

    def __contains__(self, bone: object) -> bool:
        return bone in self.values

    def __iter__(self) -> Iterator[str]:
        return iter(self.values)

    def keys(self):
        return self.values.keys()

    def subsample(self, step: int) -> "AmcMotion":
        """Every ``step``-th frame, starting with the first."""
        step = int(step)
        if step <= 1:
            return self
        return replace(
            self,
            values={k: v[::step] for k, v in self.values.items()},
            frames=self.frames[::step],
            lines=None if self.lines is None else self.lines[::step],
        )


# ------------------------------------------------------------------------------------------------
# AMC
# ------------------------------------------------------------------------------------------------
#: Largest frame number accepted.
MAX_FRAME_NUMBER = 10**9
_FRAME_NUMBER = re.compile(r"[0-9]+\Z")


def parse_amc(path: PathLike, asf: AsfSkeleton) -> AmcMotion:
    """Read an Acclaim motion file.

    The whole file is read at once; values are converted per bone with one vectorised call.

    Parameters
    ----------
    path : str or Path
    asf : AsfSkeleton
        The skeleton the motion animates: it gives the bones and their number of values.

    Returns
    -------
    AmcMotion
        ``values[bone]`` of shape (T, n_dof) per animated bone and ``values["root"]`` of shape
        (T, len(asf.root.order)).

    Raises
    ------
    DataFormatError
        Non-numeric value, wrong number of values for a bone, unknown bone, a frame with missing
        or repeated bones (e.g. a truncated file), no frames, frame numbers that are not ASCII
        integers 0..10^9 or not strictly increasing; the message names the file and line.
    """
    path = Path(path)
    lines = _read_lines(path)
    degrees, fully, start = _amc_header(path, lines, asf.units.angle == "deg")
    body = lines[start:]
    if any("#" in ln for ln in body):
        body = [_strip_comment(ln) for ln in body]
    parts = [ln.split(None, 1) for ln in body]
    keep = [k for k, p in enumerate(parts) if p]
    if not keep:
        raise DataFormatError(path, max(len(lines), 1), "no frames; expected a frame number line followed by one line per bone")
    linenos = np.asarray(keep, dtype=np.int64) + start + 1
    heads = [parts[k][0] for k in keep]
    rests = [parts[k][1] if len(parts[k]) > 1 else "" for k in keep]
    is_frame = np.fromiter((len(parts[k]) == 1 and bool(_FRAME_NUMBER.match(parts[k][0])) for k in keep), dtype=bool, count=len(keep))
    if not is_frame[0]:
        raise DataFormatError(path, int(linenos[0]), f"bone line {quote(heads[0])} before any frame number; expected a frame number")
    frame_rows = np.flatnonzero(is_frame)
    frames = _frame_numbers(path, [heads[r] for r in frame_rows], linenos[frame_rows])
    expected = ["root"] + asf.animated_bones()
    bone_rows, bone_idx = _bone_indices(path, asf, expected, np.flatnonzero(~is_frame), heads, rests, linenos)
    frame_of = np.cumsum(is_frame) - 1  # frame index of every kept line
    _check_frames(path, expected, frames, frame_of[bone_rows], bone_idx, linenos[frame_rows])
    values: Dict[str, np.ndarray] = {}
    for k, name in enumerate(expected):
        rows = bone_rows[bone_idx == k]  # in file order = frame order (checked above)
        nd = len(asf.root.order) if name == "root" else len(asf.bones[name].dof)
        values[name] = _bone_values(path, name, nd, [rests[r] for r in rows], linenos[rows])
    return AmcMotion(
        path=str(path), values=values, degrees=degrees, frames=frames, fully_specified=fully,
        lines=linenos[frame_rows],
    )


def _amc_header(path: Path, lines: List[str], degrees: bool) -> Tuple[bool, bool, int]:
    """``(degrees, fully_specified, index of the first data line)`` from the ``:KEYWORD`` lines."""
    fully = False
    for i, raw in enumerate(lines):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        if not s.startswith(":"):
            return degrees, fully, i
        key = s.split()[0].upper()
        if key == ":DEGREES":
            degrees = True
        elif key == ":RADIANS":
            degrees = False
        elif key == ":FULLY-SPECIFIED":
            fully = True
        else:
            log.debug("%s:%d: ignoring AMC keyword %s", path, i + 1, key[:40])
    return degrees, fully, len(lines)


def _frame_numbers(path: Path, heads: List[str], linenos: np.ndarray) -> np.ndarray:
    """Frame numbers, checked in 0..MAX_FRAME_NUMBER and strictly increasing."""
    big = [k for k, h in enumerate(heads) if len(h) > 10]
    if big:
        raise DataFormatError(
            path, int(linenos[big[0]]), f"frame number {quote(heads[big[0]])}; expected an integer 0..{MAX_FRAME_NUMBER}"
        )
    frames = np.array([int(h) for h in heads], dtype=np.int64)
    big = np.flatnonzero(frames > MAX_FRAME_NUMBER)
    if len(big):
        raise DataFormatError(
            path, int(linenos[big[0]]), f"frame number {heads[big[0]]}; expected an integer 0..{MAX_FRAME_NUMBER}"
        )
    back = np.flatnonzero(np.diff(frames) <= 0)
    if len(back):
        k = int(back[0]) + 1
        what = "repeats" if frames[k] == frames[k - 1] else "goes back from"
        raise DataFormatError(
            path, int(linenos[k]), f"frame number {frames[k]} {what} frame {frames[k - 1]} (line {linenos[k - 1]}); "
            "expected increasing frame numbers"
        )
    return frames


def _bone_indices(path, asf, expected, bone_rows, heads, rests, linenos):
    """``(rows, index into expected)`` of the bone lines; empty lines of static bones dropped."""
    index = {n: k for k, n in enumerate(expected)}
    static = {n for n, b in asf.bones.items() if not b.dof}
    bone_idx = np.empty(len(bone_rows), dtype=np.int64)
    for m, r in enumerate(bone_rows):
        k = index.get(heads[r], -1)
        if k < 0:
            name = heads[r]
            if not rests[r].strip() and (name[0] in "+-." or name[0].isdigit() or name[0].isnumeric()):
                raise DataFormatError(
                    path, int(linenos[r]), f"frame number {quote(name)}; expected an ASCII integer 0..{MAX_FRAME_NUMBER}"
                )
            if name not in static:
                raise DataFormatError(
                    path, int(linenos[r]), f"unknown bone {quote(name)}; expected a frame number or a bone of the ASF "
                    f"({' '.join(expected[:6])} ...)",
                )
            if rests[r].strip():
                raise DataFormatError(
                    path, int(linenos[r]), f"values for bone {quote(name)}, which has no dof in the ASF; expected no values"
                )
            k = -2  # an empty line for a static bone: ignored
        bone_idx[m] = k
    sel = bone_idx >= 0
    return bone_rows[sel], bone_idx[sel]


def _check_frames(path, expected, frames, frame_of, bone_idx, frame_lines) -> None:
    """Every frame has every expected bone exactly once, or an error at the first frame that does not."""
    T, nb = len(frames), len(expected)
    counts = np.bincount(frame_of, minlength=T)
    grid = np.zeros((T, nb), dtype=np.int64)
    np.add.at(grid, (frame_of, bone_idx), 1)
    bad_frames = np.flatnonzero((grid != 1).any(axis=1))
    if not len(bad_frames):
        return
    f = int(bad_frames[0])
    missing = [expected[k] for k in np.flatnonzero(grid[f] == 0)]
    repeated = [expected[k] for k in np.flatnonzero(grid[f] > 1)]
    what = []
    if missing:
        what.append(f"no line for bone(s) {' '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")
    if repeated:
        what.append(f"bone(s) {' '.join(repeated[:5])} given twice")
    tail = " (the file ends there: truncated?)" if f == T - 1 and missing and not repeated else ""
    raise DataFormatError(
        path, int(frame_lines[f]),
        f"frame {frames[f]} has {counts[f]} bone lines, {'; '.join(what)}{tail}; expected one line for each of the {nb} bones",
    )


def _bone_values(path: Path, name: str, nd: int, texts: List[str], linenos: np.ndarray) -> np.ndarray:
    """Parse one bone's value lines into shape (T, nd); errors name the line."""
    return numeric_rows(texts, [int(n) for n in linenos], nd, path, f"bone {name}: one value per dof")
