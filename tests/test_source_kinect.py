"""Kinect-family sources: MSR Daily Activity 3D (``msr``), MSR Action3D, UTKinect."""
from __future__ import annotations

import logging
import re
import time
from pathlib import Path

import numpy as np
import pytest

from haul.data.sources.kinect import (
    KINECT_TO_CANONICAL,
    MSR_ACTION3D_ACTIONS,
    MSR_ACTION3D_SUBSETS,
    MSR_DAILY_ACTIONS,
    MsrAction3DSource,
    MsrDailySource,
    UTKinectSource,
    kinect_to_canonical,
    register,
)
from haul.errors import DataFormatError, DatasetRootError
from haul.registry import Registries
from haul.skeleton.models import KINECT20, MODELS
from haul.skeleton.shared import body_axes, body_height, to_shared

# ------------------------------------------------------------------------------------------------
# synthetic Kinect skeletons (camera frame: x to the sensor's left, y up, z depth)
# ------------------------------------------------------------------------------------------------
# A subject facing the camera: its left is the sensor's right, i.e. -x in the camera frame.
_BODY = {
    "hip_center": (0.0, 0.0, 0.0), "spine": (0.0, 0.1, 0.0), "shoulder_center": (0.0, 0.45, 0.0),
    "head": (0.0, 0.65, 0.0), "shoulder_left": (-0.18, 0.42, 0.0), "elbow_left": (-0.25, 0.15, 0.0),
    "wrist_left": (-0.27, -0.1, 0.0), "hand_left": (-0.28, -0.18, 0.0), "shoulder_right": (0.18, 0.42, 0.0),
    "elbow_right": (0.25, 0.15, 0.0), "wrist_right": (0.27, -0.1, 0.0), "hand_right": (0.28, -0.18, 0.0),
    "hip_left": (-0.08, -0.05, 0.0), "knee_left": (-0.09, -0.5, 0.0), "ankle_left": (-0.09, -0.9, 0.0),
    "foot_left": (-0.09, -0.95, -0.1), "hip_right": (0.08, -0.05, 0.0), "knee_right": (0.09, -0.5, 0.0),
    "ankle_right": (0.09, -0.9, 0.0), "foot_right": (0.09, -0.95, -0.1),
}
BODY = np.array([_BODY[j] for j in KINECT20.joints])  # (20, 3), Kinect SDK order


def skeleton(offset=(0.0, 0.0, 2.5)) -> np.ndarray:
    """A standing subject facing the camera, shape (20, 3), camera frame."""
    return BODY + np.asarray(offset)


def msr_daily_text(frames) -> str:
    """MSR Daily file text; ``frames`` is a list of lists of (20, 3) skeletons."""
    out = [f"{len(frames)} 20"]
    for skels in frames:
        out.append(str(40 * len(skels)))
        for s in skels:
            for j in range(20):
                x, y, z = s[j]
                out.append(f"{x:.6f} {y:.6f} {z:.6f} 1")
                out.append(f"{0.5 + x / 4:.6f} {0.5 - y / 4:.6f} {int(z * 8000)} 0")
    return "\r\n".join(out) + "\r\n"


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def raises_at(fn, name: str, line: int, *words: str) -> DataFormatError:
    with pytest.raises(DataFormatError) as ei:
        fn()
    msg = str(ei.value)
    assert f"{name}:{line}:" in msg, msg
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg
    return ei.value


# ------------------------------------------------------------------------------------------------
# frame convention
# ------------------------------------------------------------------------------------------------
def test_kinect_to_canonical_is_a_proper_rotation():
    R = KINECT_TO_CANONICAL
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    p = np.random.default_rng(0).normal(size=(5, 20, 3))
    assert np.allclose(kinect_to_canonical(p), p @ R.T, atol=1e-6)
    assert np.allclose(kinect_to_canonical([0.1, 1.0, 2.5]), [0.1, -2.5, 1.0])


