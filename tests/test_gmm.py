"""Tests of the batched GMM (:class:`haul.encoders.gmm.BatchedGMM`) and the ``gmm`` encoder."""
from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch

from haul.encoders import Encoder, GMMEncoder, select_k_bic
from haul.encoders.base import default_times, sequence_points
from haul.encoders.gmm import BatchedGMM, register

sklearn_mixture = pytest.importorskip("sklearn.mixture")


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """These are many tiny tensor programs: thread start-up dominates them on a shared
    machine, so run the module on one intra-op thread and restore the setting after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def trajectories(B: int, n: int = 120, seed: int = 0, noise: float = 0.01) -> torch.Tensor:
    """``B`` smooth random 3-D curves with noise as points ``(t, ξ)``; shape (B, n, 4), float64."""
    g = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    X = np.empty((B, n, 4))
    for b in range(B):
        freq = g.uniform(0.3, 2.0, size=(3, 3))
        amp = g.uniform(0.05, 0.3, size=(3, 3))
        ph = g.uniform(0, 2 * np.pi, size=(3, 3))
        xi = (amp * np.sin(2 * np.pi * freq * t[:, None, None] + ph)).sum(-1) + g.normal(0, 0.3, 3)
        X[b, :, 0] = t
        X[b, :, 1:] = xi + g.normal(0, noise, size=xi.shape)
    return torch.from_numpy(X)


def sk_fit(X: np.ndarray, K: int, **kw):
    gm = sklearn_mixture.GaussianMixture(K, covariance_type="full", **kw)
    return gm.fit(X)


# ----------------------------------------------------------------------------- vs sklearn
def test_matches_sklearn_from_the_same_initial_parameters():
    X = trajectories(4, n=150, seed=1)
    K = 5
    # shared initial parameters: equal-count time bins
    init = BatchedGMM(K, init="time_bins", max_iter=1, tol=0.0, dtype=torch.float64).fit(X)
    w0, m0, c0 = init.weights_, init.means_, init.covariances_
    g = BatchedGMM(
        K, reg_covar=1e-6, tol=1e-6, max_iter=300, dtype=torch.float64,
        weights_init=w0, means_init=m0, covariances_init=c0,
    ).fit(X)
    ours = g.score(X)
    for b in range(X.shape[0]):
        sk = sk_fit(
            X[b].numpy(), K, reg_covar=1e-6, tol=1e-6, max_iter=300,
            weights_init=w0[b].numpy(), means_init=m0[b].numpy(),
            precisions_init=np.linalg.inv(c0[b].numpy()),
        )
        assert abs(ours[b].item() - sk.score(X[b].numpy())) < 0.05
        order = np.argsort(sk.means_[:, 0])
        np.testing.assert_allclose(g.means_[b].numpy(), sk.means_[order], atol=0.02)


def test_diag_matches_sklearn_from_the_same_initial_parameters():
    X = trajectories(4, n=150, seed=5)
    K = 4
    init = BatchedGMM(K, covariance_type="diag", init="time_bins", max_iter=1, tol=0.0, dtype=torch.float64).fit(X)
    w0, m0, c0 = init.weights_, init.means_, init.covariances_
    g = BatchedGMM(
        K, covariance_type="diag", reg_covar=1e-6, tol=1e-6, max_iter=300, dtype=torch.float64,
        weights_init=w0, means_init=m0, covariances_init=c0,
    ).fit(X)
    ours = g.score(X)
    for b in range(X.shape[0]):
        sk = sklearn_mixture.GaussianMixture(
            K, covariance_type="diag", reg_covar=1e-6, tol=1e-6, max_iter=300, weights_init=w0[b].numpy(),
            means_init=m0[b].numpy(), precisions_init=1.0 / torch.diagonal(c0[b], dim1=-2, dim2=-1).numpy(),
        ).fit(X[b].numpy())
        assert abs(ours[b].item() - sk.score(X[b].numpy())) < 0.05
        order = np.argsort(sk.means_[:, 0])
        np.testing.assert_allclose(g.means_[b].numpy(), sk.means_[order], atol=0.02)
        np.testing.assert_allclose(torch.diagonal(g.covariances_[b], dim1=-2, dim2=-1).numpy(), sk.covariances_[order],
                                   atol=0.02)


def test_close_to_sklearn_from_own_kmeans_init():
    X = trajectories(12, n=150, seed=2)
    g = BatchedGMM(6, reg_covar=1e-6, tol=1e-3).fit(X)  # float32
    ours = g.score(X).numpy()
    sk = np.array([sk_fit(x.numpy(), 6, reg_covar=1e-6, tol=1e-3, random_state=0).score(x.numpy()) for x in X])
    # different k-means seeds reach different local optima: compare the means over models
    assert ours.mean() > sk.mean() - 0.1
    assert np.all(np.isfinite(ours))


def test_float64_and_float32_agree():
    X = trajectories(6, seed=3)
    g32 = BatchedGMM(4, init="time_bins", dtype=torch.float32).fit(X)
    g64 = BatchedGMM(4, init="time_bins", dtype="float64").fit(X)
    assert g32.means_.dtype == torch.float32 and g64.means_.dtype == torch.float64
    assert g64.covariances_.dtype == torch.float64
    torch.testing.assert_close(g32.score(X), g64.score(X), rtol=0, atol=1e-3)
    # k-means++ draws its seeds in float64, so both dtypes usually start alike
    k32 = BatchedGMM(4, dtype=torch.float32).fit(X).score(X)
    k64 = BatchedGMM(4, dtype=torch.float64).fit(X).score(X)
    assert abs(k32.mean() - k64.mean()) < 0.05


# ------------------------------------------------------------------------ masks, sorting
def test_padding_is_ignored():
    X = trajectories(3, n=80, seed=4)
    pad = torch.cat([X, torch.full((3, 25, 4), float("nan"))], dim=1)
    pad[1, 80:] = 1e6  # garbage that a mask must hide
    mask = torch.zeros(3, 105, dtype=torch.bool)
    mask[:, :80] = True
    for init in ("kmeans++", "time_bins"):
        a = BatchedGMM(5, init=init, dtype=torch.float64).fit(X)
        b = BatchedGMM(5, init=init, dtype=torch.float64).fit(pad, mask)
        for attr in ("weights_", "means_", "covariances_"):
            torch.testing.assert_close(getattr(a, attr), getattr(b, attr), rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(a.n_iter_, b.n_iter_)
        torch.testing.assert_close(a.score(X), b.score(pad, mask), rtol=1e-9, atol=1e-9)


def test_variable_lengths_match_separate_fits():
    X = trajectories(3, n=90, seed=5)
    lengths = [90, 55, 70]
    mask = torch.arange(90)[None] < torch.tensor(lengths)[:, None]
    batch = BatchedGMM(4, init="time_bins", dtype=torch.float64).fit(X, mask)
    for b, L in enumerate(lengths):
        one = BatchedGMM(4, init="time_bins", dtype=torch.float64).fit(X[b : b + 1, :L])
        torch.testing.assert_close(batch.means_[b], one.means_[0], rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(batch.lower_bound_[b], one.lower_bound_[0], rtol=1e-9, atol=1e-9)


def test_float_weights_act_like_repeated_points():
    X = trajectories(1, n=60, seed=6)
    w = torch.ones(1, 60, dtype=torch.float64)
    w[0, ::2] = 2.0
    rep = torch.cat([X, X[:, ::2]], dim=1)
    a = BatchedGMM(3, init="time_bins", dtype=torch.float64, tol=1e-8).fit(X, w)
    b = BatchedGMM(3, init="time_bins", dtype=torch.float64, tol=1e-8).fit(rep)
    torch.testing.assert_close(a.means_, b.means_, rtol=1e-6, atol=1e-6)


def test_components_sorted_by_time():
    g = BatchedGMM(8).fit(trajectories(10, seed=7))
    t = g.means_[..., 0]
    assert torch.all(t[:, 1:] >= t[:, :-1])
    torch.testing.assert_close(g.weights_.sum(1), torch.ones(10), rtol=0, atol=1e-5)


def test_predict_proba_and_score_samples():
    X = trajectories(4, n=70, seed=8)
    g = BatchedGMM(3).fit(X)
    p = g.predict_proba(X)
    assert p.shape == (4, 70, 3)
    torch.testing.assert_close(p.sum(-1), torch.ones(4, 70), rtol=0, atol=1e-5)
    ss = g.score_samples(X)
    assert ss.shape == (4, 70)
    torch.testing.assert_close(ss.double().mean(1), g.score(X), rtol=0, atol=1e-4)
    assert g.predict(X).shape == (4, 70)
    # models= scores rows of X under chosen models
    cross = g.score(X[[0, 0]], models=torch.tensor([0, 1]))
    assert cross[0] > cross[1]


# ------------------------------------------------------------------------------ degenerate
@pytest.mark.parametrize("init", ["kmeans++", "time_bins"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_degenerate_inputs_stay_finite(init, dtype):
    N = 40
    X = torch.zeros(6, N, 4, dtype=torch.float64)
    X[..., 0] = torch.linspace(0, 1, N, dtype=torch.float64)
    X[0, :, 1:] = 0.3  # constant ξ
    X[1] = 0.7  # constant everything, time included
    X[2, :, 1:] = torch.randn(N, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    X[3, :, 1:] = X[2, :, 1:]  # only 3 valid points (< K)
    X[4, :, 1:] = 5.0  # all masked
    X[5, :, 1:] = 1e3 * X[2, :, 1:] + 1e4  # large offset and scale
    mask = torch.ones(6, N, dtype=torch.bool)
    mask[3, 3:] = False
    mask[4] = False
    g = BatchedGMM(10, init=init, dtype=dtype).fit(X, mask)
    for a in (g.weights_, g.means_, g.covariances_, g.lower_bound_):
        assert torch.isfinite(a).all()
    s = g.score(X, mask)
    assert torch.isfinite(s).all() and torch.isfinite(g.bic(X, mask)).all()
    assert s[4] == 0 and g.lower_bound_[4] == 0 and g.n_iter_[4] == 0
    torch.testing.assert_close(g.weights_[4], torch.full((10,), 0.1, dtype=dtype))
    # with 3 points the extra components keep tiny weights
    assert (g.weights_[3] > 0.3).sum() == 3
    # covariances are symmetric positive definite
    assert (torch.linalg.cholesky_ex(g.covariances_.double())[1] == 0).all()


def test_single_point_and_single_component():
    X = torch.tensor([[[0.5, 1.0, 2.0, 3.0]]])
    g = BatchedGMM(3).fit(X)
    assert torch.isfinite(g.means_).all() and torch.isfinite(g.score(X)).all()
    g1 = BatchedGMM(1, dtype=torch.float64).fit(trajectories(2, seed=9))
    torch.testing.assert_close(g1.weights_, torch.ones(2, 1, dtype=torch.float64))


def test_non_finite_points_are_ignored():
    X = trajectories(2, n=50, seed=10)
    Y = X.clone()
    Y[0, 10] = float("nan")
    Y[1, 20, 2] = float("inf")
    mask = torch.ones(2, 50, dtype=torch.bool)
    mask[0, 10] = False
    mask[1, 20] = False
    a = BatchedGMM(3, init="time_bins", dtype=torch.float64).fit(Y)
    b = BatchedGMM(3, init="time_bins", dtype=torch.float64).fit(X, mask)
    torch.testing.assert_close(a.means_, b.means_)


# ------------------------------------------------------------------ model selection, init
def test_bic_picks_the_true_k():
    g = torch.Generator().manual_seed(0)
    B, per = 6, 80
    centres = torch.tensor([[0.0, 0, 0, 0], [3, 3, 0, 0], [0, 3, 3, 3]], dtype=torch.float64)
    X = torch.cat([c + 0.3 * torch.randn(B, per, 4, generator=g, dtype=torch.float64) for c in centres], 1)
    res = select_k_bic(X, None, ks=[1, 2, 3, 4, 5, 6], dtype=torch.float64)
    assert set(res) == {1, 2, 3, 4, 5, 6}
    assert min(res, key=res.get) == 3


def test_n_init_keeps_the_best():
    X = trajectories(8, seed=11)
    one = BatchedGMM(6, n_init=1, random_state=3).fit(X)
    three = BatchedGMM(6, n_init=3, random_state=3).fit(X)
    assert torch.all(three.lower_bound_ >= one.lower_bound_ - 1e-9)


def test_random_state_determinism():
    X = trajectories(6, seed=12)
    a = BatchedGMM(6, random_state=5).fit(X)
    b = BatchedGMM(6, random_state=5).fit(X)
    c = BatchedGMM(6, random_state=6).fit(X)
    assert torch.equal(a.means_, b.means_) and torch.equal(a.covariances_, b.covariances_)
    assert not torch.equal(a.means_, c.means_)


def test_bad_options_raise():
    with pytest.raises(ValueError):
        BatchedGMM(3, covariance_type="tied")
    with pytest.raises(ValueError):
        BatchedGMM(3, init="random")
    with pytest.raises(ValueError):
        BatchedGMM(3).fit(torch.zeros(5, 4))
    with pytest.raises(ValueError):
        BatchedGMM(3).fit(torch.zeros(2, 5, 4), torch.ones(2, 4, dtype=torch.bool))


def test_diag_covariances():
    g = BatchedGMM(4, covariance_type="diag", dtype=torch.float64).fit(trajectories(3, seed=13))
    off = g.covariances_ - torch.diag_embed(torch.diagonal(g.covariances_, dim1=-2, dim2=-1))
    assert off.abs().max() == 0
    assert g.n_parameters() == 4 * 4 + 4 * 4 + 3


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA not available")
def test_cuda_matches_cpu():
    X = trajectories(8, seed=14)
    cpu = BatchedGMM(5, init="time_bins", dtype=torch.float64).fit(X)
    gpu = BatchedGMM(5, init="time_bins", dtype=torch.float64, device="cuda").fit(X)
    assert gpu.means_.is_cuda
    torch.testing.assert_close(gpu.score(X).cpu(), cpu.score(X), rtol=1e-6, atol=1e-6)
    g32 = BatchedGMM(5, device="cuda").fit(X)
    assert torch.isfinite(g32.score(X)).all()


# ------------------------------------------------------------------------------- encoder
def encoder_data(B=5, T=60, F=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, T)
    X = torch.stack(
        [torch.sin(2 * math.pi * (f + 1) * t[:, None] + torch.rand(3, generator=g)) for f in range(F)], dim=1
    )  # (T, F, 3)
    X = X[None] + 0.05 * torch.randn(B, T, F, 3, generator=g)
    lengths = torch.tensor([T, T - 10, T - 20, T, T - 5][:B])
    for b in range(B):
        X[b, lengths[b]:] = float("nan")  # padding holds anything
    return X, lengths


def test_encoder_shapes_and_representation_layout():
    X, lengths = encoder_data()
    K, F = 4, 3
    enc = GMMEncoder(K=K, random_state=0, representation=["means"])
    assert isinstance(enc, Encoder) and enc.name == "gmm"
    assert enc.fit_many(X, lengths) is enc
    r = enc.representation()
    assert r.shape == (5, 4 * K * F) and enc.representation_size() == 4 * K * F
    assert torch.isfinite(r).all()
    # feature-major, components in time order, (t, ξ) per component
    torch.testing.assert_close(r[:, : 4 * K].reshape(5, K, 4), enc.means_[:, 0])
    t = r.reshape(5, F, K, 4)[..., 0]
    assert torch.all(t[..., 1:] >= t[..., :-1]) and t.min() >= 0 and t.max() <= 1
    parts = ("means", "priors", "covariances")
    full = enc.representation(parts)
    assert full.shape == (5, F * K * (4 + 1 + 10)) == (5, enc.representation_size(parts))
    blk = full.reshape(5, F, -1)
    torch.testing.assert_close(blk[..., 4 * K : 5 * K], enc.weights_)
    cov = enc.covariances_
    torch.testing.assert_close(blk[..., 5 * K + 1].reshape(5, F), cov[:, :, 0, 0, 1])  # (0,1) of k=0
    with pytest.raises(ValueError):
        enc.representation(("means", "means"))
    with pytest.raises(ValueError):
        enc.representation(("velocity",))


def test_encoder_log_likelihood():
    X, lengths = encoder_data()
    enc = GMMEncoder(K=4).fit_many(X, lengths)
    ll = enc.log_likelihood(X, lengths)
    assert ll.shape == (5, 3) and torch.isfinite(ll).all()
    # per point mean of the fitted models = the GMM's own score
    P, mask, _ = sequence_points(X, lengths)
    torch.testing.assert_close(ll.reshape(-1), enc.gmm.score(P, mask))
    # sample 0 scored by every fitted sample's models: its own fit is best on average
    cross = enc.log_likelihood(X[[0] * 5], lengths[[0] * 5], models=torch.arange(5))
    assert cross.shape == (5, 3)
    assert cross[0].mean() >= cross[1:].mean(1).max()


def test_encoder_default_times_and_given_times():
    lengths = torch.tensor([5, 1, 0])
    t = default_times(lengths, 6)
    torch.testing.assert_close(t[0, :5], torch.linspace(0, 1, 5))
    assert t[1, 0] == 0
    X = torch.randn(3, 6, 2, 3)
    enc = GMMEncoder(K=2).fit_many(X, lengths)  # lengths 1 and 0 must not crash
    assert torch.isfinite(enc.representation()).all()
    a = GMMEncoder(K=2, init="time_bins").fit_many(X[:1], lengths[:1])
    b = GMMEncoder(K=2, init="time_bins").fit_many(X[:1], lengths[:1], times=t[:1])
    torch.testing.assert_close(a.representation(), b.representation())


def test_encoder_state_dict_round_trip():
    X, lengths = encoder_data()
    enc = GMMEncoder(K=3, random_state=1, representation=["means", "priors"]).fit_many(X, lengths)
    state = enc.state_dict()
    assert state["encoder"] == "gmm" and isinstance(state["format_version"], int)
    assert state["config"]["dtype"] == "float32" and state["config"]["K"] == 3
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    loaded = torch.load(buf, weights_only=True)
    back = GMMEncoder.from_state_dict(loaded)
    assert torch.equal(back.representation(), enc.representation())
    assert torch.equal(back.log_likelihood(X, lengths), enc.log_likelihood(X, lengths))
    other = GMMEncoder(K=3).load_state_dict(state)
    assert torch.equal(other.representation(("means",)), enc.representation(("means",)))
    with pytest.raises(ValueError):
        GMMEncoder(K=4).load_state_dict(state)
    with pytest.raises(ValueError):
        GMMEncoder(K=3).load_state_dict({**state, "format_version": 99})


def test_encoder_determinism_and_options():
    X, lengths = encoder_data(seed=3)
    a = GMMEncoder(K=4, random_state=7).fit_many(X, lengths).representation()
    b = GMMEncoder(K=4, random_state=7).fit_many(X, lengths).representation()
    assert torch.equal(a, b)
    with pytest.raises(TypeError):
        GMMEncoder(K=4, bogus=1)
    with pytest.raises(TypeError):
        GMMEncoder(K=4, name="hmm")
    # the whole Hydra ``encoder`` group can be passed as keywords
    cfg = dict(name="gmm", K=4, init="kmeans++", reg_covar=1e-4, tol=1e-3, max_iter=100, representation=["means"])
    assert GMMEncoder(**cfg).K == 4
    with pytest.raises(ValueError):
        GMMEncoder(K=4, init="nope")
    enc64 = GMMEncoder(K=4, dtype="float64").fit_many(X, lengths)
    assert enc64.representation().dtype == torch.float64


@pytest.mark.parametrize("init", ["kmeans++", "time_bins"])
def test_batch_size_does_not_change_results(init):
    X = trajectories(9, n=70, seed=15)
    mask = torch.arange(70)[None] < torch.tensor([70, 40, 55, 70, 62, 30, 70, 45, 66])[:, None]
    a = BatchedGMM(4, init=init, dtype=torch.float64, batch_size=2).fit(X, mask)
    b = BatchedGMM(4, init=init, dtype=torch.float64).fit(X, mask)
    for attr in ("weights_", "means_", "covariances_", "lower_bound_"):
        torch.testing.assert_close(getattr(a, attr), getattr(b, attr), rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(a.n_iter_, b.n_iter_)
    Xe, lengths = encoder_data()
    ea = GMMEncoder(K=3, init=init, batch_size=4).fit_many(Xe, lengths)
    eb = GMMEncoder(K=3, init=init).fit_many(Xe, lengths)
    torch.testing.assert_close(ea.representation(), eb.representation(), rtol=1e-4, atol=1e-4)


def test_register():
    from haul.registry import Registries

    reg = Registries()
    register(reg)
    assert reg.encoders.get("gmm") is GMMEncoder
