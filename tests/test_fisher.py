"""encoder=fisher: universal GMMs, Fisher vectors, the NumPy fast path, the linear SVM."""
import numpy as np
import pytest
import torch

from haul.align.dtw import pad_sequences
from haul.classifiers.linear import LinearSVMClassifier
from haul.encoders.fisher import FisherEncoder, frame_points, packed_frame_points
from haul.fast import fisher_vector


def _toy(n_per_class=12, seed=0):
    """Two classes of 2-feature sequences that differ only in the *order* of the same poses."""
    rng = np.random.default_rng(seed)
    seqs, labels = [], []
    for c in (0, 1):
        for _ in range(n_per_class):
            T = int(rng.integers(20, 40))
            s = np.linspace(0, 1, T)
            path = np.stack([np.cos(np.pi * s), np.sin(np.pi * s), s], -1)  # (T, 3)
            if c == 1:
                path = path[::-1]
            x = np.stack([path, 0.5 * path[:, ::-1]], 1) + 0.05 * rng.standard_normal((T, 2, 3))
            seqs.append(torch.tensor(x, dtype=torch.float32))
            labels.append(f"c{c}")
    return seqs, labels


def _fitted(**kw):
    seqs, labels = _toy()
    X, lengths = pad_sequences(seqs)
    enc = FisherEncoder(K=3, **kw).fit_universal(X, lengths)
    return enc, seqs, labels


def _gmm_arrays(enc):
    """The universal GMMs of ``enc`` as :func:`haul.fast.fisher_vector` takes them."""
    return {"weights": enc.weights_.numpy(), "means": enc.means_.numpy(), "inv_sd": 1 / enc.variances_.sqrt().numpy(),
            "log_norm": (enc.weights_.log() - 0.5 * enc.variances_.log().sum(-1)).numpy()}


def test_shape_norm_and_padding_invariance():
    enc, seqs, _ = _fitted()
    X, lengths = pad_sequences(seqs)
    R = enc.transform(X, lengths)
    F, K, D = 2, 3, 9  # xi + velocity + acceleration (the app's defaults)
    assert R.shape == (len(seqs), sum(enc.pyramid) * F * K * 2 * D) == (len(seqs), enc.representation_size())
    assert torch.allclose(R.norm(dim=1), torch.ones(len(seqs)), atol=1e-5)
    one = enc.transform(*pad_sequences(seqs[:1]))
    assert torch.allclose(one[0], R[0], atol=1e-5)  # padding of the batch changes nothing


def test_numpy_fast_path_matches_the_batched_encoder():
    enc, seqs, _ = _fitted(representation=["means", "variances", "priors"], time=True)
    gmm = _gmm_arrays(enc)
    x = seqs[3].numpy()
    v = fisher_vector(x, np.linspace(0, 1, len(x), dtype=np.float32), gmm, velocity=enc.velocity, use_time=True,
                      pyramid=enc.pyramid, parts=enc.default_parts, power=enc.power, intra=enc.intra,
                      acceleration=enc.acceleration)
    ref = enc.transform(*pad_sequences(seqs[3:4]))[0].numpy()
    np.testing.assert_allclose(v, ref, atol=2e-5)


def test_order_of_poses_is_recognised_by_a_linear_svm():
    enc, seqs, labels = _fitted()
    R = enc.transform(*pad_sequences(seqs)).double().numpy()
    test, _ = _toy(6, seed=1)
    Rt = enc.transform(*pad_sequences(test)).double().numpy()
    clf = LinearSVMClassifier(C=1.0).fit(R, labels)
    assert list(clf.predict(Rt)) == ["c0"] * 6 + ["c1"] * 6


