"""NTU RGB+D 60/120 ``.skeleton`` files (``ntu_rgbd``), written in the real format: no NTU file is in ../shared."""
from __future__ import annotations

import itertools
import json
import logging
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf

from haul.data.sources.kinect import kinect_to_canonical
from haul.data.sources.ntu import MUTUAL_ACTIONS, NtuRgbdSource, parse_ntu, pick_main_body, register
from haul.errors import ConfigError, DataFormatError
from haul.registry import Registries
from haul.skeleton.models import KINECT25
from haul.skeleton.shared import body_axes, body_height, to_shared
from tests.fuzzing import MUTATIONS, NTU_MAIN_ID, NTU_OTHER_ID, ntu_pose, ntu_sample, ntu_text, run_case
from tests.test_source_kinect import raises_at, write

REPO = Path(__file__).resolve().parents[1]
NAME = "S001C002P003R002A013.skeleton"


def sample(root: Path, name: str = NAME, frames=None, ending: str = "\r\n") -> Path:
    return write(root / name, ntu_text(ntu_sample() if frames is None else frames, ending=ending))


def load(root: Path, **kw):
    return NtuRgbdSource(root, progress=False, min_frames=3, **kw).load()


def canon(t: int, **kw) -> np.ndarray:
    """The written pose of frame ``t`` in haul's frame, as the 7 significant digits of the file give it."""
    return kinect_to_canonical(np.array([[float(f"{v:.7g}") for v in p] for p in ntu_pose(t, **kw)]))


# ------------------------------------------------------------------------------------------------
# registration, config
# ------------------------------------------------------------------------------------------------
def test_register_and_config():
    reg = Registries()
    register(reg)
    assert reg.sources.get("ntu_rgbd") is NtuRgbdSource and NtuRgbdSource.description
    cfg = OmegaConf.load(REPO / "haul" / "config" / "dataset" / "ntu.yaml")
    assert cfg.source == "ntu_rgbd" and cfg.protocol == "split" and cfg.options.version == 60  # the split's release
    train = [1, 2, 4, 5, 8, 9, 13, 14, 15, 16, 17, 18, 19, 25, 27, 28, 31, 34, 35, 38]  # NTU 60 cross-subject
    assert list(cfg.train_subjects) == train
    assert sorted(cfg.test_subjects) == sorted(set(range(1, 41)) - set(train))
    assert MUTUAL_ACTIONS == tuple(range(50, 61)) + tuple(range(106, 121))


def test_cross_view_and_cross_setup_configs_split_by_camera_and_setup(tmp_path):
    from omegaconf import OmegaConf

    for name, key, train, test in (("ntu_cv", "camera", [2, 3], [1]),
                                   ("ntu120_xset", "setup", list(range(2, 33, 2)), list(range(1, 32, 2)))):
        cfg = OmegaConf.load(REPO / "haul" / "config" / "dataset" / f"{name}.yaml")
        assert cfg.options.split_by == key and list(cfg.train_subjects) == train and list(cfg.test_subjects) == test
    xsub = OmegaConf.load(REPO / "haul" / "config" / "dataset" / "ntu120_xsub.yaml")
    ntu60 = OmegaConf.load(REPO / "haul" / "config" / "dataset" / "ntu.yaml").train_subjects
    # NTU 120's cross-subject training performers: NTU 60's 20 and 33 of 41..106, 53 of the 106
    assert len(xsub.train_subjects) == 53 and list(xsub.train_subjects)[:20] == list(ntu60)
    assert xsub.test_subjects is None and xsub.options.version == 120 and "split_by" not in xsub.options
    sample(tmp_path)  # S001C002P003R002A013
    by = {k: load(tmp_path, split_by=k)[0] for k in ("performer", "camera", "setup")}
    assert [by[k].subject for k in ("performer", "camera", "setup")] == ["3", "2", "1"]
    assert [by[k].take for k in ("performer", "camera", "setup")] == ["S001C002R002", "S001P003R002", "C002P003R002"]
    assert all(r.meta["performer"] == 3 for r in by.values())
    with pytest.raises(ConfigError, match="dataset.options.split_by.*performer, camera, setup"):
        NtuRgbdSource(None, split_by="view")


