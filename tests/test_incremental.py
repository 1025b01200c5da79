"""Incremental trajectory GMMs (direct update, Calinon & Billard 2007) and the generalisation study."""
from __future__ import annotations

import io
import json

import numpy as np
import pytest
import torch

from haul.encoders.gmm import BatchedGMM
from haul.trajectory.generalisation import generalisation_curves, prepare_demos, reproduction_rmse
from haul.trajectory.incremental import IncrementalGMM, align_demos, demo_points, direct_update

torch.set_num_threads(1)

#: Held-out log-likelihood margin (nats per point) between the model learnt demonstration by
#: demonstration and a batch refit on the same demonstrations.  Measured on the synthetic
#: default (15 classes, 12 learnt demos, 18 held-out demos of unseen subjects, K = 10):
#: |batch - incremental| <= 0.036 per class, mean over classes +0.003 (the per-point
#: log-likelihood itself is ~7.3-8.0), so 0.15 per class (~2 %) and 0.05 on the mean.
MARGIN_CLASS = 0.15
MARGIN_MEAN = 0.05
N_TRAIN = 12


# --------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def synthetic_features():
    """Limb-difference features of the synthetic default dataset, by class (data order)."""
    from haul.data.synthetic import SyntheticSource
    from haul.features.limb_diff import LimbDifference
    from haul.skeleton.models import MODELS
    from haul.skeleton.shared import normalise, to_shared

    recs = SyntheticSource(progress=False).load()
    f = LimbDifference()
    by = {}
    for r in recs:
        pos = normalise(to_shared(r.positions, MODELS[r.skeleton]))
        by.setdefault(r.label, []).append(f(torch.from_numpy(pos)))
    return by


@pytest.fixture(scope="module")
def aligned(synthetic_features):
    """DTW-aligned demos per class: ``(n, 200, F, 3)`` and times ``(n, 200)``."""
    return {c: align_demos(d, 200) for c, d in synthetic_features.items()}


def _small(synthetic_features, n_classes=3, n_demos=5):
    names = sorted(synthetic_features)[:n_classes]
    return {c: synthetic_features[c][:n_demos] for c in names}


# ------------------------------------------------------------------- the update equations
def _reference_update(E, mu0, S0, X, reg, n_iter):
    """Calinon & Billard's direct update written out literally (NumPy, float64, one model)."""
    from scipy.stats import multivariate_normal

    K, D = mu0.shape
    n0 = E.sum()
    pi = E / n0
    mu, cov = mu0.copy(), S0 + reg * np.eye(D)
    for _ in range(n_iter):
        dens = np.stack([pi[k] * multivariate_normal(mu[k], cov[k]).pdf(X) for k in range(K)], 1)
        p = dens / dens.sum(1, keepdims=True)  # (N, K)
        Et = p.sum(0)
        new_mu = (E[:, None] * mu0 + p.T @ X) / (E + Et)[:, None]
        new_cov = np.empty_like(cov)
        for k in range(K):
            d0 = mu0[k] - new_mu[k]
            dx = X - new_mu[k]
            new_cov[k] = (E[k] * (S0[k] + np.outer(d0, d0)) + (p[:, k, None] * dx).T @ dx) / (E[k] + Et[k])
            new_cov[k] += reg * np.eye(D)
        pi = (E + Et) / (n0 + X.shape[0])
        mu, cov = new_mu, new_cov
    return pi, mu, cov, E + Et


def _random_state(rng, B, K, D, N):
    X = rng.normal(size=(B, N, D)) * 0.3
    X[..., 0] = np.linspace(0, 1, N)
    E = rng.uniform(5, 30, size=(B, K))
    mu0 = rng.normal(size=(B, K, D)) * 0.3
    mu0[..., 0] = np.sort(rng.uniform(0, 1, (B, K)), 1)
    A = rng.normal(size=(B, K, D, D)) * 0.2
    S0 = A @ A.transpose(0, 1, 3, 2) + 0.01 * np.eye(D)
    return X, E, mu0, S0


