"""``python -m haul encoder=hmm`` runs the main job end to end on the embedded synthetic data."""
import json
import os
import subprocess
import sys


def test_main_job_with_hmm_encoder(tmp_path):
    out = tmp_path / "run"
    # small: 2 takes per subject and activity; the trajectory and robot stages do not use the
    # encoder (they fit their own GMMs) and are switched off to keep the test fast
    cmd = [sys.executable, "-m", "haul", "encoder=hmm", "encoder.K=5", "encoder.n_iter=15", "dataset.options.n_reps=2",
           "trajectory.enabled=false", "robot=none", "progress=false", f"hydra.run.dir={out}"]
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    res = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["representation"]["encoder"] == "hmm"
    assert metrics["representation"]["K"] == 5
    # per feature: 5 states x (3 mean values + 1 self-transition + 6 covariance terms)
    assert metrics["representation"]["length"] == metrics["features"]["n_features"] * 5 * (3 + 1 + 6)
    assert 0.0 <= metrics["accuracy"] <= 1.0
    assert metrics["accuracy"] > 0.5  # 15 well separated synthetic activities
    assert set(metrics["per_class_accuracy"]) == set(metrics["classes"])
    assert (out / "model.pt").exists()
