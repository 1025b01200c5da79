"""Acclaim ASF/AMC parsing, forward kinematics, and the hdm05 / cmu sources."""
from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest

from haul.data.sources.mocap import (
    AmcMotion,
    CmuSource,
    Hdm05Source,
    euler_matrix,
    forward_kinematics,
    parse_amc,
    parse_asf,
    register,
)
from haul.errors import ConfigError, DataFormatError, DatasetRootError
from haul.skeleton.models import MOCAP31, MOCAP_PARENTS, SHARED
from haul.skeleton.shared import body_height, to_shared

HDM05_CLASSES = {
    "depositFloorR", "elbowToKnee1RepsLelbowStart", "grabHighR", "hopBothLegs1hops",
    "jogLeftCircle4StepsRstart", "kickLFront1Reps", "lieDownFloor", "rotateArmsBothBackward1Reps",
    "sneak2StepsLStart", "squat1Reps", "throwBasketball",
}
J = MOCAP31.index


# ------------------------------------------------------------------------------------------------
# synthetic files (no shared data needed)
# ------------------------------------------------------------------------------------------------
def _asf_text(bones, hierarchy, *, units="  mass 1.0\n  length 0.45\n  angle deg\n") -> str:
    """bones: list of (name, direction, length, axis 'a b c XYZ', dof tuple)."""
    out = [":version 1.10", ":name TEST", ":units", units.rstrip("\n"), ":documentation", "   test skeleton",
           ":root", "   order TX TY TZ RX RY RZ", "   axis XYZ", "   position 0 0 0", "   orientation 0 0 0",
           ":bonedata"]
    for i, (name, direction, length, axis, dof) in enumerate(bones, 1):
        out += ["  begin", f"     id {i}", f"     name {name}", f"     direction {' '.join(map(str, direction))}",
                f"     length {length}", f"     axis {axis}"]
        if dof:
            out.append(f"    dof {' '.join(dof)}")
            out.append("    limits " + "\n           ".join("(-180.0 180.0)" for _ in dof))
        out.append("  end")
    out += [":hierarchy", "  begin"] + [f"    {h}" for h in hierarchy] + ["  end"]
    return "\n".join(out) + "\n"


def _amc_text(frames, *, header=":FULLY-SPECIFIED\n:DEGREES\n") -> str:
    """frames: list of list of (bone, values)."""
    out = ["# comment line", header.rstrip("\n")]
    for f, lines in enumerate(frames, 1):
        out.append(str(f))
        out += [f"{b} {' '.join(str(v) for v in vals)}".rstrip() for b, vals in lines]
    return "\n".join(out) + "\n"


def _mocap31_asf(path: Path) -> Path:
    """A synthetic skeleton with the 30 mocap31 bones, every bone of length 1 (ASF units)."""
    dirs = {"l": (1, -1, 0), "r": (-1, -1, 0)}
    bones = []
    for name in MOCAP31.joints[1:]:
        d = dirs.get(name[0], (0, 1, 0)) if name[0] in "lr" and name != "lowerback" and name != "lowerneck" else (0, 1, 0)
        dof = () if name.endswith("hipjoint") else ("rx", "ry", "rz")
        bones.append((name, d, 1.0, "0 0 0 XYZ", dof))
    kids = {}
    for j, p in MOCAP_PARENTS.items():
        if p:
            kids.setdefault(p, []).append(j)
    hierarchy = [f"{p} {' '.join(c)}" for p, c in kids.items()]
    path.write_text(_asf_text(bones, hierarchy))
    return path


def _mocap31_frames(n, rng=None, root_y=17.0):
    rng = rng or np.random.default_rng(0)
    frames = []
    for t in range(n):
        lines = [("root", [0.1 * t, root_y, 0.0, 0.0, 0.0, 0.0])]
        for name in MOCAP31.joints[1:]:
            if not name.endswith("hipjoint"):
                lines.append((name, list(np.round(rng.uniform(-20, 20, 3), 4))))
        frames.append(lines)
    return frames


def _chain_asf(tmp_path: Path, dof=("rx", "ry", "rz"), axis="0 0 0 XYZ", direction=(1, 0, 0)) -> Path:
    p = tmp_path / "chain.asf"
    p.write_text(_asf_text([("a", direction, 1.0, axis, dof)], ["root a"]))
    return p


def _fk_one(tmp_path, values, **kw) -> np.ndarray:
    asf = parse_asf(_chain_asf(tmp_path, **kw), scale=1.0)
    amc = tmp_path / "chain.amc"
    amc.write_text(_amc_text([[("root", [0, 0, 0, 0, 0, 0]), ("a", values)]]))
    return forward_kinematics(asf, parse_amc(amc, asf), joints=("root", "a"), z_up=False)[0, 1]


