"""CSV skeleton files: header of ``<joint>_x,<joint>_y,<joint>_z`` columns, one row per frame
(optionally after a ``frame`` column, and a ``body`` column for files of several people)."""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

from haul.data.record import SkeletonRecord
from haul.data.sources.base import SkeletonSource, sorted_glob
from haul.data.textio import is_number, quote, read_lines, utf16_kind
from haul.errors import ConfigError, DataFormatError
from haul.skeleton.models import MODELS


#: Frames without a row a file may have in all between its ``frame`` numbers (10 minutes at 30
#: fps): a corrupted frame number is an error, not gigabytes of missing frames.
MAX_MISSING_FRAMES = 18_000


class CsvSource(SkeletonSource):
    """Plain CSV skeleton sequences named ``<label>__<subject>__<take>.csv``.

    The header holds ``<joint>_x,<joint>_y,<joint>_z`` for every joint of a skeleton model, in
    its order, and each row a frame; it may start with two more columns:

    * ``frame``: the frame's number (an integer, increasing): a number skipped is a frame
      missing (interpolated over ``dataset.max_gap`` frames at most, as an empty row);
    * ``frame,body``: the rows of several people, ``body`` an id (letters, digits, ``-``, ``_``)
      and ``frame`` the sensor frame, never decreasing, each body at most once a frame.
      :meth:`read_file` keeps the body with the most rows (the first seen on a tie);
      :meth:`read_bodies` gives every one of them (``task=stream stream.bodies=true``).

    Parameters
    ----------
    fps : float
        Frame rate of every file.
    """

    name = "csv"
    description = (
        "CSV files <label>__<subject>__<take>.csv with a header of <joint>_x,<joint>_y,<joint>_z "
        "columns for the joints of a haul skeleton model (e.g. shared, kinect20)"
    )
    multi_body = True  # with a body column

    def __init__(self, root=None, *, fps: float = 30.0, **kw) -> None:
        super().__init__(root, **kw)
        try:
            self.fps = float(fps)
        except (TypeError, ValueError):
            self.fps = float("nan")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ConfigError("dataset.options.fps", f"{fps!r}; expected a positive frame rate in Hz")

    def list_files(self) -> List[Path]:
        return sorted_glob(self.check_root(), ["*.csv"])

    @staticmethod
    def _model_for(header: List[str], path: Path):
        joints = []
        for i in range(0, len(header), 3):
            cols = header[i : i + 3]
            names = {c.rsplit("_", 1)[0] for c in cols}
            axes = [c.rsplit("_", 1)[-1] for c in cols]
            if len(cols) != 3 or len(names) != 1 or axes != ["x", "y", "z"]:
                raise DataFormatError(path, 1, f"columns {quote(','.join(cols))} are not <joint>_x,<joint>_y,<joint>_z")
            joints.append(names.pop())
        for model in MODELS.values():
            if tuple(joints) == model.joints:
                return model
        raise DataFormatError(
            path, 1, f"joints {quote(' '.join(joints))} match no skeleton model; expected the joints of one of {', '.join(MODELS)} in order"
        )

    def read_file(self, path: Path) -> List[SkeletonRecord]:
        """One record per file (none, with a warning, if too short after gap filling); of a file
        with a ``body`` column, the body with the most rows.

        Raises
        ------
        DataFormatError
            A file that is not UTF-8 text, an empty file, a header without data rows, a row with
            the wrong number of cells, a non-numeric cell, an implausible coordinate, or a bad
            ``frame`` or ``body`` cell; the message names the file and line.
        """
        path = Path(path)
        label, subject, take = self._name(path)
        model, rows, lines, frames, bodies = self._parse(path)
        info: Dict = {}
        if bodies is not None:
            counts = {b: 0 for b in dict.fromkeys(bodies)}  # in the order first seen
            for b in bodies:
                counts[b] += 1
            main = max(counts, key=counts.get)
            keep = np.array([b == main for b in bodies])
            rows, lines, frames = rows[keep], [n for n, k in zip(lines, keep) if k], frames[keep]
            info.update(body_id=main, bodies=list(counts))
        pos, at = self._on_frames(rows, lines, frames, model)
        pos, clean = self.clean(pos, path=path, line_of=lambda t, j: at[t])
        if pos is None:
            return []
        return [SkeletonRecord(pos, self.fps, model.name, label, subject, take, str(path), meta={**clean, **info})]

    def read_bodies(self, path: Path) -> List[SkeletonRecord]:
        """Every body of a file with a ``body`` column, a record each, numbered in the order
        first seen (``meta``: that of :meth:`~haul.data.sources.base.SkeletonSource.clean_span`,
        ``body``, ``body_id`` the file's id); a file without one is one body."""
        path = Path(path)
        label, subject, take = self._name(path)
        model, rows, lines, frames, bodies = self._parse(path)
        ids = ["1"] * len(rows) if bodies is None else bodies
        out: List[SkeletonRecord] = []
        for k, b in enumerate(dict.fromkeys(ids)):
            keep = np.array([i == b for i in ids])
            pos, at = self._on_frames(rows[keep], [n for n, x in zip(lines, keep) if x],
                                      None if frames is None else frames[keep], model)
            first = int(frames[keep][0] - frames[0]) if frames is not None else 0  # from the file's first frame
            seg, info = self.clean_span(pos, path=f"{path} (body {k + 1})", file=path,
                                        valid=np.isfinite(pos).all(axis=(1, 2)), line_of=lambda t, j: at[t])
            if seg is None:
                continue
            info.update(body=str(k + 1), body_id=b, first_frame=first + info["first_frame"])
            out.append(SkeletonRecord(seg, self.fps, model.name, label, subject, take, str(path), meta=info))
        return out

    @staticmethod
    def _name(path: Path) -> Tuple[str, str, str]:
        parts = path.stem.split("__")
        if len(parts) != 3:
            raise DataFormatError(path, None, "file name must be <label>__<subject>__<take>.csv")
        return parts[0], parts[1], parts[2]

    def _parse(self, path: Path):
        """``(model, rows (N, J, 3), line of each row, frame numbers (N,) or None, body ids or None)``."""
        lines = self._lines(path)
        if not lines or not lines[0].strip():
            raise DataFormatError(path, 1, "empty file; expected a header row")
        header = [h.strip() for h in lines[0].split(",")]
        lead = [h.lower() for h in header[:2]]
        n_lead = 2 if lead == ["frame", "body"] else 1 if lead[:1] == ["frame"] else 0
        if "body" in lead and n_lead != 2:
            raise DataFormatError(path, 1, "a body column comes second, after a frame column (frame,body,<joint>_x,...)")
        model = self._model_for(header[n_lead:], path)
        nums = [n for n, line in enumerate(lines[1:], start=2) if line.strip()]
        if not nums:
            raise DataFormatError(path, 2, "header only, no data rows; expected one row of numbers per frame")
        rows = np.empty((len(nums), len(header) - n_lead))
        frames = np.empty(len(nums), dtype=np.int64) if n_lead else None
        bodies: Optional[List[str]] = [] if n_lead == 2 else None
        seen: set = set()
        for r, n in enumerate(nums):
            cells = lines[n - 1].split(",")
            if len(cells) != len(header):
                raise DataFormatError(path, n, f"{len(cells)} columns, expected {len(header)}")
            if n_lead:
                frames[r] = self._frame(cells[0], path, n, None if r == 0 else int(frames[r - 1]), n_lead == 2)
                span = int(frames[r] - frames[0]) + 1  # frames so far, each a row of every body or missing
                if span > r + 1 + MAX_MISSING_FRAMES:
                    raise DataFormatError(path, n, f"frame {frames[r]}: {span} frames from the first, for {r + 1} rows; "
                                                   f"at most {MAX_MISSING_FRAMES} frames without a row in a file")
            if bodies is not None:
                body = cells[1].strip()
                if not body or not all(c.isalnum() or c in "-_" for c in body):
                    raise DataFormatError(path, n, f"body {quote(body)}; expected an id of letters, digits, - or _")
                if (int(frames[r]), body) in seen:
                    raise DataFormatError(path, n, f"body {quote(body)} twice in frame {frames[r]}")
                seen.add((int(frames[r]), body))
                bodies.append(body)
            rows[r] = [self._cell(c, path, n) for c in cells[n_lead:]]
        return model, rows.reshape(len(rows), model.n_joints, 3), nums, frames, bodies

    @staticmethod
    def _frame(cell: str, path: Path, line: int, before: Optional[int], shared: bool) -> int:
        """The ``frame`` cell: an integer >= 0 after ``before`` (or equal to it, for the bodies of
        one frame when ``shared``)."""
        cell = cell.strip()
        if not (cell.isascii() and cell.isdigit()) or len(cell) > 12:  # "²" is a digit to str.isdigit
            raise DataFormatError(path, line, f"frame {quote(cell)}; expected a frame number (an integer >= 0)")
        f = int(cell)
        if before is not None and (f < before or (f == before and not shared)):
            raise DataFormatError(path, line, f"frame {f} after frame {before}; expected increasing frame numbers"
                                  + (" (never decreasing with a body column)" if shared else ""))
        return f

    @staticmethod
    def _on_frames(rows: np.ndarray, lines: List[int], frames: Optional[np.ndarray], model):
        """The rows on their frames' places, a frame without a row ``nan`` (missing):
        ``(positions (T, J, 3), line of each frame: its row's, or the next row's)``."""
        if frames is None:
            return rows, list(lines)
        span = int(frames[-1] - frames[0]) + 1
        pos = np.full((span, model.n_joints, 3), np.nan)
        k = frames - frames[0]
        pos[k] = rows
        at = np.asarray(lines)[np.searchsorted(k, np.arange(span))]
        return pos, [int(a) for a in at]

    @staticmethod
    def _lines(path: Path) -> List[str]:
        """UTF-8 lines for any line ending; a non-UTF-8 byte is an error naming its line."""
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise DataFormatError(path, None, f"cannot be read ({exc.strerror or exc}); expected a CSV file") from None
        try:
            if utf16_kind(data) is None:
                data.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = data.count(b"\n", 0, exc.start) + 1 if b"\n" in data else data.count(b"\r", 0, exc.start) + 1
            raise DataFormatError(
                path, line, f"byte 0x{data[exc.start]:02x} is not UTF-8 text; expected a UTF-8 (or ASCII) CSV file"
            ) from None
        return read_lines(path, what="a CSV file")

    @staticmethod
    def _cell(cell: str, path: Path, line: int) -> float:
        cell = cell.strip()
        if not cell:
            return np.nan
        if not is_number(cell):
            raise DataFormatError(path, line, f"non-numeric value {quote(cell)}; expected numbers or empty cells")
        return float(cell)
