"""Skeleton models, the shared-skeleton mapping and normalisation invariances."""
import numpy as np
import pytest

from haul.skeleton.models import KINECT20, MOCAP31, MODELS, MSR_ACTION3D, SHARED
from haul.skeleton.shared import body_axes, body_height, normalise, to_shared


def random_body(rng, T=12):
    """A plausible shared-skeleton sequence: standing body with small random motion."""
    base = {
        "root": (0, 0, 1.0), "spine": (0, 0, 1.2), "neck": (0, 0, 1.5), "head": (0, 0, 1.65),
        "shoulder_l": (0, 0.2, 1.45), "elbow_l": (0, 0.25, 1.2), "wrist_l": (0.05, 0.25, 0.95),
        "shoulder_r": (0, -0.2, 1.45), "elbow_r": (0, -0.25, 1.2), "wrist_r": (0.05, -0.25, 0.95),
        "hip_l": (0, 0.1, 0.95), "knee_l": (0.02, 0.1, 0.5), "ankle_l": (0, 0.1, 0.08),
        "hip_r": (0, -0.1, 0.95), "knee_r": (0.02, -0.1, 0.5), "ankle_r": (0, -0.1, 0.08),
    }
    x = np.array([base[j] for j in SHARED.joints], dtype=np.float64)
    return (x[None] + 0.02 * rng.normal(size=(T,) + x.shape)).astype(np.float32)


def yaw(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_models_are_trees_with_shared_maps():
    assert KINECT20.n_joints == 20 and MSR_ACTION3D.n_joints == 20 and MOCAP31.n_joints == 31
    assert SHARED.n_joints == 16
    for m in (KINECT20, MSR_ACTION3D, MOCAP31):
        assert set(m.shared_map) == set(SHARED.joints)
    # the two Kinect orders hold the same joints with the same structure
    assert set(KINECT20.joints) == set(MSR_ACTION3D.joints)
    for j in KINECT20.joints:
        pk, pm = KINECT20.parents[KINECT20.index(j)], MSR_ACTION3D.parents[MSR_ACTION3D.index(j)]
        assert (pk < 0 and pm < 0) or KINECT20.joints[pk] == MSR_ACTION3D.joints[pm]


def test_to_shared_reorders_and_averages():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, MOCAP31.n_joints, 3)).astype(np.float32)
    s = to_shared(x, MOCAP31)
    assert s.shape == (5, 16, 3)
    np.testing.assert_allclose(s[:, SHARED.index("elbow_l")], x[:, MOCAP31.index("lhumerus")])
    head = 0.5 * (x[:, MOCAP31.index("upperneck")] + x[:, MOCAP31.index("head")])
    np.testing.assert_allclose(s[:, SHARED.index("head")], head, rtol=1e-6)
    k = rng.normal(size=(5, 20, 3)).astype(np.float32)
    # the same body in both Kinect orders maps to the same shared skeleton
    perm = [KINECT20.index(j) for j in MSR_ACTION3D.joints]
    np.testing.assert_allclose(to_shared(k, KINECT20), to_shared(k[:, perm], MSR_ACTION3D))


@pytest.mark.parametrize("body_frame", ["heading", "first", "frame"])
def test_normalise_removes_position_size_and_heading(body_frame):
    rng = np.random.default_rng(1)
    x = random_body(rng)
    moved = (1.3 * x) @ yaw(2.1).T + np.array([3.0, -1.0, 0.0], dtype=np.float32)
    a = normalise(x, body_frame=body_frame)
    b = normalise(moved.astype(np.float32), body_frame=body_frame)
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_without_body_frame_heading_is_kept():
    rng = np.random.default_rng(2)
    x = random_body(rng)
    turned = (x @ yaw(1.0).T).astype(np.float32)
    assert np.abs(normalise(x, body_frame="none") - normalise(turned, body_frame="none")).max() > 0.05


def test_body_axes_are_rotations_facing_forward():
    x = random_body(np.random.default_rng(3))
    R = body_axes(x.astype(np.float64))
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-6)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-6)
    # the test body has its left on +y and up on +z, so it faces +x
    assert (R[:, 0, 0] > 0.9).all()


def test_body_height_and_scale():
    x = random_body(np.random.default_rng(4))
    assert 1.4 < body_height(x) < 1.8
    n = normalise(x)
    assert abs(body_height(n) - 1.0) < 1e-4
    np.testing.assert_allclose(n[:, SHARED.index("root")], 0.0, atol=1e-6)


def test_bad_mode_is_rejected():
    with pytest.raises(ValueError, match="body_frame"):
        normalise(random_body(np.random.default_rng(5)), body_frame="sideways")


def test_all_models_registered():
    from haul.registry import build_registries

    reg = build_registries(load_plugins=False)
    for name in MODELS:
        assert reg.skeletons.get(name) is MODELS[name]