@pytest.mark.parametrize("opts", [{"version": 90}, {"version": True}, {"min_state": 3}, {"min_state": "2"}])
def test_bad_options(opts):
    with pytest.raises(ConfigError, match="dataset.options"):
        NtuRgbdSource(None, **opts)


# ------------------------------------------------------------------------------------------------
# a realistic sample
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("ending", ["\r\n", "\n"])
def test_sample_positions_names_and_gaps(tmp_path, ending):
    sample(tmp_path, ending=ending)
    (rec,) = load(tmp_path)
    assert (rec.label, rec.subject, rec.take, rec.fps, rec.skeleton) == ("A013", "3", "S001C002R002", 30.0, "kinect25")
    assert rec.positions.shape == (40, 25, 3) and rec.positions.dtype == np.float32
    m = rec.meta
    assert (m["setup"], m["camera"], m["replication"], m["action"], m["mutual"]) == (1, 2, 2, 13, False)
    assert m["body_id"] == NTU_MAIN_ID and m["bodies"] == [NTU_MAIN_ID, NTU_OTHER_ID]
    assert (m["empty_frames"], m["untracked_frames"], m["multi_body_frames"]) == (1, 1, 25)
    assert (m["missing_frames"], m["filled_frames"], m["trimmed_frames"]) == (2, 2, 0)
    for t in (0, 7, 25, 39):  # 7: the other body listed first; 25: an unused joint untracked, kept
        np.testing.assert_allclose(rec.positions[t], canon(t), atol=2e-6)
    for t in (12, 20):  # nobody / the right elbow not tracked: interpolated from the neighbours
        np.testing.assert_allclose(rec.positions[t], (canon(t - 1) + canon(t + 1)) / 2, atol=2e-6)
        assert np.abs(rec.positions[t] - canon(t)).max() > 1e-3  # not what the file says
    s = to_shared(rec.positions, KINECT25)
    assert 1.4 < body_height(s) < 1.8
    assert np.median(body_axes(s)[:, 1, 0]) > 0.99  # the subject faces the camera: +y
    assert np.allclose(np.median(s[:, 0, 1]), -3.0, atol=0.05)  # 3 m in front of the sensor


def test_min_state(tmp_path):
    sample(tmp_path)
    (rec,) = load(tmp_path, min_state=0)
    assert rec.meta["untracked_frames"] == 0 and rec.meta["missing_frames"] == 1
    np.testing.assert_allclose(rec.positions[20], canon(20), atol=2e-6)
    frames = ntu_sample()
    ankle = KINECT25.index("ankle_left")
    for bodies in frames[30:33]:
        bodies[0][2][ankle] = 1  # inferred
    sample(tmp_path, frames=frames)
    assert load(tmp_path)[0].meta["untracked_frames"] == 1
    assert load(tmp_path, min_state=2)[0].meta["untracked_frames"] == 4


def test_main_actor(tmp_path):
    # a second person moving a lot but seen in only 10 of 30 frames is not the actor
    still = lambda t: ntu_pose(t, wave=0.0)  # noqa: E731
    states = np.full(25, 2)
    frames = [[("1", still(t), states)] + ([("2", ntu_pose(t, offset=(0.3 * t, 0, 3)), states)] if t < 10 else [])
              for t in range(30)]
    (rec,) = load(write(tmp_path / "a" / NAME, ntu_text(frames)).parent)
    assert rec.meta["body_id"] == "1"
    np.testing.assert_allclose(rec.positions[5], canon(5, wave=0.0), atol=2e-6)
    # two people throughout (a mutual action): the one who moves most, listed second
    frames = [[("1", still(t), states), ("2", ntu_pose(t, offset=(-0.8, 0, 3.4)), states)] for t in range(30)]
    (rec,) = load(write(tmp_path / "b" / "S002C001P007R001A055.skeleton", ntu_text(frames)).parent)
    assert rec.meta["body_id"] == "2" and rec.meta["mutual"] and rec.label == "A055" and rec.subject == "7"
    np.testing.assert_allclose(rec.positions[5], canon(5, offset=(-0.8, 0, 3.4)), atol=2e-6)
    # the same body id tells one body through the frames, whatever its place in the list
    body, present = pick_main_body(parse_ntu(write(tmp_path / "c.skeleton", ntu_text([f[::-1] for f in frames]))))
    assert body == "2" and present == {"2": 30, "1": 30}