@pytest.mark.parametrize("n_iter", [1, 4])
def test_direct_update_matches_reference_equations(n_iter):
    rng = np.random.default_rng(0)
    B, K, D, N, reg = 3, 4, 4, 60, 1e-3
    X, E, mu0, S0 = _random_state(rng, B, K, D, N)
    r = direct_update(torch.tensor(E), torch.tensor(mu0), torch.tensor(S0), torch.tensor(X),
                      reg_covar=reg, tol=-1.0, max_iter=n_iter, dtype=torch.float64)
    assert (r["n_iter"] == n_iter).all() and not r["converged"].any()
    for b in range(B):
        pi, mu, cov, Etot = _reference_update(E[b], mu0[b], S0[b], X[b], reg, n_iter)
        assert np.allclose(r["counts"][b].numpy(), Etot, rtol=1e-9, atol=1e-9)
        assert np.allclose((r["counts"][b] / r["counts"][b].sum()).numpy(), pi, atol=1e-10)
        assert np.allclose(r["means"][b].numpy(), mu, atol=1e-9)
        assert np.allclose(r["scatter"][b].numpy() + reg * np.eye(D), cov, atol=1e-9)
    # the stored counts add up to all points absorbed
    assert torch.allclose(r["counts"].sum(1), torch.tensor(E).sum(1) + N)


def test_direct_update_masked_points_and_empty_rows():
    rng = np.random.default_rng(1)
    X, E, mu0, S0 = _random_state(rng, 2, 3, 4, 40)
    X[0, 30:] = np.nan  # padding: ignored
    mask = torch.ones(2, 40, dtype=torch.bool)
    mask[1] = False  # no new points at all: the model is unchanged
    args = (torch.tensor(E), torch.tensor(mu0), torch.tensor(S0))
    r = direct_update(*args, torch.tensor(X), mask, reg_covar=1e-3, dtype=torch.float64)
    r30 = direct_update(*(a[:1] for a in args), torch.tensor(X[:1, :30]), reg_covar=1e-3, dtype=torch.float64)
    assert torch.allclose(r["means"][0], r30["means"][0], atol=1e-12)
    assert torch.allclose(r["counts"][0].sum(), torch.tensor(E[0].sum() + 30))
    assert torch.equal(r["means"][1], torch.tensor(mu0[1])) and torch.equal(r["counts"][1], torch.tensor(E[1]))
    assert torch.isfinite(r["scatter"]).all()


def test_negligible_history_is_plain_em():
    """With E ~ 0 (the current parameters carry no data) the update is EM on the new points."""
    rng = np.random.default_rng(2)
    X, E, mu0, S0 = _random_state(rng, 2, 3, 4, 80)
    pi = E / E.sum(1, keepdims=True)
    reg = 1e-3
    r = direct_update(torch.tensor(pi * 1e-12), torch.tensor(mu0), torch.tensor(S0), torch.tensor(X),
                      reg_covar=reg, tol=-1.0, max_iter=8, dtype=torch.float64)
    g = BatchedGMM(3, reg_covar=reg, tol=-1.0, max_iter=8, dtype=torch.float64,
                   weights_init=torch.tensor(pi), means_init=torch.tensor(mu0),
                   covariances_init=torch.tensor(S0 + reg * np.eye(4))).fit(torch.tensor(X))
    order = torch.argsort(r["means"][..., 0], dim=1)
    mu = torch.gather(r["means"], 1, order[..., None].expand(-1, -1, 4))
    w = torch.gather(r["counts"] / r["counts"].sum(1, keepdim=True), 1, order)
    assert torch.allclose(mu, g.means_, atol=1e-7)
    assert torch.allclose(w, g.weights_, atol=1e-7)