def test_state_dict_round_trip_and_errors():
    enc, seqs, _ = _fitted()
    X, lengths = pad_sequences(seqs)
    back = FisherEncoder.from_state_dict(enc.state_dict())
    assert torch.allclose(back.transform(X, lengths), enc.transform(X, lengths))
    with pytest.raises(RuntimeError, match="fit_universal"):
        FisherEncoder(K=3).transform(X, lengths)
    with pytest.raises(ValueError, match="features"):
        enc.transform(X[:, :, :1], lengths)
    with pytest.raises(TypeError, match="unknown options"):
        FisherEncoder(K=3, bogus=1)
    ll = enc.log_likelihood(X, lengths)
    assert ll.shape == (len(seqs), 2) and torch.isfinite(ll).all()


def test_fit_many_fits_on_the_given_samples_when_not_fitted():
    seqs, _ = _toy(4)
    X, lengths = pad_sequences(seqs)
    enc = FisherEncoder(K=2, pyramid=[1]).fit_many(X, lengths)
    assert enc.fitted and enc.representation().shape == (8, 2 * 2 * 2 * 9)


def test_intra_normalisation_blocks_and_fast_path():
    enc, seqs, _ = _fitted(intra=True, pyramid=[1, 2, 3, 4], power=1.0)
    assert enc.config()["intra"] is True
    X, lengths = pad_sequences(seqs[:2])
    R = enc.transform(X, lengths)
    F, K, P = 2, 3, 18  # means + variances of xi + velocity + acceleration
    blocks = R.reshape(2, sum(enc.pyramid), F, K, P).norm(dim=-1)
    # within a cell, every (feature, component) block has the same norm after intra-normalisation
    # (or less: a component that (almost) no frame of the cell reaches)
    top = blocks.amax((2, 3), keepdim=True)
    assert ((top - blocks).abs() < 1e-5).float().mean() > 0.8
    assert (blocks <= top + 1e-6).all()
    plain = FisherEncoder.from_state_dict(enc.state_dict(), intra=False)
    assert not torch.allclose(plain.transform(X, lengths), R, atol=1e-3)
    gmm = _gmm_arrays(enc)
    x = seqs[0].numpy()
    v = fisher_vector(x, np.linspace(0, 1, len(x), dtype=np.float32), gmm, velocity=enc.velocity, use_time=False,
                      pyramid=enc.pyramid, parts=enc.default_parts, power=enc.power, intra=True,
                      acceleration=enc.acceleration)
    np.testing.assert_allclose(v, R[0].numpy(), atol=2e-5)


def test_acceleration_points_and_fast_path_agree():
    enc, seqs, _ = _fitted(acceleration=10.0, intra=True, representation=["means", "variances", "priors"])
    assert enc.D == 9 and enc.config()["acceleration"] == 10.0
    X, lengths = pad_sequences(seqs[:3])
    P, valid, _ = enc._points(X, lengths, None)
    x = seqs[1].numpy().astype(np.float64)
    v = np.gradient(x, axis=0)  # central differences, one-sided at the ends: dx/dframe
    np.testing.assert_allclose(P[1, :len(x), :, 6:].numpy(), 10.0 * np.gradient(v, axis=0), atol=1e-4)
    gmm = _gmm_arrays(enc)
    R = enc.transform(X, lengths).numpy()
    for i in range(3):
        x = seqs[i].numpy()
        fv = fisher_vector(x, np.linspace(0, 1, len(x), dtype=np.float32), gmm, velocity=enc.velocity, use_time=False,
                           pyramid=enc.pyramid, parts=enc.default_parts, power=enc.power, intra=True, acceleration=10.0)
        np.testing.assert_allclose(fv, R[i], atol=2e-5)
    plain = FisherEncoder.from_state_dict(enc.state_dict())
    assert plain.acceleration == 10.0 and np.allclose(plain.transform(X, lengths).numpy(), R)
    with pytest.raises(ValueError, match="acceleration"):
        FisherEncoder(K=2, acceleration=-1.0)


