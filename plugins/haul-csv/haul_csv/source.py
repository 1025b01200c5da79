"""CSV skeleton files: header of ``<joint>_x,<joint>_y,<joint>_z`` columns, one row per frame."""
from __future__ import annotations

from pathlib import Path
from typing import List

import numpy as np

from haul.data.record import SkeletonRecord
from haul.data.sources.base import SkeletonSource, sorted_glob
from haul.data.textio import is_number, quote, read_lines, utf16_kind
from haul.errors import ConfigError, DataFormatError
from haul.skeleton.models import MODELS


class CsvSource(SkeletonSource):
    """Plain CSV skeleton sequences named ``<label>__<subject>__<take>.csv``.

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
        """One record per file (none, with a warning, if too short after gap filling).

        Raises
        ------
        DataFormatError
            A file that is not UTF-8 text, an empty file, a header without data rows, a row with
            the wrong number of cells, a non-numeric cell, or an implausible coordinate; the
            message names the file and line.
        """
        path = Path(path)
        parts = path.stem.split("__")
        if len(parts) != 3:
            raise DataFormatError(path, None, "file name must be <label>__<subject>__<take>.csv")
        label, subject, take = parts
        lines = self._lines(path)
        if not lines or not lines[0].strip():
            raise DataFormatError(path, 1, "empty file; expected a header row")
        header = [h.strip() for h in lines[0].split(",")]
        model = self._model_for(header, path)
        nums = [n for n, line in enumerate(lines[1:], start=2) if line.strip()]
        if not nums:
            raise DataFormatError(path, 2, "header only, no data rows; expected one row of numbers per frame")
        rows = np.empty((len(nums), len(header)))
        for r, n in enumerate(nums):
            cells = lines[n - 1].split(",")
            if len(cells) != len(header):
                raise DataFormatError(path, n, f"{len(cells)} columns, expected {len(header)}")
            rows[r] = [self._cell(c, path, n) for c in cells]
        pos = rows.reshape(len(rows), model.n_joints, 3)
        pos, info = self.clean(pos, path=path, line_of=lambda t, j: nums[t])
        if pos is None:
            return []
        return [SkeletonRecord(pos, self.fps, model.name, label, subject, take, str(path), meta=info)]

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