# ------------------------------------------------------------------------------- the model
def test_incremental_close_to_batch_refit(aligned):
    """Held-out log-likelihood after 12 one-by-one updates vs a batch refit on the same 12 demos."""
    diffs, gains = [], []
    for c, (al, tt) in aligned.items():
        train, test = list(al[:N_TRAIN]), list(al[N_TRAIN:])
        inc = IncrementalGMM(10)
        for i, d in enumerate(train):
            inc.partial_fit(d, tt[i])
            if i == 0:
                first = inc.log_likelihood_many(test).mean().item()
        assert inc.n_demos_ == N_TRAIN
        batch = IncrementalGMM(10).fit(train)
        ll_inc = inc.log_likelihood_many(test).mean().item()
        ll_batch = batch.log_likelihood_many(test).mean().item()
        assert abs(ll_batch - ll_inc) <= MARGIN_CLASS, (c, ll_inc, ll_batch)
        # also on the learnt demos (the batch fit maximises exactly their likelihood)
        tr_inc = inc.log_likelihood_many(train).mean().item()
        tr_batch = batch.log_likelihood_many(train).mean().item()
        assert tr_batch - tr_inc <= MARGIN_CLASS, (c, tr_inc, tr_batch)
        diffs.append(ll_batch - ll_inc)
        gains.append(ll_inc - first)
    assert abs(float(np.mean(diffs))) <= MARGIN_MEAN
    # learning from more demonstrations generalises better than the first demo alone
    assert min(gains) > 0.2 and float(np.mean(gains)) > 1.0


def test_parameters_shapes_and_invariants(aligned):
    al, tt = aligned["drink"]
    m = IncrementalGMM(6, random_state=3)
    for i in range(4):
        m.partial_fit(al[i], tt[i])
    F = al.shape[2]
    assert m.weights_.shape == (F, 6) and m.means_.shape == (F, 6, 4) and m.covariances_.shape == (F, 6, 4, 4)
    assert m.weights_.dtype == torch.float32 and m.counts_.dtype == torch.float64
    assert torch.allclose(m.weights_.sum(1), torch.ones(F))
    assert torch.allclose(m.n_points_, torch.full((F,), 4 * 200.0, dtype=torch.float64))
    assert torch.linalg.eigvalsh(m.covariances_.double()).min() > 0
    assert (m.means_[:, 1:, 0] >= m.means_[:, :-1, 0]).all()  # components in time order
    st = m.state_dict()["tensors"]
    assert torch.allclose(st["weights"].float(), m.weights_) and st["covariances"].dtype == torch.float64
    ll = m.log_likelihood(al[5], tt[5])
    assert ll.shape == (F,) and ll.dtype == torch.float64 and torch.isfinite(ll).all()
    # default times are linspace(0, 1, T): the same as the aligned ones
    assert torch.allclose(m.log_likelihood(al[5]), ll)
    mean, cov = m.predict_trajectory(tt[0])
    assert mean.shape == (F, 200, 3) and cov.shape == (F, 200, 3, 3)
    assert demo_points(al[0]).shape == (F, 200, 4)


def test_determinism(aligned):
    al, tt = aligned["punch"]

    def run():
        m = IncrementalGMM(10, random_state=0)
        for i in range(6):
            m.partial_fit(al[i], tt[i])
        return m

    a, b = run(), run()
    for key in ("counts_", "means_", "covariances_", "weights_"):
        assert torch.equal(getattr(a, key), getattr(b, key))
    c = IncrementalGMM(10, random_state=1)
    for i in range(6):
        c.partial_fit(al[i], tt[i])
    assert not torch.equal(a.means_, c.means_)  # the seed matters (k-means++ of the first demo)


def test_partial_fit_many_matches_one_by_one(aligned):
    names = ["drink", "squat", "wave_left"]
    opts = dict(K=10, dtype=torch.float64)
    seq = {c: IncrementalGMM(**opts) for c in names}
    bat = {c: IncrementalGMM(**opts) for c in names}
    for i in range(4):
        for c in names:
            seq[c].partial_fit(aligned[c][0][i])
        IncrementalGMM.partial_fit_many([bat[c] for c in names], [aligned[c][0][i] for c in names])
    for c in names:
        assert bat[c].n_demos_ == 4
        assert torch.allclose(bat[c].means_, seq[c].means_, atol=1e-8)
        assert torch.allclose(bat[c].covariances_, seq[c].covariances_, atol=1e-8)
        assert torch.allclose(bat[c].counts_, seq[c].counts_, atol=1e-6)


