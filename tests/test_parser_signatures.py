"""Every parser failure listed in issue 9, and UTKinect's frame-id time axis (issue 12), as tests.

Real files come from ``../shared/data`` (copied into a temporary folder and corrupted); UTKinect
and CSV inputs are written from real MSR Action3D frames in those formats.
"""
from __future__ import annotations

import logging
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from haul.data.gaps import clean_sequence
from haul.data.sources.kinect import MsrAction3DSource, MsrDailySource, UTKinectSource
from haul.data.sources.mocap import CmuSource, Hdm05Source
from haul.errors import DataFormatError, HaulError
from tests.fuzzing import write_csv, write_utkinect

CsvSource = pytest.importorskip("haul_csv.source", reason="the haul-csv plugin is not installed").CsvSource

REPO = Path(__file__).resolve().parents[1]
AMC = "HDM_bk_hopBothLegs1hops_020_120.amc"


def fails_at(fn, name: str, line, *words: str) -> DataFormatError:
    """``fn()`` raises a DataFormatError naming ``name`` (and ``line``), short, with ``words``."""
    with pytest.raises(DataFormatError) as ei:
        fn()
    msg = str(ei.value)
    where = f"{name}:{line}:" if line is not None else f"{name}:"
    assert where in msg, msg
    assert "\n" not in msg and len(msg) <= 300, msg
    for w in words:
        assert re.search(w, msg), msg
    return ei.value


@pytest.fixture
def hdm(shared_data, tmp_path):
    for n in (AMC, "HDM_bk.asf"):
        shutil.copy(shared_data / "hdm05" / n, tmp_path / n)
    return tmp_path


def _edit_amc(root: Path, fn) -> Path:
    p = root / AMC
    lines = p.read_bytes().split(b"\n")
    fn(lines)
    p.write_bytes(b"\n".join(lines))
    return p


def _frame_lines(lines):
    return [i for i, ln in enumerate(lines) if ln.strip().isdigit()]


def _load(cls, root, **kw):
    return cls(root, progress=False, **kw).load()


# ------------------------------------------------------------------------------------------------
# AMC / ASF
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("token", ["1\xb2".encode("latin-1"), b"9223372036854775808", "\u0661\u0662".encode()])
def test_amc_frame_number_not_an_ascii_integer(hdm, token):
    def put(lines):
        lines[_frame_lines(lines)[3]] = token
    _edit_amc(hdm, put)
    line = _frame_lines((hdm / AMC).read_bytes().split(b"\n"))[2] + 1 + 30  # the 4th frame number line
    fails_at(lambda: _load(Hdm05Source, hdm), AMC, line, "frame number", "expected")


@pytest.mark.parametrize("how, word", [("repeat", "repeats frame"), ("back", "goes back")])
def test_amc_duplicate_or_out_of_order_frames(hdm, how, word):
    def put(lines):
        f = _frame_lines(lines)
        lines[f[5]] = lines[f[4]] if how == "repeat" else b"2"
    _edit_amc(hdm, put)
    line = _frame_lines((hdm / AMC).read_bytes().split(b"\n"))[5] + 1 if how == "back" else None
    err = fails_at(lambda: _load(Hdm05Source, hdm), AMC, line, word, "expected increasing")
    assert err.line is not None


def test_amc_root_value_1e55_is_a_bound_error_not_inf(hdm):
    def put(lines):
        i = next(i for i, ln in enumerate(lines) if ln.startswith(b"root"))
        lines[i] = b"root 1e55 17.1 2.1 168.3 -0.5 -174.4"
    _edit_amc(hdm, put)
    err = fails_at(lambda: _load(Hdm05Source, hdm), AMC, None, "implausible", r"<= 10 m")
    assert err.line is not None  # the frame's line


