"""Every bad config is one line ``haul: error: ...``, exit 2, before any work (issue 9, part 4; issue 13, part 3)."""
import os
import sys

import numpy as np
import pytest
from hydra.core.global_hydra import GlobalHydra

from haul.errors import ConfigError
from tests.test_app import haul

SMALL = ["dataset.options.n_subjects=2", "dataset.options.n_reps=1"]


def call_app(args, tmp_path, monkeypatch, stdin=None) -> int:
    """``haul ARGS`` in this process (fast), in ``tmp_path``, with the bytes ``stdin`` (decoded as
    UTF-8, as a pipe is) on standard input when given; returns the exit status."""
    import io

    from haul import app

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["haul", *args])
    if stdin is not None:
        monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(stdin), encoding="utf-8"))
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.setenv("HAUL_DATASET_DEFAULTED", "0")  # main() sets it; monkeypatch restores it afterwards
    GlobalHydra.instance().clear()
    try:
        app.main()
        return 0
    except SystemExit as exc:
        return exc.code
    finally:
        GlobalHydra.instance().clear()
        os.environ.pop("HYDRA_FULL_ERROR", None)


def run_app(args, tmp_path, monkeypatch, capsys):
    """``haul ARGS`` in this process (fast); returns (exit status, stderr lines)."""
    code = call_app(args, tmp_path, monkeypatch)
    return code, [line for line in capsys.readouterr().err.splitlines() if line.strip()]


# through the app in this process: exit 2, one line, no run folder
APP_CASES = [
    (["encoder.K=abc"], "config key 'encoder.K': Value 'abc' could not be converted to Integer"),
    (["seed=abc"], "config key 'seed'"),
    (["mode=foo"], "config group 'mode': no option 'foo'; available: batch, individual"),
    (["+dataset=nonexistent"], "config group 'dataset': no option 'nonexistent'; available: cmu,"),
    (["classifier.C=-1"], "config key 'classifier.C': got -1"),
    (["encoder=hmm", "encoder.K=abc"], "config key 'encoder.K': got 'abc'; expected an integer"),
    (["action=nosuch"], "config key 'action': no class 'nosuch' in dataset 'synthetic'; known: bend_pick_up"),
]


@pytest.mark.parametrize("args,expected", APP_CASES, ids=[" ".join(a) for a, _ in APP_CASES])
def test_bad_config_is_one_line_before_any_work(args, expected, tmp_path, monkeypatch, capsys):
    small = [] if any(a.startswith("+dataset=") for a in args) else SMALL
    code, err = run_app([*args, *small], tmp_path, monkeypatch, capsys)
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("haul: error: "), err
    assert expected in err[0], err[0]
    assert "_schema" not in err[0]
    assert list(tmp_path.iterdir()) == [], "an error caught before any work creates no run folder"


# validate_config on composed configs (the same function the app calls before loading data)
VALIDATE_CASES = [
    ([], "seed=-1", "seed"),
    ([], "encoder.K=0", "encoder.K"),
    ([], "task.bic_ks=[0]", "task.bic_ks"),
    ([], "trajectory.K=0", "trajectory.K"),
    ([], "trajectory.covariance=bogus", "trajectory.covariance"),
    ([], "aligner.length=1", "aligner.length"),
    ([], "threads=0", "threads"),
    ([], "dataset.min_frames=-1", "dataset.min_frames"),
    ([], "dataset.max_gap=-1", "dataset.max_gap"),
    ([], "+dataset.options.bogus=1", "dataset.options.bogus"),
    ([], "dataset.root=/nonexistent", "dataset.root"),
    ([], "classifier.gamma=-2", "classifier.gamma"),
    ([], "device=tpu", "device"),
    ([], "mode.train_windows=[20,1]", "mode.train_windows"),
    ([], "mode.window_stride=0", "mode.window_stride"),
    (["mode=batch"], "mode.train_windows=[20]", "mode.train_windows"),
    ([], "mode.train_transitions=[20,1]", "mode.train_transitions"),
    (["mode=batch"], "mode.train_transitions=[20]", "mode.train_transitions"),
    ([], "mode.transition_min=1.5", "mode.transition_min"),
    ([], "mode.transition_stride=0", "mode.transition_stride"),
    (["+dataset=msr"], "dataset.root=/nonexistent", "dataset.root"),
    (["+dataset=hdm05"], "+dataset.options.bogus=1", "dataset.options.bogus"),
    (["task=imitate"], "dataset.classes=[squat,drink]", None),
    (["task=imitate", "dataset.classes=[squat,drink]"], "action=nosuch", "action"),
    (["encoder=hmm"], "+encoder.bogus=1", "encoder.bogus"),
    (["encoder=hmm"], "encoder.use_time=maybe", "encoder.use_time"),
    (["task=classify"], "model=null", "model"),
]


