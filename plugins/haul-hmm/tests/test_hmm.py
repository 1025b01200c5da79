"""The batched Gaussian HMM (haul-hmm): agreement with hmmlearn, batching, masks, encoder API."""
import io
import math

import numpy as np
import pytest
import torch

from haul_hmm.hmm import BatchedHMM, HMMEncoder

torch.set_num_threads(1)

F64 = torch.float64


def walk(rng, T, D=3, scale=0.3):
    """A smooth random trajectory plus noise: something HMM states can segment."""
    return np.cumsum(rng.normal(size=(T, D)), 0) * scale + rng.normal(size=(T, D)) * 0.1


def padded(seqs, fill=np.nan):
    T = max(len(s) for s in seqs)
    X = np.full((len(seqs), T, seqs[0].shape[1]), fill)
    for i, s in enumerate(seqs):
        X[i, :len(s)] = s
    return torch.tensor(X), torch.tensor([len(s) for s in seqs])


def ref_log_prob(pi, A, means, covs, X, observed):
    """Plain numpy forward algorithm in log space; unobserved frames have emission 1."""
    K = len(pi)
    logB = np.zeros((len(X), K))
    for k in range(K):
        d = X - means[k]
        P = np.linalg.inv(covs[k])
        _, logdet = np.linalg.slogdet(covs[k])
        logB[:, k] = -0.5 * (np.einsum("ti,ij,tj->t", d, P, d) + logdet + X.shape[1] * math.log(2 * math.pi))
    logB[~observed] = 0.0
    with np.errstate(divide="ignore"):
        la, lA = np.log(pi) + logB[0], np.log(A)
    for t in range(1, len(X)):
        m = la.max()
        with np.errstate(divide="ignore"):
            la = m + np.log(np.exp(la - m) @ np.exp(lA)) + logB[t]
    m = la.max()
    return m + np.log(np.exp(la - m).sum())


# ----------------------------------------------------------------------------- hmmlearn
def _hmmlearn():
    return pytest.importorskip(
        "hmmlearn.hmm", reason="hmmlearn is not installed (pip install hmmlearn==0.3.3): the comparison is skipped")


def _make_hmmlearn(hmm, cov_type, K, n_iter, sp, A, mu, C):
    # no priors (covars_prior=0), no re-initialisation: plain maximum-likelihood Baum-Welch
    h = hmm.GaussianHMM(K, covariance_type=cov_type, init_params="", params="stmc", covars_prior=0.0,
                        n_iter=max(n_iter, 1), tol=-np.inf, implementation="log")
    h.startprob_, h.transmat_, h.means_ = sp, A, mu
    h.covars_ = C if cov_type == "full" else np.diagonal(C, axis1=1, axis2=2)
    return h


@pytest.mark.parametrize("topology", ["left_to_right", "ergodic"])
@pytest.mark.parametrize("cov_type", ["full", "diag"])
def test_agrees_with_hmmlearn(topology, cov_type):
    hmm = _hmmlearn()
    rng = np.random.default_rng(1)
    K, n_iter = 4, 5
    seqs = [walk(rng, T) for T in (60, 45, 72)]  # one model per sequence, padded together
    X, L = padded(seqs)
    # initial parameters from our own initialisation, handed to both implementations
    init = BatchedHMM(K, topology=topology, covariance_type=cov_type, n_iter=0, reg_covar=0.0, dtype=F64).fit(X, L)
    p0 = [init.startprob_, init.transmat_, init.means_, init.covariances_]
    # 0 iterations: the exact forward algorithm
    ours0 = BatchedHMM.from_parameters(*p0, dtype=F64).log_prob(X, L)
    ours = BatchedHMM(K, topology=topology, covariance_type=cov_type, n_iter=n_iter, tol=0.0, reg_covar=0.0, dtype=F64,
                      startprob_init=p0[0], transmat_init=p0[1], means_init=p0[2], covariances_init=p0[3]).fit(X, L)
    assert bool((ours.n_iter_ == n_iter).all())
    lp = ours.log_prob(X, L)
    for m, s in enumerate(seqs):
        sp, A, mu, C = (v[m].numpy() for v in p0)
        h0 = _make_hmmlearn(hmm, cov_type, K, 0, sp, A, mu, C)
        assert float(ours0[m]) == pytest.approx(h0.score(s), abs=1e-6)
        h = _make_hmmlearn(hmm, cov_type, K, n_iter, sp, A, mu, C).fit(s)
        assert float(lp[m]) == pytest.approx(h.score(s), abs=1e-6)
        if topology == "left_to_right":  # ergodic states are re-ordered by occupancy time
            np.testing.assert_allclose(ours.means_[m].numpy(), h.means_, atol=1e-8)
            np.testing.assert_allclose(ours.transmat_[m].numpy(), h.transmat_, atol=1e-8)
        # float32 tracks the float64 result closely
    ours32 = BatchedHMM(K, topology=topology, covariance_type=cov_type, n_iter=n_iter, tol=0.0, reg_covar=0.0,
                        startprob_init=p0[0], transmat_init=p0[1], means_init=p0[2], covariances_init=p0[3]).fit(X, L)
    np.testing.assert_allclose(ours32.log_prob(X, L).numpy(), lp.numpy(), atol=5e-3)