# ------------------------------------------------------------------------------------------------
# conventions, on hand-checkable skeletons
# ------------------------------------------------------------------------------------------------
def test_euler_order_applies_first_letter_first():
    a = np.deg2rad([90.0, 90.0, 0.0])
    R = euler_matrix(a, "XYZ")
    # Rx(90) takes y to z, then Ry(90) takes z to x
    np.testing.assert_allclose(R @ [0, 1, 0], [1, 0, 0], atol=1e-12)


def test_fk_right_handed_rotation(tmp_path):
    np.testing.assert_allclose(_fk_one(tmp_path, [0, 0, 90]), [0, 1, 0], atol=1e-12)


def test_fk_dof_order_is_application_order(tmp_path):
    # rx then ry (as listed): Ry(90) Rx(90) y = x
    np.testing.assert_allclose(_fk_one(tmp_path, [90, 90, 0], direction=(0, 1, 0)), [1, 0, 0], atol=1e-12)
    # listed ry rx: Rx(90) Ry(90) y = z
    np.testing.assert_allclose(
        _fk_one(tmp_path, [90, 90], dof=("ry", "rx"), direction=(0, 1, 0)), [0, 0, 1], atol=1e-12
    )


def test_fk_axis_frame(tmp_path):
    # local x is global y (axis 0 0 90): rx 90 turns x about global y to -z
    np.testing.assert_allclose(_fk_one(tmp_path, [90], dof=("rx",), axis="0 0 90 XYZ"), [0, 0, -1], atol=1e-12)


def test_fk_z_up_and_metres(tmp_path):
    asf = parse_asf(_chain_asf(tmp_path, direction=(0, 1, 0)))
    assert asf.scale == pytest.approx(0.0254 / 0.45)
    amc = tmp_path / "up.amc"
    amc.write_text(_amc_text([[("root", [1, 2, 3, 0, 0, 0]), ("a", [0, 0, 0])]]))
    p = forward_kinematics(asf, parse_amc(amc, asf), joints=("root", "a"))[0]
    s = 0.0254 / 0.45
    np.testing.assert_allclose(p[0], np.array([1, -3, 2]) * s, atol=1e-12)  # (x, -z, y)
    np.testing.assert_allclose(p[1] - p[0], [0, 0, s], atol=1e-12)  # ASF +y is up


def test_amc_radians_comments_crlf_latin1(tmp_path):
    asf = parse_asf(_chain_asf(tmp_path), scale=1.0)
    amc = tmp_path / "rad.amc"
    # HDM05 files mix CRLF and LF endings and carry a Latin-1 path in the first comment
    amc.write_bytes(
        b"#!OML:ASF X:\\f\xfcr Bonn\\x.ASF\r\n:FULLY-SPECIFIED\r\n:RADIANS\r\n1\n"
        b"root 0 0 0 0 0 0 # trailing comment\r\n# a comment line\r\na 0 0 1.5707963267948966\r\n"
    )
    m = parse_amc(amc, asf)
    assert not m.degrees and m.fully_specified and isinstance(m, AmcMotion) and m["a"].shape == (1, 3)
    p = forward_kinematics(asf, m, joints=("root", "a"), z_up=False)[0, 1]
    np.testing.assert_allclose(p, [0, 1, 0], atol=1e-12)


# ------------------------------------------------------------------------------------------------
# malformed input
# ------------------------------------------------------------------------------------------------
def _synthetic_pair(tmp_path, n=4):
    asf_path = _mocap31_asf(tmp_path / "HDM_xx.asf")
    text = _amc_text(_mocap31_frames(n))
    return asf_path, text


def _expect_error(path: Path, asf, line: int, words: str):
    with pytest.raises(DataFormatError) as ei:
        parse_amc(path, asf)
    msg = str(ei.value)
    assert msg.startswith(f"{path}:{line}:"), msg
    assert path.name in msg and "expected" in msg and re.search(words, msg), msg
    assert "\n" not in msg


def _line_of(text: str, prefix: str, nth: int = 0) -> int:
    hits = [i for i, ln in enumerate(text.split("\n"), 1) if ln.startswith(prefix)]
    return hits[nth]


def test_bad_number(tmp_path):
    asf_path, text = _synthetic_pair(tmp_path)
    asf = parse_asf(asf_path)
    ln = _line_of(text, "ltibia ", 2)
    lines = text.split("\n")
    lines[ln - 1] = "ltibia 1.0 abc 3.0"
    p = tmp_path / "HDM_xx_bad_001_120.amc"
    p.write_text("\n".join(lines))
    _expect_error(p, asf, ln, "non-numeric value 'abc'")


