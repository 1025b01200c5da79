"""Action-label learning on the synthetic default: accuracy floor, modes, protocols, saved model."""
import json

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from haul.recognition import batch_samples, confusion, individual_samples, scores
from tests.test_app import haul


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("default")
    p = haul(f"hydra.run.dir={tmp / 'run'}", "trajectory.enabled=false", cwd=tmp)  # labels only
    return tmp / "run", json.loads((tmp / "run" / "metrics.json").read_text()), p


def test_synthetic_default_accuracy_floor(default_run):
    run_dir, m, p = default_run
    assert m["accuracy"] >= 0.95, m["per_class_accuracy"]
    assert m["test_grouping"] == "none (each test instance alone)"
    assert "accuracy" in p.stdout
    C = len(m["class_names"])
    M = np.array(m["confusion"])
    assert M.shape == (C, C) and M.sum() == m["test_instances"] == m["counts"]["test"]
    assert set(m["per_class_accuracy"]) == set(m["class_names"])
    assert m["classify_ms_per_activity"] > 0
    assert {"load", "preprocess", "samples", "encode", "classify"} <= set(m["timings"])
    # the default encoder=fisher: 6 pyramid cells x K = 16 components x (means + variances) of
    # D = 9 values (xi, velocity, acceleration) per feature
    assert m["representation"]["length"] == 6 * 16 * 2 * 9 * m["features"]["n_features"]
    assert (run_dir / "confusion.png").stat().st_size > 1000
    assert "encoder_diagnostics" in m  # null for encoder=fisher (its universal GMMs: fit_seconds in the log)


def test_saved_model_classifies_new_recordings(default_run, tmp_path):
    run_dir, m, _ = default_run
    # write two synthetic test recordings as CSV files is not needed: the synthetic source is virtual,
    # so classify through the API on records the model has not seen
    from haul.data.synthetic import SyntheticSource
    from haul.model_io import load_model
    from haul.recognition import Recognizer
    from haul.registry import get_registries

    rec = Recognizer.from_payload(load_model(run_dir / "model.pt"), get_registries())
    recs = [r for r in SyntheticSource(progress=False, seed=123).load() if r.subject == "6"][:20]
    pred = rec.predict_records(recs)
    assert np.mean([p == r.label for p, r in zip(pred, recs)]) >= 0.8


def test_not_a_model_file_says_so(tmp_path):
    bad = tmp_path / "model.pt"
    torch.save({"something": 1}, bad)
    p = haul("task=classify", f"model={bad}", f"input={tmp_path}", cwd=tmp_path, check=False)
    assert p.returncode == 2 and "not a haul model file" in p.stderr


def test_batch_mode_and_loso_run(tmp_path):
    run_dir = tmp_path / "run"
    haul(f"hydra.run.dir={run_dir}", "mode=batch", "dataset.protocol=loso", "dataset.options.n_subjects=3",
         "dataset.options.n_reps=4", "encoder.K=5", "trajectory.enabled=false", cwd=tmp_path)
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["mode"] == "batch" and m["protocol"] == "loso"
    assert m["test_grouping"] == "true subject and class (paper protocol)"
    assert [f["fold"] for f in m["folds"]] == ["1", "2", "3"]
    # 3 subjects x classes x 2 groups per (subject, class)
    assert m["test_instances"] == 3 * len(m["class_names"]) * 2
    assert m["accuracy"] > 0.8


def test_batch_samples_group_by_subject_and_class():
    class Aligner:
        length = 7

        def align(self, seqs):
            out = torch.stack([torch.nn.functional.interpolate(s.T[None], size=7, mode="linear")[0].T for s in seqs])
            return out, torch.linspace(0, 1, 7).expand(len(seqs), 7)

    xi = [torch.randn(10 + i, 2, 3) for i in range(6)]
    labels = ["a", "a", "a", "b", "b", "a"]
    subjects = ["1", "1", "1", "1", "2", "2"]
    s = batch_samples(xi, labels, subjects, Aligner(), groups_per_subject=2)
    assert [(x.subject, x.label, x.members) for x in s] == [
        ("1", "a", [0, 1]), ("1", "a", [2]), ("1", "b", [3]), ("2", "a", [5]), ("2", "b", [4])]
    assert s[0].xi.shape == (14, 2, 3) and float(s[0].times.max()) == 1.0
    ind = individual_samples(xi, labels, subjects)
    assert len(ind) == 6 and ind[2].xi.shape[0] == 12 and float(ind[2].times[-1]) == 1.0