@pytest.mark.parametrize("units, word", [(b"length 1e-300", "positive factor"), (b"length 0", "positive factor")])
def test_asf_extreme_units(hdm, units, word):
    p = hdm / "HDM_bk.asf"
    p.write_bytes(re.sub(rb"length 0\.45", units, p.read_bytes(), count=1))
    fails_at(lambda: _load(Hdm05Source, hdm), "HDM_bk.asf", None, word)


def test_asf_negative_bone_length(hdm):
    p = hdm / "HDM_bk.asf"
    text = p.read_bytes()
    m = re.search(rb"\n(\s*length )([0-9.]+)", text[text.index(b":bonedata"):])
    start = text.index(b":bonedata") + m.start(2)
    p.write_bytes(text[:start] + b"-" + text[start:])
    line = text[:start].count(b"\n") + 1
    fails_at(lambda: _load(Hdm05Source, hdm), "HDM_bk.asf", line, "length", "expected 0..3 m")


def test_cmu_real_file_with_crlf_loads(shared_data, tmp_path):
    for n in ("backflip.amc", "backflip.asf"):
        (tmp_path / n).write_bytes((shared_data / "cmu-mocap" / n).read_bytes().replace(b"\n", b"\r\r\n"))
    (rec,) = _load(CmuSource, tmp_path, downsample=4)
    assert np.isfinite(rec.positions).all() and np.abs(rec.positions).max() < 10


def test_gaps_never_cast_to_inf():
    pos = np.ones((20, 3, 3))
    pos[4] = 1e39  # beyond float32
    seg, info = clean_sequence(pos, path="x", max_gap=5, min_frames=1)
    assert seg.dtype == np.float32 and np.isfinite(seg).all() and info["filled_frames"] == 1


# ------------------------------------------------------------------------------------------------
# Kinect family
# ------------------------------------------------------------------------------------------------
def _action3d(shared_data, root, name="a01_s01_e01_skeleton3D.txt") -> Path:
    shutil.copy(shared_data / "msr-action3d" / name, root / name)
    return root / name


def test_coordinate_1e30_rejected_in_every_source(shared_data, tmp_path):
    cases = []
    (tmp_path / "a").mkdir()
    p = _action3d(shared_data, tmp_path / "a")
    cases.append((MsrAction3DSource, p.parent, p, {}))
    d = tmp_path / "d"; d.mkdir()
    shutil.copy(shared_data / "msr-daily" / "a01_s01_e01_skeleton.txt", d)
    cases.append((MsrDailySource, d, d / "a01_s01_e01_skeleton.txt", {}))
    u = tmp_path / "u"; u.mkdir()
    write_utkinect(shared_data, u)
    cases.append((UTKinectSource, u, u / "joints_s01_e01.txt", {}))
    c = tmp_path / "c"; c.mkdir()
    write_csv(shared_data, c)
    cases.append((CsvSource, c, c / "wave__3__1.csv", {}))
    for cls, root, f, kw in cases:
        text = f.read_text()
        num = re.search(r"(?<=[ ,])-?\d+\.\d+", text[text.index("\n", 60):]).start() + text.index("\n", 60)
        end = re.match(r"-?\d+\.\d+", text[num:]).end()
        f.write_text(text[:num] + "1e30" + text[num + end:])
        err = fails_at(lambda: _load(cls, root, **kw), f.name, None, "implausible", "dataset.max_coord")
        assert err.line == text[:num].count("\n") + 1, (cls.name, str(err))


def test_action3d_moved_to_cr_only_endings_loads(shared_data, tmp_path):
    p = _action3d(shared_data, tmp_path)
    want = _load(MsrAction3DSource, tmp_path)[0].positions
    p.write_bytes(p.read_bytes().replace(b"\r\n", b"\n").replace(b"\n", b"\r"))
    assert np.array_equal(_load(MsrAction3DSource, tmp_path)[0].positions, want)


