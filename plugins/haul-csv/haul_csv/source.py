"""CSV skeleton files: header of ``<joint>_x,<joint>_y,<joint>_z`` columns, one row per frame."""
from __future__ import annotations

from pathlib import Path
from typing import List

import numpy as np

from haul.data.record import SkeletonRecord
from haul.data.sources.base import SkeletonSource, sorted_glob
from haul.errors import DataFormatError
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
        self.fps = float(fps)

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
                raise DataFormatError(path, 1, f"columns {cols} are not <joint>_x,<joint>_y,<joint>_z")
            joints.append(names.pop())
        for model in MODELS.values():
            if tuple(joints) == model.joints:
                return model
        raise DataFormatError(
            path, 1, f"joints {joints} match no skeleton model; expected the joints of one of {', '.join(MODELS)} in order"
        )

    def read_file(self, path: Path) -> List[SkeletonRecord]:
        parts = path.stem.split("__")
        if len(parts) != 3:
            raise DataFormatError(path, None, "file name must be <label>__<subject>__<take>.csv")
        label, subject, take = parts
        lines = path.read_text().splitlines()
        if not lines:
            raise DataFormatError(path, 1, "empty file; expected a header row")
        header = [h.strip() for h in lines[0].split(",")]
        model = self._model_for(header, path)
        rows = []
        for n, line in enumerate(lines[1:], start=2):
            if not line.strip():
                continue
            cells = line.split(",")
            if len(cells) != len(header):
                raise DataFormatError(path, n, f"{len(cells)} columns, expected {len(header)}")
            try:
                rows.append([float(c) if c.strip() else np.nan for c in cells])
            except ValueError:
                raise DataFormatError(path, n, "non-numeric value; expected numbers or empty cells") from None
        pos = np.asarray(rows, dtype=np.float32).reshape(len(rows), model.n_joints, 3)
        pos, info = self.clean(pos, path=path)
        if pos is None:
            return []
        return [SkeletonRecord(pos, self.fps, model.name, label, subject, take, str(path), meta=info)]
