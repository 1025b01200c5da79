"""The haul-csv plugin reads CSV files and is found through its entry point."""
from pathlib import Path

import numpy as np
import pytest

from haul.errors import DataFormatError
from haul.skeleton.models import SHARED
from haul_csv.source import CsvSource


def write_csv(path: Path, T: int = 20, bad_row: str = "") -> None:
    header = ",".join(f"{j}_{a}" for j in SHARED.joints for a in "xyz")
    rng = np.random.default_rng(0)
    rows = [",".join(f"{v:.4f}" for v in rng.normal(size=SHARED.n_joints * 3)) for _ in range(T)]
    if bad_row:
        rows.insert(3, bad_row)
    path.write_text(header + "\n" + "\n".join(rows) + "\n")


def test_reads_files(tmp_path):
    write_csv(tmp_path / "wave__1__1.csv")
    write_csv(tmp_path / "wave__2__1.csv", T=30)
    recs = CsvSource(tmp_path, progress=False).load()
    assert [(r.label, r.subject, r.n_frames, r.skeleton) for r in recs] == [
        ("wave", "1", 20, "shared"),
        ("wave", "2", 30, "shared"),
    ]


def test_bad_row_names_file_and_line(tmp_path):
    write_csv(tmp_path / "wave__1__1.csv", bad_row="1,2,3")
    with pytest.raises(DataFormatError, match=r"wave__1__1\.csv:5: 3 columns"):
        CsvSource(tmp_path, progress=False).load()