def test_long_line_gives_a_short_message(shared_data, tmp_path):
    p = _action3d(shared_data, tmp_path)
    lines = p.read_text().splitlines()
    lines[3] = " ".join(["0.1"] * 50000)  # a 200 KB line
    p.write_text("\n".join(lines))
    fails_at(lambda: _load(MsrAction3DSource, tmp_path), p.name, 4, "found 50000 values")


@pytest.mark.parametrize("ending", [b"\r\r\n", b"\n"])
def test_arabic_indic_digits_name_the_line(shared_data, tmp_path, ending):
    p = _action3d(shared_data, tmp_path)
    lines = p.read_bytes().replace(b"\r\n", b"\n").split(b"\n")
    lines[6] = lines[6].replace(b"0", "\u0660".encode(), 1)
    p.write_bytes(ending.join(lines))
    fails_at(lambda: _load(MsrAction3DSource, tmp_path), p.name, 7, "non-numeric")


def test_msr_daily_screen_space_row_read_as_metres(shared_data, tmp_path):
    p = tmp_path / "a01_s01_e01_skeleton.txt"
    lines = (shared_data / "msr-daily" / p.name).read_text().splitlines()
    lines[2], lines[3] = lines[3], lines[2]  # first joint: the 'u v depth c' row where 'x y z c' belongs
    p.write_text("\n".join(lines))
    fails_at(lambda: _load(MsrDailySource, tmp_path), p.name, 3, "implausible", "joint 1")


def test_empty_inputs_are_errors(shared_data, tmp_path):
    (tmp_path / "a01_s01_e01_skeleton3D.txt").write_text("")
    fails_at(lambda: _load(MsrAction3DSource, tmp_path), "a01_s01_e01_skeleton3D.txt", 1, "empty file")
    u = tmp_path / "u"; u.mkdir()
    write_utkinect(shared_data, u)
    (u / "actionLabel.txt").write_text("\n")
    fails_at(lambda: _load(UTKinectSource, u), "actionLabel.txt", 1, "no labelled segment")
    write_utkinect(shared_data, u)
    (u / "joints_s01_e01.txt").write_text("")
    fails_at(lambda: _load(UTKinectSource, u), "joints_s01_e01.txt", 1, "empty file")
    c = tmp_path / "c"; c.mkdir()
    write_csv(shared_data, c)
    f = c / "wave__3__1.csv"
    f.write_text(f.read_text().splitlines()[0] + "\n")
    fails_at(lambda: _load(CsvSource, c), f.name, 2, "header only")


def test_files_that_give_nothing_are_counted(shared_data, tmp_path, caplog):
    _action3d(shared_data, tmp_path)
    zero = tmp_path / "a02_s01_e01_skeleton3D.txt"
    zero.write_text("0 0 0 0\n" * 40)  # two all-zero frames: nothing usable
    with caplog.at_level(logging.WARNING):
        recs = _load(MsrAction3DSource, tmp_path)
    assert len(recs) == 1 and "1 of 2 file(s) gave no usable sequence" in caplog.text
    (tmp_path / "a01_s01_e01_skeleton3D.txt").unlink()
    fails_at(lambda: _load(MsrAction3DSource, tmp_path), zero.name, None, "no usable sequence")


def test_csv_foreign_encodings(shared_data, tmp_path):
    write_csv(shared_data, tmp_path)
    f = tmp_path / "wave__3__1.csv"
    text = f.read_text()
    want = _load(CsvSource, tmp_path)[0].positions
    f.write_bytes(text.encode("utf-16"))  # UTF-16 with a byte order mark: read as text
    assert np.array_equal(_load(CsvSource, tmp_path)[0].positions, want)
    lines = text.splitlines()
    lines[4] = lines[4] + "\xe9"
    f.write_bytes("\n".join(lines).encode("latin-1"))
    fails_at(lambda: _load(CsvSource, tmp_path), f.name, 5, "not UTF-8")