def test_file_without_skeleton_warns(tmp_path, caplog):
    sample(tmp_path)
    empty = write(tmp_path / "sub" / "S017C003P040R001A060.skeleton", ntu_text([[] for _ in range(12)]))
    write(tmp_path / "S017C003P040R002A060.skeleton", "0\r\n")
    with caplog.at_level(logging.WARNING):
        recs = load(tmp_path)
    assert [r.label for r in recs] == ["A013"]
    assert f"{empty}: no body in any of its 12 frames" in caplog.text
    assert "2 of 3 file(s) gave no usable sequence" in caplog.text
    with caplog.at_level(logging.WARNING):
        assert NtuRgbdSource(tmp_path, progress=False).read_file(empty) == []
    (tmp_path / NAME).unlink()
    with pytest.raises(DataFormatError, match="no usable sequence"):
        load(tmp_path)


def test_listing_names_and_version(tmp_path):
    for name in (NAME, "S018C001P041R001A013.skeleton", "S001C001P001R001A061.skeleton", "s002c003p004r001a120.skeleton"):
        sample(tmp_path, name)
    write(tmp_path / "notes.skeleton", "1\n0\n")
    write(tmp_path / "S001C001P001R001A001.txt", "1\n0\n")
    src = NtuRgbdSource(tmp_path, progress=False)
    assert [p.name for p in src.list_files()] == [
        "S001C001P001R001A061.skeleton", NAME, "S018C001P041R001A013.skeleton", "s002c003p004r001a120.skeleton"
    ]
    assert [p.name for p in NtuRgbdSource(tmp_path, version=60).list_files()] == [NAME]
    assert {r.label for r in load(tmp_path)} == {"A013", "A061", "A120"}
    with pytest.raises(DataFormatError, match="A121 in the file name; expected A001..A120"):
        src.read_file(sample(tmp_path, "S001C001P001R001A121.skeleton"))
    with pytest.raises(DataFormatError, match="expected SsssCcccPpppRrrrAaaa.skeleton"):
        src.read_file(tmp_path / "notes.skeleton")


# ------------------------------------------------------------------------------------------------
# malformed input: one line naming the file and the line
# ------------------------------------------------------------------------------------------------
def _set(i, text):
    def edit(ls):
        ls[i] = text
    return edit


def _sub(i, old, new):
    def edit(ls):
        assert old in ls[i]
        ls[i] = ls[i].replace(old, new, 1)
    return edit


