"""The embedded synthetic dataset: determinism, layouts, body kinematics, sensor model, learnability."""
from __future__ import annotations

import time
from collections import Counter

import numpy as np
import pytest

from haul.data import synthetic as S
from haul.data.synthetic import ACTIVITIES, SyntheticSource, generate
from haul.errors import ConfigError
from haul.skeleton.models import KINECT20, MOCAP31, MODELS
from haul.skeleton.shared import normalise, to_shared

STANDING = ("drink", "call_cellphone", "wave_right", "wave_left", "cheer_up", "punch", "squat", "bend_pick_up")


def _resample(x: np.ndarray, n: int) -> np.ndarray:
    """Linear resampling along time of a (T, ...) array to n frames."""
    idx = np.linspace(0, len(x) - 1, n)
    lo = np.floor(idx).astype(int)
    hi = np.minimum(lo + 1, len(x) - 1)
    w = (idx - lo).reshape((-1,) + (1,) * (x.ndim - 1))
    return (1 - w) * x[lo] + w * x[hi]


def _shared_traj(rec, n: int = 20) -> np.ndarray:
    return _resample(normalise(to_shared(rec.positions, MODELS[rec.skeleton])), n)


@pytest.fixture(scope="module")
def default_data():
    t0 = time.perf_counter()
    recs = SyntheticSource(progress=False).load()
    elapsed = time.perf_counter() - t0
    print(f"\ndefault synthetic data: {len(recs)} records in {elapsed:.2f} s")
    return recs, elapsed


# -- API ---------------------------------------------------------------------------------------
def test_activity_list():
    assert isinstance(ACTIVITIES, tuple) and len(ACTIVITIES) >= 10
    for name in ("sit_down", "stand_up", "drink", "call_cellphone", "write", "use_laptop", "wave_right",
                 "wave_left", "squat", "kick_front", "bend_pick_up", "jumping_jack", "walk_in_place",
                 "cheer_up", "punch"):
        assert name in ACTIVITIES
    for a, b in S.SIMILAR_PAIRS + S.REVERSAL_PAIRS:
        assert a in ACTIVITIES and b in ACTIVITIES


def test_default_dataset(default_data):
    recs, elapsed = default_data
    assert len(recs) == 6 * 5 * len(ACTIVITIES)
    assert elapsed < 10.0  # about 1 s on one core; generous for loaded machines
    assert {r.subject for r in recs} == {str(i) for i in range(1, 7)}
    assert {r.take for r in recs} == {str(i) for i in range(1, 6)}
    assert {r.label for r in recs} == set(ACTIVITIES)
    assert len({r.key for r in recs}) == len(recs)
    for r in recs:
        assert r.skeleton == "kinect20" and r.fps == 30.0
        assert r.positions.dtype == np.float32 and np.isfinite(r.positions).all()
        assert 1.5 - 0.2 <= r.n_frames / r.fps <= 3.0 + 0.05  # a few frames may be trimmed
        assert r.path == f"synthetic://kinect20/{r.label}/s{r.subject}/e{r.take}"
        assert r.meta["synthetic"] is True


def test_source_options_and_paths():
    src = SyntheticSource(layout="mocap31", n_subjects=2, n_reps=3, classes=["squat", "drink"], progress=False)
    files = src.list_files()
    assert files[0] == "synthetic://mocap31/drink/s1/e1"  # ACTIVITIES order, not the given order
    assert len(files) == 2 * 2 * 3
    recs = src.load()
    assert [r.path for r in recs] == files
    assert all(r.skeleton == "mocap31" and r.n_joints == 31 for r in recs)
    # a path that went through pathlib (which folds '//') still reads
    from pathlib import Path

    (rec,) = src.read_file(Path(files[0]))
    np.testing.assert_array_equal(rec.positions, recs[0].positions)
    assert src.needs_root is False and src.root is None
    with pytest.raises(ConfigError, match="classes"):
        SyntheticSource(classes=["fly"])
    with pytest.raises(ConfigError, match="layout"):
        SyntheticSource(layout="nao")
    with pytest.raises(ValueError):
        generate("fly", 1, 1)