def test_synthetic_subject_facing_camera_faces_plus_y():
    """The convention itself: a correctly labelled subject facing the sensor faces +y."""
    pos = kinect_to_canonical(skeleton()[None])
    R = body_axes(to_shared(pos, KINECT20))[0]
    assert R[1, 0] > 0.99  # forward = +y (towards the camera at the origin)
    assert R[0, 1] < -0.99  # the subject's left is canonical -x
    assert R[2, 2] > 0.99


def test_register():
    reg = Registries()
    register(reg)
    assert reg.sources.get("msr") is MsrDailySource
    assert reg.sources.get("msr_action3d") is MsrAction3DSource
    assert reg.sources.get("utkinect") is UTKinectSource
    for cls in (MsrDailySource, MsrAction3DSource, UTKinectSource):
        assert cls.description and cls.name


# ------------------------------------------------------------------------------------------------
# MSR Daily Activity 3D
# ------------------------------------------------------------------------------------------------
@pytest.mark.shared
def test_msr_daily_real_files(shared_data):
    recs = MsrDailySource(shared_data / "msr-daily", progress=False).load()
    by = {Path(r.path).name: r for r in recs}
    assert set(by) == {"a01_s01_e01_skeleton.txt", "play_guitar_subject_unknown.txt"}
    a, g = by["a01_s01_e01_skeleton.txt"], by["play_guitar_subject_unknown.txt"]
    assert (a.n_frames, a.label, a.subject, a.take) == (129, "drink", "1", "1")
    assert (g.n_frames, g.label, g.subject, g.take) == (206, "play_guitar", "unknown", "play_guitar_subject_unknown")
    for r in recs:
        assert r.positions.shape[1:] == (20, 3) and r.positions.dtype == np.float32
        assert r.fps == 30 and r.skeleton == "kinect20"
        assert r.meta["missing_frames"] == 0 and r.meta["multi_skeleton_frames"] == 0
        s = to_shared(r.positions, MODELS[r.skeleton])
        # metres; both subjects are seated, and Kinect foreshortens their occluded legs, so the
        # ankle-to-head chain reads 1.32 m (drink) and 1.13 m (guitar)
        assert 1.0 < body_height(s) < 2.0
        assert (s[:, 3, 2] > s[:, 0, 2] + 0.25).all()  # head above hips
        assert -3.5 < np.median(s[:, 0, 1]) < -2.0  # 2-3 m in front of the camera
    assert body_height(to_shared(a.positions, KINECT20)) > 1.2


def test_msr_daily_two_skeletons_and_missing_frame(tmp_path, caplog):
    A = [skeleton((0.02 * t, 0.0, 2.5)) for t in range(8)]
    B = skeleton((1.2, 0.0, 3.5))
    frames = [
        [B, A[0]],  # two skeletons before any single one: follow the next single-skeleton frame (A)
        [A[1]],
        [B, A[2]],
        [],  # missing: interpolated
        [A[4], B],
        [B * 0, A[5]],  # an all-zero second skeleton is no candidate
        [A[6]],
        [B, A[7]],
    ]
    f = write(tmp_path / "a06_s03_e02_skeleton.txt", msr_daily_text(frames))
    (rec,) = MsrDailySource(tmp_path, progress=False, min_frames=3).load()
    assert (rec.label, rec.subject, rec.take, rec.n_frames) == ("use_laptop", "3", "2", 8)
    assert rec.meta["missing_frames"] == 1 and rec.meta["filled_frames"] == 1
    assert rec.meta["empty_frames"] == 1 and rec.meta["multi_skeleton_frames"] == 4
    expect = kinect_to_canonical(np.stack(A))
    expect[3] = 0.5 * (expect[2] + expect[4])
    assert np.allclose(rec.positions, expect, atol=1e-5)
    assert rec.path == str(f)


