"""The Hydra app end to end, as a user runs it (subprocess, from another folder)."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def haul(*args, cwd, env=None, check=True):
    e = dict(os.environ, HYDRA_FULL_ERROR="0")
    e.pop("HAUL_CONFIG_DIR", None)
    e.update(env or {})
    p = subprocess.run([sys.executable, "-m", "haul", *args], cwd=cwd, env=e, capture_output=True, text=True, timeout=600)
    if check and p.returncode != 0:
        raise AssertionError(f"haul {' '.join(args)} exited {p.returncode}\nstdout:\n{p.stdout}\nstderr:\n{p.stderr}")
    return p


def test_list_shows_every_registry(tmp_path):
    out = haul("task=list", cwd=tmp_path).stdout
    for kind in ("sources", "skeletons", "features", "aligners", "encoders", "classifiers", "robots", "playback"):
        assert f"{kind} (config group:" in out
    for name in ("synthetic", "msr", "msr_action3d", "utkinect", "ntu_rgbd", "hdm05", "cmu", "kinect20", "mocap31", "gmm", "svm"):
        assert f"  {name} " in out or f"  {name}\n" in out


def test_console_script_is_the_same_app(tmp_path):
    exe = shutil.which("haul", path=str(Path(sys.executable).parent))
    assert exe, "the console script 'haul' is not installed beside this python"
    a = subprocess.run([exe, "task=list"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert a.returncode == 0, a.stderr
    assert a.stdout == haul("task=list", cwd=tmp_path).stdout


def test_default_run_on_synthetic_writes_results(tmp_path):
    run_dir = tmp_path / "run"
    p = haul(f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert "synthetic" in p.stdout
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["dataset"] == "synthetic" and m["mode"] == "individual"
    assert m["counts"]["train"] > 0 and m["counts"]["test"] > 0
    assert m["counts"]["train"] + m["counts"]["test"] == m["counts"]["total"]
    assert {"load", "preprocess", "total"} <= set(m["timings"])
    assert len(m["classes"]) >= 8
    assert m["dataset_summary"]["instances"] == m["counts"]["total"]
    assert m["accuracy"] >= 0.95 and set(m["trajectory"]["classes"]) == set(m["classes"])
    assert m["robot"]["name"] == "nao" and set(m["robot"]["classes"]) == set(m["classes"])
    for f in ("model.pt", "confusion.png", "trajectories.pt", "generalisation.png", "robot/squat_naoqi.json"):
        assert (run_dir / f).is_file(), f
    assert (run_dir / "config.yaml").is_file()
    assert (run_dir / "haul.log").is_file(), "hydra.job.name should name the log haul.log"
    assert not list(run_dir.glob(".staging-*"))


def test_default_run_dir_is_under_outputs(tmp_path):
    haul("task=summary", cwd=tmp_path)
    assert list((tmp_path / "outputs").glob("*/*_synthetic/metrics.json"))


def test_dataset_override_composes(tmp_path):
    p = haul("+dataset=msr", "encoder.K=7", "mode=batch", "--cfg", "job", cwd=tmp_path)
    assert "name: msr" in p.stdout and "K: 7" in p.stdout and "name: batch" in p.stdout


def test_bad_type_is_a_clear_config_error(tmp_path):
    p = haul("encoder.K=abc", cwd=tmp_path, check=False)
    assert p.returncode != 0
    assert "encoder.K" in p.stderr and "Integer" in p.stderr


def test_missing_root_fails_cleanly_and_keeps_earlier_results(tmp_path):
    run_dir = tmp_path / "run"
    haul(f"hydra.run.dir={run_dir}", "task=summary", cwd=tmp_path)
    before = (run_dir / "metrics.json").read_text()
    p = haul(f"hydra.run.dir={run_dir}", "+dataset=msr", f"dataset.root={tmp_path}/nowhere", cwd=tmp_path, check=False)
    assert p.returncode == 2
    err = [l for l in p.stderr.splitlines() if l.startswith("haul: error:")]
    assert len(err) == 1 and "dataset.root" in err[0] and "MSR Daily Activity" in err[0]
    assert (run_dir / "metrics.json").read_text() == before
    assert not list(run_dir.glob(".staging-*"))


def test_unknown_class_names_the_key(tmp_path):
    p = haul("dataset.classes=[nosuchclass]", "task=summary", cwd=tmp_path, check=False)
    assert p.returncode == 2 and "dataset.classes" in p.stderr and "nosuchclass" in p.stderr


def test_class_subset_and_split_override(tmp_path):
    run_dir = tmp_path / "run"
    haul(f"hydra.run.dir={run_dir}", "dataset.classes=[sit_down,stand_up]", "dataset.train_subjects=[1,2]",
         "dataset.test_subjects=[3]", "trajectory.enabled=false", cwd=tmp_path)
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["classes"] == ["sit_down", "stand_up"]
    assert m["subjects"] == {"train": ["1", "2"], "test": ["3"]}


def test_user_conf_folder_adds_options(tmp_path):
    d = tmp_path / "conf" / "dataset"
    d.mkdir(parents=True)
    (d / "tiny.yaml").write_text("defaults:\n  - synthetic\n  - _self_\nname: tiny\noptions:\n  n_reps: 2\n")
    run_dir = tmp_path / "run"
    haul(f"hydra.run.dir={run_dir}", "+dataset=tiny", "task=summary", cwd=tmp_path)
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["dataset_summary"]["name"] == "tiny"


def test_msr_action3d_summary_on_real_files(shared_data, tmp_path):
    run_dir = tmp_path / "run"
    p = haul(f"hydra.run.dir={run_dir}", "+dataset=msr_action3d", f"dataset.root={shared_data / 'msr-action3d'}",
             "task=summary", cwd=tmp_path)
    m = json.loads((run_dir / "metrics.json").read_text())["dataset_summary"]
    assert m["instances"] == 566 and len(m["classes"]) == 20 and len(m["subjects"]) == 10
    assert len(m["dropped"]) == 1 and "a13_s09_e02" in m["dropped"][0]
    assert "high_arm_wave" in p.stdout


def test_msr_action3d_action_set_by_name(shared_data, tmp_path):
    """dataset.classes=[AS1] keeps the eight actions of Li et al.'s first subset; a wrong name says
    which subsets there are."""
    run_dir = tmp_path / "run"
    haul(f"hydra.run.dir={run_dir}", "+dataset=msr_action3d", f"dataset.root={shared_data / 'msr-action3d'}",
         "dataset.classes=[AS1]", "task=summary", cwd=tmp_path)
    m = json.loads((run_dir / "metrics.json").read_text())["dataset_summary"]
    assert m["classes"] == sorted(["horizontal_arm_wave", "hammer", "forward_punch", "high_throw", "hand_clap", "bend",
                                   "tennis_serve", "pickup_throw"])
    p = haul("+dataset=msr_action3d", f"dataset.root={shared_data / 'msr-action3d'}", "dataset.classes=[AS4]",
             "task=summary", cwd=tmp_path, check=False)
    assert p.returncode == 2 and "dataset.classes" in p.stderr and "AS1, AS2, AS3" in p.stderr, p.stderr


@pytest.mark.slow
def test_hdm05_summary_on_real_files(shared_data, tmp_path):
    run_dir = tmp_path / "run"
    haul(f"hydra.run.dir={run_dir}", "+dataset=hdm05", f"dataset.root={shared_data / 'hdm05'}", "task=summary",
         cwd=tmp_path)
    m = json.loads((run_dir / "metrics.json").read_text())["dataset_summary"]
    assert m["instances"] == 188 and len(m["classes"]) == 11 and m["subjects"] == ["bd", "bk", "dg"]


def test_default_dataset_is_added_next_to_the_overrides():
    from haul.app import with_default_dataset as w

    assert w([]) == ["+dataset=synthetic"]
    assert w(["-m", "a=1", "b=2,3"]) == ["-m", "a=1", "b=2,3", "+dataset=synthetic"]
    assert w(["task=list", "--info", "searchpath"]) == ["task=list", "+dataset=synthetic", "--info", "searchpath"]
    assert w(["+dataset=msr", "encoder.K=5"]) == ["+dataset=msr", "encoder.K=5"]
    assert w(["dataset=msr"]) == ["+dataset=msr"]
    assert w(["dataset.root=x"]) == ["dataset.root=x", "+dataset=synthetic"]
