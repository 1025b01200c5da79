"""A plugin installed in the environment registers components and Hydra options through its entry point."""
import os

import pytest

from haul.registry import build_registries, plugin_entry_points

from tests.test_app import haul


def _require_csv_plugin():
    if not any(ep.name == "csv" for ep in plugin_entry_points()):
        msg = "the haul-csv test plugin is not installed (pip install -e plugins/haul-csv)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


def test_entry_point_registers_the_source():
    _require_csv_plugin()
    reg = build_registries()
    assert "csv" in reg.sources
    assert reg.sources.entry("csv").origin == "plugin 'csv'"
    assert ("csv", "haul_csv.plugin:register") in reg.plugins
    assert "csv" not in build_registries(load_plugins=False).sources


def test_task_list_shows_the_plugin(tmp_path):
    _require_csv_plugin()
    out = haul("task=list", cwd=tmp_path).stdout
    assert "[plugin 'csv']" in out and "plugins: csv (haul_csv.plugin:register)" in out


def test_plugin_config_option_runs(tmp_path):
    _require_csv_plugin()
    from haul.skeleton.models import SHARED

    data = tmp_path / "data"
    data.mkdir()
    header = ",".join(f"{j}_{a}" for j in SHARED.joints for a in "xyz")
    row = ",".join(["0.1"] * (3 * SHARED.n_joints))
    for subj in ("1", "2"):
        (data / f"wave__{subj}__1.csv").write_text(header + "\n" + "\n".join([row] * 20) + "\n")
    p = haul("+dataset=csv", f"dataset.root={data}", "task=summary", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert "dataset csv: 2 instances" in p.stdout
