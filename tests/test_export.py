"""Files a real NAO can run: NAOqi angleInterpolation JSON and CSV."""
import csv as stdlib_csv
import json
import warnings

import numpy as np
import pytest

from haul.errors import DataFormatError
from haul.robots import export
from haul.robots.nao import JOINTS, LIMITS

FPS = 25.0


def trajectory(T=40, span=(0.1, 0.9), seed=0):
    rng = np.random.default_rng(seed)
    lo = np.array([LIMITS[j][0] for j in JOINTS])
    hi = np.array([LIMITS[j][1] for j in JOINTS])
    t = np.arange(T) / FPS
    u = span[0] + (span[1] - span[0]) * 0.5 * (1 + np.sin(2 * np.pi * 0.7 * t[:, None] + rng.uniform(0, 6, len(JOINTS))))
    q = lo + (hi - lo) * u
    q[:, JOINTS.index("RHipYawPitch")] = q[:, JOINTS.index("LHipYawPitch")]
    return q


def test_naoqi_json_round_trips_exactly(tmp_path):
    q = trajectory()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an in-limit, coupled trajectory raises no warning
        p = export.naoqi_json(tmp_path / "t.json", JOINTS, q, FPS, metadata={"class": "squat"})
    d = export.load_naoqi_json(p)
    assert d["names"] == list(JOINTS) and d["isAbsolute"] is True
    assert np.array_equal(d["q"], q)  # bit-exact floats
    assert d["angleLists"] == [[float(v) for v in q[:, k]] for k in range(len(JOINTS))]
    for tl in d["timeLists"]:
        assert len(tl) == q.shape[0] and tl[0] > 0 and all(b > a for a, b in zip(tl, tl[1:]))
    np.testing.assert_allclose(np.diff(d["times"]), 1 / FPS)
    assert d["times"][0] == 1.0 and d["fps"] == FPS and d["frames"] == q.shape[0]
    assert d["metadata"]["class"] == "squat" and d["metadata"]["checks"]["clipped"] == 0
    raw = json.loads(p.read_text())
    assert set(raw) >= {"names", "angleLists", "timeLists", "isAbsolute"}
    assert not list(tmp_path.glob(".*"))  # atomic write leaves no temporary file


def test_every_angle_within_limits_and_coupled(tmp_path):
    q = trajectory(span=(-0.2, 1.2))
    q[:, JOINTS.index("RHipYawPitch")] += 0.05
    with pytest.warns(export.LimitWarning) as rec:
        p = export.naoqi_json(tmp_path / "t.json", JOINTS, q, FPS)
    msgs = " ".join(str(w.message) for w in rec)
    assert "outside their joint limits" in msgs and "RHipYawPitch must equal LHipYawPitch" in msgs
    d = export.load_naoqi_json(p)
    for name, angles in zip(d["names"], d["angleLists"]):
        lo, hi = LIMITS[name]
        assert min(angles) >= lo and max(angles) <= hi, name
    assert d["angleLists"][JOINTS.index("RHipYawPitch")] == d["angleLists"][JOINTS.index("LHipYawPitch")]
    chk = d["metadata"]["checks"]
    assert chk["clipped"] > 0 and chk["coupling_fixed"]["RHipYawPitch"] > 0.04


def test_raise_instead_of_clip(tmp_path):
    q = trajectory()
    k = JOINTS.index("LElbowRoll")
    q[7, k] = 0.5  # LElbowRoll is at most -0.0349
    with pytest.raises(ValueError, match="LElbowRoll at frame 7"):
        export.naoqi_json(tmp_path / "t.json", JOINTS, q, FPS, on_limit="raise")
    q = trajectory()
    q[:, JOINTS.index("RHipYawPitch")] += 0.1
    with pytest.raises(ValueError, match="RHipYawPitch must equal LHipYawPitch"):
        export.csv(tmp_path / "t.csv", JOINTS, q, FPS, on_coupling="raise")
    assert not (tmp_path / "t.json").exists() and not (tmp_path / "t.csv").exists()


