"""Tests of the public mixture package :mod:`haul.mixture` (EM, kernels, Cholesky policy, diagnostics)."""
from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
import torch

import haul.mixture as mx
from haul.mixture import (
    BatchedGMM,
    StandardFrame,
    as_device,
    as_dtype,
    diagonal_coefficients,
    diagonal_features,
    gaussian_coefficients,
    gmr,
    jittered_cholesky,
    kmeans,
    nearest_center,
    quadratic_features,
    tri_index,
)


def _two_clusters(B=3, n=300, seed=0):
    """``B`` data sets of two well-separated 2-D Gaussian clusters (weights 0.3 / 0.7)."""
    g = torch.Generator().manual_seed(seed)
    n0 = int(0.3 * n)
    a = torch.randn(B, n0, 2, generator=g) * 0.2 + torch.tensor([-2.0, 0.0])
    b = torch.randn(B, n - n0, 2, generator=g) * torch.tensor([0.3, 0.1]) + torch.tensor([2.0, 1.0])
    return torch.cat([a, b], 1)


def test_public_names_are_exported():
    for name in mx.__all__:
        assert hasattr(mx, name), name
    assert not any(n.startswith("_") for n in mx.__all__)


def test_shapes_of_fit_and_scoring():
    B, N, D, K = 4, 120, 3, 5
    X = torch.randn(B, N, D)
    mask = torch.arange(N)[None] < torch.tensor([120, 100, 80, 60])[:, None]
    g = BatchedGMM(K, random_state=0).fit(X, mask)
    assert g.weights_.shape == (B, K) and g.means_.shape == (B, K, D) and g.covariances_.shape == (B, K, D, D)
    assert g.score_samples(X).shape == (B, N)
    assert g.predict_proba(X).shape == (B, N, K)
    assert g.predict(X).shape == (B, N)
    assert g.score(X, mask).shape == (B,) and g.bic(X, mask).shape == (B,)
    for a in ("converged_", "n_iter_", "n_fallback_", "n_jitter_", "n_cov_failed_", "stopped_"):
        assert getattr(g, a).shape == (B,), a
    torch.testing.assert_close(g.weights_.sum(1), torch.ones(B), atol=1e-5, rtol=0)


def test_known_two_cluster_fit():
    X = _two_clusters()
    g = BatchedGMM(2, random_state=0, dtype="float64").fit(X)
    # components are sorted by dimension 0: the cluster at x = -2 first
    torch.testing.assert_close(g.means_[:, 0], torch.tensor([-2.0, 0.0], dtype=torch.float64).expand(3, 2),
                               atol=0.06, rtol=0)
    torch.testing.assert_close(g.means_[:, 1], torch.tensor([2.0, 1.0], dtype=torch.float64).expand(3, 2),
                               atol=0.06, rtol=0)
    torch.testing.assert_close(g.weights_, torch.tensor([0.3, 0.7], dtype=torch.float64).expand(3, 2),
                               atol=1e-6, rtol=0)
    sd = torch.sqrt(torch.diagonal(g.covariances_[:, 1], dim1=-2, dim2=-1))
    torch.testing.assert_close(sd, torch.tensor([0.3, 0.1], dtype=torch.float64).expand(3, 2), atol=0.04, rtol=0)
    d = g.diagnostics()
    assert d["models"] == 3 and d["converged"] == 3 and d["failed_models"] == 0
    # BIC prefers the true number of components
    bic = mx.select_k_bic(X, ks=(1, 2, 4), dtype="float64")
    assert min(bic, key=bic.get) == 2


def test_cholesky_policy_leaves_good_matrices_alone():
    A = torch.randn(6, 4, 4, dtype=torch.float64)
    S = A @ A.transpose(-1, -2) + 0.1 * torch.eye(4, dtype=torch.float64)
    r = jittered_cholesky(S, 1e-10)
    assert torch.equal(r.L, torch.linalg.cholesky(S)) and torch.equal(r.cov, S)
    assert not bool(r.jittered.any()) and not bool(r.failed.any())


def test_cholesky_policy_jitters_singular_and_replaces_broken_matrices():
    v = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    singular = torch.outer(v, v)  # rank 1: not positive definite
    broken = torch.full((3, 3), float("nan"), dtype=torch.float64)
    good = torch.eye(3, dtype=torch.float64) * 2.0
    S = torch.stack([good, singular, broken])
    r = jittered_cholesky(S, 1e-10)
    assert r.jittered.tolist() == [False, True, True]
    assert r.failed.tolist() == [False, False, True]
    assert bool(torch.isfinite(r.L).all())
    torch.testing.assert_close(r.L[1] @ r.L[1].T, r.cov[1])
    extra = r.cov[1] - singular  # only the diagonal was raised, by a small relative amount
    assert torch.count_nonzero(extra - torch.diag(torch.diagonal(extra))) == 0
    assert 0 < float(extra.diagonal().max()) < 1e-3 * float(singular.diagonal().abs().mean())
    assert torch.equal(r.cov[2], torch.eye(3, dtype=torch.float64)) and torch.equal(r.L[2], r.cov[2])
    # a caller-chosen fallback
    r2 = jittered_cholesky(S, 1e-10, fallback=3.0 * torch.eye(3, dtype=torch.float64))
    torch.testing.assert_close(r2.cov[2], 3.0 * torch.eye(3, dtype=torch.float64))