def test_register():
    from haul.registry import Registries

    reg = Registries()
    S.register(reg)
    assert reg.sources.get("synthetic") is SyntheticSource


# -- determinism -----------------------------------------------------------------------------------
def test_deterministic_by_seed():
    a = generate("punch", 2, 3, seed=7)
    b = generate("punch", 2, 3, seed=7)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.meta == b.meta
    c = generate("punch", 2, 3, seed=8)
    assert a.positions.shape != c.positions.shape or not np.allclose(a.positions, c.positions)
    d = generate("punch", 2, 4, seed=7)  # another take
    assert a.positions.shape != d.positions.shape or not np.allclose(a.positions, d.positions)
    s1 = SyntheticSource(n_subjects=1, n_reps=2, classes=["drink"], progress=False, seed=7).load()
    s2 = SyntheticSource(n_subjects=1, n_reps=2, classes=["drink"], progress=False, seed=7).load()
    for r1, r2 in zip(s1, s2):
        np.testing.assert_array_equal(r1.positions, r2.positions)


def test_layouts_share_the_motion():
    k = generate("squat", 3, 2, layout="kinect20", noise=0, drop_rate=0)
    m = generate("squat", 3, 2, layout="mocap31", noise=0, drop_rate=0)
    assert k.positions.shape[1:] == (KINECT20.n_joints, 3) and k.n_joints == 20
    assert m.positions.shape[1:] == (MOCAP31.n_joints, 3) and m.n_joints == 31
    assert k.n_frames == m.n_frames
    np.testing.assert_allclose(k.positions[:, KINECT20.index("hip_center")], m.positions[:, MOCAP31.index("root")],
                               atol=1e-5)
    # the shared skeletons of both layouts agree closely
    dk = to_shared(k.positions, KINECT20)
    dm = to_shared(m.positions, MOCAP31)
    assert np.abs(dk - dm).max() < 1e-4


# -- body ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("layout", ["kinect20", "mocap31"])
def test_bones_rigid_without_noise(layout):
    model = MODELS[layout]
    for label in ("walk_in_place", "bend_pick_up", "cheer_up", "sit_down"):
        rec = generate(label, 4, 1, layout=layout, noise=0, drop_rate=0)
        lengths = model.bone_lengths(rec.positions.astype(np.float64))
        assert lengths.min() > 0.005
        assert lengths.std(axis=0).max() < 2e-5, label


def test_bones_rigid_up_to_noise():
    rec = generate("jumping_jack", 1, 1, layout="kinect20", noise=0.01, drop_rate=0)
    std = KINECT20.bone_lengths(rec.positions.astype(np.float64)).std(axis=0)
    # length noise of two points with 1 cm per coordinate is about 1.4 cm
    assert 0.005 < np.median(std) < 0.03
    rec = generate("jumping_jack", 1, 1, layout="mocap31")
    std = MOCAP31.bone_lengths(rec.positions.astype(np.float64)).std(axis=0)
    assert np.median(std) < 0.006


def test_subjects_differ():
    lengths, heights = [], []
    for subject in range(1, 7):
        rec = generate("drink", subject, 1, layout="mocap31", noise=0, drop_rate=0)
        lengths.append(MOCAP31.bone_lengths(rec.positions[0].astype(np.float64)))
        heights.append(rec.meta["height"])
        top = rec.positions[0, MOCAP31.index("head"), 2]
        assert abs(top - rec.meta["height"]) < 0.1  # standing upright at the start
    assert all(1.5 <= h <= 1.95 for h in heights)
    lengths = np.array(lengths)
    for i in range(6):
        for j in range(i + 1, 6):
            assert np.abs(lengths[i] - lengths[j]).max() > 0.01
    # proportions vary too, not only the overall size
    ratios = lengths / lengths.sum(axis=1, keepdims=True)
    assert (ratios.std(axis=0) / ratios.mean(axis=0)).max() > 0.01
    # the same subject keeps its body across activities and takes
    other = generate("squat", 3, 4, layout="mocap31", noise=0, drop_rate=0)
    np.testing.assert_allclose(MOCAP31.bone_lengths(other.positions[0].astype(np.float64)), lengths[2], atol=1e-5)