def test_msr_daily_names(tmp_path):
    assert MsrDailySource.parse_name(Path("a16_s10_e02_skeleton.txt")) == ("sit_down", "10", "2")
    assert MsrDailySource.parse_name(Path("lie_down_on_sofa_x.txt")) == ("lie_down_on_sofa", "unknown", "lie_down_on_sofa_x")
    assert MsrDailySource.parse_name(Path("mystery.txt")) == ("mystery", "unknown", "mystery")
    with pytest.raises(DataFormatError, match="a17"):
        MsrDailySource.parse_name(Path("a17_s01_e01_skeleton.txt"))
    assert len(MSR_DAILY_ACTIONS) == 16
    write(tmp_path / "readme.txt", "not data")
    write(tmp_path / "sub" / "a01_s01_e01_skeleton.txt", msr_daily_text([[skeleton()]]))
    assert [p.name for p in MsrDailySource(tmp_path).list_files()] == ["a01_s01_e01_skeleton.txt"]


def test_msr_daily_malformed(tmp_path):
    good = msr_daily_text([[skeleton()], [skeleton()]]).replace("\r\n", "\n").splitlines()
    # lines: 1 header, 2 "40", 3..42 frame 1, 43 "40", 44..83 frame 2
    src = MsrDailySource(tmp_path, progress=False, min_frames=1)
    name = "a01_s01_e01_skeleton.txt"

    def case(lines, line, *words):
        p = write(tmp_path / name, "\n".join(lines) + "\n")
        raises_at(lambda: src.read_file(p), name, line, "expected", *words)

    bad = list(good); bad[4] = "0.1 0.2 0.3"
    case(bad, 5, "3 values")
    bad = list(good); bad[6] = "0.1 abc 0.3 1"
    case(bad, 7, "non-numeric", "'abc'")
    case(good[:60], 43, "truncated")
    bad = list(good); bad[0] = "3 20"
    case(bad, 83, "header count mismatch")
    bad = list(good); bad[0] = "1 20"
    case(bad, 43, "header count mismatch")
    bad = list(good); bad[0] = "2"
    case(bad, 1, "header")
    bad = list(good); bad[0] = "2 25"
    case(bad, 1, "20")
    bad = list(good); bad[42] = "41"
    case(bad, 43, "multiple of 40")


# ------------------------------------------------------------------------------------------------
# MSR Action3D
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def action3d(shared_data):
    root = shared_data / "msr-action3d"
    src = MsrAction3DSource(root, progress=False, min_frames=8)
    t0 = time.perf_counter()
    recs = src.load()
    elapsed = time.perf_counter() - t0
    print(f"\nMSR Action3D: {len(recs)} records from {len(src.list_files())} files in {elapsed:.2f} s")
    return root, src, recs, elapsed


@pytest.mark.shared
def test_msr_action3d_loads_all(action3d, caplog):
    root, src, recs, elapsed = action3d
    files = src.list_files()
    assert len(files) == 567
    assert len(recs) == 566  # a13_s09_e02 is all zeros
    assert elapsed < 10
    names = {Path(r.path).name for r in recs}
    assert {f.name for f in files} - names == {"a13_s09_e02_skeleton3D.txt"}
    with caplog.at_level(logging.WARNING):
        assert src.read_file(root / "a13_s09_e02_skeleton3D.txt") == []
    assert "a13_s09_e02_skeleton3D.txt: dropped" in caplog.text
    keys = {r.key for r in recs}
    assert len(keys) == len(recs)
    assert {r.label for r in recs} == set(MSR_ACTION3D_ACTIONS)
    assert {r.subject for r in recs} == {str(i) for i in range(1, 11)}
    assert {r.take for r in recs} == {"1", "2", "3"}
    for r in recs:
        m = re.match(r"a(\d+)_s(\d+)_e(\d+)_skeleton3D\.txt", Path(r.path).name)
        a, s, e = map(int, m.groups())
        assert (r.label, r.subject, r.take) == (MSR_ACTION3D_ACTIONS[a - 1], str(s), str(e))
        assert r.meta["action"] == a and r.fps == 15 and r.skeleton == "msr_action3d20"
        rows = sum(1 for line in open(r.path) if line.strip())
        assert r.meta["frames_raw"] == rows // 20
        assert r.n_frames == r.meta["frames_raw"] - r.meta["trimmed_frames"]
        assert not (np.abs(r.positions).sum(axis=(1, 2)) == 0).any()


