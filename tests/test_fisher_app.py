"""encoder=fisher through the app: universal GMMs fitted per fold on training samples only."""
import json

from tests.test_app import haul


def test_fisher_loso_run_and_fast_model(tmp_path):
    run_dir = tmp_path / "run"
    haul(f"hydra.run.dir={run_dir}", "encoder=fisher", "classifier=linear_svm", "classifier.C=10",
         "dataset.protocol=loso", "dataset.options.n_subjects=3", "dataset.options.n_reps=2",
         "dataset.classes=[squat,wave_right,kick_front,punch]", "trajectory.enabled=false", cwd=tmp_path)
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["representation"]["encoder"] == "fisher" and m["test_instances"] == 3 * 4 * 2
    assert m["accuracy"] >= 0.75
    assert 0 < m["classify_ms_per_activity"] < 50
    d = m["encoder_diagnostics"]  # of the universal GMMs, one per feature
    assert d["models"] > 0 and d["converged"] + d["not_converged"] == d["models"] and d["frames"] > 0
    from haul.model_io import load_model

    payload = load_model(run_dir / "model.pt")
    fast = payload["fast"]
    assert fast["coef"].shape == (4, m["representation"]["length"]) and fast["classes"] == sorted(fast["classes"])