# the written sample: line 1 the frame count 40; frames 1-5 hold one body, 28 lines each (the body
# count, the body line, the joint count 25, 25 joint lines); line 2 is frame 1's body count
MALFORMED = {
    "two values for the frame count": (_set(0, "40 1"), 1, ("found 2 values", "number of frames")),
    "frame count not a number": (_set(0, "4x"), 1, ("'4x'", "expected an integer")),
    "negative body count": (_set(1, "-1"), 2, ("'-1'", "body count of frame 1")),
    "too many bodies": (_set(29, "7"), 30, ("7 bodies in frame 2", "expected 0..6")),
    "short body line": (_sub(2, " 2", ""), 3, ("found 9 values", "body 1 of frame 1", "expected 10")),
    "body id not an integer": (_sub(2, NTU_MAIN_ID, NTU_MAIN_ID[:-1] + "x"), 3, ("body id", "expected an integer")),
    "body value not a number": (_sub(2, "0.1269217", "0.12.69"), 3, ("non-numeric", "'0.12.69'")),
    "20 joints": (_set(3, "20"), 4, ("20 joints in body 1 of frame 1", "expected 25")),
    "short joint line": (_sub(6, " 2", "", ), 7, ("found 11 values on joint line 3", "expected 12")),
    "joint value not a number": (_sub(7, ".", ".x"), 8, ("non-numeric",)),
    "arabic-indic digit": (_sub(8, "3", "\u0663"), 9, ("non-numeric",)),
    "tracking state 3": (lambda ls: ls.__setitem__(9, ls[9][:-1] + "3"), 10, ("tracking state '3'", "0, 1 or 2")),
    "tracking state nan": (lambda ls: ls.__setitem__(9, ls[9][:-1] + "nan"), 10, ("tracking state 'nan'",)),
    "joint line deleted": (lambda ls: ls.pop(9), 29, ("found 1 values on joint line 25 of body 1 of frame 1",)),
    "coordinate 1e30": (lambda ls: ls.__setitem__(4, "1e30" + ls[4][ls[4].index(" "):]), 5,
                        ("implausible", "dataset.max_coord")),
    "fewer frames announced": (_set(0, "39"), None, ("data after the last of the 39 frames", "expected end of file")),
    "more frames announced": (_set(0, "41"), -1, ("file ends after 40 of the 41 frames",)),
    "truncated": (lambda ls: ls.__delitem__(slice(-10, None)), -1, ("file ends inside body 1 of frame 40",)),
    "trailing garbage": (lambda ls: ls.append("end"), -1, ("data after the last of the 40 frames",)),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed(tmp_path, case):
    edit, line, words = MALFORMED[case]
    f = tmp_path / NAME
    lines = ntu_text(ntu_sample(), ending="\n").splitlines()
    edit(lines)
    f.write_text("\n".join(lines) + "\n", encoding="utf-8")
    if line == -1:
        line = len(lines)
    elif line is None:  # the body count of the last frame, which holds one body (28 lines)
        line = len(lines) - 27
    raises_at(lambda: load(tmp_path), NAME, line, *words)


def test_empty_file(tmp_path):
    write(tmp_path / NAME, "\n  \n")
    raises_at(lambda: load(tmp_path), NAME, 1, "empty file")


# ------------------------------------------------------------------------------------------------
# fuzzing: corrupted copies of the written sample
# ------------------------------------------------------------------------------------------------
_COUNTER = itertools.count()


def test_corrupted_samples_load_sane_or_fail_cleanly(tmp_path_factory):
    """Every corrupted sample gives sane records or haul's own one-line error naming the file
    (and its line); see ``tests/fuzzing.py``."""
    base = tmp_path_factory.mktemp("fz_ntu")

    @settings(max_examples=80, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(mutations=st.lists(st.tuples(st.sampled_from(sorted(MUTATIONS)), st.integers(0, 2**31 - 1)),
                              min_size=1, max_size=2),
           seed=st.integers(0, 2**31 - 1))
    def check(mutations, seed):
        out, desc = run_case("ntu_rgbd", None, Path(base) / str(next(_COUNTER)), mutations, seed, timeout=30.0)
        assert out.kind in ("sane", "error"), f"{out.kind}: {desc}: {out.detail}"

    check()


# ------------------------------------------------------------------------------------------------
# end to end
# ------------------------------------------------------------------------------------------------
def test_app_summary_of_a_small_ntu_folder(tmp_path):
    from tests.test_app import haul

    root = tmp_path / "nturgb+d_skeletons"
    for name in (NAME, "S001C001P001R001A013.skeleton", "S002C003P004R002A050.skeleton"):
        sample(root, name)
    write(root / "S001C001P001R001A001.skeleton", ntu_text([[]] * 5))
    run_dir = tmp_path / "run"
    p = haul(f"hydra.run.dir={run_dir}", "+dataset=ntu", f"dataset.root={root}", "task=summary", cwd=tmp_path)
    m = json.loads((run_dir / "metrics.json").read_text())["dataset_summary"]
    assert m["name"] == "ntu" and m["instances"] == 3 and m["classes"] == ["A013", "A050"]
    assert m["subjects"] == ["1", "3", "4"] and len(m["dropped"]) == 1 and "A001" in m["dropped"][0]
    assert "A013" in p.stdout
    # the cross-view protocol: the cameras are the split's subjects (NTU 60's files only)
    cv_dir = tmp_path / "cv"
    haul(f"hydra.run.dir={cv_dir}", "+dataset=ntu_cv", f"dataset.root={root}", "task=summary", cwd=tmp_path)
    m = json.loads((cv_dir / "metrics.json").read_text())["dataset_summary"]
    assert m["name"] == "ntu_cv" and m["subjects"] == ["1", "2", "3"] and m["instances"] == 3
