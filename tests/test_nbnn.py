"""classifier=fv_nbnn: the linear SVM on Fisher vectors fused with NBNN over frames."""
import json

import numpy as np
import pytest

from haul.classifiers.linear import LinearSVMClassifier
from haul.classifiers.nbnn import FrameBank, NBNNFusionClassifier, context_descriptors, fuse


def test_context_descriptors_are_the_clamped_frame_differences():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(7, 4))
    d = context_descriptors(x, (-3, 2))
    assert d.shape == (7, 12)
    for t in range(7):
        lo, hi = x[max(t - 3, 0)], x[min(t + 2, 6)]
        np.testing.assert_allclose(d[t], np.concatenate([x[t], lo - x[t], hi - x[t]]))
    np.testing.assert_allclose(context_descriptors(x[:1], (-3, 2)), np.concatenate([x[:1], 0 * x[:1], 0 * x[:1]], 1))


def _brute_force(bank_rows, q):
    return np.mean([min(((q_t - r) ** 2).sum() for r in bank_rows) for q_t in q])


def test_distances_are_nbnn_over_every_training_frame():
    """With every frame kept (no centres) and every axis (no PCA), a class's distance is the mean
    over the query frames of the squared distance to the nearest standardised training descriptor."""
    rng = np.random.default_rng(1)
    frames = [rng.normal(size=(int(rng.integers(3, 9)), 5)) + 3 * (i % 3) for i in range(12)]
    times = [np.linspace(0, 1, len(f)) for f in frames]
    y = [f"c{i % 3}" for i in range(12)]
    fb = FrameBank(context=(-1, 1), pca=None, time_scale=2.0, centers=None).fit(frames, times, y, ["c0", "c1", "c2"])
    raw = [context_descriptors(f, (-1, 1)) for f in frames]
    X = np.concatenate(raw)
    mu, sd = X.mean(0), X.std(0) + 1e-6
    desc = [np.concatenate([(r - mu) / sd, 2.0 * t[:, None]], 1) for r, t in zip(raw, times)]
    q_raw = rng.normal(size=(6, 5)) + 3
    q_t = np.linspace(0, 1, 6)
    q = np.concatenate([(context_descriptors(q_raw, (-1, 1)) - mu) / sd, 2.0 * q_t[:, None]], 1)
    want = [_brute_force(np.concatenate([d for d, c in zip(desc, y) if c == k]), q) for k in ("c0", "c1", "c2")]
    np.testing.assert_allclose(fb.distances(q_raw, q_t), want, rtol=1e-4, atol=1e-4)
    assert int(np.argmin(want)) == 1  # the class the query was drawn near


@pytest.mark.parametrize("T", [1, 2, 5, 7, 13])
def test_frame_distances_clamp_offsets_past_both_ends(T):
    """The test-time path (the projection split per context block, the shifted sums, the
    product with the bank) gives every frame's squared distance to its nearest centre of each
    class, as the descriptors of :func:`context_descriptors` do, for sequences shorter and
    longer than the context offsets (the packaged -6, -3, 3, 6)."""
    rng = np.random.default_rng(T)
    frames = [rng.normal(size=(int(rng.integers(4, 12)), 6)) + (i % 2) for i in range(10)]
    times = [np.linspace(0, 1, len(f)) for f in frames]
    y = [f"c{i % 2}" for i in range(10)]
    fb = FrameBank(context=(-6, -3, 3, 6), pca=5, time_scale=3.0, centers=4).fit(frames, times, y, ["c0", "c1"])
    q = rng.normal(size=(T, 6))
    t = np.linspace(0, 1, T) if T > 1 else np.zeros(1)
    desc = fb._describe(context_descriptors(q, fb.context), t).astype(np.float64)
    bank = fb.bank_.astype(np.float64)
    d2 = ((desc[:, None, :] - bank[None]) ** 2).sum(-1)  # (T, n_centres)
    want = np.stack([d2[:, a:b].min(1) for a, b in zip(fb.starts_, list(fb.starts_[1:]) + [len(bank)])], 1)
    got = fb.frame_distances(q.astype(np.float32), t)
    assert got.shape == (T, 2) and got.dtype == np.float32
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-3)


def test_centres_and_projection_shapes():
    rng = np.random.default_rng(2)
    frames = [rng.normal(size=(20, 6)) for _ in range(8)]
    times = [np.linspace(0, 1, 20)] * 8
    y = ["a", "b"] * 4
    fb = FrameBank(context=(-2, 2), pca=4, time_scale=10.0, centers=16).fit(frames, times, y, ["a", "b"])
    assert fb.proj_.shape == (18, 4) and fb.bank_.shape == (32, 5) and list(fb.starts_) == [0, 16]
    # the projection is standardisation then the leading principal axes: orthonormal columns after scaling back
    X = np.concatenate([context_descriptors(f, (-2, 2)) for f in frames])
    sd = X.std(0) + 1e-6
    V = fb.proj_ * sd[:, None]
    np.testing.assert_allclose(V.T @ V, np.eye(4), atol=1e-4)
    with pytest.raises(ValueError, match="pca"):
        FrameBank(pca=0)


