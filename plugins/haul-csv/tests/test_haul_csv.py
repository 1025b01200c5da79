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


def _rows(pos, frames=None, bodies=None):
    """CSV text of frames ``pos`` (N, J, 3) of the shared skeleton, after the optional columns."""
    head = (["frame"] if frames is not None else []) + (["body"] if bodies is not None else [])
    header = ",".join(head + [f"{j}_{a}" for j in SHARED.joints for a in "xyz"])
    out = []
    for i, p in enumerate(pos):
        lead = ([str(frames[i])] if frames is not None else []) + ([bodies[i]] if bodies is not None else [])
        out.append(",".join(lead + [f"{v:.5f}" for v in p.ravel()]))
    return header + "\n" + "\n".join(out) + "\n"


def _walk(T, x0):
    """A person at ``x0`` whose joints move smoothly, (T, J, 3)."""
    base = np.random.default_rng(int(10 * (x0 + 2))).normal(scale=0.3, size=(SHARED.n_joints, 3)) + [x0, 3.0, 1.0]
    return base[None] + 0.05 * np.sin(np.arange(T)[:, None, None] / 6.0 + np.arange(3))


def test_frame_numbers_put_rows_on_their_frames_and_a_skipped_one_is_missing(tmp_path):
    pos = _walk(30, 0.0)
    keep = [i for i in range(30) if i not in (10, 11, 12)]  # three frames without a row: filled
    (tmp_path / "wave__1__1.csv").write_text(_rows(pos[keep], frames=[100 + i for i in keep]))
    (rec,) = CsvSource(tmp_path, progress=False).load()
    assert rec.n_frames == 30 and rec.meta["filled_frames"] == 3
    np.testing.assert_allclose(rec.positions[keep], pos[keep], atol=1e-5)
    np.testing.assert_allclose(rec.positions[11], (pos[9] + pos[13]) / 2, atol=1e-5)  # linear between 9 and 13
    for frames, words in (([0, 2, 1], "frame 1 after frame 2"), ([0, 0, 1], "frame 0 after frame 0"),
                          ([0, "x", 2], "frame 'x'"), ([0, -1, 2], "frame '-1'"), ([0, "\u00b2", 2], "frame '\u00b2'"),
                          ([0, 1, 10**9], "at most 18000 frames without a row")):
        (tmp_path / "wave__1__1.csv").write_text(_rows(pos[:3], frames=frames))
        with pytest.raises(DataFormatError, match=r"wave__1__1\.csv:[34]: .*" + words):
            CsvSource(tmp_path, progress=False).load()


def test_a_body_column_gives_every_person_and_read_file_the_one_with_most_rows(tmp_path):
    a, b = _walk(40, -1.0), _walk(25, 1.0)
    rows, frames, bodies = [], [], []
    for t in range(50):
        for who, pos, start in (("7", a, 0), ("3", b, 10)):
            if 0 <= t - start < len(pos) and not (who == "3" and 20 <= t < 23):  # body 3: 3 frames unseen
                rows.append(pos[t - start])
                frames.append(t)
                bodies.append(who)
    path = tmp_path / "wave__2__1.csv"
    path.write_text(_rows(np.array(rows), frames=frames, bodies=bodies))
    src = CsvSource(tmp_path, progress=False)
    one, two = src.read_bodies(path)
    assert [(r.meta["body"], r.meta["body_id"], r.meta["first_frame"], r.n_frames) for r in (one, two)] == \
        [("1", "7", 0, 40), ("2", "3", 10, 25)]
    np.testing.assert_allclose(one.positions, a, atol=1e-5)
    np.testing.assert_allclose(two.positions[:10], b[:10], atol=1e-5)
    assert two.meta["filled_frames"] == 3
    (main,) = src.read_file(path)  # training keeps one person: the one with the most rows
    assert main.meta["body_id"] == "7" and main.meta["bodies"] == ["7", "3"] and main.n_frames == 40
    # a file without a body column is one person
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "wave__2__2.csv").write_text(_rows(a))
    (alone,) = src.read_bodies(tmp_path / "x" / "wave__2__2.csv")
    assert alone.meta["body"] == "1" and alone.n_frames == 40
    for text, line, words in (
            (_rows(a[:3], frames=[0, 0, 1], bodies=["1", "1", "2"]), 3, "body '1' twice in frame 0"),
            (_rows(a[:3], frames=[0, 1, 1], bodies=["1", "a b", "2"]), 3, "body 'a b'"),
            (_rows(a[:3], frames=[0, 1, 0], bodies=["1", "1", "2"]), 4, "never decreasing")):
        path.write_text(text)
        with pytest.raises(DataFormatError, match=rf"wave__2__1\.csv:{line}: .*{words}"):
            src.read_bodies(path)
    path.write_text(_rows(a[:3], bodies=["1", "1", "2"]).replace("\n", "\n", 1))
    with pytest.raises(DataFormatError, match=r"wave__2__1\.csv:1: a body column comes second"):
        src.read_file(path)