def test_wrong_dof_count(tmp_path):
    asf_path, text = _synthetic_pair(tmp_path)
    asf = parse_asf(asf_path)
    ln = _line_of(text, "head ", 1)
    lines = text.split("\n")
    lines[ln - 1] = "head 1.0 2.0"
    p = tmp_path / "HDM_xx_dof_001_120.amc"
    p.write_text("\n".join(lines))
    _expect_error(p, asf, ln, "2 values; expected 3")


def test_truncated_file(tmp_path):
    asf_path, text = _synthetic_pair(tmp_path, n=3)
    asf = parse_asf(asf_path)
    cut = _line_of(text, "lhumerus ", 2)
    p = tmp_path / "HDM_xx_trunc_001_120.amc"
    p.write_text("\n".join(text.split("\n")[: cut - 1]) + "\n")
    frame3 = _line_of(text, "3")
    _expect_error(p, asf, frame3, "frame 3 .*no line for bone.*truncated")


def test_missing_bone_in_middle_frame(tmp_path):
    asf_path, text = _synthetic_pair(tmp_path, n=3)
    asf = parse_asf(asf_path)
    lines = text.split("\n")
    del lines[_line_of(text, "rfoot ", 1) - 1]
    p = tmp_path / "HDM_xx_miss_001_120.amc"
    p.write_text("\n".join(lines))
    _expect_error(p, asf, _line_of(text, "2"), "frame 2 .*rfoot")


def test_unknown_bone(tmp_path):
    asf_path, text = _synthetic_pair(tmp_path)
    asf = parse_asf(asf_path)
    ln = _line_of(text, "thorax ", 1)
    lines = text.split("\n")
    lines[ln - 1] = "tail 1 2 3"
    p = tmp_path / "HDM_xx_unk_001_120.amc"
    p.write_text("\n".join(lines))
    _expect_error(p, asf, ln, "unknown bone 'tail'")


def test_asf_missing_section(tmp_path):
    text = _chain_asf(tmp_path).read_text()
    p = tmp_path / "nohier.asf"
    p.write_text(text[: text.index(":hierarchy")])
    with pytest.raises(DataFormatError, match=r"nohier\.asf:\d+: no :hierarchy section.*expected"):
        parse_asf(p)


def test_asf_hierarchy_unknown_bone(tmp_path):
    text = _chain_asf(tmp_path).read_text().replace("    root a", "    root a\n    a b")
    p = tmp_path / "badhier.asf"
    p.write_text(text)
    ln = text.split("\n").index("    a b") + 1
    with pytest.raises(DataFormatError, match=rf"badhier\.asf:{ln}: hierarchy names unknown bone 'b'.*expected"):
        parse_asf(p)


def test_asf_bad_number(tmp_path):
    text = _chain_asf(tmp_path).read_text().replace("length 1.0", "length one")
    p = tmp_path / "badlen.asf"
    p.write_text(text)
    ln = text.split("\n").index("     length one") + 1
    with pytest.raises(DataFormatError, match=rf"badlen\.asf:{ln}: .*non-numeric value 'one'"):
        parse_asf(p)


# ------------------------------------------------------------------------------------------------
# sources on synthetic data
# ------------------------------------------------------------------------------------------------
def test_missing_root_raises(tmp_path):
    for cls in (Hdm05Source, CmuSource):
        with pytest.raises(DatasetRootError, match="expected"):
            cls(tmp_path / "nowhere", progress=False).load()
        with pytest.raises(DatasetRootError, match="no data files"):
            cls(tmp_path, progress=False).load()


def test_options_validated():
    with pytest.raises(ConfigError, match="downsample"):
        Hdm05Source(None, downsample=0)
    with pytest.raises(ConfigError, match="fps"):
        CmuSource(None, fps=-1)


def test_nan_frames_are_gap_filled(tmp_path):
    _mocap31_asf(tmp_path / "HDM_xx.asf")
    text = _amc_text(_mocap31_frames(30))
    lines = text.split("\n")
    ln = _line_of(text, "lowerback ", 10)
    lines[ln - 1] = "lowerback nan 0 0"
    amc = tmp_path / "HDM_xx_testClass_007_120.amc"
    amc.write_text("\n".join(lines))
    src = Hdm05Source(tmp_path, progress=False, downsample=1)
    (rec,) = src.load()
    assert (rec.label, rec.subject, rec.take, rec.fps, rec.skeleton) == ("testClass", "xx", "007", 120.0, "mocap31")
    assert rec.positions.shape == (30, 31, 3) and np.isfinite(rec.positions).all()
    assert rec.meta["missing_frames"] == 1 and rec.meta["filled_frames"] == 1
    # a second file of the same subject reuses the cached skeleton
    amc2 = tmp_path / "HDM_xx_testClass_008_120.amc"
    amc2.write_text(text)
    src.load()
    assert len(src._asf_cache) == 1


