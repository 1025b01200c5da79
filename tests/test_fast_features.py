"""The fast path's folded features: linear maps of the extractors, and one product per sequence
that equals the app's normalisation followed by its extractor."""
import numpy as np
import pytest
import torch

from haul.data.synthetic import SyntheticSource
from haul.fast import FastRecognizer
from haul.features.combined import CombinedArmsFeatures, CombinedFeatures
from haul.features.joints import JointVectors, JointVelocities, central_difference
from haul.features.limb_diff import LimbDifference
from haul.registry import get_registries
from haul.skeleton.models import SHARED

SKELETON = {"name": "shared", "center": "frame", "scale": "height", "body_frame": "heading", "reference_frames": 10}


def _apply(lm, X):
    """A linear map applied to positions X (T, 16, 3) the slow way."""
    out = np.einsum("nj,tjc->tnc", lm.A, X)
    out[:, lm.diff] = central_difference(torch.from_numpy(out[:, lm.diff]), dim=0).numpy()
    u = lm.unit_rows
    out[:, u] /= np.linalg.norm(out[:, u], axis=-1, keepdims=True)
    return out


@pytest.mark.parametrize("make", [LimbDifference, JointVectors, lambda: JointVelocities(scale=3.0), CombinedArmsFeatures,
                                  lambda: CombinedFeatures(directions=[]), lambda: JointVectors(unit=True),
                                  CombinedFeatures])
def test_linear_map_reproduces_the_extractor(make):
    f = make()
    lm = f.linear_map()
    X = np.random.default_rng(0).standard_normal((25, SHARED.n_joints, 3))
    assert lm.A.shape == (f.n_features, SHARED.n_joints) and lm.translation_invariant
    np.testing.assert_allclose(_apply(lm, X), f(torch.from_numpy(X).float()).numpy(), atol=1e-5)


def test_bone_directions_are_unit_rows():
    assert JointVectors(unit=True).linear_map().unit_rows.all()
    assert not JointVectors().linear_map().unit_rows.any()
    u = CombinedFeatures().linear_map().unit_rows
    assert u.sum() == 10 and u[-10:].all()  # the ten bone directions come last
    assert not CombinedArmsFeatures().linear_map().unit_rows.any()


def _fast(skeleton=SKELETON, features="combined_arms"):
    """A FastRecognizer with random GMMs and weights: only its feature path is under test."""
    reg = get_registries()
    F = reg.features.create({"name": features}, "features").n_features
    K, D, C = 2, 9, 6
    rng = np.random.default_rng(1)
    gmm = {"weights": np.full((F, K), 0.5, np.float32), "means": rng.standard_normal((F, K, D)).astype(np.float32),
           "variances": np.ones((F, K, D), np.float32)}
    cfg = {"skeleton": dict(skeleton), "features": {"name": features},
           "encoder": {"name": "fisher", "velocity": 10.0, "acceleration": 10.0, "pyramid": [1, 2, 3], "intra": True}}
    coef = rng.standard_normal((3, C * F * K * 2 * D)).astype(np.float32)
    return FastRecognizer(cfg, gmm, coef, np.zeros(3, np.float32), ["a", "b", "c"], reg)


def _reference(fast, positions, skeleton):
    return fast.features(fast.positions(positions, skeleton)).transpose(1, 2, 0)


@pytest.mark.parametrize("skeleton", [SKELETON, dict(SKELETON, body_frame="first", center="first"),
                                      dict(SKELETON, body_frame="none", scale="none")])
def test_folded_features_equal_normalise_then_extract(skeleton):
    fast = _fast(skeleton)
    assert fast._fold("kinect20") is not None
    recs = SyntheticSource(progress=False, n_subjects=2, n_reps=1).load()[:6]
    for r in recs:
        got = fast.feature_values(r.positions, r.skeleton)
        ref = _reference(fast, r.positions, r.skeleton)
        assert got.shape == ref.shape == (30, 3, r.n_frames) and got.dtype == np.float32
        np.testing.assert_allclose(got, ref, atol=2e-5 * max(1.0, np.abs(ref).max()))
        # the scores from raw positions are those of the app's features
        np.testing.assert_allclose(fast.score_positions(r.positions, r.skeleton), fast.scores(ref.transpose(2, 0, 1)),
                                   rtol=1e-4, atol=1e-5)


def test_no_fold_for_per_frame_body_frames():
    fast = _fast(dict(SKELETON, body_frame="frame"))
    assert fast._fold("kinect20") is None
    r = SyntheticSource(progress=False, n_subjects=1, n_reps=1).load()[0]
    np.testing.assert_array_equal(fast.feature_values(r.positions, r.skeleton), _reference(fast, r.positions, r.skeleton))


@pytest.mark.parametrize("layout", ["kinect20", "mocap31"])
def test_bone_directions_fold_too(layout):
    """features=combined (the app's default, with its ten unit bone directions) is folded on
    both skeletons and equals the app's normalisation then extractor."""
    fast = _fast(features="combined")
    recs = SyntheticSource(progress=False, n_subjects=2, n_reps=1, layout=layout).load()[:4]
    assert fast._fold(recs[0].skeleton) is not None
    for r in recs:
        got = fast.feature_values(r.positions, r.skeleton)
        ref = _reference(fast, r.positions, r.skeleton)
        assert got.shape == ref.shape == (34, 3, r.n_frames)
        np.testing.assert_allclose(got, ref, atol=2e-5 * max(1.0, np.abs(ref).max()))
        np.testing.assert_allclose(fast.score_positions(r.positions, r.skeleton), fast.scores(ref.transpose(2, 0, 1)),
                                   rtol=1e-4, atol=1e-5)