# ------------------------------------------------------------------------------------------------
# UTKinect: frame ids as the time axis
# ------------------------------------------------------------------------------------------------
def _ut_rows(ids, x0=0.0):
    rng = np.random.default_rng(0)
    base = rng.normal(0, 0.3, size=(20, 3)) + [0, 0, 2.5]
    return [" ".join([str(i)] + [f"{v:.5f}" for v in (base + [x0 + 0.01 * i, 0, 0]).ravel()]) for i in ids]


def test_utkinect_frame_id_1e30(tmp_path):
    rows = _ut_rows(range(10, 20))
    rows[3] = "1e30" + rows[3][2:]
    (tmp_path / "joints_s01_e01.txt").write_text("\n".join(rows))
    (tmp_path / "actionLabel.txt").write_text("s01_e01\nwalk: 10 19\n")
    fails_at(lambda: _load(UTKinectSource, tmp_path), "joints_s01_e01.txt", 4, "frame id", "expected an integer")


def test_utkinect_sparse_repeated_ids_and_times(tmp_path, caplog):
    ids = [10, 11, 14, 14, 20, 21, 30, 31, 32, 33, 50]  # sparse, one repeated
    (tmp_path / "joints_s01_e01.txt").write_text("\n".join(_ut_rows(ids)) + "\n")
    (tmp_path / "actionLabel.txt").write_text("s01_e01\nwalk: 10 20\nsitDown: 30 32\nthrow: 40 50\npush: 21 NaN\n")
    with caplog.at_level(logging.WARNING):
        recs = _load(UTKinectSource, tmp_path)
    assert [r.label for r in recs] == ["walk", "sitDown"]  # throw: 1 frame; push: NaN bound
    assert "'push' of s01_e01 has a NaN bound" in caplog.text and "throw 40-50]: dropped, 1 usable" in caplog.text
    walk = recs[0]
    assert walk.meta["frame_ids"] == [10, 11, 14, 20] and walk.meta["skeleton_frames"] == 4
    assert walk.n_frames == 11 and walk.fps == 30 and walk.uniform  # one frame per id 10..20
    # interpolated in time: x moves 0.01 per frame id, so the resampled track is linear in the id
    x = walk.positions[:, 0, 0]
    assert np.allclose(np.diff(x), 0.01, atol=1e-5)
    raw = _load(UTKinectSource, tmp_path, resample_fps=None)[0]
    assert raw.n_frames == 4 and not raw.uniform
    assert np.allclose(raw.frame_times, np.array([0, 1, 4, 10]) / 30.0)
    assert np.allclose(raw.positions[:, 0, 0], walk.positions[[0, 1, 4, 10], 0, 0], atol=1e-6)


def test_utkinect_default_keeps_every_segment_with_three_frames(tmp_path):
    """A dataset shaped like the real one: 10 subjects x 2 takes x 10 actions, segments of 3-14
    tracked frames whose video-frame bounds skip, one NaN bound: the configured defaults keep 199."""
    from haul.data.sources.kinect import UTKINECT_ACTIONS

    cfg = OmegaConf.load(REPO / "haul" / "config" / "dataset" / "utkinect.yaml")
    rng = np.random.default_rng(1)
    labels = []
    for s in range(1, 11):
        for e in (1, 2):
            ids, fid = [], 100
            labels.append(f"s{s:02d}_e{e:02d}")
            for a, act in enumerate(UTKINECT_ACTIONS):
                n = int(rng.integers(3, 15))
                seg = list(fid + np.cumsum(rng.integers(1, 6, size=n)))
                lo = "NaN" if (s, e, a) == (4, 2, 7) else str(seg[0])
                labels.append(f"{act}: {lo} {seg[-1]}")
                ids += seg
                fid = seg[-1] + int(rng.integers(5, 30))
            (tmp_path / f"joints_s{s:02d}_e{e:02d}.txt").write_text("\n".join(_ut_rows(ids)) + "\n")
    (tmp_path / "actionLabel.txt").write_text("\n".join(labels) + "\n")
    src = UTKinectSource(tmp_path, progress=False, min_frames=cfg.min_frames, max_gap=10)
    recs = src.load()
    assert len(recs) == 199 and not src.dropped
    assert min(r.meta["skeleton_frames"] for r in recs) == 3


