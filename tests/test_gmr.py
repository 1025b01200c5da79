"""Batched Gaussian Mixture Regression (haul.trajectory.gmr) against the ``gmr`` package."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from haul.trajectory.gmr import gmr

gmr_pkg = pytest.importorskip("gmr")

torch.set_num_threads(1)

TOL = 1e-6  # float64, against the gmr package on identical parameters (measured ~1e-15)


def _random_models(M=4, K=5, D=4, seed=0, time_scale=1.0):
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.ones(K), size=M)
    mu = rng.normal(size=(M, K, D))
    mu[..., 0] = np.sort(rng.uniform(0, 1, (M, K)), axis=1) * time_scale
    A = rng.normal(size=(M, K, D, D)) * 0.3
    cov = A @ A.transpose(0, 1, 3, 2) + 0.01 * np.eye(D)
    return w, mu, cov


def _reference(w, mu, cov, x, in_dims):
    """Per model: gmr.predict mean, total covariance and Eq. 9 covariance from gmr.condition."""
    M, K, D = mu.shape
    means, totals, papers = [], [], []
    for i in range(M):
        g = gmr_pkg.GMM(n_components=K, priors=w[i], means=mu[i], covariances=cov[i])
        xi = x[i] if x.ndim == 3 else x
        means.append(g.predict(list(in_dims), xi))
        tc, pc = [], []
        for q in range(xi.shape[0]):
            c = g.condition(list(in_dims), xi[q])
            m = (c.priors[:, None] * c.means).sum(0)
            d = c.means - m
            tc.append(np.einsum("k,kab->ab", c.priors, c.covariances) + np.einsum("k,ka,kb->ab", c.priors, d, d))
            pc.append(np.einsum("k,kab->ab", c.priors**2, c.covariances))
        totals.append(tc)
        papers.append(pc)
    return np.array(means), np.array(totals), np.array(papers)


@pytest.mark.parametrize("K", [1, 3, 10])
def test_matches_gmr_package_float64(K):
    w, mu, cov = _random_models(M=3, K=K, seed=K)
    t = np.linspace(-0.3, 1.3, 41)
    ref_mean, ref_total, ref_paper = _reference(w, mu, cov, t[:, None], (0,))
    args = (torch.tensor(w), torch.tensor(mu), torch.tensor(cov), torch.tensor(t))
    mean_p, cov_p = gmr(*args, covariance="paper")
    mean_t, cov_t = gmr(*args, covariance="total")
    assert mean_p.dtype == torch.float64 and mean_p.shape == (3, 41, 3) and cov_p.shape == (3, 41, 3, 3)
    assert np.abs(mean_p.numpy() - ref_mean).max() <= TOL
    assert np.abs(mean_t.numpy() - ref_mean).max() <= TOL
    assert np.abs(cov_t.numpy() - ref_total).max() <= TOL
    assert np.abs(cov_p.numpy() - ref_paper).max() <= TOL
    if K == 1:  # one component: both covariance definitions are the Schur complement
        assert torch.allclose(cov_p, cov_t, atol=1e-12)


def test_per_model_queries_and_several_inputs():
    w, mu, cov = _random_models(M=3, K=4, D=5, seed=7)
    rng = np.random.default_rng(1)
    # (M, Q) queries on time
    t = rng.uniform(-0.2, 1.2, size=(3, 17))
    ref_mean, ref_total, _ = _reference(w, mu, cov, t[..., None], (0,))
    mean, c = gmr(torch.tensor(w), torch.tensor(mu), torch.tensor(cov), torch.tensor(t), covariance="total")
    assert mean.shape == (3, 17, 4)
    assert np.abs(mean.numpy() - ref_mean).max() <= TOL
    assert np.abs(c.numpy() - ref_total).max() <= TOL
    # two input dimensions, (Q, D_in) queries shared by all models
    x = rng.normal(size=(11, 2))
    ref_mean, ref_total, ref_paper = _reference(w, mu, cov, x, (0, 2))
    mean, c = gmr(torch.tensor(w), torch.tensor(mu), torch.tensor(cov), torch.tensor(x), in_dims=(0, 2),
                  covariance="total")
    assert mean.shape == (3, 11, 3)
    assert np.abs(mean.numpy() - ref_mean).max() <= TOL
    assert np.abs(c.numpy() - ref_total).max() <= TOL
    _, cp = gmr(torch.tensor(w), torch.tensor(mu), torch.tensor(cov), torch.tensor(x), in_dims=(0, 2))
    assert np.abs(cp.numpy() - ref_paper).max() <= TOL


def test_far_away_queries_are_stable():
    """Queries far outside the data: log-space β stays finite and goes to the nearest component."""
    w, mu, cov = _random_models(M=2, K=6, seed=3)
    t = torch.tensor([-1e3, -50.0, 50.0, 1e3], dtype=torch.float64)
    for dt in (torch.float64, torch.float32):
        mean, c, beta = gmr(torch.tensor(w, dtype=dt), torch.tensor(mu, dtype=dt), torch.tensor(cov, dtype=dt),
                            t.to(dt), covariance="total", return_responsibilities=True)
        assert torch.isfinite(mean).all() and torch.isfinite(c).all() and torch.isfinite(beta).all()
        assert torch.allclose(beta.sum(-1), torch.ones((), dtype=dt), atol=1e-5)
    # float64 agrees with the gmr package (which also normalises safely) at ±50
    ref_mean, ref_total, _ = _reference(w, mu, cov, np.array([[-50.0], [50.0]]), (0,))
    mean, c = gmr(torch.tensor(w), torch.tensor(mu), torch.tensor(cov), torch.tensor([-50.0, 50.0]),
                  covariance="total")
    assert np.abs(mean.numpy() - ref_mean).max() <= 1e-6 * max(1.0, np.abs(ref_mean).max())
    assert np.abs(c.numpy() - ref_total).max() <= 1e-6 * max(1.0, np.abs(ref_total).max())


def test_float32_close_to_float64():
    w, mu, cov = _random_models(M=5, K=10, seed=11)
    t = torch.linspace(0, 1, 200)
    m64, c64 = gmr(torch.tensor(w), torch.tensor(mu), torch.tensor(cov), t.double(), covariance="total")
    m32, c32 = gmr(torch.tensor(w).float(), torch.tensor(mu).float(), torch.tensor(cov).float(), t,
                   covariance="total")
    assert m32.dtype == torch.float32
    assert (m32.double() - m64).abs().max() <= 1e-4 * (1 + m64.abs().max())
    assert (c32.double() - c64).abs().max() <= 1e-4 * (1 + c64.abs().max())


def test_paper_covariance_is_below_total_and_priors_flag():
    w, mu, cov = _random_models(M=3, K=5, seed=5)
    t = torch.linspace(0, 1, 30, dtype=torch.float64)
    args = (torch.tensor(w), torch.tensor(mu), torch.tensor(cov), t)
    _, cp = gmr(*args, covariance="paper")
    _, ct = gmr(*args, covariance="total")
    assert torch.linalg.eigvalsh(ct - cp).min() >= -1e-12  # Σ β² Σ̂ <= Σ β Σ̂ <= total
    assert torch.linalg.eigvalsh(cp).min() > 0
    # Eq. 8 as printed (no priors) == standard GMR with uniform priors
    m_np, c_np = gmr(*args, priors=False, covariance="total")
    uni = torch.full_like(args[0], 1.0 / 5)
    m_u, c_u = gmr(uni, *args[1:], covariance="total")
    assert torch.allclose(m_np, m_u, atol=1e-12) and torch.allclose(c_np, c_u, atol=1e-12)


def test_responsibilities_and_conditionals_by_hand():
    """One model, a query: β (Eq. 8), ξ̂_k and Σ̂_k (Eq. 7), Eq. 9, computed by hand."""
    w, mu, cov = _random_models(M=1, K=3, seed=2)
    tq = 0.37
    logp = []
    xk, Sk = [], []
    for k in range(3):
        m, S = mu[0, k], cov[0, k]
        logp.append(np.log(w[0, k]) - 0.5 * (np.log(2 * np.pi * S[0, 0]) + (tq - m[0]) ** 2 / S[0, 0]))
        xk.append(m[1:] + S[1:, 0] / S[0, 0] * (tq - m[0]))
        Sk.append(S[1:, 1:] - np.outer(S[1:, 0], S[0, 1:]) / S[0, 0])
    b = np.exp(np.array(logp) - max(logp))
    b /= b.sum()
    mean, c, beta = gmr(torch.tensor(w), torch.tensor(mu), torch.tensor(cov), torch.tensor([tq]),
                        return_responsibilities=True)
    assert np.allclose(beta[0, 0].numpy(), b, atol=1e-12)
    assert np.allclose(mean[0, 0].numpy(), sum(b[k] * xk[k] for k in range(3)), atol=1e-12)
    assert np.allclose(c[0, 0].numpy(), sum(b[k] ** 2 * Sk[k] for k in range(3)), atol=1e-12)


def test_bad_inputs():
    w, mu, cov = (torch.tensor(a) for a in _random_models(M=2, K=3))
    t = torch.linspace(0, 1, 5, dtype=torch.float64)
    with pytest.raises(ValueError, match="covariance"):
        gmr(w, mu, cov, t, covariance="nope")
    with pytest.raises(ValueError, match="weights"):
        gmr(w[:, :2], mu, cov, t)
    with pytest.raises(ValueError, match="in_dims"):
        gmr(w, mu, cov, t, in_dims=(4,))
    with pytest.raises(ValueError, match="output"):
        gmr(w, mu, cov, t, in_dims=(0, 1, 2, 3))
    with pytest.raises(ValueError, match="t must have shape"):
        gmr(w, mu, cov, torch.zeros(3, 5, dtype=torch.float64))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    w, mu, cov = (torch.tensor(a) for a in _random_models(M=6, K=10, seed=4))
    t = torch.linspace(-0.2, 1.2, 100, dtype=torch.float64)
    for covariance in ("paper", "total"):
        m0, c0 = gmr(w, mu, cov, t, covariance=covariance)
        m1, c1 = gmr(w.cuda(), mu.cuda(), cov.cuda(), t.cuda(), covariance=covariance)
        assert m1.is_cuda
        assert torch.allclose(m1.cpu(), m0, atol=1e-10) and torch.allclose(c1.cpu(), c0, atol=1e-10)


def test_fitted_trajectory_models_match_gmr_package():
    """Parameters of GMMs fitted on (t, ξ) trajectories (narrow in time), 200 time stamps."""
    from haul.encoders.gmm import BatchedGMM

    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 200)
    X = np.stack([np.column_stack([t, np.sin(2 * np.pi * (t + p)), np.cos(3 * t + p), t * p])
                  + rng.normal(scale=[0, 0.01, 0.01, 0.01], size=(200, 4)) for p in (0.1, 0.5, 0.9)])
    g = BatchedGMM(10, dtype=torch.float64, reg_covar=1e-4).fit(torch.tensor(X))
    w, mu, cov = g.weights_.numpy(), g.means_.numpy(), g.covariances_.numpy()
    ref_mean, ref_total, ref_paper = _reference(w, mu, cov, t[:, None], (0,))
    mean, cp = gmr(g.weights_, g.means_, g.covariances_, torch.tensor(t))
    _, ct = gmr(g.weights_, g.means_, g.covariances_, torch.tensor(t), covariance="total")
    assert np.abs(mean.numpy() - ref_mean).max() <= TOL
    assert np.abs(cp.numpy() - ref_paper).max() <= TOL
    assert np.abs(ct.numpy() - ref_total).max() <= TOL
    # the regression follows the curves
    assert np.sqrt(((mean.numpy() - X[..., 1:]) ** 2).mean()) < 0.05
