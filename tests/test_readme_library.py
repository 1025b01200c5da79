"""README sections that must not drift: the library example runs, the config-groups table matches
the registries and packaged options, the plugin section names the encoder interface exactly."""
import re
from pathlib import Path

import numpy as np
import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def section(title: str) -> str:
    start = README.index(f"## {title}\n")
    end = README.find("\n## ", start + 1)
    return README[start:end if end > 0 else None]


def test_library_example_runs():
    code = re.search(r"```python\n(.*?)```", section("Use as a library"), re.S).group(1)
    assert len(code.strip().splitlines()) <= 10
    torch.set_num_threads(1)
    env: dict = {}
    exec(compile(code, "README.md:Use as a library", "exec"), env)
    assert env["joints"].shape == (200, 16, 3)
    assert env["angles"].shape == (200, 26) and np.isfinite(env["angles"]).all()
    assert list(env["rec"].predict([env["generate"]("squat", 4, 1).positions])) == ["squat"]


def table_rows():
    rows = {}
    for line in section("Config groups").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells
    return rows


def test_config_groups_table_matches_registries_and_options():
    from hydra import compose, initialize_config_module

    from haul.registry import KINDS, build_registries
    from haul.schema import register_configs

    register_configs()
    with initialize_config_module(config_module="haul.config", version_base=None):
        cfg = compose(config_name="config", overrides=["+dataset=synthetic"])
    reg = build_registries(load_plugins=False)
    rows = table_rows()
    groups = {p.name for p in (REPO / "haul" / "config").iterdir() if p.is_dir() and p.name not in ("hydra", "__pycache__")}
    assert set(rows) == groups
    group_kind = {g: k for k, g in KINDS.items()}
    for group, (_, kind, options, keys) in rows.items():
        assert kind.strip("`") == group_kind.get(group, "—"), group
        if group == "dataset":
            continue
        listed = re.findall(r"`(\w+)`", options)
        packaged = sorted(p.stem for p in (REPO / "haul" / "config" / group).glob("*.yaml"))
        assert sorted(listed) == packaged, f"{group}: README lists {listed}, packaged options {packaged}"
        default = re.search(r"`(\w+)` \(default\)", options)
        assert default and default.group(1) == cfg[group].name, f"{group}: default is {cfg[group].name}"
        if group in group_kind:
            for name in listed:
                assert name == "none" or name in reg[group_kind[group]], (group, name)
        for key in re.findall(r"`(\w+)`", keys.split(";")[0]):
            assert key in cfg[group], f"{group}.{key} is in the README table but not in the config"


def test_plugin_section_names_the_encoder_interface():
    from haul.encoders.base import Encoder

    text = section("Writing a plugin")
    methods = text.split("abstract methods:")[1].split("\n- ")[0]
    assert set(re.findall(r"`(\w+)\(", methods)) == set(Encoder.__abstractmethods__)
    attrs = text.split("class attributes:")[1].split("\n- ")[0]
    assert set(re.findall(r"`(\w+)`", attrs)) == {"name", "parts"}
    assert all(isinstance(getattr(Encoder, a), (str, tuple)) for a in ("name", "parts"))
