"""DART playback of NAO joint trajectories, and the robot GIF."""
import json
import shutil
import subprocess
import time

import numpy as np
import pytest
import torch

torch.set_num_threads(1)

dartpy = pytest.importorskip("dartpy", reason="dartpy (DART 6.x) is not installed")

from haul.playback.dart import DartPlayback, PlaybackResult, URDFError, load_skeleton  # noqa: E402
from haul.robots.nao import NaoRobot  # noqa: E402
from haul.robots.plots import robot_gif  # noqa: E402

FPS = 30.0


@pytest.fixture(scope="module")
def robot():
    return NaoRobot()


def smooth(robot, T=60, fps=FPS, span=(0.2, 0.8), freq=0.5):
    """Joint trajectory inside the limits, starting at rest: lo + (hi-lo)(a + b(1-cos))."""
    lo, hi = robot.lower.double().numpy(), robot.upper.double().numpy()
    t = np.arange(T) / fps
    a, b = span[0], (span[1] - span[0]) / 2
    return lo + (hi - lo) * (a + b * (1 - np.cos(2 * np.pi * freq * t[:, None])))


def test_kinematic_replay_is_exact(robot):
    q = smooth(robot)
    res = DartPlayback(mode="kinematic").play(robot, q, FPS)
    assert isinstance(res, PlaybackResult)
    assert res.reached.shape == q.shape and res.joint_names == list(robot.joint_names)
    np.testing.assert_allclose(res.reached, q, atol=1e-12, rtol=0)
    m = res.metrics
    assert m["tracking_error"]["max_rad"] < 1e-12
    assert m["limit_violations"]["count"] == 0 and m["commanded_limit_violations"]["count"] == 0
    assert m["fk_check"]["max_m"] < 1e-5  # DART's FK agrees with pytorch-kinematics (float32)
    assert m["frames"] == q.shape[0] and m["mode"] == "kinematic"
    assert json.loads(json.dumps(m)) == res.to_dict()


def test_velocity_mode_tracks_within_tolerance(robot):
    q = smooth(robot)
    res = DartPlayback(mode="fixed", time_step=0.005).play(robot, q, FPS)
    m = res.metrics
    # servo actuators, gravity on, effort limits from the URDF: a smooth in-limit motion from rest
    # is tracked to well under a milliradian (measured ~3e-11 rad with dartpy 6.20.0)
    assert m["tracking_error"]["max_rad"] < 1e-3, m["tracking_error"]
    assert m["tracking_error"]["mean_rad"] < 1e-4
    assert m["limit_violations"]["count"] == 0
    assert m["coupling"]["RHipYawPitch"]["max_diff_rad"] < 1e-6
    assert m["steps"] == (q.shape[0] - 1) * m["steps_per_frame"]
    assert m["time_step"] <= 0.005 and abs(m["time_step"] * m["steps_per_frame"] * FPS - 1) < 1e-12
    assert set(m["tracking_error"]["per_joint"]) == set(robot.joint_names)
    assert {"load_s", "play_s", "total_s", "realtime_factor"} <= set(m["timing"])
    json.dumps(m)


def test_velocity_limits_show_as_tracking_error(robot):
    q = smooth(robot, freq=3.0)  # far above NAO's joint speeds
    res = DartPlayback(mode="fixed").play(robot, q, FPS)
    m = res.metrics
    assert m["velocity_limits"]["count"] > 0 and m["saturated_commands"] > 0
    assert m["tracking_error"]["max_rad"] > 0.01
    assert m["limit_violations"]["count"] == 0


def test_ideal_velocity_actuator_and_mimic_coupling(robot):
    q = smooth(robot)
    m = DartPlayback(mode="fixed", actuator="velocity", gravity=False).play(robot, q, FPS).metrics
    assert m["tracking_error"]["max_rad"] < 1e-9
    m = DartPlayback(mode="fixed", coupling="mimic").play(robot, q, FPS).metrics
    lag = m["coupling"]["RHipYawPitch"]["max_diff_rad"]
    assert m["coupling"]["RHipYawPitch"]["dart_mimic"] and 0 < lag < 0.05
    assert m["tracking_error"]["worst_joint"] == "RHipYawPitch"


@pytest.mark.parametrize("kw", [dict(mode="kinematic"), dict(mode="fixed"), dict(mode="fixed", actuator="velocity")])
def test_limits_are_enforced(robot, kw):
    lo, hi = robot.lower.double().numpy(), robot.upper.double().numpy()
    q = smooth(robot, span=(-0.1, 1.1))  # 10 % of the range beyond both limits
    res = DartPlayback(**kw).play(robot, q, FPS)
    m = res.metrics
    assert m["commanded_limit_violations"]["count"] > 0
    assert m["limit_violations"]["count"] == 0, m["limit_violations"]
    assert np.all(res.reached >= lo - 1e-3) and np.all(res.reached <= hi + 1e-3)
    assert m["tracking_error"]["max_rad"] > 0.05  # the part beyond the limits is not reached


def test_dofs_are_mapped_by_name(robot):
    joints = ["RElbowRoll", "HeadYaw", "LKneePitch", "LShoulderRoll"]
    sub = NaoRobot(joints=joints)
    q = smooth(sub, T=20)
    res = DartPlayback(mode="kinematic").play(sub, q, FPS)
    np.testing.assert_allclose(res.reached, q, atol=1e-12, rtol=0)
    assert res.joint_names == joints
    assert res.metrics["fk_check"]["max_m"] < 1e-5  # held joints take the robot's defaults in DART too