def test_state_round_trip(aligned):
    al, tt = aligned["sit_down"]
    m = IncrementalGMM(8, reg_covar=2e-4, random_state=5)
    for i in range(3):
        m.partial_fit(al[i], tt[i])
    buf = io.BytesIO()
    torch.save(m.state_dict(), buf)
    buf.seek(0)
    r = IncrementalGMM.from_state_dict(torch.load(buf))
    assert r.config() == m.config() and r.n_demos_ == 3
    for key in ("counts_", "means_", "covariances_", "weights_"):
        assert torch.equal(getattr(r, key), getattr(m, key))
    assert torch.equal(r.log_likelihood(al[10]), m.log_likelihood(al[10]))
    # continuing from the restored state is the same as continuing the original
    m.partial_fit(al[3], tt[3])
    r.partial_fit(al[3], tt[3])
    assert torch.equal(r.means_, m.means_) and torch.equal(r.counts_, m.counts_)
    assert r.n_demos_ == m.n_demos_ == 4
    # an unfitted model round-trips too; a bad version is refused
    u = IncrementalGMM.from_state_dict(IncrementalGMM(8).state_dict())
    assert not u.fitted and u.n_demos_ == 0
    bad = m.state_dict()
    bad["version"] = 99
    with pytest.raises(ValueError, match="version"):
        IncrementalGMM.from_state_dict(bad)


def test_errors(aligned):
    al, _ = aligned["drink"]
    m = IncrementalGMM(4)
    with pytest.raises(RuntimeError, match="not fitted"):
        m.log_likelihood(al[0])
    m.partial_fit(al[0])
    with pytest.raises(ValueError, match="features"):
        m.partial_fit(al[1][:, :5])
    with pytest.raises(ValueError, match="shape"):
        m.partial_fit(al[1][:, :, :2])
    with pytest.raises(ValueError, match="times"):
        m.partial_fit(al[1], torch.linspace(0, 1, 10))
    with pytest.raises(ValueError):
        IncrementalGMM(4, init="nope")


def test_align_demos(synthetic_features):
    demos = synthetic_features["kick_front"][:4]
    al, tt = align_demos(demos, length=50)
    F = demos[0].shape[1]
    assert al.shape == (4, 50, F, 3) and tt.shape == (4, 50)
    assert torch.allclose(tt[0], torch.linspace(0, 1, 50))
    with pytest.raises(ValueError):
        align_demos([])


# ------------------------------------------------------------------------ generalisation
def test_generalisation_curves(synthetic_features):
    data = _small(synthetic_features, n_classes=3, n_demos=5)
    res = generalisation_curves(data, {"K": 4}, length=60)
    json.dumps(res)  # plain JSON
    assert set(res["classes"]) == set(data)
    for c, e in res["classes"].items():
        mat = np.array(e["inverse_log_likelihood"])
        assert mat.shape == (5, 5) and np.isfinite(mat).all()
        assert e["n_demos"] == e["n_models"] == 5
        assert np.allclose(e["mean"], mat.mean(1))
        assert np.isclose(e["seen"][1], mat[1, :2].mean()) and np.isclose(e["unseen"][1], mat[1, 2:].mean())
        assert e["unseen"][-1] is None
        t = e["time_ms"]
        assert len(t["per_demo"]) == 5 and t["n"] == 4 and t["median"] > 0 and t["max"] >= t["median"]
        assert e["reproduction"]["mean"] > 0 and len(e["reproduction"]["rmse"]) == 5
        # more demonstrations: unseen demos are explained better than by the first one alone
        assert mat[-1, 1:].mean() < mat[0, 1:].mean()
    means = np.array([res["classes"][c]["mean"] for c in data])
    assert np.allclose(res["average"], means.mean(0)) and np.allclose(res["average_std"], means.std(0))
    assert res["models"] == [1, 2, 3, 4, 5] and res["average_n_classes"] == [3] * 5
    assert res["time_ms"]["n"] == 12
    # capped number of models; batched classes give the same curves
    capped = generalisation_curves(data, {"K": 4, "dtype": torch.float64}, length=60, max_models=3,
                                   reproduction=False)
    assert np.array(capped["classes"][next(iter(data))]["inverse_log_likelihood"]).shape == (3, 5)
    batched = generalisation_curves(data, {"K": 4, "dtype": torch.float64}, length=60, max_models=3,
                                    reproduction=False, batch_classes=True)
    json.dumps(batched)
    for c in data:
        assert np.allclose(batched["classes"][c]["inverse_log_likelihood"],
                           capped["classes"][c]["inverse_log_likelihood"], atol=1e-6)
    assert len(batched["batched_step_ms"]["per_step"]) == 3


