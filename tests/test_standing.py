"""Standing physics in DART: a free-standing NAO on a ground plane stands still, topples when pushed
past its support, and reports falls, tilt, foot slip and tracking error."""
import json

import numpy as np
import pytest
import torch

torch.set_num_threads(1)
pytest.importorskip("dartpy", reason="dartpy (DART 6.x) is not installed")

from haul.playback.dart import DartPlayback  # noqa: E402
from haul.playback.standing import NEUTRAL_STANCE  # noqa: E402
from haul.robots.nao import NaoRobot  # noqa: E402

FPS = 30.0


@pytest.fixture(scope="module")
def robot():
    return NaoRobot()


def hold(robot, seconds, changes=None, ramp_s=0.2):
    """The neutral stance for ``seconds``; ``changes`` (joint -> angle) reached linearly in ``ramp_s``."""
    T = int(round(seconds * FPS))
    base = np.array([NEUTRAL_STANCE[j] for j in robot.joint_names])
    q = np.repeat(base[None], T, axis=0)
    s = np.clip(np.arange(T) / (ramp_s * FPS), 0, 1)
    for j, v in (changes or {}).items():
        k = robot.joint_names.index(j)
        q[:, k] = base[k] + s * (v - base[k])
    return q


def test_neutral_stance_stands_still(robot):
    q = hold(robot, 3.0)
    res = DartPlayback().play(robot, q, FPS)
    m = res.metrics
    b = m["balance"]
    assert m["mode"] == "standing" and not m["fixed_torso"]
    assert m["fell"] is False and b["fall_reason"] is None
    assert m["max_torso_tilt_deg"] < 1.0
    assert m["foot_slip_m"] < 1e-3 and m["balance"]["foot_drift_m"] < 1e-3
    assert b["pelvis_height_min_m"] > 0.98 * b["pelvis_height_start_m"] > 0.2
    assert m["tracking_error"]["max_rad"] < 1e-3
    assert b["simulated_frames"] == q.shape[0]
    base = res.base
    assert base.shape == (q.shape[0], 6) and np.ptp(base[:, 3:5], axis=0).max() < 1e-3  # it did not wander
    json.dumps(m)


def test_leaning_far_forward_fast_topples(robot):
    q = hold(robot, 1.5, {"LAnklePitch": -1.0, "RAnklePitch": -1.0})
    m = DartPlayback().play(robot, q, FPS).metrics
    assert m["fell"] is True and "tilt" in m["balance"]["fall_reason"]
    assert m["max_torso_tilt_deg"] > 45
    assert m["balance"]["simulated_frames"] < q.shape[0]  # stopped at the fall
    # without stopping, the robot ends on the ground: the pelvis drops below half its start height
    b = DartPlayback(stop_on_fall=False, fall_tilt_deg=180).play(robot, q, FPS).metrics["balance"]
    assert b["fell"] and "pelvis" in b["fall_reason"]
    assert b["pelvis_height_min_m"] < 0.5 * b["pelvis_height_start_m"]


def test_a_slow_small_bend_is_no_fall_and_fixed_mode_cannot_see_falls(robot):
    q = hold(robot, 1.5, {"LHipPitch": -0.6, "RHipPitch": -0.6}, ramp_s=1.0)
    m = DartPlayback().play(robot, q, FPS).metrics
    assert m["fell"] is False and 3 < m["max_torso_tilt_deg"] < 20
    q = hold(robot, 1.0, {"LAnklePitch": -1.0, "RAnklePitch": -1.0})
    m = DartPlayback(mode="fixed").play(robot, q, FPS).metrics
    assert "fell" not in m and m["fixed_torso"]


def test_options_are_checked():
    with pytest.raises(ValueError, match="mode: 'velocity' is now called 'fixed'"):
        DartPlayback(mode="velocity")
    for kw, key in ((dict(friction=-1), "friction"), (dict(fall_tilt_deg=0), "fall_tilt_deg"),
                    (dict(fall_height_ratio=2), "fall_height_ratio"), (dict(lead_in="x"), "lead_in")):
        with pytest.raises(ValueError, match=key):
            DartPlayback(**kw)


def test_render_of_a_standing_playback(robot, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    res = DartPlayback(render=True, max_frames=4, lead_in=0.2, settle=0.0).play(
        robot, hold(robot, 0.4), FPS, gif_path=tmp_path / "stand.gif")
    assert res.metrics["render"]["renderer"] == "matplotlib" and res.gif.is_file()
    assert res.metrics["timing"]["render_s"] > 0


@pytest.mark.slow
def test_app_renders_the_standing_playback(tmp_path, monkeypatch):
    """playback.render=true makes the robot stage write robot/<class>_dart.gif."""
    from tests.test_app import haul

    monkeypatch.delenv("DISPLAY", raising=False)
    haul("task=imitate", "action=squat", "playback.render=true", "playback.max_frames=5", "trajectory.plot_classes=0",
         "dataset.options.n_subjects=3", "dataset.options.n_reps=2", "dataset.classes=[squat,wave_right]",
         f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    pb = m["robot"]["classes"]["squat"]["playback"]
    assert pb["render"]["renderer"] == "matplotlib" and (tmp_path / "run" / "robot" / "squat_dart.gif").is_file()
    assert "fell" in pb and isinstance(m["robot"]["falls"], list)


def test_legs_turning_against_planted_feet_make_them_slip(robot):
    # HipYawPitch turns both legs outwards: two flat feet cannot follow without sliding
    q = hold(robot, 1.5, {"LHipYawPitch": -0.6, "RHipYawPitch": -0.6}, ramp_s=0.3)
    m = DartPlayback().play(robot, q, FPS).metrics
    assert m["fell"] is False
    assert m["foot_slip_m"] > 0.01 and m["balance"]["foot_drift_m"] > 0.01