def test_diagnostics_count_a_forced_fallback():
    """Two components of model 1 lie on lines (no spread in y): with reg_covar = 0 their
    covariances are singular, the Cholesky policy jitters them, and the fit says so."""
    g0 = torch.Generator().manual_seed(1)
    X = torch.randn(2, 200, 2, generator=g0, dtype=torch.float64)
    x = torch.randn(200, generator=g0, dtype=torch.float64)
    X[1, :, 0] = torch.where(torch.arange(200) < 100, x - 5.0, x + 5.0)
    X[1, :, 1] = torch.where(torch.arange(200) < 100, 0.0, 1.0)  # constant within each line
    g = BatchedGMM(2, reg_covar=0.0, dtype="float64", init="time_bins").fit(X)
    assert int(g.n_jitter_[0]) == 0 and int(g.n_jitter_[1]) > 0
    d = g.diagnostics()
    assert d["covariance_jitter_models"] == 1 and d["failed_models"] == 1
    assert d["covariance_jitter_events"] == int(g.n_jitter_.sum())
    assert bool(torch.isfinite(g.covariances_).all()) and bool(torch.isfinite(g.score(X)).all())
    json.dumps(d)  # plain ints and floats


def test_diagnostics_count_non_convergence():
    X = _two_clusters(B=2)
    d = BatchedGMM(6, max_iter=1, random_state=0).fit(X).diagnostics()
    assert d["not_converged"] == 2 and d["n_iter_max"] == 1 and d["max_iter"] == 1


def test_encoder_exposes_diagnostics_and_keeps_them_in_its_state():
    from haul.encoders.gmm import GMMEncoder

    g = torch.Generator().manual_seed(0)
    X = torch.randn(3, 40, 2, 3, generator=g).cumsum(1) * 0.1
    enc = GMMEncoder(K=3, reg_covar=1e-3).fit_many(X, torch.tensor([40, 35, 30]))
    d = enc.diagnostics_
    assert d["models"] == 6 and d["converged"] + d["not_converged"] == 6
    json.dumps(d)
    again = GMMEncoder(K=3, reg_covar=1e-3).load_state_dict(enc.state_dict())
    assert again.diagnostics_ == d


def test_old_private_names_stay_importable_from_the_encoder_module():
    from haul.encoders import gmm

    for name in ("BatchedGMM", "GMMEncoder", "select_k_bic", "register", "_as_dtype", "_Tri", "_tri", "_Frame",
                 "_features_t", "_safe_cholesky", "_coefficients", "_kmeans", "_nearest", "_time_bins"):
        assert hasattr(gmm, name), name
    L, cov, bumped = gmm._safe_cholesky(torch.eye(2, dtype=torch.float64)[None], 1e-10)
    assert L.shape == (1, 2, 2) and not bool(bumped.any())


def test_quadratic_features_and_coefficients_give_gaussian_log_densities():
    g = torch.Generator().manual_seed(2)
    B, K, N, D = 2, 3, 7, 4
    X = torch.randn(B, N, D, generator=g, dtype=torch.float64)
    mu = torch.randn(B, K, D, generator=g, dtype=torch.float64)
    A = torch.randn(B, K, D, D, generator=g, dtype=torch.float64)
    cov = A @ A.transpose(-1, -2) + 0.5 * torch.eye(D, dtype=torch.float64)
    log_w = torch.log(torch.softmax(torch.randn(B, K, generator=g, dtype=torch.float64), 1))
    tri = tri_index(D, X.device)
    coef = gaussian_coefficients(log_w, mu, torch.linalg.cholesky(cov), tri)  # (B, K, Q)
    phi = quadratic_features(X, tri)  # (B, Q, N)
    assert torch.equal(quadratic_features(X, tri, points_last=False), phi.transpose(1, 2))
    ref = torch.distributions.MultivariateNormal(mu[:, :, None], cov[:, :, None]).log_prob(X[:, None]) + log_w[..., None]
    torch.testing.assert_close(torch.bmm(coef, phi), ref)