@pytest.fixture(scope="module")
def compose():
    from hydra import compose as hydra_compose, initialize_config_module

    from haul.app import register_resolvers
    from haul.schema import register_configs

    register_configs()
    register_resolvers()
    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="haul.config", version_base=None):
        cache = {}

        def make(groups, override):
            key = tuple(groups)
            if key not in cache:
                ds = [] if any(g.startswith("+dataset=") for g in groups) else ["+dataset=synthetic"]
                cache[key] = hydra_compose(config_name="config", overrides=[*groups, *ds])
            import copy

            import yaml
            from omegaconf import OmegaConf

            cfg = copy.deepcopy(cache[key])
            OmegaConf.set_struct(cfg, False)
            k, v = override.lstrip("+").split("=", 1)
            OmegaConf.update(cfg, k, yaml.safe_load(v), force_add=True)
            return cfg

        yield make
    GlobalHydra.instance().clear()


@pytest.mark.parametrize("groups,override,key", VALIDATE_CASES, ids=[" ".join([*g, o]) for g, o, _ in VALIDATE_CASES])
def test_validate_names_the_key(compose, groups, override, key):
    from haul.registry import get_registries
    from haul.tasks import tasks
    from haul.validate import validate_config

    cfg = compose(groups, override)
    if key is None:
        validate_config(cfg, get_registries(), task_names=sorted(tasks()))
        return
    with pytest.raises(ConfigError) as e:
        validate_config(cfg, get_registries(), task_names=sorted(tasks()))
    assert e.value.key == key and "\n" not in str(e.value), str(e.value)


def test_task_list_creates_no_run_folder(tmp_path, monkeypatch, capsys):
    code, _ = run_app(["task=list"], tmp_path, monkeypatch, capsys)
    assert code in (0, None) and list(tmp_path.iterdir()) == []


def test_errors_through_the_console_are_one_line(tmp_path):
    """The same promise through a real process (composition and validation errors; --help writes nothing)."""
    for args, expected in [(["mode=foo"], "available: batch, individual")]:
        p = haul(*args, cwd=tmp_path, check=False)
        err = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(err) == 1 and err[0].startswith("haul: error:") and expected in err[0], p.stderr
    assert haul("--help", cwd=tmp_path).returncode == 0
    assert list(tmp_path.iterdir()) == []


def test_one_class_training_set_is_a_clean_error(shared_data, tmp_path):
    p = haul("+dataset=msr", f"dataset.root={shared_data / 'msr-daily'}", "trajectory.enabled=false", cwd=tmp_path,
             check=False)
    err = [line for line in p.stderr.strip().splitlines() if not line.startswith("WARNING ")]
    assert p.returncode == 2 and len(err) == 1 and err[0].startswith("haul: error:"), p.stderr
    assert "config key 'dataset.train_subjects'" in err[0] and "at least 2 classes" in err[0]
    assert not (tmp_path / "outputs").exists()


def test_checks_that_need_the_data():
    from haul.validate import check_k_fits, check_memory, check_training_classes, encoder_bytes

    with pytest.raises(ConfigError, match=r"encoder.K.*K=50 is more than the 30 frames of the shortest sample"):
        check_k_fits(50, [80, 30, 60])
    check_k_fits(30, [80, 30, 60])
    with pytest.raises(ConfigError, match="at least 2 classes"):
        check_training_classes(["drink", "drink"], "split", ["1"])
    # encoder.K=100000 on the synthetic default (150 x 15 features x ~90 frames): refused with the estimate
    need = encoder_bytes(100000, 300, 15, 91, 1024)
    assert need > 2 ** 36
    with pytest.raises(ConfigError, match=r"encoder.K.*would need about [0-9.]+ GiB, more than the"):
        check_memory(need, "encoder.K=100000", "encoder.K")
    check_memory(encoder_bytes(10, 300, 15, 91, 1024), "encoder.K=10", "encoder.K")


def test_signature_check_follows_kwargs_to_the_base():
    from haul.validate import accepted_parameters

    from haul.data.sources.mocap import Hdm05Source  # noqa: F401  (kwargs to SkeletonSource)

    params, open_ended = accepted_parameters(Hdm05Source)
    assert not open_ended and {"downsample", "scale", "min_frames"} <= set(params)