def test_scores_rows_are_truth():
    r = scores(["a", "a", "b"], ["a", "b", "b"], ["a", "b"])
    assert r["confusion"] == [[1, 1], [0, 1]] and r["accuracy"] == pytest.approx(2 / 3)
    assert r["per_class_accuracy"] == {"a": 0.5, "b": 1.0}
    assert confusion([], [], ["a"]).shape == (1, 1)


@pytest.mark.slow  # four runs in two processes (about 20 s); CI runs it, the default run keeps the launcher's test
def test_joblib_sweep_and_tables(tmp_path):
    sweep = tmp_path / "sweep"
    haul("-m", f"hydra.sweep.dir={sweep}", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
         "encoder.K=3,5", "mode=individual,batch", "dataset.options.n_subjects=3", "dataset.options.n_reps=2",
         "dataset.train_subjects=[1,2]", "dataset.test_subjects=[3]", "trajectory.enabled=false", cwd=tmp_path)
    runs = sorted(sweep.glob("*/metrics.json"))
    assert len(runs) == 4
    ms = [json.loads(p.read_text()) for p in runs]
    assert {(m["mode"], m["representation"]["K"]) for m in ms} == {
        ("individual", 3), ("individual", 5), ("batch", 3), ("batch", 5)}
    from haul.tables import main

    assert main([str(sweep)]) == 0
    assert "| Individual mode |" in (sweep / "accuracy_table.md").read_text()


def test_default_sweep_launcher_is_joblib_with_two_jobs(tmp_path):
    p = haul("encoder.K=3", "--cfg", "hydra", cwd=tmp_path)
    assert "_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher" in p.stdout
    assert "n_jobs: 2" in p.stdout


@pytest.mark.slow  # a sweep through submitit's local launcher, about 15 s: in CI's slow run (the joblib sweep runs by default)
def test_cluster_launcher_runs_locally_through_submitit(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="hydra-submitit-launcher not installed")
    p = haul("hydra/launcher=slurm", "--cfg", "hydra", cwd=tmp_path)
    assert "SlurmLauncher" in p.stdout and "cpus_per_task: 1" in p.stdout
    sweep = tmp_path / "sweep"
    haul("-m", f"hydra.sweep.dir={sweep}", "hydra/launcher=submitit_local_haul", "encoder.K=3,5",
         "dataset.options.n_subjects=3", "dataset.options.n_reps=2", "dataset.train_subjects=[1,2]",
         "dataset.test_subjects=[3]", "trajectory.enabled=false", cwd=tmp_path)
    assert len(list(sweep.glob("*/metrics.json"))) == 2


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device: the CUDA path runs only where a GPU is present")
def test_main_job_on_cuda(tmp_path):
    run_dir = tmp_path / "run"
    haul(f"hydra.run.dir={run_dir}", "device=cuda", "dataset.options.n_subjects=3", "dataset.options.n_reps=2",
         "dataset.train_subjects=[1,2]", "dataset.test_subjects=[3]", cwd=tmp_path)
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["device"] == "cuda" and m["accuracy"] > 0.8 and "robot" in m


def test_ray_launcher_sweep(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_ray_launcher", reason="hydra-ray-launcher not installed (pip install -e '.[ray]')")
    sweep = tmp_path / "sweep"
    haul("-m", f"hydra.sweep.dir={sweep}", "hydra/launcher=ray_local", "encoder.K=3,5",
         "dataset.options.n_subjects=3", "dataset.options.n_reps=2", "dataset.train_subjects=[1,2]",
         "dataset.test_subjects=[3]", "trajectory.enabled=false", cwd=tmp_path)
    assert len(list(sweep.glob("*/metrics.json"))) == 2