def test_record_times_are_checked():
    from haul.data.record import SkeletonRecord

    pos = np.zeros((3, 2, 3))
    with pytest.raises(ValueError, match="strictly increasing"):
        SkeletonRecord(pos, 30.0, "x", "a", "1", "1", "p", times=[0.0, 0.2, 0.1])
    r = SkeletonRecord(pos, 30.0, "x", "a", "1", "1", "p", times=[0.0, 0.1, 0.5])
    assert np.allclose(r.with_positions(pos + 1).frame_times, [0.0, 0.1, 0.5])
    assert np.allclose(r.with_positions(pos[:2]).frame_times, [0.0, 1 / 30])


def test_errors_are_haul_errors():
    assert issubclass(DataFormatError, HaulError)


@pytest.mark.parametrize("ending", [b"\n", b"\r\n", b"\r", b"\r\r\n"])
def test_read_lines_any_ending(tmp_path, ending):
    from haul.data.textio import read_lines

    p = tmp_path / "f.txt"
    p.write_bytes(ending.join([b"a 1", b"b", b"", b"c"]) + ending)
    assert read_lines(p) == ["a 1", "b", "", "c"]
    p.write_bytes("x y\n".encode("utf-16"))
    assert read_lines(p) == ["x y"]


def test_uneven_records_are_made_even_for_the_pipeline():
    from haul.data.record import SkeletonRecord

    t = np.array([0.0, 0.1, 0.4])
    pos = np.zeros((3, 2, 3)); pos[:, 0, 0] = t  # x equals the time
    r = SkeletonRecord(pos, 10.0, "x", "a", "1", "1", "p", times=t)
    even = r.uniform_positions()
    assert even.shape == (5, 2, 3) and np.allclose(even[:, 0, 0], [0.0, 0.1, 0.2, 0.3, 0.4])
    assert SkeletonRecord(pos, 10.0, "x", "a", "1", "1", "p").uniform_positions() is not None


# ------------------------------------------------------------------------------------------------
# text helpers, property-based
# ------------------------------------------------------------------------------------------------
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(st.floats(allow_nan=False, allow_infinity=False), st.sampled_from(["{!r}", "{:.6f}", "{:e}", "{:g}"]))
def test_parse_number_reads_every_ascii_float(x, fmt):
    from haul.data.textio import parse_number

    tok = fmt.format(x)
    assert parse_number(tok, Path("f"), 1, "x") == float(tok)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(st.characters(whitelist_categories=("Nd", "No", "Zs")).filter(lambda c: not c.isascii()),
       st.sampled_from(["{}", "1{}", "{}.5", "-{}", "2{}e3"]))
def test_parse_number_rejects_non_ascii_digits(ch, fmt):
    from haul.data.textio import parse_number

    tok = fmt.format(ch)
    with pytest.raises(DataFormatError, match=r"f:3: non-numeric"):
        parse_number(tok, Path("f"), 3, "x")


@settings(max_examples=100, deadline=None, derandomize=True, database=None)
@given(st.lists(st.text(alphabet=st.characters(blacklist_characters="\r\n", blacklist_categories=("Cs",))), max_size=8),
       st.sampled_from(["\n", "\r\n", "\r", "\r\r\n"]))
def test_read_lines_round_trip(tmp_path_factory, lines, ending):
    from haul.data.textio import read_lines

    if lines and lines[0].startswith("\ufeff"):
        lines[0] = lines[0].lstrip("\ufeff")
    p = tmp_path_factory.mktemp("rl") / "f.txt"
    p.write_bytes((ending.join(lines) + (ending if lines else "")).encode("utf-8"))
    assert read_lines(p) == lines