def test_standard_frame_round_trip():
    X = torch.randn(2, 50, 3, dtype=torch.float64) * torch.tensor([1.0, 10.0, 0.01]) + 5.0
    fr = StandardFrame.from_data(X, torch.ones(2, 50, dtype=torch.float64), 0.0)
    Xs = fr.points(X, torch.float64)
    torch.testing.assert_close(Xs.mean(1), torch.zeros(2, 3, dtype=torch.float64), atol=1e-12, rtol=0)
    torch.testing.assert_close(Xs.var(1, unbiased=False), torch.ones(2, 3, dtype=torch.float64))
    mu = X[:, :4]
    torch.testing.assert_close(fr.means_out(fr.means_in(mu)), mu)


def test_kmeans_recovers_two_clusters_and_classic_seeding():
    X = _two_clusters(B=2).float()
    w = torch.ones(2, 300)
    u = torch.rand(2, 1 + mx.kmeans_trials(2), dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    labels, centers = kmeans(X, w, 2, 30, u)
    assert labels.shape == (2, 300) and centers.shape == (2, 2, 2)
    for b in range(2):
        assert len(set(labels[b, :90].tolist())) == 1 and len(set(labels[b, 90:].tolist())) == 1
    labels1, _ = kmeans(X, w, 2, 30, u[:, :2], n_trials=1)
    assert labels1.shape == (2, 300)


def test_dtype_and_device_parsing():
    assert as_dtype("float32") is torch.float32 and as_dtype("torch.float64") is torch.float64
    assert as_dtype(torch.float64) is torch.float64
    with pytest.raises(ValueError, match="float32 or float64"):
        as_dtype("int8")
    with pytest.raises(ValueError, match="float32 or float64"):
        BatchedGMM(2, dtype="half")
    assert as_device(None) == torch.device("cpu") and as_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="device"):
        as_device("no-such-device")