def test_downsample(tmp_path):
    _mocap31_asf(tmp_path / "HDM_xx.asf")
    (tmp_path / "HDM_xx_c_001_120.amc").write_text(_amc_text(_mocap31_frames(62)))
    (rec,) = Hdm05Source(tmp_path, progress=False, downsample=4).load()
    assert rec.fps == 30.0 and rec.n_frames == 16


def test_bad_hdm05_name(tmp_path):
    _mocap31_asf(tmp_path / "HDM_xx.asf")
    p = tmp_path / "HDM_xx_noTake.amc"
    p.write_text(_amc_text(_mocap31_frames(20)))
    with pytest.raises(DataFormatError, match="expected HDM_<subject>_<motionClass>_<take>_<fps>.amc"):
        Hdm05Source(tmp_path, progress=False).read_file(p)


def test_cmu_prefix_asf(tmp_path):
    _mocap31_asf(tmp_path / "dance.asf")
    _mocap31_asf(tmp_path / "d.asf")
    for stem in ("dance1", "dance2", "d7"):
        (tmp_path / f"{stem}.amc").write_text(_amc_text(_mocap31_frames(20)))
    recs = CmuSource(tmp_path, progress=False, fps=60).load()
    assert [(r.take, r.subject, r.label, r.fps) for r in recs] == [
        ("d7", "d", "d", 60.0), ("dance1", "dance", "dance", 60.0), ("dance2", "dance", "dance", 60.0)
    ]
    (tmp_path / "zzz.amc").write_text("")
    with pytest.raises(DataFormatError, match=r"zzz\.amc: no skeleton file"):
        CmuSource(tmp_path, progress=False).read_file(tmp_path / "zzz.amc")


def test_register():
    added = {}

    class _Reg:
        class sources:  # noqa: N801
            @staticmethod
            def add(name, obj, **kw):
                added[name] = obj

    register(_Reg())
    assert added == {"hdm05": Hdm05Source, "cmu": CmuSource}


# ------------------------------------------------------------------------------------------------
# real data
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def hdm05(shared_data):
    t = time.perf_counter()
    recs = Hdm05Source(shared_data / "hdm05", progress=False).load()
    elapsed = time.perf_counter() - t
    print(f"\nloaded {len(recs)} HDM05 motions in {elapsed:.1f} s")
    return recs


@pytest.fixture(scope="module")
def hdm05_asf(shared_data):
    return {s: parse_asf(shared_data / "hdm05" / f"HDM_{s}.asf") for s in ("bd", "bk", "dg")}


def _by(recs, label, subject=None):
    return [r for r in recs if r.label == label and (subject is None or r.subject == subject)]


def test_hdm05_all(hdm05):
    assert len(hdm05) == 188
    assert {r.label for r in hdm05} == HDM05_CLASSES
    assert {r.subject for r in hdm05} == {"bd", "bk", "dg"}
    assert {r.fps for r in hdm05} == {120.0} and {r.skeleton for r in hdm05} == {"mocap31"}
    assert len({r.key for r in hdm05}) == 188
    assert all(r.positions.shape[1:] == (31, 3) and np.isfinite(r.positions).all() for r in hdm05)


def test_asf_parsed(hdm05_asf):
    asf = hdm05_asf["bd"]
    assert asf.scale == pytest.approx(0.056444, abs=1e-6)
    assert asf.root.order == ("TX", "TY", "TZ", "RX", "RY", "RZ") and asf.root.axis == "XYZ"
    assert len(asf.bones) == 30 and len(asf.animated_bones()) == 28
    assert asf.bones["lfemur"].dof == ("rx", "ry", "rz") and asf.bones["lclavicle"].dof == ("ry", "rz")
    assert asf.bones["lfemur"].length_m == pytest.approx(7.34031 * 0.0254 / 0.45)
    np.testing.assert_allclose(asf.bones["lfemur"].axis, np.deg2rad([0, 0, 20]))
    assert asf.parents["lthumb"] == "lwrist" and asf.children["thorax"] == ["lowerneck", "lclavicle", "rclavicle"]