def test_a_zero_length_bone_falls_back_to_the_extractor():
    fast = _fast(features="combined")
    r = SyntheticSource(progress=False, n_subjects=1, n_reps=1).load()[0]
    pos = np.array(r.positions, np.float64)
    model = fast.skeleton_model(r.skeleton)
    elbow, wrist = model.index(model.shared_map["elbow_l"]), model.index(model.shared_map["wrist_l"])
    pos[5, wrist] = pos[5, elbow]  # one frame's left forearm of length 0
    fold = fast._fold(r.skeleton)
    assert fast._linear_values(pos, r.skeleton, *fold) is None
    np.testing.assert_array_equal(fast.feature_values(pos, r.skeleton), _reference(fast, pos, r.skeleton))


def test_limb_difference_singularity_falls_back_to_the_extractor():
    fast = _fast()
    r = SyntheticSource(progress=False, n_subjects=1, n_reps=1).load()[0]
    model = get_registries().skeletons.get(r.skeleton)
    pos = np.array(r.positions, np.float32)
    assert r.skeleton == "kinect20"
    j = model.joints.index
    # the left elbow exactly half-way between shoulder and wrist in frame 5: xi = 2 p2 - p1 - p3 = 0
    pos[5, j("elbow_left")] = 0.5 * (pos[5, j("shoulder_left")] + pos[5, j("wrist_left")])
    assert fast._linear_values(pos, r.skeleton, *fast._fold(r.skeleton)) is None
    np.testing.assert_array_equal(fast.feature_values(pos, r.skeleton), _reference(fast, pos, r.skeleton))


def test_folded_points_equal_the_points_of_the_features():
    from haul.fast import _points, _uniform_times

    fast = _fast()
    for r in SyntheticSource(progress=False, n_subjects=1, n_reps=1).load()[:4] + [None]:
        pos = np.random.default_rng(2).standard_normal((1, 20, 3)).astype(np.float32) if r is None else r.positions
        P = fast.feature_values(pos, "kinect20")
        ref = _points(P, _uniform_times(P.shape[-1]), fast.velocity, fast.acceleration, False)
        got = fast._linear_values(pos, "kinect20", *fast._fold("kinect20"), points=True)
        assert got.shape == ref.shape == (30, 9, len(pos))
        np.testing.assert_allclose(got, ref, atol=1e-4 * max(1.0, np.abs(ref).max()))


def _rotation_reference(left_up, body_frame):
    """:func:`haul.skeleton.shared.nearest_rotation` of the mean body frame, in NumPy (the SVD)."""
    from haul.skeleton.shared import nearest_rotation

    m = np.zeros((3, 3))
    for left, up in left_up:
        u = np.asarray(up, float) / max(np.linalg.norm(up), 1e-9)
        lv = np.asarray(left, float)
        lv = lv - (lv @ u) * u
        lv = lv / max(np.linalg.norm(lv), 1e-9)
        m += np.stack([np.cross(lv, u), lv, u], -1)
    return nearest_rotation(m / len(left_up), body_frame)


@pytest.mark.parametrize("body_frame", ["heading", "first"])
def test_rotation_in_floats_is_the_svd_one(body_frame):
    """The fast path's body rotation (Newton's polar iteration in plain floats) equals the SVD
    of :func:`haul.skeleton.shared.nearest_rotation`, for tight and loose reference frames, for
    a body lying down (forward axis vertical) and for a mean that Newton cannot take (SVD)."""
    from haul.fast import _polar, _rotation

    rng = np.random.default_rng(0)
    cases = []
    for spread in (0.0, 0.05, 0.5, 1.5):
        q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        frames = [q @ (np.eye(3) + spread * rng.standard_normal((3, 3))) for _ in range(int(rng.integers(1, 11)))]
        cases.append([[list(f[:, 1] * rng.uniform(0.2, 3)), list(f[:, 2])] for f in frames])
    cases.append([[[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]])  # lying on the back: forward is +z
    opposite = [[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [[0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]]  # the mean is singular
    cases.append(opposite)
    for left_up in cases:
        got = _rotation(left_up, body_frame)
        np.testing.assert_allclose(got, _rotation_reference(left_up, body_frame), atol=1e-9)
        if body_frame == "heading":
            assert got[2, 2] == 1.0 and np.allclose(got @ got.T, np.eye(3))
    assert _polar([0.5, 0, 0, 0, 0, 0, 0, 0, 1.0]) is None  # rank 2: goes to the SVD
    assert np.allclose(_polar([2.0, 0, 0, 0, 0, -3.0, 0, 3.0, 0]), [1, 0, 0, 0, 0, -1, 0, 1, 0])  # scale gone


def test_flush_denormals_flushes_and_restores_the_mode_found():
    from haul.fast import flush_denormals

    tiny = np.array([1e-38], np.float32)
    subnormal = lambda: float((tiny * np.float32(0.01))[0])  # noqa: E731  about 1e-40: subnormal in float32
    if not torch.set_flush_denormal(False):
        pytest.skip("this CPU has no flush-to-zero mode that torch can set")
    assert subnormal() > 0.0
    with flush_denormals():
        assert subnormal() == 0.0
    assert subnormal() > 0.0  # restored: off
    torch.set_flush_denormal(True)
    try:
        with flush_denormals():
            assert subnormal() == 0.0
        assert subnormal() == 0.0  # a caller that had it on keeps it
    finally:
        torch.set_flush_denormal(False)