def test_gmr_falls_back_with_a_warning_instead_of_raising():
    w = torch.full((1, 2), 0.5, dtype=torch.float64)
    mu = torch.tensor([[[0.0, 0.0], [1.0, 1.0]]], dtype=torch.float64)
    cov = torch.eye(2, dtype=torch.float64).repeat(1, 2, 1, 1)
    cov[0, 1, 0, 0] = float("nan")  # an input block that no jitter can repair
    with pytest.warns(RuntimeWarning, match="replaced by the identity"):
        mean, c = gmr(w, mu, cov, torch.linspace(0, 1, 5))
    assert mean.shape == (1, 5, 1) and c.shape == (1, 5, 1, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ok_cov = torch.eye(2, dtype=torch.float64).repeat(1, 2, 1, 1)
        gmr(w, mu, ok_cov, torch.linspace(0, 1, 5))
    assert math.isfinite(float(gmr(w, mu, ok_cov, torch.tensor([0.5]))[0]))


def test_diagonal_features_and_coefficients_give_gaussian_log_densities():
    g = torch.Generator().manual_seed(4)
    B, K, N, D = 2, 3, 7, 4
    X = torch.randn(B, N, D, generator=g, dtype=torch.float64)
    mu = torch.randn(B, K, D, generator=g, dtype=torch.float64)
    var = torch.rand(B, K, D, generator=g, dtype=torch.float64) + 0.1
    log_w = torch.log(torch.softmax(torch.randn(B, K, generator=g, dtype=torch.float64), 1))
    phi = diagonal_features(X)  # (B, 2D + 1, N)
    assert phi.shape == (B, 2 * D + 1, N)
    assert torch.equal(diagonal_features(X, points_last=False), phi.transpose(1, 2))
    ref = torch.distributions.Normal(mu[:, :, None], var[:, :, None].sqrt()).log_prob(X[:, None]).sum(-1) + log_w[..., None]
    torch.testing.assert_close(torch.bmm(diagonal_coefficients(log_w, mu, var), phi), ref)


def test_diag_fit_scores_and_is_a_fixed_point_of_diagonal_em():
    """The short diagonal feature map fits diagonal Gaussians: its scores are theirs, and one
    more E/M step (written out here) from the fitted parameters moves them by little."""
    X = _two_clusters(B=3, n=200, seed=5).double()
    noise = torch.randn(3, 200, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    X = torch.cat([X, X[..., :1] * 0.5 + 0.1 * noise], -1)  # D = 3
    g = BatchedGMM(3, covariance_type="diag", dtype=torch.float64, tol=1e-8, max_iter=200).fit(X)
    assert bool(g.converged_.all())  # a fixed point only once converged (a spare component can drift for long)
    w, mu, cov = g.weights_, g.means_, g.covariances_
    ref = torch.distributions.Normal(mu[:, :, None], torch.diagonal(cov, dim1=-2, dim2=-1)[:, :, None].sqrt())
    lp = ref.log_prob(X[:, None]).sum(-1) + torch.log(w)[..., None]  # (B, K, N)
    torch.testing.assert_close(g.score_samples(X), torch.logsumexp(lp, 1))
    r = torch.softmax(lp, 1)
    nk = r.sum(-1)
    mu1 = torch.einsum("bkn,bnd->bkd", r, X) / nk[..., None]
    var1 = torch.einsum("bkn,bnd->bkd", r, X * X) / nk[..., None] - mu1 ** 2 + 1e-6
    torch.testing.assert_close(mu1, mu, atol=1e-3, rtol=0)
    torch.testing.assert_close(var1, torch.diagonal(cov, dim1=-2, dim2=-1), atol=1e-3, rtol=1e-3)
    torch.testing.assert_close(nk / nk.sum(1, keepdim=True), w, atol=1e-4, rtol=0)


def _first_nearest(X, C):
    """The first nearest centre of every point, from float64 squared distances (``torch.cdist``
    is no reference for ties: its float32 distances to two equal centres can differ in the last
    bit, by CPU, so that its argmin takes the second)."""
    return ((X.double()[:, :, None] - C.double()[:, None]) ** 2).sum(-1).argmin(-1)


def test_nearest_center_is_the_first_minimum_like_argmin():
    g = torch.Generator().manual_seed(6)
    X = torch.randn(4, 500, 3, generator=g)
    C = torch.randn(4, 6, 3, generator=g)
    C[:, 4] = C[:, 1]  # duplicated centres: ties go to the first one
    C[2, 5] = X[2, 7]
    ref = _first_nearest(X, C)
    got = nearest_center(X, C)
    assert got.dtype == torch.long and torch.equal(got, ref)
    assert not bool((got == 4).any())
    Xn = X.clone()
    Xn[0, 3] = float("nan")  # no minimum: a valid index all the same
    assert 0 <= int(nearest_center(Xn, C)[0, 3]) < 6


def test_init_points_subsamples_the_kmeans_only():
    X = _two_clusters(B=3, n=400, seed=7)
    full = BatchedGMM(2, random_state=0).fit(X)
    same = BatchedGMM(2, random_state=0, init_points=400).fit(X)  # no subsampling when N <= init_points
    assert torch.equal(full.means_, same.means_)
    sub = BatchedGMM(2, random_state=0, init_points=50).fit(X)  # k-means on every 8th point, EM on all
    torch.testing.assert_close(sub.score(X), full.score(X), atol=1e-3, rtol=0)
    torch.testing.assert_close(sub.means_, full.means_, atol=1e-2, rtol=0)
    with pytest.raises(ValueError, match="init_points"):
        BatchedGMM(2, init_points=0)


def test_nearest_center_in_blocks_of_points_is_the_same(monkeypatch):
    import haul.mixture.init as init

    monkeypatch.setattr(init, "_NEAREST_BLOCK_BYTES", 1)  # blocks of the 512-point minimum
    g = torch.Generator().manual_seed(11)
    X = torch.randn(3, 1700, 4, generator=g)
    C = torch.randn(3, 7, 4, generator=g)
    C[:, 5] = C[:, 2]  # ties go to the first centre in every block
    X[1, 900] = float("nan")
    ref = _first_nearest(X, C)
    buf = torch.empty(3, 7, 1700)
    for out in (None, buf):
        got = init.nearest_center(X, C, out)
        assert got.shape == (3, 1700) and not bool((got == 5).any())
        valid = torch.isfinite(X).all(-1)
        assert torch.equal(got[valid], ref[valid]) and 0 <= int(got[1, 900]) < 7


def test_estep_in_blocks_of_points_is_the_same_fit(monkeypatch):
    """On CPUs the E-step cuts long point sets into cache-sized blocks: the same fit to rounding."""
    import haul.mixture.em as em

    X = _two_clusters(B=5, n=1500, seed=9)
    whole = BatchedGMM(2, random_state=0).fit(X)
    calls = []
    real = em.responsibilities_
    monkeypatch.setattr(em, "responsibilities_", lambda lp, *a: calls.append(lp.shape[-1]) or real(lp, *a))
    g = BatchedGMM(2, random_state=0)
    g._estep_block_bytes = 1  # blocks of the 256-point minimum
    g.fit(X)
    assert max(calls) == 256 and len(calls) == 6 * int(g.n_iter_.max())  # 1500 points in 6 blocks
    assert torch.equal(g.n_iter_, whole.n_iter_)
    torch.testing.assert_close(g.means_, whole.means_, atol=1e-5, rtol=0)
    torch.testing.assert_close(g.covariances_, whole.covariances_, atol=1e-5, rtol=0)
    torch.testing.assert_close(g.lower_bound_, whole.lower_bound_, atol=2e-5, rtol=0)  # float32 sums