def _separable(n_per_class=6, seed=0):
    """Representations that carry no label, frames that do (each class its own mean)."""
    rng = np.random.default_rng(seed)
    X, frames, times, y = [], [], [], []
    for c in range(3):
        for _ in range(n_per_class):
            T = int(rng.integers(5, 12))
            X.append(rng.normal(size=8))
            frames.append(rng.normal(size=(T, 4)) + 3.0 * np.eye(4)[c])
            times.append(np.linspace(0, 1, T))
            y.append(f"k{c}")
    return np.array(X), frames, times, y


def test_beta_zero_is_the_linear_svm_and_nbnn_labels_from_frames():
    X, frames, times, y = _separable()
    Xt, ft, tt, yt = _separable(seed=1)
    svm = LinearSVMClassifier(C=1.0).fit(X, y)
    zero = NBNNFusionClassifier(C=1.0, beta=0.0, pca=None, centers=None).fit(X, y, frames=frames, times=times)
    np.testing.assert_allclose(zero.decision_function(Xt, frames=ft, times=tt), svm.decision_function(Xt))
    strong = NBNNFusionClassifier(C=1.0, beta=1e3, context=(), pca=None, centers=None).fit(X, y, frames=frames, times=times)
    assert (strong.predict(Xt, frames=ft, times=tt) == np.array(yt)).mean() == 1.0
    assert (svm.predict(Xt) == np.array(yt)).mean() < 0.8  # the representations alone carry nothing
    with pytest.raises(ValueError, match="fv_nbnn"):
        NBNNFusionClassifier().fit(X, y)
    with pytest.raises(ValueError, match="beta"):
        NBNNFusionClassifier(beta=-1)


def test_fuse_standardises_the_distances_per_sequence():
    s = np.array([[1.0, 0.0, 0.0]])
    d = np.array([[5.0, 1.0, 3.0]])
    out = fuse(s, d, 1.0)
    np.testing.assert_allclose(out, s - (d - 3.0) / (np.std(d) + 1e-9))
    np.testing.assert_allclose(fuse(s, 10 * d + 7, 1.0), out, atol=1e-9)  # scale and offset of the distances drop out


def test_state_round_trip_and_damaged_states():
    X, frames, times, y = _separable()
    m = NBNNFusionClassifier(C=1.0, beta=0.7, pca=3, centers=4).fit(X, y, frames=frames, times=times)
    r = NBNNFusionClassifier.from_state_dict(m.state_dict())
    np.testing.assert_array_equal(r.decision_function(X, frames=frames, times=times),
                                  m.decision_function(X, frames=frames, times=times))
    bad = m.state_dict()
    bad["frames"] = dict(bad["frames"], starts=np.array([0, 0, 4]))
    with pytest.raises(ValueError, match="frame bank"):
        NBNNFusionClassifier.from_state_dict(bad)


@pytest.fixture(scope="module")
def fitted_run(tmp_path_factory):
    from tests.test_app import haul

    tmp = tmp_path_factory.mktemp("nbnn")
    run_dir = tmp / "run"
    haul(f"hydra.run.dir={run_dir}", "classifier=fv_nbnn", "dataset.options.n_subjects=3", "dataset.options.n_reps=2",
         "dataset.train_subjects=[1,2]", "dataset.test_subjects=[3]",
         "dataset.classes=[squat,wave_right,kick_front,punch]", "trajectory.enabled=false", cwd=tmp)
    return tmp, run_dir


def test_app_run_saves_the_frame_bank_and_the_fast_path_agrees(fitted_run):
    from haul.data.synthetic import SyntheticSource
    from haul.fast import FastRecognizer
    from haul.model_io import load_model
    from haul.recognition import Recognizer
    from haul.registry import get_registries

    _, run_dir = fitted_run
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["accuracy"] >= 0.75 and m["test_instances"] == 4 * 2
    payload = load_model(run_dir / "model.pt")
    assert isinstance(payload["classifier"], NBNNFusionClassifier)
    assert payload["fast"]["nbnn"]["beta"] == 0.3
    reg = get_registries()
    rec = Recognizer.from_payload(payload, reg)
    fast = FastRecognizer.from_plain(payload["fast"], reg)
    assert fast.frames is not None and fast.frames.bank_.shape[0] == payload["classifier"].frames_.bank_.shape[0]
    recs = [r for r in SyntheticSource(n_subjects=3, n_reps=2, progress=False).load()
            if r.label in {"squat", "wave_right", "kick_front", "punch"} and r.subject == "3"]
    xi = rec.preprocess(recs)
    samples = rec.samples(xi, [r.label for r in recs], [r.subject for r in recs])
    reps = rec.represent(samples)
    kw = dict(zip(("frames", "times"), rec.frames_of(samples)))
    app = rec.classifier.decision_function(reps, **kw)
    quick = np.stack([fast.score_positions(r.positions, r.skeleton) for r in recs])
    np.testing.assert_allclose(quick, app, rtol=2e-3, atol=2e-3)
    assert fast.predict_records(recs) == rec.predict_records(recs)
    # without the frames, a fused classifier says what it needs
    from haul.errors import ConfigError

    with pytest.raises(ConfigError, match="fv_nbnn"):
        rec.predict_reps(reps)