@pytest.mark.shared
def test_msr_action3d_gap_filling(action3d):
    _, _, recs, _ = action3d
    by = {Path(r.path).name[:11]: r for r in recs}
    r = by["a13_s06_e03"]  # frames 19..27 of 37 are all zeros: interpolated
    assert r.meta["frames_raw"] == 37 and r.meta["missing_frames"] == 9
    assert r.meta["filled_frames"] == 9 and r.n_frames == 37
    lo, hi = r.positions[18], r.positions[28]
    assert np.allclose(r.positions[23], lo + 0.5 * (hi - lo), atol=1e-5)
    r = by["a20_s02_e01"]  # trailing zeros (24..55) are cut
    assert r.n_frames == 24 and r.meta["trimmed_frames"] == 32
    assert sum(rr.meta["missing_frames"] > 0 for rr in recs) == 18  # 19 files with zero frames, one dropped


@pytest.mark.shared
def test_msr_action3d_plausible(action3d):
    _, _, recs, _ = action3d
    m = MODELS["msr_action3d20"]
    h, a_l, a_r = m.index("head"), m.index("ankle_left"), m.index("ankle_right")
    for r in recs:
        p = r.positions
        stature = np.median(np.linalg.norm(p[:, h] - 0.5 * (p[:, a_l] + p[:, a_r]), axis=-1))
        assert 1.2 < stature < 2.0, r.key
        assert np.median(p[:, h, 2] - p[:, m.index("hip_center"), 2]) > 0.15, r.key  # "bend" dips the head


def test_msr_action3d_subsets():
    assert sorted(MSR_ACTION3D_SUBSETS) == ["AS1", "AS2", "AS3"]
    assert all(len(v) == 8 and set(v) <= set(MSR_ACTION3D_ACTIONS) for v in MSR_ACTION3D_SUBSETS.values())
    assert MSR_ACTION3D_SUBSETS["AS1"][:2] == ["horizontal_arm_wave", "hammer"]
    assert MSR_ACTION3D_SUBSETS["AS2"][0] == "high_arm_wave"
    assert MSR_ACTION3D_SUBSETS["AS3"][-1] == "pickup_throw"
    assert len(set(sum(MSR_ACTION3D_SUBSETS.values(), []))) == 20


def test_msr_action3d_malformed(tmp_path):
    name = "a01_s01_e01_skeleton3D.txt"
    rows = [f"{x:.4f} {y:.4f} {z:.4f} 1" for x, y, z in np.tile(skeleton(), (3, 1))]  # 3 frames

    def case(lines, line, *words):
        p = write(tmp_path / name, "\n".join(lines) + "\n")
        raises_at(lambda: MsrAction3DSource(tmp_path, min_frames=1).read_file(p), name, line, "expected", *words)

    case(rows[:45], 41, "not a multiple of 20")
    bad = list(rows); bad[6] = "0.1 0.2 0.3 1 7"
    case(bad, 7, "5 values")
    bad = list(rows); bad[11] = "0.1 0.2 nope 1"
    case(bad, 12, "non-numeric")
    with pytest.raises(DataFormatError, match="aXX_sYY_eZZ_skeleton3D"):
        MsrAction3DSource(tmp_path).read_file(write(tmp_path / "x_skeleton3D.txt", "\n".join(rows)))


# ------------------------------------------------------------------------------------------------
# UTKinect
# ------------------------------------------------------------------------------------------------
def ut_lines(frame_ids, offset=(0.0, 0.0, 2.5)):
    """Joint-file lines; joint x of row i carries i/1000 so rows can be identified."""
    out = []
    for i, fid in enumerate(frame_ids):
        s = skeleton(offset).copy()
        s[:, 0] += i / 1000
        out.append(" ".join([str(fid)] + [f"{v:.6f}" for v in s.ravel()]))
    return out