def test_feet_stay_on_the_floor():
    foot = [MOCAP31.index(j) for j in ("lfoot", "rfoot")]
    for label in ACTIVITIES:
        for subject in (1, 5):
            rec = generate(label, subject, 2, layout="mocap31", noise=0, drop_rate=0)
            z = rec.positions[..., 2]
            assert z.min() > -1e-3, label  # nothing goes through the floor
            if label in STANDING + ("sit_down", "stand_up", "write", "use_laptop"):
                assert z[:, foot].max() < 0.03, label  # both feet planted
            if label == "kick_front":
                assert z[:, foot[0]].max() < 0.03  # the stance foot
                assert z[:, foot[1]].max() > 0.3  # the kicking foot
            if label == "walk_in_place":
                assert z[:, foot].max(axis=0).min() > 0.05  # each foot is lifted in turn
                assert z[:, foot].min(axis=1).max() < 0.01  # the other stays down
            if label == "jumping_jack":
                assert z[:, foot].min(axis=1).max() > 0.02  # both feet leave the floor
    # squatting and sitting lower the pelvis, feet staying put
    rec = generate("squat", 2, 1, layout="mocap31", noise=0, drop_rate=0)
    root = rec.positions[:, MOCAP31.index("root"), 2]
    assert root.min() < 0.65 * root[0]
    feet = rec.positions[:, foot, :2]
    assert np.abs(feet - feet[:1]).max() < 0.03


def test_placement_varies():
    recs = [generate("wave_left", 1, e, noise=0, drop_rate=0) for e in range(1, 9)]
    origins = np.array([r.meta["origin"] for r in recs])
    headings = np.array([r.meta["heading"] for r in recs])
    assert np.hypot(*origins.T).max() <= 3.0 and np.ptp(origins, axis=0).min() > 0.5
    assert np.ptp(headings) > 2.0
    durations = [r.meta["duration"] for r in recs]
    assert min(durations) >= 1.5 and max(durations) <= 3.0 and np.ptp(durations) > 0.1


# -- temporal structure -------------------------------------------------------------------------------
def test_sit_down_is_stand_up_reversed(default_data):
    recs, _ = default_data
    means = {a: np.mean([_shared_traj(r, 30) for r in recs if r.label == a], axis=0) for a in ACTIVITIES}

    def dist(a, b):
        return float(np.linalg.norm(a - b, axis=-1).mean())

    rev = dist(means["sit_down"][::-1], means["stand_up"])
    others = min(dist(means[a], means["stand_up"]) for a in ACTIVITIES if a != "stand_up")
    forward = dist(means["sit_down"], means["stand_up"])
    assert rev < 0.4 * others, (rev, others)
    assert rev < 0.4 * forward


# -- sensor model ---------------------------------------------------------------------------------------
def test_dropped_frames_are_filled():
    checked = 0
    for take in range(1, 9):
        rec = generate("cheer_up", 2, take, noise=0, drop_rate=0.08)
        meta = rec.meta
        assert meta["dropped_frames"] == meta["missing_frames"]
        assert meta["missing_frames"] > 0
        assert 0 < meta["filled_frames"] <= meta["missing_frames"]
        assert rec.n_frames == meta["frames_raw"] - meta["trimmed_frames"]
        assert (np.abs(rec.positions).sum(axis=(1, 2)) > 0).all()  # no zero frame left
        if meta["trimmed_frames"] == 0:
            truth = generate("cheer_up", 2, take, noise=0, drop_rate=0).positions
            assert truth.shape == rec.positions.shape
            err = np.linalg.norm(rec.positions - truth, axis=-1)
            assert (err.max(axis=1) == 0).sum() == len(truth) - meta["filled_frames"]
            filled = err.max(axis=1) > 0
            assert np.median(err[filled]) < 0.05  # linear interpolation over a few frames
            assert err.max() < 0.5
            checked += 1
    assert checked >= 2
    # the default Kinect rate drops about 2 % of the frames
    src = SyntheticSource(n_subjects=2, n_reps=2, progress=False)
    recs = src.load()
    frac = sum(r.meta["missing_frames"] for r in recs) / sum(r.meta["frames_raw"] for r in recs)
    assert 0.005 < frac < 0.05
    assert all(r.meta["missing_frames"] == 0 for r in SyntheticSource(layout="mocap31", n_subjects=1,
                                                                      n_reps=2, progress=False).load())