# --------------------------------------------------------------------- batching and masks
@pytest.mark.parametrize("topology", ["left_to_right", "ergodic"])
def test_batched_equals_one_by_one(topology):
    rng = np.random.default_rng(2)
    seqs = [walk(rng, T) for T in (50, 31, 64, 12, 40)]
    X, L = padded(seqs)  # NaN padding must be ignored
    opts = dict(topology=topology, n_iter=40, dtype=F64, random_state=3)
    together = BatchedHMM(5, **opts).fit(X, L)
    small_chunks = BatchedHMM(5, batch_size=2, **opts).fit(X, L)
    for m, s in enumerate(seqs):
        alone = BatchedHMM(5, **opts)
        if topology == "ergodic":  # the same k-means draws as in the batch: hand over the batch's init
            ref = BatchedHMM(5, **dict(opts, n_iter=0)).fit(X, L)
            alone.startprob_init, alone.transmat_init = ref.startprob_[m:m + 1], ref.transmat_[m:m + 1]
            alone.means_init, alone.covariances_init = ref.means_[m:m + 1], ref.covariances_[m:m + 1]
            alone.n_iter = 40
            together_m = BatchedHMM(5, **opts)
            together_m.startprob_init, together_m.transmat_init = ref.startprob_, ref.transmat_
            together_m.means_init, together_m.covariances_init = ref.means_, ref.covariances_
            tm = together_m.fit(X, L)
        else:
            tm = together
        alone.fit(torch.tensor(s)[None])
        for name in ("means_", "covariances_", "transmat_", "startprob_"):
            np.testing.assert_allclose(getattr(tm, name)[m].numpy(), getattr(alone, name)[0].numpy(), atol=1e-8,
                                       err_msg=name)
        assert float(tm.lower_bound_[m]) == pytest.approx(float(alone.lower_bound_[0]), abs=1e-9)
    assert len(set(together.n_iter_.tolist())) > 1  # models converged at different iterations
    # chunking changes nothing
    for name in ("means_", "transmat_", "lower_bound_"):
        np.testing.assert_allclose(getattr(small_chunks, name).numpy(), getattr(together, name).numpy(), atol=1e-8)


def test_missing_frames_are_marginalised():
    rng = np.random.default_rng(4)
    s = walk(rng, 40)
    h = BatchedHMM(4, n_iter=5, dtype=F64).fit(torch.tensor(s)[None])
    p = [v[0].numpy() for v in (h.startprob_, h.transmat_, h.means_, h.covariances_)]
    observed = np.ones(40, bool)
    observed[[3, 17, 18]] = False
    # a mask and NaN frames are the same thing; both equal the reference forward algorithm
    by_mask = h.log_prob(torch.tensor(s)[None], mask=torch.tensor(observed)[None])
    s_nan = s.copy()
    s_nan[~observed] = np.nan
    by_nan = h.log_prob(torch.tensor(s_nan)[None])
    ref = ref_log_prob(*p, s, observed)
    assert float(by_mask[0]) == pytest.approx(ref, abs=1e-8)
    assert float(by_nan[0]) == pytest.approx(ref, abs=1e-8)
    # score is the mean over the observed frames only
    assert float(h.score(torch.tensor(s_nan)[None])[0]) == pytest.approx(ref / observed.sum(), abs=1e-9)
    # fitting with missing frames runs and keeps the likelihood finite
    h2 = BatchedHMM(4, n_iter=5, dtype=F64).fit(torch.tensor(s_nan)[None])
    assert bool(torch.isfinite(h2.lower_bound_).all())


def test_padding_content_and_lengths():
    rng = np.random.default_rng(5)
    s = walk(rng, 30)
    X = torch.tensor(np.concatenate([s, rng.normal(size=(10, 3)) * 1e6]))[None]  # garbage after the end
    a = BatchedHMM(3, n_iter=6, dtype=F64).fit(X, torch.tensor([30]))
    b = BatchedHMM(3, n_iter=6, dtype=F64).fit(torch.tensor(s)[None])
    np.testing.assert_allclose(a.means_.numpy(), b.means_.numpy(), atol=1e-9)
    np.testing.assert_allclose(a.transmat_.numpy(), b.transmat_.numpy(), atol=1e-9)
    assert float(a.log_prob(X, torch.tensor([30]))[0]) == pytest.approx(float(b.log_prob(torch.tensor(s)[None])[0]))


