"""The ``dmp`` encoder of the haul-dmp plugin: reference comparison, reproduction, generalisation,
batching, representation, persistence, registration and the main job."""
from __future__ import annotations

import contextlib
import importlib
import json
import math
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch

from haul.model_io import read_plain
from haul.align.dtw import pad_sequences
from haul_dmp import DMPEncoder, euler_schedule, resample_demos

torch.set_num_threads(1)

CONF = Path(__file__).resolve().parents[1] / "haul_dmp" / "conf" / "encoder" / "dmp.yaml"


# ------------------------------------------------------------------------------------ helpers
def min_jerk_demos(n=6, F=4, seed=0, lo=40, hi=160, bump=0.2):
    """Smooth rest-to-rest demos of random lengths: list of (T_i, F, 3) float64 tensors."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        T = int(rng.integers(lo, hi))
        t = np.linspace(0.0, 1.0, T)
        s = 10 * t**3 - 15 * t**4 + 6 * t**5
        a, b, c = rng.normal(size=(3, F, 3))
        x = a[None] + (b - a)[None] * s[:, None, None] + bump * np.sin(np.pi * t)[:, None, None] * c[None]
        out.append(torch.tensor(x))
    return out


def demo_curve(N=101):
    t = np.linspace(0.0, 1.0, N)
    return t, np.stack([np.sin(2 * t + 0.3), np.cos(3 * t), t**2 - 0.5 * np.sin(5 * t)], -1)


@contextlib.contextmanager
def _pytransform3d_stub():
    """movement_primitives.dmp imports pytransform3d for its Cartesian DMPs only; the plain
    ``DMP`` never uses it.  Without pytransform3d installed, empty stand-in modules satisfy
    the import and are removed again afterwards."""
    try:
        importlib.import_module("pytransform3d")
        yield
        return
    except ImportError:
        pass
    names = ["pytransform3d"] + [f"pytransform3d.{s}" for s in ("rotations", "batch_rotations", "transformations",
                                                                 "trajectories", "uncertainty")]
    pkg = types.ModuleType("pytransform3d")
    pkg.__path__ = []
    sys.modules["pytransform3d"] = pkg
    for n in names[1:]:
        m = types.ModuleType(n)
        sys.modules[n] = m
        setattr(pkg, n.split(".")[1], m)
    try:
        yield
    finally:
        for n in names:
            sys.modules.pop(n, None)


@pytest.fixture(scope="module")
def mp_dmp():
    try:
        importlib.import_module("movement_primitives")
    except ImportError:
        pytest.skip("movement_primitives is not installed (pip install movement-primitives==0.9.1); "
                    "the reference comparison needs it")
    with _pytransform3d_stub():
        mod = importlib.import_module("movement_primitives.dmp")
    return mod


# ------------------------------------------------------------------ reference implementation
@pytest.mark.parametrize("reg", [0.0, 1e-3, 1.0])
@pytest.mark.parametrize("step", ["euler", "euler-cython"])
def test_matches_movement_primitives_euler(mp_dmp, reg, step):
    """Same demo, same parameters, same integrator: weights to 1e-10 relative, rollout to 1e-9."""
    N = 101
    T, Y = demo_curve(N)
    ref = mp_dmp.DMP(n_dims=3, execution_time=1.0, dt=1.0 / (N - 1), n_weights_per_dim=10, int_dt=1e-3)
    ref.imitate(T, Y, regularization_coefficient=reg)
    _, Yref = ref.open_loop(step_function=step)
    enc = DMPEncoder(K=10, reg=reg, n_points=N, dtype="float64").fit_many(torch.tensor(Y)[None, :, None], [N])
    W = enc.weights_[0, 0].numpy()
    np.testing.assert_allclose(W, ref.forcing_term.weights_, rtol=1e-10, atol=1e-10 * np.abs(W).max())
    np.testing.assert_allclose(enc.start_[0, 0].numpy(), ref.start_y, atol=1e-15)
    np.testing.assert_allclose(enc.goal_[0, 0].numpy(), ref.goal_y, atol=1e-15)
    np.testing.assert_allclose(enc.rollout()[0, 0].numpy(), Yref[:N], atol=1e-9)
    # a new start and goal: the same as movement_primitives' configure(start_y=..., goal_y=...)
    s, g = np.array([0.2, -0.1, 0.4]), np.array([1.5, 0.3, -0.6])
    ref.configure(start_y=s, goal_y=g)
    _, Yref2 = ref.open_loop(step_function=step)
    got = enc.rollout(torch.tensor(s), torch.tensor(g))[0, 0].numpy()
    np.testing.assert_allclose(got, Yref2[:N], atol=1e-9)


def test_matches_movement_primitives_float32(mp_dmp):
    """The default float32 working dtype: rollout within 1e-4 of the float64 reference."""
    N = 101
    T, Y = demo_curve(N)
    ref = mp_dmp.DMP(n_dims=3, execution_time=1.0, dt=1.0 / (N - 1), n_weights_per_dim=10, int_dt=1e-3)
    ref.imitate(T, Y, regularization_coefficient=1e-3)
    _, Yref = ref.open_loop(step_function="euler")
    enc = DMPEncoder(K=10, reg=1e-3, n_points=N).fit_many(torch.tensor(Y)[None, :, None], [N])
    np.testing.assert_allclose(enc.rollout()[0, 0].numpy(), Yref[:N], atol=1e-4)


def test_movement_primitives_rk4_evaluates_the_forcing_one_step_late(mp_dmp):
    """movement_primitives' default integrator (rk4) reads the forcing term at ``t + dt``: its
    rollout differs from the exact solution by up to ~0.04 on this unit-amplitude demo, while
    our Euler rollout converges (int_dt -> 0) to the exact one; shifting the forcing term by
    one frame reproduces the reference rk4 to 1e-4."""
    N = 101
    T, Y = demo_curve(N)
    ref = mp_dmp.DMP(n_dims=3, execution_time=1.0, dt=1.0 / (N - 1), n_weights_per_dim=10, int_dt=1e-3)
    ref.imitate(T, Y)
    _, Yrk = ref.open_loop()  # default: rk4(-cython)
    enc = DMPEncoder(K=10, reg=0.0, n_points=N, dtype="float64").fit_many(torch.tensor(Y)[None, :, None], [N])
    ours = enc.rollout()[0, 0].numpy()
    assert np.abs(ours - Yrk[:N]).max() < 0.05  # the documented discrepancy
    # exact-solution check of the shift: fine Euler with the forcing term read one frame late
    from haul_dmp.dmp import basis_centers_widths, forcing_features

    c, h = basis_centers_widths(10, math.log(100.0))
    W, g, y, yd = ref.forcing_term.weights_, Y[-1], Y[0].copy(), np.zeros(3)
    per = 100  # fine Euler sub-steps per frame
    frame = 1.0 / (N - 1)
    dt = frame / per
    tk = np.arange(1, per * (N - 1) + 1) * dt
    f_all = forcing_features(np.exp(-math.log(100.0) * (tk + frame)), c, h) @ W.T  # read one frame late
    out = [y.copy()]
    for k in range(len(tk)):
        yd += dt * (25.0 * (6.25 * (g - y) - yd) + f_all[k])
        y += dt * yd
        if (k + 1) % per == 0:
            out.append(y.copy())
    assert np.abs(np.array(out) - Yrk[:N]).max() < 5e-4


def test_euler_schedule_is_movement_primitives_loop():
    t, d, ends = euler_schedule(101, 1e-3)
    assert len(ends) == 100 and ends[-1] == len(t)
    assert np.all(d > 0) and np.all(d <= 1e-3 + 1e-18)
    assert abs(t[-1] - 1.0) < 1e-12 and abs(d.sum() - 1.0) < 1e-12


# ------------------------------------------------------------------ reproduction, generalisation
def test_reproduction_rmse_small_on_smooth_demos():
    X, L = pad_sequences(min_jerk_demos())
    amp = float(X.abs().max())
    for dtype in ("float64", "float32"):
        enc = DMPEncoder(K=10, reg=0.0, dtype=dtype).fit_many(X, L)
        rmse = enc.reproduction_rmse(X, L)
        assert rmse.shape == (6, 4)
        assert float(rmse.max()) < 0.01 * amp, float(rmse.max())
        # the fitted residual variance is the rollout's mean squared error on the resampled demo
        assert torch.all(enc.residual_var_ > 0)
        assert float(enc.residual_var_.sqrt().max()) < 0.01 * amp


def test_new_goal_moves_the_endpoint():
    X, L = pad_sequences(min_jerk_demos())
    enc = DMPEncoder(K=10, reg=0.0).fit_many(X, L)
    shift = torch.tensor([0.5, -0.8, 0.3])
    new_goal = enc.goal_ + shift
    r = enc.rollout(goal=new_goal, n_frames=150)
    assert r.shape == (6, 4, 150, 3)
    end_err = (r[:, :, -1] - new_goal).norm(dim=-1)
    assert float(end_err.max()) < 0.03 * float(shift.norm()) + 0.02
    # the start is kept, the old goal is left
    assert torch.allclose(r[:, :, 0], enc.start_)
    assert float((r[:, :, -1] - enc.goal_).norm(dim=-1).min()) > 0.5 * float(shift.norm())
    # a new start: the first frame is the new start
    r2 = enc.rollout(start=torch.zeros(3), n_frames=50)
    assert torch.all(r2[:, :, 0] == 0)


def test_batched_equals_one_by_one():
    demos = min_jerk_demos(n=5, F=3, seed=1)
    # a pooled sample: two demonstrations, each with times 0..1, concatenated (batch mode)
    pooled = torch.cat([demos[0], demos[1] * 1.1])
    ptimes = torch.cat([torch.linspace(0, 1, demos[0].shape[0]), torch.linspace(0, 1, demos[1].shape[0])])
    seqs = demos + [pooled]
    times = [torch.linspace(0, 1, s.shape[0]) for s in demos] + [ptimes]
    X, L = pad_sequences(seqs)
    Tm, _ = pad_sequences(times)
    X[0, L[0]:] = float("nan")  # padding may hold anything
    enc = DMPEncoder(K=8, dtype="float64").fit_many(X, L, Tm)
    chunked = DMPEncoder(K=8, dtype="float64", batch_size=2).fit_many(X, L, Tm)
    for b, (s, t) in enumerate(zip(seqs, times)):
        one = DMPEncoder(K=8, dtype="float64").fit_many(s[None], [s.shape[0]], t[None])
        for a in ("weights_", "start_", "goal_", "residual_var_"):
            torch.testing.assert_close(getattr(enc, a)[b], getattr(one, a)[0], rtol=1e-10, atol=1e-10)
            torch.testing.assert_close(getattr(chunked, a)[b], getattr(one, a)[0], rtol=1e-10, atol=1e-10)
        torch.testing.assert_close(enc.log_likelihood(X[b:b + 1, :s.shape[0]], [s.shape[0]], Tm[b:b + 1, :s.shape[0]],
                                                      models=[b]),
                                   one.log_likelihood(s[None], [s.shape[0]], t[None]), rtol=1e-9, atol=1e-9)


def test_pooled_sample_is_the_mean_demo():
    """A sample whose time restarts is fitted as the average of its segments (the stacked
    least-squares DMP of both, with the mean goal)."""
    a, b = min_jerk_demos(n=2, F=2, seed=3, lo=60, hi=61)
    pooled = torch.cat([a, b])[None]
    t = torch.cat([torch.linspace(0, 1, 60), torch.linspace(0, 1, 60)])[None]
    enc = DMPEncoder(K=6, n_points=60, dtype="float64").fit_many(pooled, [120], t)
    mean = DMPEncoder(K=6, n_points=60, dtype="float64").fit_many(((a + b) / 2)[None], [60])
    torch.testing.assert_close(enc.weights_, mean.weights_, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(enc.goal_, mean.goal_)


def test_resampling_is_exact_on_the_grid_and_linear_between():
    t = torch.linspace(0, 1, 11)
    x = torch.stack([t, 2 * t, -t], -1)[:, None]  # linear in time: interpolation is exact
    Y = resample_demos(x[None], [11], n_points=37, dtype=torch.float64)
    torch.testing.assert_close(Y[0, 0, 0], torch.linspace(0, 1, 37, dtype=torch.float64))
    torch.testing.assert_close(Y[0, 0, 1], 2 * torch.linspace(0, 1, 37, dtype=torch.float64))


def test_degenerate_input_is_finite():
    X = torch.zeros(3, 10, 2, 3)
    X[0] = torch.randn(10, 2, 3)
    X[0, 4, 1] = float("nan")  # a missing point inside the valid frames
    X[1, 0] = 1.0  # a sample of one frame
    X[2, :, 0] = float("nan")  # a feature missing throughout
    enc = DMPEncoder(K=5).fit_many(X, [10, 1, 10])
    assert torch.isfinite(enc.representation()).all()
    assert torch.isfinite(enc.rollout()).all()
    ll = enc.log_likelihood(X, [10, 1, 10])
    assert ll.shape == (3, 2) and torch.isfinite(ll[:2]).all() and ll[2, 0] == 0
    torch.testing.assert_close(enc.goal_[1], torch.ones(2, 3))


# ------------------------------------------------------------------- representation, scoring
def test_representation_shape_and_layout():
    X, L = pad_sequences(min_jerk_demos(n=4, F=5))
    enc = DMPEncoder(K=7).fit_many(X, L)
    assert enc.parts == ("weights", "goal", "start")
    rep = enc.representation()
    assert rep.shape == (4, 5 * (3 * 7 + 3 + 3)) == (4, enc.representation_size())
    per = rep.reshape(4, 5, 27)
    torch.testing.assert_close(per[..., :21].reshape(4, 5, 3, 7), enc.weights_)
    torch.testing.assert_close(per[..., 21:24], enc.goal_)
    torch.testing.assert_close(per[..., 24:], enc.start_)
    # goal and start are the demonstrations' last and first valid frames
    Xf = X.float()
    torch.testing.assert_close(enc.start_, Xf[:, 0])
    torch.testing.assert_close(enc.goal_, Xf[torch.arange(4), L - 1])
    assert enc.representation(["goal"]).shape == (4, 15)
    with pytest.raises(ValueError, match="representation parts"):
        enc.representation(["means"])


def test_log_likelihood_prefers_the_own_model():
    X, L = pad_sequences(min_jerk_demos(n=4, F=3, seed=2))
    enc = DMPEncoder(K=10, reg=0.0).fit_many(X, L)
    own = enc.log_likelihood(X, L)
    assert own.shape == (4, 3) and own.dtype == torch.float64
    other = enc.log_likelihood(X, L, models=[1, 2, 3, 0])
    assert torch.all(own > other)
    # endpoints="data": the scored sequence's own start and goal; the own model still fits best
    assert torch.all(enc.log_likelihood(X, L, endpoints="data") >= other)
    with pytest.raises(ValueError, match="pass models="):
        enc.log_likelihood(X[:2], L[:2])


# -------------------------------------------------------------------------------- persistence
def test_state_round_trip(tmp_path):
    X, L = pad_sequences(min_jerk_demos(n=3, F=2))
    enc = DMPEncoder(K=6, reg=0.01, n_points=80).fit_many(X, L)
    torch.save(enc.state_dict(), tmp_path / "s.pt")
    state = torch.load(tmp_path / "s.pt", weights_only=True)
    assert state["encoder"] == "dmp" and state["config"]["n_points"] == 80
    back = DMPEncoder.from_state_dict(state)
    torch.testing.assert_close(back.representation(), enc.representation())
    torch.testing.assert_close(back.log_likelihood(X, L), enc.log_likelihood(X, L))
    torch.testing.assert_close(back.rollout(n_frames=30), enc.rollout(n_frames=30))
    # unfitted state, and a mismatched K
    assert DMPEncoder.from_state_dict(DMPEncoder(K=6).state_dict())._w is None
    with pytest.raises(ValueError, match="K=5"):
        DMPEncoder(K=5).load_state_dict(state)


def test_config_file_builds_the_encoder():
    import yaml

    cfg = yaml.safe_load(CONF.read_text())
    enc = DMPEncoder(**cfg, random_state=0, device="cpu")
    assert enc.config()["K"] == cfg["K"] and enc.default_parts == tuple(cfg["representation"])
    again = DMPEncoder(**enc.config())
    assert again.config() == enc.config()
    with pytest.raises(TypeError, match="unknown options"):
        DMPEncoder(K=5, alpha=3)
    with pytest.raises(ValueError, match="K must be >= 2"):
        DMPEncoder(K=1)


# ------------------------------------------------------------------------- plugin, main job
def _require_plugin():
    from haul.registry import plugin_entry_points

    if not any(ep.name == "dmp" for ep in plugin_entry_points()):
        msg = "the haul-dmp plugin is not installed (pip install -e plugins/haul-dmp)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


def test_entry_point_registers_the_encoder():
    _require_plugin()
    from haul.registry import build_registries

    reg = build_registries()
    assert reg.encoders.get("dmp") is DMPEncoder
    assert reg.encoders.entry("dmp").origin == "plugin 'dmp'"
    assert ("dmp", "haul_dmp.plugin:register") in reg.plugins
    assert "dmp" not in build_registries(load_plugins=False).encoders
    enc = reg.encoders.create({"name": "dmp", "K": 4}, "encoder", random_state=0, device="cpu")
    assert isinstance(enc, DMPEncoder) and enc.K == 4


def _haul(*args, cwd):
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    env.pop("HAUL_CONFIG_DIR", None)
    p = subprocess.run([sys.executable, "-m", "haul", *args], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, f"stdout:\n{p.stdout}\nstderr:\n{p.stderr}"
    return p


def test_main_job_runs_with_the_dmp_encoder(tmp_path):
    _require_plugin()
    run = tmp_path / "run"
    p = _haul("encoder=dmp", "dataset.options.n_reps=2", "trajectory.enabled=false", f"hydra.run.dir={run}",
              cwd=tmp_path)
    assert "dmp K=10" in p.stdout
    m = json.loads((run / "metrics.json").read_text())
    assert m["representation"]["encoder"] == "dmp"
    assert m["representation"]["length"] == m["features"]["n_features"] * (3 * 10 + 6)
    assert 0.0 <= m["accuracy"] <= 1.0 and m["accuracy"] > 0.5  # 15 classes: chance is 0.067
    state = read_plain(run / "model.pt")  # tensors and plain data only (JSON and .npy)
    # a per-sample encoder refits every new sample: its training fits are not stored
    assert state["encoder"] == "dmp" and state["encoder_state"] is None