def test_fast_path_cells_follow_uneven_times():
    """Frames unevenly spread in time (UTKinect's skipped frames) fall in the cells their times say."""
    enc, seqs, _ = _fitted(pyramid=[1, 2, 3])
    x = seqs[0].numpy()
    t = np.sort(np.random.default_rng(3).random(len(x))).astype(np.float32)
    t[0], t[-1] = 0.0, 1.0
    gmm = _gmm_arrays(enc)
    fv = fisher_vector(x, t, gmm, velocity=enc.velocity, use_time=False, pyramid=enc.pyramid,
                       parts=enc.default_parts, power=enc.power, intra=enc.intra, acceleration=enc.acceleration)
    ref = enc.transform(torch.from_numpy(x)[None], torch.tensor([len(x)]), torch.from_numpy(t)[None])[0].numpy()
    np.testing.assert_allclose(fv, ref, atol=2e-5)


def test_keyword_defaults_are_the_apps_and_old_states_load_without_acceleration():
    from haul.estimators._config import group_config

    enc = FisherEncoder()
    app = group_config("encoder", "fisher")
    assert {k: v for k, v in enc.config().items() if k in app} == {k: v for k, v in app.items() if k != "name"}
    old, seqs, _ = _fitted(acceleration=0.0)
    state = old.state_dict()
    del state["config"]["acceleration"]  # a model file written before the option existed
    back = FisherEncoder.from_state_dict(state)
    X, lengths = pad_sequences(seqs[:2])
    assert back.acceleration == 0.0 and torch.allclose(back.transform(X, lengths), old.transform(X, lengths))


@pytest.mark.parametrize("velocity, use_time, acceleration", [(5.0, False, 10.0), (0.0, True, 3.0), (2.0, True, 0.0), (0.0, False, 0.0)])
def test_packed_points_are_the_valid_frames_of_the_padded_ones(velocity, use_time, acceleration):
    g = torch.Generator().manual_seed(3)
    lengths = torch.tensor([7, 1, 2, 12, 3])
    X = torch.randn(5, 12, 4, 3, generator=g)
    X[torch.arange(12)[None] >= lengths[:, None]] = 1e6  # padding must not leak into the differences
    t = torch.rand(5, 12, generator=g)
    valid = torch.arange(12)[None] < lengths[:, None]
    ref = frame_points(X, lengths, t, velocity, use_time, acceleration)[valid]
    got = packed_frame_points(X, lengths, t, velocity, use_time, acceleration)
    assert got.shape == (int(lengths.sum()), 4, 3 * (1 + (velocity > 0) + (acceleration > 0)) + use_time)
    assert torch.equal(got, ref)


def test_universal_fit_diagnostics_are_kept_in_the_state():
    enc, seqs, _ = _fitted()
    assert FisherEncoder(K=3).diagnostics_ is None
    d = enc.diagnostics_
    assert d["models"] == 2 and d["converged"] + d["not_converged"] == 2 and d["failed_models"] == 0
    assert d["frames"] == sum(len(s) for s in seqs) and d["fit_seconds"] > 0 and np.isfinite(d["mean_log_likelihood"])
    state = enc.state_dict()
    assert FisherEncoder.from_state_dict(state).diagnostics_ == d
    old = {k: v for k, v in state.items() if k != "diagnostics"}  # written before diagnostics existed
    assert FisherEncoder.from_state_dict(old).diagnostics_ is None
    import json
    json.dumps(d)


@pytest.mark.parametrize("pyramid", [[1, 2, 3], [1, 2, 4], [1]])
def test_fast_path_on_short_sequences_with_few_runs(pyramid):
    """Sequences of 1 to 7 frames have fewer runs of frames than pyramid cells (the parts are taken
    on the runs and mixed into the cells after); the priors part is mixed before its offset."""
    enc, seqs, _ = _fitted(pyramid=pyramid, representation=["means", "variances", "priors"], intra=True)
    gmm = _gmm_arrays(enc)
    for T in (1, 2, 3, 5, 7):
        x = seqs[T].numpy()[:T]
        t = np.linspace(0, 1, T, dtype=np.float32) if T > 1 else np.zeros(1, np.float32)
        fv = fisher_vector(x, t, gmm, velocity=enc.velocity, use_time=False, pyramid=pyramid, parts=enc.default_parts,
                           power=enc.power, intra=True, acceleration=enc.acceleration)
        ref = enc.transform(torch.from_numpy(x)[None], torch.tensor([T]), torch.from_numpy(t)[None])[0].numpy()
        np.testing.assert_allclose(fv, ref, atol=2e-5)