def test_bench_stage_costs_skip_one_stage_each_and_leave_the_path_as_it_was(fitted_run):
    """``benchmarks/bench_classify.py --stages``: each variant skips its own stage on copies,
    and the fast path labels the same afterwards (timings are not asserted: the machine is shared)."""
    import importlib.util
    from pathlib import Path

    import haul.fast as hf
    from haul.data.synthetic import SyntheticSource
    from haul.fast import FastRecognizer
    from haul.model_io import load_model
    from haul.registry import get_registries

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_classify.py"
    spec = importlib.util.spec_from_file_location("bench_classify", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    fast = FastRecognizer.from_plain(load_model(fitted_run[1] / "model.pt")["fast"], get_registries())
    recs = [r for r in SyntheticSource(n_subjects=3, n_reps=1, progress=False).load()
            if r.label in {"squat", "punch"} and r.subject == "3"]
    before, encode, coef = fast.predict_records(recs), hf._encode_points, fast._coef
    out = bench.stage_costs(fast, recs, repeat=1)
    assert list(out) == ["whole path", "SVM product", "NBNN stage", "Fisher vector", "rest"]
    assert out["whole path"] > 0 and abs(sum(list(out.values())[1:]) - out["whole path"]) < 1e-9
    assert hf._encode_points is encode and fast._coef is coef and fast.frames is not None
    assert fast.predict_records(recs) == before


def test_fv_nbnn_needs_a_universal_encoder(tmp_path):
    from tests.test_app import haul

    p = haul(f"hydra.run.dir={tmp_path / 'run'}", "classifier=fv_nbnn", "encoder=gmm", "encoder.K=2",
             "dataset.options.n_subjects=2", "dataset.options.n_reps=1", "dataset.train_subjects=[1]",
             "dataset.test_subjects=[2]", "dataset.classes=[squat,punch]", "trajectory.enabled=false",
             cwd=tmp_path, check=False)
    assert p.returncode == 2, p.stderr
    assert "classifier" in p.stderr and "encoder=fisher" in p.stderr


def test_keyword_defaults_are_the_schemas_and_the_packaged_options():
    import inspect

    from haul.estimators._config import group_config
    from haul.schema import NBNNFusionConfig

    sig = inspect.signature(NBNNFusionClassifier.__init__).parameters
    packaged = group_config("classifier", "fv_nbnn")
    schema = NBNNFusionConfig()
    for key in ("C", "beta", "context", "pca", "time_scale", "centers", "max_iter"):
        default = sig[key].default
        default = list(default) if isinstance(default, tuple) else default
        assert default == getattr(schema, key) == packaged[key], key


def test_a_fused_model_labels_a_stream(fitted_run):
    from haul.data.synthetic import SyntheticSource
    from haul.fast import FastRecognizer
    from haul.model_io import load_model
    from haul.registry import get_registries
    from haul.stream import frame_accuracy, label_stream

    _, run_dir = fitted_run
    fast = FastRecognizer.from_plain(load_model(run_dir / "model.pt")["fast"], get_registries())
    recs = [r for r in SyntheticSource(n_subjects=3, n_reps=2, progress=False).load()
            if r.label in {"squat", "wave_right", "kick_front", "punch"} and r.subject == "3"]
    pos = np.concatenate([r.positions for r in recs])
    truth = [r.label for r in recs for _ in range(r.n_frames)]
    out = label_stream(fast, pos, recs[0].skeleton, window=40, hop=10, smooth=1)
    assert len(out["frame_labels"]) == len(pos)
    assert frame_accuracy(out["frame_labels"], truth) >= 0.6


def test_a_damaged_frame_bank_is_our_error(fitted_run, tmp_path):
    from haul.errors import HaulError
    from haul.model_io import load_model, read_plain, save_tensors
    from haul.registry import get_registries
    from haul.tasks.stream import load_fast

    _, run_dir = fitted_run
    data = read_plain(run_dir / "model.pt")
    fast_bad = tmp_path / "fast_bad.pt"
    nb = data["fast"]["nbnn"]["frames"]
    nb["starts"] = dict(nb["starts"], v=nb["starts"]["v"][:1] * 0 + 5)  # the first class starting past row 0
    save_tensors(fast_bad, data)
    with pytest.raises(HaulError, match="damaged haul model file"):
        load_fast(fast_bad, get_registries())
    data = read_plain(run_dir / "model.pt")
    clf_bad = tmp_path / "clf_bad.pt"
    del data["classifier"]["state"]["frames"]["bank"]
    save_tensors(clf_bad, data)
    with pytest.raises(HaulError, match="damaged haul model file"):
        load_model(clf_bad)