def test_degenerate_sequences():
    rng = np.random.default_rng(6)
    seqs = [walk(rng, 25), np.ones((25, 3)), walk(rng, 3), walk(rng, 1)]
    X, L = padded(seqs)
    L = torch.cat([L, torch.tensor([0])])
    X = torch.cat([X, torch.zeros(1, X.shape[1], 3)])
    for topology in ("left_to_right", "ergodic"):
        for cov in ("full", "diag"):
            h = BatchedHMM(5, topology=topology, covariance_type=cov, n_iter=10).fit(X, L)
            for name in ("means_", "covariances_", "transmat_", "startprob_", "lower_bound_"):
                assert bool(torch.isfinite(getattr(h, name)).all()), (topology, cov, name)
            np.testing.assert_allclose(h.transmat_.sum(-1).numpy(), 1.0, atol=1e-5)
            sc = h.score(X, L)
            assert bool(torch.isfinite(sc).all()) and float(sc[-1]) == 0.0


def test_left_to_right_structure_and_ergodic_order():
    rng = np.random.default_rng(7)
    X, L = padded([walk(rng, T) for T in (60, 48)])
    h = BatchedHMM(5, n_iter=10).fit(X, L)
    A = h.transmat_
    assert float(torch.tril(A, -1).abs().max()) == 0.0 and float(torch.triu(A, 2).abs().max()) == 0.0
    assert float(h.startprob_[:, 0].min()) == pytest.approx(1.0)
    assert bool((h.state_times_.diff(dim=1) >= 0).all())
    e = BatchedHMM(5, topology="ergodic", n_iter=10).fit(X, L)
    assert bool((e.state_times_.diff(dim=1) >= -1e-6).all())


def test_expected_trajectory_follows_the_states():
    # three plateaus: the left-to-right model with three states generates them in order
    levels = np.array([[0.0, 0, 0], [1.0, 2, 0], [3.0, 0, 1]])
    s = np.repeat(levels, [20, 30, 25], axis=0) + np.random.default_rng(8).normal(size=(75, 3)) * 0.05
    h = BatchedHMM(3, n_iter=20, dtype=F64).fit(torch.tensor(s)[None])
    np.testing.assert_allclose(h.means_[0].numpy(), levels, atol=0.05)
    # twice as long: the segments 20/30/25 frames become 40/60/50
    step = h.expected_trajectory(150, smooth=False)[0].numpy()
    np.testing.assert_allclose(step[:38], np.repeat(levels[:1], 38, 0), atol=0.05)
    np.testing.assert_allclose(step[42:98], np.repeat(levels[1:2], 56, 0), atol=0.05)
    np.testing.assert_allclose(step[102:], np.repeat(levels[2:], 48, 0), atol=0.05)
    smooth = h.expected_trajectory(150)[0].numpy()
    assert smooth.shape == (150, 3)
    np.testing.assert_allclose(smooth[[0, 70, 149]], levels, atol=0.1)  # the segment centres 20, 70, 125
    assert np.abs(np.diff(smooth, axis=0)).max() < 0.1  # continuous
    chain = h.expected_trajectory(150, method="chain")[0].numpy()
    np.testing.assert_allclose(chain[0], levels[0], atol=0.05)
    # an ergodic model of a periodic signal cycles through its states
    cyc = np.tile(np.repeat(levels, 10, axis=0), (4, 1)) + np.random.default_rng(9).normal(size=(120, 3)) * 0.05
    e = BatchedHMM(3, topology="ergodic", n_iter=20, dtype=F64).fit(torch.tensor(cyc)[None])
    g = e.expected_trajectory(120, smooth=False)[0].numpy()
    nearest = np.abs(g[:, None, :] - levels[None]).sum(-1).argmin(1)
    runs = [int(v) for i, v in enumerate(nearest) if i == 0 or v != nearest[i - 1]]
    assert len(runs) >= 10 and runs[:9] == [0, 1, 2] * 3