def test_hdm05_bones_rigid_and_match_asf(hdm05, hdm05_asf):
    bones = MOCAP31.bones()
    for subject, asf in hdm05_asf.items():
        expected = np.array([asf.bones[MOCAP31.joints[j]].length_m for _, j in bones])
        for r in (r for r in hdm05 if r.subject == subject):
            lengths = MOCAP31.bone_lengths(r.positions.astype(np.float64))
            assert np.abs(lengths - expected).max() < 1e-4, r.key


def test_hdm05_symmetric_and_height(hdm05, hdm05_asf):
    for subject, asf in hdm05_asf.items():
        for name in ("hipjoint", "femur", "tibia", "foot", "clavicle", "humerus", "radius"):
            left, right = asf.bones["l" + name].length_m, asf.bones["r" + name].length_m
            # the subjects' own calibrations differ by up to 13 % (bk radius, dg clavicle)
            assert abs(left - right) < 0.15 * max(left, right), (subject, name)
        stand = _by(hdm05, "squat1Reps", subject)[0].positions[0]
        ankles = stand[[J("ltibia"), J("rtibia")], 2].mean()
        assert 1.4 < stand[J("head"), 2] - ankles < 2.0, subject
        assert stand[J("head"), 2] > stand[J("root"), 2] + 0.4
        feet = stand[[J("lfoot"), J("rfoot"), J("ltoes"), J("rtoes")], 2]
        assert np.all(np.abs(feet) < 0.15), feet
        shared = to_shared(_by(hdm05, "squat1Reps", subject)[0].positions, MOCAP31)
        assert 1.3 < body_height(shared) < 2.0


def test_hdm05_jog_moves(hdm05):
    for r in _by(hdm05, "jogLeftCircle4StepsRstart"):
        root = r.positions[:, J("root")]
        travel = np.ptp(root[:, :2], axis=0)
        assert travel.max() > 1.0, (r.key, travel)
        assert np.ptp(root[:, 2]) < 0.4, r.key  # a jog keeps the pelvis height


def test_hdm05_shared_skeleton(hdm05):
    s = to_shared(hdm05[0].positions[:1], MOCAP31)[0]
    j = SHARED.index
    width = np.linalg.norm(s[j("shoulder_l")] - s[j("shoulder_r")])
    assert 0.25 < width < 0.5, width
    for side in "lr":
        upper = np.linalg.norm(s[j(f"shoulder_{side}")] - s[j(f"elbow_{side}")])
        fore = np.linalg.norm(s[j(f"elbow_{side}")] - s[j(f"wrist_{side}")])
        assert 0.2 < upper < 0.4 and 0.15 < fore < 0.35, (upper, fore)
    # handedness: with z up, the left shoulder lies on the left of the direction the feet point
    frame = hdm05[0].positions[0]
    fwd = (frame[J("ltoes")] - frame[J("ltibia")]) + (frame[J("rtoes")] - frame[J("rtibia")])
    fwd[2] = 0.0
    left = np.cross([0.0, 0.0, 1.0], fwd)
    assert left @ (s[j("shoulder_l")] - s[j("shoulder_r")]) > 0
    assert left @ (s[j("hip_l")] - s[j("hip_r")]) > 0


def test_hdm05_downsample_real(shared_data):
    f = sorted((shared_data / "hdm05").glob("HDM_bd_squat1Reps_*.amc"))[:2]
    full = Hdm05Source(shared_data / "hdm05", progress=False).load(f)
    half = Hdm05Source(shared_data / "hdm05", progress=False, downsample=2).load(f)
    for a, b in zip(full, half):
        assert b.fps == 60.0
        np.testing.assert_array_equal(a.positions[::2], b.positions)


def test_cmu_all(shared_data):
    root = shared_data / "cmu-mocap"
    recs = CmuSource(root, progress=False).load()
    assert [r.take for r in recs] == ["backflip", "charleston1", "charleston2", "lambada", "pirouette", "zombie"]
    for r in recs:
        expected_asf = "charleston" if r.take.startswith("charleston") else r.take
        assert r.subject == expected_asf and r.meta["asf"] == str(root / f"{expected_asf}.asf")
        assert r.label == expected_asf and r.fps == 120.0
        asf = parse_asf(root / f"{expected_asf}.asf")
        expected = np.array([asf.bones[MOCAP31.joints[j]].length_m for _, j in MOCAP31.bones()])
        assert np.abs(MOCAP31.bone_lengths(r.positions.astype(np.float64)) - expected).max() < 1e-4
        first = r.positions[0]
        assert first[J("head"), 2] > first[J("root"), 2] or r.take == "backflip"
        assert np.abs(first[[J("ltoes"), J("rtoes")], 2]).max() < 0.25, r.take
