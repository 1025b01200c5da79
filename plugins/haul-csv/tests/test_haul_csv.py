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


def test_foreign_bytes_and_encodings(tmp_path):
    f = tmp_path / "wave__1__1.csv"
    write_csv(f)
    text = f.read_text()
    want = CsvSource(tmp_path, progress=False).load()[0].positions
    f.write_bytes(text.encode("utf-16"))  # UTF-16 (with a byte order mark) is read as text
    assert np.array_equal(CsvSource(tmp_path, progress=False).load()[0].positions, want)
    f.write_bytes(text.replace("\n", "\r").encode())  # old-Mac line endings
    assert np.array_equal(CsvSource(tmp_path, progress=False).load()[0].positions, want)
    lines = text.splitlines()
    lines[6] = lines[6] + "\xb2"
    f.write_bytes("\n".join(lines).encode("latin-1"))
    with pytest.raises(DataFormatError, match=r"wave__1__1\.csv:7: byte 0xb2 is not UTF-8"):
        CsvSource(tmp_path, progress=False).load()
    lines = text.splitlines()
    lines[2] = lines[2].replace("0", "\u0660", 1)  # an Arabic-Indic digit
    f.write_text("\n".join(lines))
    with pytest.raises(DataFormatError, match=r"wave__1__1\.csv:3: non-numeric"):
        CsvSource(tmp_path, progress=False).load()


def test_empty_header_only_and_implausible(tmp_path):
    f = tmp_path / "wave__1__1.csv"
    f.write_text("")
    with pytest.raises(DataFormatError, match=r"wave__1__1\.csv:1: empty file"):
        CsvSource(tmp_path, progress=False).load()
    write_csv(f)
    f.write_text(f.read_text().splitlines()[0] + "\n")
    with pytest.raises(DataFormatError, match=r"wave__1__1\.csv:2: header only"):
        CsvSource(tmp_path, progress=False).load()
    write_csv(f, bad_row=",".join(["1e30"] * SHARED.n_joints * 3))
    with pytest.raises(DataFormatError, match=r"wave__1__1\.csv:5: coordinate .* implausible"):
        CsvSource(tmp_path, progress=False).load()