def test_curves_feed_the_plots(synthetic_features, tmp_path):
    """The result dict is what haul.trajectory.plots draws (Figs. 9 and 10)."""
    plots = pytest.importorskip("haul.trajectory.plots")
    pytest.importorskip("matplotlib")
    res = generalisation_curves(_small(synthetic_features, n_classes=2, n_demos=3), {"K": 3}, length=40,
                                reproduction=False)
    assert plots.generalisation_png(tmp_path / "fig9.png", res).stat().st_size > 0
    avg = {"synthetic": {"mean": res["average"], "std": res["average_std"]}}
    assert plots.generalisation_average_png(tmp_path / "fig10.png", avg).stat().st_size > 0


def test_uneven_classes_and_unaligned(synthetic_features):
    names = sorted(synthetic_features)[:2]
    data = {names[0]: synthetic_features[names[0]][:4], names[1]: synthetic_features[names[1]][:2]}
    res = generalisation_curves(data, {"K": 3}, align=False, reproduction=False)
    assert res["average_n_classes"] == [2, 2, 1, 1]
    assert res["average"][2] == res["classes"][names[0]]["mean"][2]
    assert np.array(res["classes"][names[1]]["inverse_log_likelihood"]).shape == (2, 2)


def test_reproduction_rmse(synthetic_features):
    data = _small(synthetic_features, n_classes=2, n_demos=6)
    res = reproduction_rmse(data, gmm_options={"K": 10}, length=100)
    json.dumps(res)
    prep = prepare_demos(data, length=100)
    for c, (demos, times) in prep.items():
        e = res["classes"][c]
        assert len(e["rmse"]) == 6 and len(e["per_feature"]) == demos[0].shape[1]
        # the GMR mean follows the demonstrations closely (feature units: body heights)
        assert 0 < e["mean"] < 0.05
        # recompute one demo's RMSE by hand from a model learnt the same way
        m = IncrementalGMM(10)
        for d, t in zip(demos, times):
            m.partial_fit(d, t)
        mean, _ = m.predict_trajectory(times[2])
        rmse = ((mean.permute(1, 0, 2).double() - demos[2].double()) ** 2).mean().sqrt().item()
        assert np.isclose(e["rmse"][2], rmse, rtol=1e-5)
        # given models are used as they are
        again = reproduction_rmse({c: data[c]}, {c: m}, length=100)
        assert np.allclose(again["classes"][c]["rmse"], e["rmse"], rtol=1e-5)
    assert np.isclose(res["average"], np.mean([res["classes"][c]["mean"] for c in data]))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu(aligned):
    al, tt = aligned["squat"]
    cpu = IncrementalGMM(10, dtype=torch.float64)
    gpu = IncrementalGMM(10, dtype=torch.float64, device="cuda")
    for i in range(5):
        cpu.partial_fit(al[i], tt[i])
        gpu.partial_fit(al[i].cuda(), tt[i].cuda())
    assert gpu.means_.is_cuda
    assert torch.allclose(gpu.means_.cpu(), cpu.means_, atol=1e-6)
    assert torch.allclose(gpu.log_likelihood(al[7]).cpu(), cpu.log_likelihood(al[7]), atol=1e-6)