@pytest.mark.parametrize("parts", [["means"], ["variances"], ["variances", "means"], ["priors", "means", "variances"],
                                   ["means", "priors", "variances"]])
@pytest.mark.parametrize("power,intra", [(1.0, True), (0.5, False), (0.7, True)])
def test_fast_path_parts_in_any_order_and_every_power(parts, power, intra):
    """The fast path computes means and variances in one pass when they are adjacent in that
    order, and one part at a time otherwise; both give the encoder's vector, for the three
    power branches of the normalisation (none, square root, any other)."""
    enc, seqs, _ = _fitted(representation=parts, power=power, intra=intra)
    gmm = _gmm_arrays(enc)
    for i in (0, 5, 17):
        x = seqs[i].numpy()
        t = np.linspace(0, 1, len(x), dtype=np.float32)
        fv = fisher_vector(x, t, gmm, velocity=enc.velocity, use_time=False, pyramid=enc.pyramid, parts=enc.default_parts,
                           power=power, intra=intra, acceleration=enc.acceleration)
        ref = enc.transform(*pad_sequences(seqs[i:i + 1]))[0].numpy()
        assert fv.shape == ref.shape
        np.testing.assert_allclose(fv, ref, atol=2e-5)


@pytest.mark.parametrize("T", [48, 49, 50, 120, 400])
def test_fast_path_on_long_sequences_takes_differences_directly(T):
    """Beyond ``_DENSE_MAX_T`` frames the fast path takes the frame differences directly (O(T))
    instead of one product with the dense (B T, T) operators; both give the encoder's vector."""
    from haul import fast

    enc, _, _ = _fitted(acceleration=10.0, intra=True)
    gmm = _gmm_arrays(enc)
    rng = np.random.default_rng(T)
    s = np.linspace(0, 1, T)
    path = np.stack([np.cos(3 * s), np.sin(3 * s), s], -1)
    x = (np.stack([path, 0.5 * path], 1) + 0.05 * rng.standard_normal((T, 2, 3))).astype(np.float32)
    t = np.linspace(0, 1, T, dtype=np.float32)
    fv = fisher_vector(x, t, gmm, velocity=enc.velocity, use_time=False, pyramid=enc.pyramid, parts=enc.default_parts,
                       power=enc.power, intra=True, acceleration=10.0)
    ref = enc.transform(torch.from_numpy(x)[None], torch.tensor([T]), torch.from_numpy(t)[None])[0].numpy()
    np.testing.assert_allclose(fv, ref, atol=2e-5)
    # and the direct differences are the dense operators' products, with and without the features' central difference
    y = rng.standard_normal((T, 7))
    O, Od = fast._time_operators(T, 5.0, 10.0)
    for central, op in ((False, O), (True, Od)):
        np.testing.assert_allclose(fast._time_points(y, 5.0, 10.0, central=central), (op @ y).reshape(-1, T, 7),
                                   rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast._time_points(y, 0.0, 0.0), y[None], rtol=0, atol=0)


def test_time_operators_are_the_apps_differences_applied_to_the_identity():
    from haul import fast
    from haul.encoders.fisher import _frame_diff
    from haul.features.joints import central_difference

    for T in list(range(1, 12)) + [47, 48]:
        I = torch.eye(T, dtype=torch.float64)
        D = _frame_diff(I[None, :, :, None], torch.tensor([T]))[0, :, :, 0].numpy()
        Dc = central_difference(I, dim=0).numpy()
        O, Od = fast._time_operators(T, 5.0, 10.0)
        ref = np.concatenate([np.eye(T), 5.0 * D, 10.0 * (D @ D)])
        np.testing.assert_allclose(O, ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Od, ref @ Dc, rtol=0, atol=1e-12)
        assert fast._time_operators(T, 0.0, 0.0)[0].shape == (T, T)