# ----------------------------------------------------------------------------- encoder
def _encoder_data(B=6, T=40, F=4, seed=0):
    rng = np.random.default_rng(seed)
    X = np.stack([np.stack([walk(rng, T) for _ in range(F)], 1) for _ in range(B)])  # (B, T, F, 3)
    L = torch.tensor(rng.integers(T // 2, T + 1, size=B))
    X = torch.tensor(X, dtype=torch.float32)
    for b in range(B):
        X[b, int(L[b]):] = float("nan")
    return X, L


@pytest.mark.parametrize("use_time", [False, True])
def test_encoder_shapes(use_time):
    X, L = _encoder_data()
    enc = HMMEncoder(K=4, n_iter=5, use_time=use_time).fit_many(X, L)
    D = 4 if use_time else 3
    assert enc.means_.shape == (6, 4, 4, D) and enc.transmat_.shape == (6, 4, 4, 4)
    sizes = {"means": 4 * D, "transitions": 4, "durations": 4, "occupancy": 4, "times": 4, "start": 4,
             "transmat": 16, "covariances": 4 * D * (D + 1) // 2}
    for part, size in sizes.items():
        assert enc.part_size(part) == size
        assert enc.representation([part]).shape == (6, 4 * size)
    R = enc.representation(["means", "transitions"])
    assert R.shape == (6, enc.representation_size(["means", "transitions"])) == (6, 4 * (4 * D + 4))
    assert bool(torch.isfinite(R).all())
    # feature-major layout: feature 1's block follows feature 0's
    np.testing.assert_allclose(R[:, 4 * D + 4:8 * D + 4].numpy(), enc.means_[:, 1].reshape(6, -1).numpy())
    np.testing.assert_allclose(R[:, 4 * D:4 * D + 4].numpy(),
                               torch.diagonal(enc.transmat_[:, 0], dim1=-2, dim2=-1).numpy())
    # the default parts: means, transitions, covariances
    assert enc.representation().shape == (6, 4 * (4 * D + 4 + 4 * D * (D + 1) // 2))
    ll = enc.log_likelihood(X, L)
    assert ll.shape == (6, 4) and ll.dtype == torch.float64 and bool(torch.isfinite(ll).all())
    # models= picks which sample's models score each sample
    ll2 = enc.log_likelihood(X[[2, 2]], L[[2, 2]], models=torch.tensor([2, 0]))
    assert float((ll2[0] - ll[2]).abs().max()) < 1e-4
    g = enc.generate(30, sample=1)
    assert g.shape == (4, 30, 3) and bool(torch.isfinite(g).all())
    with pytest.raises(ValueError, match="representation parts"):
        enc.representation(["nope"])


def test_encoder_batched_equals_one_by_one():
    X, L = _encoder_data(B=4, F=3, seed=1)
    enc = HMMEncoder(K=4, n_iter=6, dtype="float64").fit_many(X, L)
    R = enc.representation(["means", "transitions", "occupancy"])
    for b in range(4):
        one = HMMEncoder(K=4, n_iter=6, dtype="float64").fit_many(X[b:b + 1, :int(L[b])], L[b:b + 1])
        np.testing.assert_allclose(one.representation(["means", "transitions", "occupancy"])[0].numpy(), R[b].numpy(),
                                   atol=1e-8)


def test_state_round_trip():
    X, L = _encoder_data()
    enc = HMMEncoder(K=3, n_iter=5, topology="ergodic", covariance_type="diag",
                     representation=["means", "durations"]).fit_many(X, L)
    buf = io.BytesIO()
    torch.save(enc.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    back = HMMEncoder.from_state_dict(state)
    assert back.config() == enc.config()
    torch.testing.assert_close(back.representation(), enc.representation())
    torch.testing.assert_close(back.log_likelihood(X, L), enc.log_likelihood(X, L))
    torch.testing.assert_close(back.generate(20, sample=2), enc.generate(20, sample=2))
    fresh = HMMEncoder(**state["config"])
    assert fresh.config() == enc.config() and fresh._hmm is None
    with pytest.raises(ValueError, match="state has K"):
        HMMEncoder(K=5).load_state_dict(state)


def test_encoder_rejects_bad_options():
    with pytest.raises(TypeError, match="unknown options"):
        HMMEncoder(K=3, bogus=1)
    with pytest.raises(ValueError, match="topology"):
        HMMEncoder(K=3, topology="circular")
    with pytest.raises(ValueError, match="covariance_type"):
        HMMEncoder(K=3, covariance_type="tied")
    HMMEncoder(K=3, name="hmm")  # the whole config group may be passed


def test_registered_through_entry_point():
    from haul.registry import build_registries

    reg = build_registries()
    assert "hmm" in reg.encoders
    entry = reg.encoders.entry("hmm")
    assert entry.obj is HMMEncoder and entry.origin == "plugin 'hmm'"
    enc = reg.encoders.create({"name": "hmm", "K": 3, "topology": "ergodic"}, "encoder", random_state=0, device="cpu")
    assert isinstance(enc, HMMEncoder) and enc.K == 3


def test_config_option_composes():
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    from haul.registry import build_registries
    from haul.schema import register_configs

    register_configs()
    with initialize_config_module("haul.config", version_base=None):
        cfg = compose("config", overrides=["encoder=hmm", "encoder.K=4"])
    assert cfg.encoder.name == "hmm" and cfg.encoder.K == 4
    enc = build_registries().encoders.create(cfg.encoder, "encoder", random_state=0, device="cpu")
    assert isinstance(enc, HMMEncoder)
    assert OmegaConf.to_container(cfg.encoder)["representation"] == list(enc.default_parts)
