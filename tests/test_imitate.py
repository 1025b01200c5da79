"""task=imitate and the trajectory stage of the main job, end to end."""
import json

import numpy as np
import pytest
import torch
from PIL import Image

from haul.model_io import save_tensors
from tests.test_app import haul

SMALL = ["dataset.options.n_subjects=3", "dataset.options.n_reps=2", "dataset.classes=[squat,wave_right,sit_down]"]


@pytest.fixture(scope="module")
def imitate_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("imitate")
    haul("task=imitate", f"hydra.run.dir={tmp / 'run'}", "trajectory.plot_classes=1", *SMALL, cwd=tmp)
    return tmp / "run"


def test_outputs_for_every_class(imitate_run):
    m = json.loads((imitate_run / "metrics.json").read_text())
    t = m["trajectory"]
    assert set(t["classes"]) == {"squat", "wave_right", "sit_down"}
    for c, v in t["classes"].items():
        assert v["n_demos"] == 6 and np.isfinite(v["final_inverse_log_likelihood"])
        assert v["update_ms_median"] > 0
        g = np.load(imitate_run / "trajectories" / f"{c}.npz")
        L = g["times"].shape[0]
        assert g["xi_mean"].shape == (L, 10, 3) and g["xi_cov"].shape == (L, 10, 3, 3)
        assert g["joints"].shape == (L, 16, 3) and np.isfinite(g["joints"]).all()
        meta = json.loads((imitate_run / "trajectories" / f"{c}.json").read_text())
        assert meta["class"] == c and meta["arrays"]["joints"] == [L, 16, 3]
    gif = Image.open(imitate_run / "trajectories" / "sit_down.gif")
    assert gif.n_frames > 10
    assert (imitate_run / "trajectories" / "sit_down_gmr.png").is_file()
    assert not (imitate_run / "trajectories" / "squat.gif").exists()  # plot_classes=1
    for f in ("generalisation.json", "generalisation.png", "generalisation_average.png", "trajectories.pt"):
        assert (imitate_run / f).stat().st_size > 100


def test_generated_squat_lowers_the_hips(imitate_run):
    """The generated joints are a squat: the ankles rise relative to the root mid-way."""
    j = np.load(imitate_run / "trajectories" / "squat.npz")["joints"]
    from haul.skeleton.models import SHARED

    drop = j[:, SHARED.index("ankle_l"), 2]  # root at the origin: ankle height = -(leg reach)
    assert drop[len(drop) // 2] - drop[0] > 0.05


def test_saved_models_regenerate_one_action(imitate_run, tmp_path):
    run = tmp_path / "again"
    haul("task=imitate", f"model={imitate_run / 'trajectories.pt'}", "action=squat", f"hydra.run.dir={run}",
         "trajectory.plot_classes=0", *SMALL, cwd=tmp_path)
    a = np.load(imitate_run / "trajectories" / "squat.npz")["joints"]
    b = np.load(run / "trajectories" / "squat.npz")["joints"]
    np.testing.assert_allclose(a, b, atol=1e-5)
    assert sorted(p.name for p in (run / "trajectories").glob("*.npz")) == ["squat.npz"]


def test_unknown_action_lists_the_known_ones(imitate_run, tmp_path):
    p = haul("task=imitate", f"model={imitate_run / 'trajectories.pt'}", "action=moonwalk", *SMALL,
             cwd=tmp_path, check=False)
    assert p.returncode == 2 and "moonwalk" in p.stderr and "known: sit_down, squat, wave_right" in p.stderr


def test_wrong_model_file_says_so(imitate_run, tmp_path):
    bad = tmp_path / "bad.pt"
    save_tensors(bad, {"format": "haul-trajectories", "version": 99, "encoder": "gmm"})
    p = haul("task=imitate", f"model={bad}", *SMALL, cwd=tmp_path, check=False)
    assert p.returncode == 2 and "version 99" in p.stderr
    other = tmp_path / "other.pt"
    save_tensors(other, {"format": "haul-trajectories", "version": 2, "encoder": "hmm", "config": {}, "models": {},
                         "anchors": {}, "bone_lengths": [], "n_demos": {}})
    p = haul("task=imitate", f"model={other}", *SMALL, cwd=tmp_path, check=False)
    assert p.returncode == 2 and "'hmm'" in p.stderr
    p = haul("task=imitate", f"model={imitate_run / 'generalisation.json'}", *SMALL, cwd=tmp_path, check=False)
    assert p.returncode == 2 and "not a haul trajectory file" in p.stderr


def test_robot_stage_outputs(imitate_run):
    """The default robot (nao) and playback (dart) turn every generated class into robot files."""
    from haul.robots.export import load_naoqi_json
    from haul.robots.nao import LIMITS

    m = json.loads((imitate_run / "metrics.json").read_text())
    r = m["robot"]
    assert r["name"] == "nao" and r["playback"] == "dart" and r["ik_violations_after"] == 0
    assert r["ik_error_after_mean_m"] <= r["ik_error_before_mean_m"]
    for c, v in r["classes"].items():
        assert v["ik"]["violations_after"] == 0
        assert v["playback"]["frames"] == v["frames"]
        j = load_naoqi_json(imitate_run / "robot" / f"{c}_naoqi.json")
        assert len(j["names"]) == 26 and all(len(a) == v["frames"] for a in j["angleLists"])
        for name, angles in zip(j["names"], j["angleLists"]):
            lo, hi = LIMITS[name]
            assert lo - 1e-6 <= min(angles) and max(angles) <= hi + 1e-6
        assert (imitate_run / "robot" / f"{c}.csv").is_file()
        f = v["feasibility"]  # a standing NAO can do it: the gate passed, or the class is flagged
        assert f["ok"] or f["flags"]
        assert j["metadata"]["feasibility"]["ok"] == f["ok"]
    assert Image.open(imitate_run / "robot" / "sit_down.gif").n_frames > 10