LABELS = """s01_e01
walk: 10 19 \r
sitDown: 20 NaN  \r
standUp: 25 34\r
s02_e01 \r
pickUp: 100 110
carry: NaN NaN
throw: 111 130
"""


def make_utkinect(root: Path):
    ids1 = list(range(5, 40))
    ids1.insert(12, 16)  # a repeated frame id (16): the first occurrence is kept
    ids2 = list(range(100, 131, 2))  # frame ids with a step of 2
    write(root / "joints" / "joints_s01_e01.txt", "\n".join(ut_lines(ids1)) + "\n")
    write(root / "joints" / "joints_s02_e01.txt", "\n".join(ut_lines(ids2, (0.5, 0.0, 3.0))) + "\n")
    write(root / "actionLabel.txt", LABELS)
    return ids1, ids2


def test_utkinect(tmp_path, caplog):
    ids1, _ = make_utkinect(tmp_path)
    src = UTKinectSource(tmp_path, progress=False, min_frames=3)
    with caplog.at_level(logging.WARNING):
        recs = src.load()
    assert [(r.label, r.subject, r.take) for r in recs] == [
        ("walk", "1", "1"), ("standUp", "1", "1"), ("pickUp", "2", "1"), ("throw", "2", "1")
    ]
    assert "'sitDown' of s01_e01 has a NaN bound; skipped" in caplog.text
    assert "'carry' of s02_e01 has a NaN bound; skipped" in caplog.text
    walk, stand, pick, throw = recs
    assert walk.meta["segment"] == (10, 19) and walk.n_frames == 10
    assert walk.meta["duplicate_frame_ids"] == 1 and walk.meta["sequence"] == "s01_e01"
    assert stand.n_frames == 10
    # row with frame id 10 is the 5th line of the file, row for id 17 comes after the repeated 16
    x0 = kinect_to_canonical(skeleton())[0, 0]
    assert np.isclose(walk.positions[0, 0, 0], x0 + ids1.index(10) / 1000, atol=1e-5)
    assert np.isclose(walk.positions[6, 0, 0], x0 + 11 / 1000, atol=1e-5)  # id 16: first occurrence (row 11)
    assert np.isclose(walk.positions[7, 0, 0], x0 + 13 / 1000, atol=1e-5)  # id 17 is row 13
    # ids 100..110 and 112..130 by steps of 2: 6 and 10 tracked frames, resampled to one per frame id
    assert pick.meta["skeleton_frames"] == 6 and throw.meta["skeleton_frames"] == 10
    assert pick.n_frames == 11 and throw.n_frames == 19 and pick.uniform
    assert pick.meta["segment"] == (100, 110) and pick.meta["frame_ids"] == list(range(100, 111, 2))
    for r in recs:
        assert r.fps == 30 and r.skeleton == "kinect20" and r.positions.shape[1:] == (20, 3)
        assert np.allclose(np.median(r.positions[:, 0, 1]), -2.5 if r.subject == "1" else -3.0, atol=1e-3)