def test_bad_inputs(tmp_path):
    q = trajectory(T=5)
    q[2, 3] = np.nan
    with pytest.raises(ValueError, match=rf"frame 2, joint '{JOINTS[3]}'"):
        export.naoqi_json(tmp_path / "t.json", JOINTS, q, FPS)
    with pytest.raises(ValueError, match="shape"):
        export.naoqi_json(tmp_path / "t.json", JOINTS[:3], trajectory(T=5), FPS)
    with pytest.raises(ValueError, match="start_time"):
        export.naoqi_json(tmp_path / "t.json", JOINTS, trajectory(T=5), FPS, start_time=0)
    with pytest.raises(ValueError, match="without limits"):
        export.naoqi_json(tmp_path / "t.json", ["HeadYaw", "Tail"], np.zeros((3, 2)), FPS)
    with pytest.raises(ValueError, match="fps"):
        export.csv(tmp_path / "t.csv", JOINTS, trajectory(T=5), -1)


def test_subset_of_joints_and_custom_limits(tmp_path):
    names = ["HeadYaw", "LShoulderPitch"]
    q = np.array([[0.0, 0.5], [0.1, 0.6], [0.2, 3.0]])
    with pytest.warns(export.LimitWarning):
        d = export.load_naoqi_json(export.naoqi_json(tmp_path / "t.json", names, q, 10.0, start_time=0.5,
                                                     limits={"HeadYaw": (-1, 1), "LShoulderPitch": (-1, 1)}))
    assert d["angleLists"][1] == [0.5, 0.6, 1.0] and d["timeLists"][0] == [0.5, 0.6, 0.7]


def test_csv_parses(tmp_path):
    q = trajectory(T=12)
    p = export.csv(tmp_path / "t.csv", JOINTS, q, FPS)
    with open(p, newline="") as fh:
        rows = list(stdlib_csv.reader(fh))
    assert rows[0] == ["time", *JOINTS] and len(rows) == 13 and all(len(r) == 27 for r in rows)
    names, times, q2 = export.load_csv(p)
    assert names == list(JOINTS) and np.array_equal(q2, q)
    np.testing.assert_allclose(times, np.arange(12) / FPS)
    assert times[0] == 0.0


def test_load_rejects_malformed_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(DataFormatError, match="not JSON"):
        export.load_naoqi_json(bad)
    bad.write_text(json.dumps({"names": ["HeadYaw"], "angleLists": [[0.0, 0.1]], "timeLists": [[0.0, 0.1]],
                               "isAbsolute": True}))
    with pytest.raises(DataFormatError, match="start above 0"):
        export.load_naoqi_json(bad)
    bad.write_text(json.dumps({"names": ["HeadYaw"], "angleLists": [[0.0]]}))
    with pytest.raises(DataFormatError, match="missing"):
        export.load_naoqi_json(bad)
    c = tmp_path / "bad.csv"
    c.write_text("time,HeadYaw\n0.0,0.1\n0.04\n")
    with pytest.raises(DataFormatError, match=":3"):
        export.load_csv(c)


def test_export_after_ik_and_playback(tmp_path):
    """The main job's path: IK angles (float32 tensor) -> files; times and limits hold."""
    torch = pytest.importorskip("torch")
    from haul.robots.nao import NaoRobot

    torch.set_num_threads(1)
    r = NaoRobot()
    q = r.clamp(torch.as_tensor(trajectory(T=8), dtype=torch.float32))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", export.LimitWarning)  # float32 rounding at a limit
        d = export.load_naoqi_json(export.naoqi_json(tmp_path / "ik.json", r.joint_names, q, FPS))
    lo, hi = r.lower.double().numpy(), r.upper.double().numpy()
    assert np.all(d["q"] >= lo - 1e-6) and np.all(d["q"] <= hi + 1e-6)
    assert all(LIMITS[n][0] <= v <= LIMITS[n][1] for n, a in zip(d["names"], d["angleLists"]) for v in a)
