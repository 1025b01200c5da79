"""Model files hold tensors and plain data only: loading never runs code (issue 9, part 1)."""
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch

from haul.errors import HaulError
from haul.imitation import TrajectoryLearner
from haul.model_io import (MODEL_FORMAT, MODEL_VERSION, classifier_from_state, classifier_state, from_plain,
                           load_model, read_plain, save_model, save_tensors)
from tests.test_app import haul


class Payload:
    """Unpickling this writes a marker file: what a hostile model.pt would do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def _fitted_svm(grid=False, seed=0):
    from haul.classifiers.svm import SVMClassifier

    rng = np.random.default_rng(seed)
    X = np.concatenate([rng.normal(m, 1.0, (20, 6)) for m in (0.0, 1.5, 3.0)])
    y = np.repeat(["drink", "squat", "wave"], 20)
    clf = SVMClassifier(C=10.0, gamma="scale", gamma_factor=0.5, grid_search=grid, C_grid=[1.0, 10.0])
    clf.fit(X, y, groups=np.tile(["1", "2", "3", "4"], 15) if grid else None)
    return clf, rng.normal(1.5, 2.0, (50, 6))


def _roundtrip(state, tmp_path):
    f = tmp_path / "s.pt"
    save_tensors(f, state)
    return from_plain(read_plain(f))


@pytest.mark.parametrize("grid", [False, True])
def test_rebuilt_svc_predicts_identically(tmp_path, grid):
    clf, Xt = _fitted_svm(grid)
    back = classifier_from_state(_roundtrip(classifier_state(clf), tmp_path), "svm")
    assert list(back.predict(Xt)) == list(clf.predict(Xt))
    np.testing.assert_array_equal(back.model_.decision_function(Xt), clf.model_.decision_function(Xt))
    assert back.best_params_ == clf.best_params_ and list(back.classes_) == list(clf.classes_)


def _payload(clf):
    return {"config": {"classifier": {"name": "svm"}, "encoder": {"name": "gmm", "K": 3}}, "classifier": clf,
            "classes": ["drink", "squat", "wave"], "encoder": "gmm", "encoder_state": {"t": torch.zeros(2, 3)},
            "encoded_samples": [{"label": "drink", "subject": "1", "members": [0]}]}


def test_model_file_roundtrip_records_dataset(tmp_path):
    clf, Xt = _fitted_svm()
    f = save_model(tmp_path / "model.pt", _payload(clf), dataset={"name": "msr", "source": "msr", "root": "/private",
                                                                  "options": {}}, skeleton="kinect20")
    raw = read_plain(f)  # JSON and .npy only: every haul model file reads without any pickle
    import zipfile

    names = zipfile.ZipFile(f).namelist()
    assert names[0] == "haul.json" and all(n.endswith(".npy") for n in names[1:]) and len(names) > 1
    assert raw["format"] == MODEL_FORMAT and raw["version"] == MODEL_VERSION
    m = load_model(f)
    assert list(m["classifier"].predict(Xt)) == list(clf.predict(Xt))
    assert m["dataset"] == {"name": "msr", "source": "msr", "options": {}} and m["skeleton"] == "kinect20"


def _one_line(exc_info, *words):
    msg = str(exc_info.value)
    assert "\n" not in msg and len(msg) < 700, msg
    for w in words:
        assert w in msg, msg


def test_bad_model_files_are_one_line_errors(tmp_path):
    clf, _ = _fitted_svm()
    good = save_model(tmp_path / "good.pt", _payload(clf))
    cases = {
        "missing.pt": (None, "does not exist"),
        "text.pt": (b"hello, not a model", "not a haul model file"),
        "truncated.pt": (good.read_bytes()[:300], "not a haul model file"),
        "list.pt": ([1, 2, 3], "no 'haul-model' format tag"),
        "other.pt": ({"format": "something-else", "version": 2}, "no 'haul-model' format tag"),
        "v1.pt": ({"format": MODEL_FORMAT, "version": 1, "classifier": pickle.dumps([1])}, "older haul"),
        "v9.pt": ({"format": MODEL_FORMAT, "version": 9}, "version 9"),
        "keys.pt": ({"format": MODEL_FORMAT, "version": MODEL_VERSION, "config": {}}, "lacks 'classifier'"),
        "svc.pt": ({"format": MODEL_FORMAT, "version": MODEL_VERSION, "config": {"classifier": {"name": "svm"}},
                    "classifier": {"kind": "svm", "params": {}, "scaler": {}, "svc": {"params": {}, "fitted": {}}},
                    "classes": [], "encoder": "gmm"}, "damaged"),
    }
    for name, (content, words) in cases.items():
        f = tmp_path / name
        if isinstance(content, bytes):
            f.write_bytes(content)
        elif content is not None:
            save_tensors(f, content)
        with pytest.raises(HaulError) as e:
            load_model(f)
        _one_line(e, str(f) if content is not None else "does not exist", words)


def _hostile_files(tmp_path, marker):
    evil = Payload(marker)
    files = {}
    files["model_zip.pt"] = {"format": MODEL_FORMAT, "version": MODEL_VERSION, "classifier": evil}
    files["traj_zip.pt"] = {"format": "haul-trajectories", "version": 2, "models": evil}
    for name, obj in files.items():
        torch.save(obj, tmp_path / name)
    (tmp_path / "model_raw.pt").write_bytes(pickle.dumps({"format": MODEL_FORMAT, "x": evil}))  # legacy, not a zip
    (tmp_path / "traj_raw.pt").write_bytes(pickle.dumps(evil))
    return [tmp_path / n for n in ("model_zip.pt", "model_raw.pt")], [tmp_path / n for n in ("traj_zip.pt", "traj_raw.pt")]


def test_hostile_files_never_run_through_the_api(tmp_path):
    marker = tmp_path / "marker"
    # the payload is real: an unsafe load runs it
    pickle.loads(pickle.dumps(Payload(marker)))
    assert marker.read_text() == "ran"
    marker.unlink()
    models, trajs = _hostile_files(tmp_path, marker)
    for f in models:
        with pytest.raises(HaulError) as e:
            load_model(f)
        _one_line(e, str(f), "refused")
    for f in trajs:
        with pytest.raises(HaulError) as e:
            TrajectoryLearner.load(f)
        _one_line(e, str(f), "refused")
    assert not marker.exists()


def test_hostile_files_never_run_through_a_command(tmp_path):
    marker = tmp_path / "marker"
    models, trajs = _hostile_files(tmp_path, marker)
    for f in models[:1]:
        p = haul("task=classify", f"model={f}", f"input={tmp_path}", cwd=tmp_path, check=False)
        err = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(err) == 1 and err[0].startswith("haul: error:") and "refused" in err[0], p.stderr
    for f in trajs[:1]:  # the raw-pickle variants go through the same loader (API test above)
        p = haul("task=imitate", f"model={f}", "dataset.options.n_subjects=2", "dataset.options.n_reps=1",
                 "dataset.classes=[squat,wave_right]", "robot=none", "playback=none", cwd=tmp_path, check=False)
        err = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(err) == 1 and "refused" in err[0], p.stderr
    assert not marker.exists()
    assert not (tmp_path / "outputs").exists(), "an error before any work creates no run folder"


@pytest.mark.slow
def test_classify_reads_with_the_models_own_source(shared_data, tmp_path):
    """model.pt records its dataset source: task=classify needs no +dataset, and a foreign file is one line."""
    root = shared_data / "msr-action3d"
    run = tmp_path / "run"
    haul("+dataset=msr_action3d", f"dataset.root={root}", "dataset.classes=[high_arm_wave,hand_clap]",
         "trajectory.enabled=false", "encoder.K=3", f"hydra.run.dir={run}", cwd=tmp_path)
    f = root / "a10_s02_e01_skeleton3D.txt"  # hand clap, a test subject
    p = haul("task=classify", f"model={run / 'model.pt'}", f"input={f}", f"hydra.run.dir={tmp_path / 'c'}", cwd=tmp_path)
    assert any(line.endswith(": hand_clap") for line in p.stdout.splitlines()), p.stdout
    amc = next((shared_data / "hdm05").glob("*.amc"))
    p = haul("task=classify", f"model={run / 'model.pt'}", f"input={amc}", cwd=tmp_path, check=False)
    err = [line for line in p.stderr.strip().splitlines() if not line.startswith("WARNING ")]
    assert p.returncode == 2 and len(err) == 1 and err[0].startswith("haul: error:") and str(amc) in err[0], p.stderr


def test_an_older_trajectory_file_is_refused_with_a_reason(tmp_path):
    old = tmp_path / "trajectories.pt"
    torch.save({"format": "haul-trajectories", "version": 1, "anchors": {"squat": np.zeros((4, 3))}}, old)
    with pytest.raises(HaulError) as e:
        TrajectoryLearner.load(old)
    _one_line(e, str(old), "refused", "older haul", "train again")


def test_plain_files_round_trip_every_kind_of_value(tmp_path):
    data = {"f32": torch.arange(6, dtype=torch.float32).reshape(2, 3), "bf16": torch.tensor([1.5, -2.0], dtype=torch.bfloat16),
            "i64": torch.tensor([[1, 2]]), "b": torch.tensor([True, False]), "nd": np.eye(2), "s": np.array(["a", "bc"]),
            "t": (1, "x", None), "raw": b"\x00\xff", "nan": float("nan"), "nested": [{"k": [1.5, True]}]}
    back = from_plain(read_plain(save_tensors(tmp_path / "p.pt", data)))
    for k in ("f32", "bf16", "i64", "b"):
        assert back[k].dtype == data[k].dtype and torch.equal(back[k], data[k])
    np.testing.assert_array_equal(back["nd"], data["nd"])
    assert list(back["s"]) == ["a", "bc"] and back["t"] == (1, "x", None) and back["raw"] == b"\x00\xff"
    assert back["nan"] != back["nan"] and back["nested"] == [{"k": [1.5, True]}]


def test_a_file_of_another_haul_kind_is_named_for_what_it_is(tmp_path):
    """A run's trajectories.pt given as a recognizer model, or its model.pt as trajectories: the
    one line says what the file is and which task takes it."""
    from haul.model_io import TRAJECTORY_FORMAT, load_model, save_tensors

    traj, model = tmp_path / "trajectories.pt", tmp_path / "model.pt"
    save_tensors(traj, {"format": TRAJECTORY_FORMAT, "version": 2})
    save_tensors(model, {"format": MODEL_FORMAT, "version": MODEL_VERSION})
    with pytest.raises(HaulError, match=r"trajectories\.pt: not a haul model file but haul trajectory models "
                                        r"\(a run's trajectories\.pt, for task=imitate\)"):
        load_model(traj)
    with pytest.raises(HaulError, match=r"model\.pt: not a haul trajectory file but a haul recognizer model "
                                        r"\(a run's model\.pt, for task=classify and task=stream\)"):
        TrajectoryLearner.load(model)
    save_tensors(traj, {"format": "something-else", "version": 2})
    with pytest.raises(HaulError, match="not a haul model file \\(no 'haul-model' format tag\\)"):
        load_model(traj)