# -- learnability ---------------------------------------------------------------------------------------
def test_learnable_but_not_trivial(default_data):
    from sklearn.metrics import confusion_matrix
    from sklearn.neighbors import KNeighborsClassifier

    recs, _ = default_data
    y = np.array([r.label for r in recs])
    subj = np.array([int(r.subject) for r in recs])
    train, test = subj <= 4, subj >= 5

    def evaluate(X):
        pred = KNeighborsClassifier(n_neighbors=1).fit(X[train], y[train]).predict(X[test])
        errors = Counter(tuple(sorted((a, b))) for a, b in zip(y[test], pred) if a != b)
        return float((pred == y[test]).mean()), errors, pred

    X = np.array([_shared_traj(r, 20).ravel() for r in recs])
    acc, errors, pred = evaluate(X)
    C = confusion_matrix(y[test], pred, labels=list(ACTIVITIES))
    print(f"\n1-NN on resampled normalised shared positions, subjects 1-4 -> 5-6: accuracy {acc:.3f}")
    for (a, b), n in errors.most_common():
        print(f"  confused {a} <-> {b}: {n}")
    assert acc >= 0.9
    assert C.trace() == (pred == y[test]).sum()
    # the errors there are fall on the similar upper-body pairs
    similar = {tuple(sorted(p)) for p in S.SIMILAR_PAIRS}
    if errors:
        assert errors.most_common(1)[0][0] in similar
        assert sum(n for p, n in errors.items() if p in similar) >= 0.5 * sum(errors.values())
    # not trivial: the similar pairs are the closest classes, overlapping (class means closer
    # than twice the spread within a class), while all other classes lie well apart
    means = {a: X[y == a].mean(0) for a in ACTIVITIES}
    spread = np.mean([np.linalg.norm(X[y == a] - means[a], axis=1).mean() for a in ACTIVITIES])
    pair_dist = {tuple(sorted((a, b))): float(np.linalg.norm(means[a] - means[b]))
                 for i, a in enumerate(ACTIVITIES) for b in ACTIVITIES[i + 1:]}
    closest = sorted(pair_dist, key=pair_dist.get)
    print("  closest class pairs:", ", ".join(f"{a}/{b} {pair_dist[(a, b)]:.2f}" for a, b in closest[:4]),
          f"(mean within-class spread {spread:.2f})")
    assert set(closest[: len(similar)]) == similar
    assert all(pair_dist[p] < 2.0 * spread for p in similar)
    assert pair_dist[closest[len(similar)]] > 1.5 * max(pair_dist[p] for p in similar)
    # temporal order matters: without it (the mean pose) sit_down and stand_up mix more
    Xmean = np.array([normalise(to_shared(r.positions, MODELS[r.skeleton])).mean(0).ravel() for r in recs])
    _, errors_mean, _ = evaluate(Xmean)
    assert errors_mean[("sit_down", "stand_up")] > errors[("sit_down", "stand_up")]


def test_variability_controls_difficulty():
    from sklearn.neighbors import KNeighborsClassifier

    classes = ["drink", "call_cellphone", "write", "use_laptop", "punch", "squat"]

    def accuracy(variability):
        recs = SyntheticSource(progress=False, variability=variability, classes=classes).load()
        X = np.array([_shared_traj(r, 20).ravel() for r in recs])
        y = np.array([r.label for r in recs])
        subj = np.array([int(r.subject) for r in recs])
        pred = KNeighborsClassifier(n_neighbors=1).fit(X[subj <= 4], y[subj <= 4]).predict(X[subj >= 5])
        return float((pred == y[subj >= 5]).mean())

    easy, hard = accuracy(0.0), accuracy(3.0)
    assert easy == 1.0 and hard < 0.9
    with pytest.raises(ConfigError, match="variability"):
        SyntheticSource(variability=-1)
