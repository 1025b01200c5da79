"""Limb-difference features ξ (paper Eq. 1, Fig. 4 singularity fix)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from haul.features.limb_diff import DEFAULT_PAIRS, EXTENDED_PAIRS, LimbDifference
from haul.registry import Registries
from haul.skeleton.models import SHARED


def _random_pose(*shape, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, SHARED.n_joints, 3, generator=g, dtype=torch.float64)


def _pose(**joints) -> torch.Tensor:
    """One frame (1, 16, 3): named joints set, the rest at random positions."""
    X = _random_pose(1, seed=1)
    for name, p in joints.items():
        X[0, SHARED.index(name)] = torch.tensor(p, dtype=torch.float64)
    return X


def test_hand_computed_bent_arm():
    f = LimbDifference([["shoulder_l", "elbow_l", "wrist_l"]], dtype=torch.float64)
    X = _pose(shoulder_l=[0.0, 0.0, 0.0], elbow_l=[0.0, 0.0, -0.3], wrist_l=[0.2, 0.0, -0.3])
    xi = f(X)
    # u1 = (0, 0, -0.3), u2 = (0.2, 0, 0): xi = u1 - u2 = 2 p2 - p1 - p3
    assert xi.shape == (1, 1, 3)
    torch.testing.assert_close(xi[0, 0], torch.tensor([-0.2, 0.0, -0.3], dtype=torch.float64))
    assert f.names == ["shoulder_l-elbow_l-wrist_l"]
    assert f.n_features == 1


def test_default_pairs_shape_and_names():
    f = LimbDifference()
    X = _random_pose(3, 7).float()
    xi = f(X)
    assert xi.shape == (3, 7, len(DEFAULT_PAIRS), 3) and xi.dtype == torch.float32
    assert f.n_features == 10 and len(f.names) == 10
    assert "shoulder_r-elbow_r-wrist_r" in f.names and "hip_l-knee_l-ankle_l" in f.names
    assert LimbDifference("extended").n_features == len(EXTENDED_PAIRS) == 12
    # ndarray input and an unbatched (T, J, 3) sequence
    xi1 = f(X[1].numpy())
    assert xi1.shape == (7, 10, 3)
    torch.testing.assert_close(xi1, xi[1])


def test_singularity_fix_straight_arm():
    # straight arm, equal lengths: plain Eq. 1 gives exactly zero
    X = _pose(shoulder_l=[0.0, 0.0, 0.0], elbow_l=[0.0, 0.25, 0.0], wrist_l=[0.0, 0.5, 0.0])
    raw = LimbDifference([["shoulder_l", "elbow_l", "wrist_l"]], singularity_fix=False, dtype=torch.float64)(X)
    assert torch.all(raw == 0)
    xi = LimbDifference([["shoulder_l", "elbow_l", "wrist_l"]], dtype=torch.float64)(X)
    # along the upper arm (+y) with the forearm's length (0.25)
    torch.testing.assert_close(xi[0, 0], torch.tensor([0.0, 0.25, 0.0], dtype=torch.float64))


def test_singularity_fix_uses_subsequent_length_and_no_zeros():
    T = 20
    X = _random_pose(T, seed=3)
    s, e, w = (SHARED.index(n) for n in ("shoulder_r", "elbow_r", "wrist_r"))
    d = torch.nn.functional.normalize(torch.randn(T, 3, dtype=torch.float64), dim=-1)
    X[:, e] = X[:, s] + 0.3 * d
    X[:, w] = X[:, e] + 0.3 * d * (1 + 1e-9)  # straight, |xi| ~ 3e-10 < eps
    f = LimbDifference(dtype=torch.float64)
    xi = f(X)[:, f.names.index("shoulder_r-elbow_r-wrist_r")]
    assert torch.all(torch.linalg.vector_norm(xi, dim=-1) > 0.29)
    torch.testing.assert_close(xi, 0.3 * d * (1 + 1e-9))
    assert torch.isfinite(f(X)).all()


def test_translation_and_scale():
    f = LimbDifference(dtype=torch.float64)
    X = _random_pose(2, 5, seed=4)
    xi = f(X)
    shift = torch.tensor([10.0, -3.0, 2.5], dtype=torch.float64)
    torch.testing.assert_close(f(X + shift), xi)
    torch.testing.assert_close(f(2.5 * X), 2.5 * xi)


def test_batched_equals_per_sample():
    f = LimbDifference("extended")
    X = _random_pose(4, 9, seed=5).float()
    xi = f(X)
    for b in range(4):
        torch.testing.assert_close(f(X[b]), xi[b])


def test_nan_propagates_without_fix():
    f = LimbDifference()
    X = _random_pose(1, 3, seed=6).float()
    X[0, 1, SHARED.index("wrist_l")] = float("nan")
    xi = f(X)
    bad = f.names.index("shoulder_l-elbow_l-wrist_l")
    assert torch.isnan(xi[0, 1, bad]).all()
    assert torch.isfinite(xi[0, 0]).all() and torch.isfinite(xi[0, 1, :bad]).all()


def test_bad_joint_name_lists_valid_joints():
    with pytest.raises(ValueError, match=r"elbow_x.*valid shared-skeleton joints: root, spine"):
        LimbDifference([["shoulder_l", "elbow_x", "wrist_l"]])
    with pytest.raises(ValueError, match="three joint names"):
        LimbDifference([["shoulder_l", "elbow_l"]])
    with pytest.raises(ValueError, match="three different"):
        LimbDifference([["neck", "neck", "head"]])
    with pytest.raises(ValueError, match=r"\(B, T, 16, 3\)"):
        LimbDifference()(np.zeros((5, 20, 3)))


def test_register():
    reg = Registries()
    from haul.features import limb_diff

    limb_diff.register(reg)
    assert reg.features.get("limb_diff") is LimbDifference