def test_nan_names_frame_and_joint(robot):
    q = smooth(robot, T=10)
    j = robot.joint_names.index("LElbowYaw")
    q[3, j] = np.nan
    with pytest.raises(ValueError, match=r"frame 3 .*'LElbowYaw'"):
        DartPlayback().play(robot, q, FPS)


def test_bad_inputs(robot):
    with pytest.raises(ValueError, match="shape"):
        DartPlayback().play(robot, np.zeros((5, 3)), FPS)
    with pytest.raises(ValueError, match="fps"):
        DartPlayback().play(robot, smooth(robot, T=5), 0)
    for kw, key in ((dict(mode="dynamic"), "mode"), (dict(time_step=0), "time_step"),
                    (dict(actuator="torque"), "actuator"), (dict(coupling="x"), "coupling")):
        with pytest.raises(ValueError, match=key):
            DartPlayback(**kw)


class _Stub:
    def __init__(self, urdf, joints=("HeadYaw",)):
        self.urdf = urdf
        self.joint_names = list(joints)
        self.limits = {j: (-1.0, 1.0) for j in joints}


def test_bad_urdf_is_a_clear_error(robot):
    with pytest.raises(URDFError, match="not well-formed XML"):
        DartPlayback().play(_Stub("<robot name='x'><link name='a'></robot"), np.zeros((2, 1)), FPS)
    with pytest.raises(URDFError, match="<robot>"):
        load_skeleton("<model/>")
    broken = "<robot name='x'><joint name='j' type='revolute'><parent link='a'/><child link='b'/></joint></robot>"
    with pytest.raises(URDFError, match="DART could not"):
        DartPlayback().play(_Stub(broken), np.zeros((2, 1)), FPS)
    with pytest.raises(ValueError, match="not in the URDF"):
        DartPlayback().play(_Stub(robot.urdf, joints=("HeadYaw", "Tail")), np.zeros((2, 2)), FPS)
    assert issubclass(URDFError, ValueError)


def test_registered_and_built_from_config():
    from haul.errors import ConfigError
    from haul.playback import register
    from haul.registry import Registries

    reg = Registries()
    register(reg)
    p = reg.playback.create({"name": "dart", "mode": "kinematic", "time_step": 0.002}, "playback")
    assert isinstance(p, DartPlayback) and p.mode == "kinematic" and p.time_step == 0.002
    with pytest.raises(ConfigError, match="mode"):
        reg.playback.create({"name": "dart", "mode": "fast"}, "playback")


def test_packaged_config_matches_defaults():
    from pathlib import Path

    import yaml

    import haul

    cfg = yaml.safe_load((Path(haul.__file__).parent / "config" / "playback" / "dart.yaml").read_text())
    cfg.pop("defaults")
    assert DartPlayback(**cfg).config() == {**DartPlayback().config(), "render_size": [480, 480]}


def _frames(path):
    from PIL import Image

    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames


def test_robot_gif(robot, tmp_path):
    q = smooth(robot, T=90)
    human = robot.forward(torch.as_tensor(q, dtype=torch.float32)).numpy() / 0.58
    t0 = time.perf_counter()
    p = robot_gif(tmp_path / "robot.gif", robot, q, human, FPS, "test")
    assert time.perf_counter() - t0 < 20
    assert _frames(p) == 60 and p.stat().st_size < 400_000
    p1 = robot_gif(tmp_path / "solo.gif", robot, q[:10], None, FPS, "")
    assert _frames(p1) == 10
    with pytest.raises(ValueError, match="frames"):
        robot_gif(tmp_path / "x.gif", robot, q, human[:5], FPS)
    assert not (tmp_path / "x.gif").exists()


def test_render_falls_back_to_matplotlib_without_display(robot, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    q = smooth(robot, T=12)
    res = DartPlayback(mode="kinematic", render=True, max_frames=6).play(robot, q, FPS, gif_path=tmp_path / "pb.gif")
    r = res.metrics["render"]
    assert r["renderer"] == "matplotlib" and "DISPLAY" in r["reason"]
    assert res.gif == tmp_path / "pb.gif" and _frames(res.gif) == 6


@pytest.mark.skipif(shutil.which("Xvfb") is None,
                    reason="Xvfb is not installed (Debian: apt-get install xvfb); DART's viewer needs a display")
def test_dart_viewer_under_xvfb(robot, tmp_path, monkeypatch):
    display = ":97"
    proc = subprocess.Popen(["Xvfb", display, "-screen", "0", "640x640x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        if proc.poll() is not None:
            pytest.skip(f"Xvfb {display} did not start (exit {proc.returncode})")
        monkeypatch.setenv("DISPLAY", display)
        q = smooth(robot, T=8)
        res = DartPlayback(mode="kinematic", render=True, max_frames=4, render_size=(240, 240)).play(
            robot, q, FPS, gif_path=tmp_path / "viewer.gif")
        r = res.metrics["render"]
        assert r["renderer"] == "dart-viewer", r
        assert _frames(res.gif) == 4
    finally:
        proc.terminate()
        proc.wait(timeout=10)