def test_utkinect_malformed(tmp_path):
    make_utkinect(tmp_path)
    src = UTKinectSource(tmp_path, progress=False, min_frames=1)
    jf = tmp_path / "joints" / "joints_s01_e01.txt"
    lines = jf.read_text().splitlines()
    bad = list(lines); bad[3] = " ".join(bad[3].split()[:-1])
    write(jf, "\n".join(bad))
    raises_at(lambda: src.read_file(jf), jf.name, 4, "60 values", "expected 61")
    bad = list(lines); bad[2] = bad[2].replace(bad[2].split()[5], "x?", 1)
    write(jf, "\n".join(bad))
    raises_at(lambda: src.read_file(jf), jf.name, 3, "non-numeric", "expected")
    bad = list(lines); bad[1] = "6.5" + bad[1][1:]
    write(jf, "\n".join(bad))
    raises_at(lambda: src.read_file(jf), jf.name, 2, "frame id", "expected an integer")
    write(jf, "\n".join(lines))
    for text, line, words in [
        (LABELS.replace("standUp: 25 34", "standUp 25 34"), 4, ("bad label line",)),
        (LABELS.replace("standUp: 25 34", "standUp: 25 3x4"), 4, ("'3x4'",)),
        (LABELS.replace("standUp: 25 34", "standUp: 34 25"), 4, ("start <= end",)),
        ("walk: 1 2\n" + LABELS, 1, ("before any sequence",)),
    ]:
        write(tmp_path / "actionLabel.txt", text)
        src = UTKinectSource(tmp_path, progress=False, min_frames=1)
        raises_at(lambda: src.read_file(jf), "actionLabel.txt", line, "expected", *words)
    (tmp_path / "actionLabel.txt").unlink()
    with pytest.raises(DatasetRootError, match="actionLabel.txt"):
        UTKinectSource(tmp_path, progress=False).read_file(jf)


# ------------------------------------------------------------------------------------------------
# roots, handedness on the real data
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [MsrDailySource, MsrAction3DSource, UTKinectSource])
def test_missing_or_empty_root(cls, tmp_path):
    with pytest.raises(DatasetRootError, match="does not exist"):
        cls(tmp_path / "nope", progress=False).load()
    with pytest.raises(DatasetRootError, match="dataset.root is not set"):
        cls(None, progress=False).load()
    with pytest.raises(DatasetRootError, match="no data files"):
        cls(tmp_path, progress=False).load()


def _forward(records):
    """Median forward axis (body_axes column 0) per record, shape (N, 3)."""
    return np.array([np.median(body_axes(to_shared(r.positions, MODELS[r.skeleton]))[:, :, 0], axis=0) for r in records])


def _toes(r):
    """Foot minus ankle, both sides, shape (T, 2, 3)."""
    m = MODELS[r.skeleton]
    feet = [m.index("foot_left"), m.index("foot_right")]
    ankles = [m.index("ankle_left"), m.index("ankle_right")]
    return r.positions[:, feet] - r.positions[:, ankles]


@pytest.mark.shared
def test_handedness_msr_daily(shared_data):
    """Subjects face the camera (+y): the feet point that way too, so left/right are not mirrored."""
    recs = MsrDailySource(shared_data / "msr-daily", progress=False).load()
    fwd = _forward(recs)
    assert (fwd[:, 1] > 0.9).all(), fwd
    for r in recs:
        toes = _toes(r)
        assert np.median(toes[..., 1]) > 0.0  # feet in front of the ankles, towards the camera


@pytest.mark.shared
def test_handedness_msr_action3d(action3d):
    _, _, recs, _ = action3d
    fwd = _forward(recs)
    # all but one record (99.8 %) face +y; the trunk leans ~25 deg towards the camera in this data
    assert np.median(fwd[:, 1]) > 0.8 and (fwd[:, 1] > 0).mean() > 0.99
    toes = np.concatenate([_toes(r)[..., 1].ravel() for r in recs])
    assert np.median(toes) > 0.03


def test_a_subset_name_stands_for_its_labels_in_dataset_classes():
    from haul.data.dataset import expand_classes

    assert expand_classes(["AS1"], MSR_ACTION3D_SUBSETS) == MSR_ACTION3D_SUBSETS["AS1"]
    both = expand_classes(["AS1", "AS3", "bend", "draw_x"], MSR_ACTION3D_SUBSETS)  # AS1, AS3 share 3; bend is in AS1
    assert both[:8] == MSR_ACTION3D_SUBSETS["AS1"] and len(both) == len(set(both)) == 14 and both[-1] == "draw_x"
    assert expand_classes(["walk", "AS1"], None) == ["walk", "AS1"]  # a source without subsets: names as given
