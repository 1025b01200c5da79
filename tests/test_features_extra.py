"""Joint-vector features (relative positions, directions, velocities) and the combined extractor."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from haul.features.combined import CombinedFeatures
from haul.features.joints import (
    ARM_VELOCITY_VECTORS,
    BONE_DIRECTIONS,
    HAND_VECTORS,
    POSITION_VECTORS,
    JointVectors,
    JointVelocities,
    central_difference,
)
from haul.features.limb_diff import LimbDifference
from haul.preprocess import features_of
from haul.registry import Registries
from haul.skeleton.models import SHARED


def _random_pose(*shape, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, SHARED.n_joints, 3, generator=g, dtype=torch.float64)


def test_relative_positions_hand_computed():
    X = _random_pose(2, 4, seed=1)
    f = JointVectors([["root", "wrist_r"], ["wrist_r", "wrist_l"]], dtype=torch.float64)
    v = f(X)
    assert v.shape == (2, 4, 2, 3) and f.n_features == 2
    r, wr, wl = (SHARED.index(j) for j in ("root", "wrist_r", "wrist_l"))
    torch.testing.assert_close(v[..., 0, :], X[..., wr, :] - X[..., r, :])
    torch.testing.assert_close(v[..., 1, :], X[..., wl, :] - X[..., wr, :])
    assert f.names == ["root->wrist_r", "wrist_r->wrist_l"]
    assert JointVectors().n_features == len(POSITION_VECTORS) == 9


def test_translation_and_scale():
    X = _random_pose(2, 6, seed=2)
    shift = torch.tensor([3.0, -1.0, 0.5], dtype=torch.float64)
    for f in (JointVectors(dtype=torch.float64), JointVelocities(dtype=torch.float64),
              CombinedFeatures(directions=[], dtype=torch.float64)):
        torch.testing.assert_close(f(X + shift), f(X))
        torch.testing.assert_close(f(2.0 * X), 2.0 * f(X))
    full = CombinedFeatures(dtype=torch.float64)
    torch.testing.assert_close(full(X + shift), full(X))
    dirs = JointVectors("bones", unit=True, dtype=torch.float64)
    torch.testing.assert_close(dirs(2.0 * X + shift), dirs(X))


def test_unit_directions():
    X = _random_pose(3, 5, seed=3)
    f = JointVectors("bones", unit=True, dtype=torch.float64)
    d = f(X)
    assert d.shape == (3, 5, len(BONE_DIRECTIONS), 3)
    ones = torch.ones(3, 5, len(BONE_DIRECTIONS), dtype=torch.float64)
    torch.testing.assert_close(torch.linalg.vector_norm(d, dim=-1), ones)
    assert f.names[0] == "dir(neck->head)"
    Z = torch.zeros(1, 2, SHARED.n_joints, 3)
    assert torch.all(JointVectors("bones", unit=True)(Z) == 0)  # zero vectors stay zero, no NaN


def test_central_difference_and_velocities():
    t = torch.arange(6, dtype=torch.float64)
    x = (t ** 2)[:, None, None].expand(6, 1, 3)  # (T, N, 3)
    v = central_difference(x)
    torch.testing.assert_close(v[1:-1, 0, 0], 2 * t[1:-1])  # exact for a parabola
    torch.testing.assert_close(v[0, 0, 0], torch.tensor(0.5, dtype=torch.float64))  # (x1 - x0) / 2
    torch.testing.assert_close(v[-1, 0, 0], torch.tensor(4.5, dtype=torch.float64))  # (x5 - x4) / 2
    assert torch.all(central_difference(x[:1]) == 0)
    # joint moving at constant velocity relative to the neck
    X = _random_pose(1, 1, seed=4).expand(1, 8, SHARED.n_joints, 3).clone()
    step = torch.tensor([0.1, 0.0, -0.2], dtype=torch.float64)
    X[0, :, SHARED.index("wrist_r")] += torch.arange(8, dtype=torch.float64)[:, None] * step
    f = JointVelocities(scale=2.0, dtype=torch.float64)
    v = f(X)
    assert v.shape == (1, 8, len(ARM_VELOCITY_VECTORS), 3)
    k = f.names.index("d(neck->wrist_r)")
    torch.testing.assert_close(v[0, 1:-1, k], (2.0 * step).expand(6, 3))
    assert torch.all(v[0, :, f.names.index("d(neck->elbow_l)")] == 0)


def test_velocity_independent_of_padding():
    """features_of pads by repeating the last frame: valid frames must not change."""
    rng = np.random.default_rng(5)
    short, long_ = rng.normal(size=(7, 16, 3)).astype(np.float32), rng.normal(size=(12, 16, 3)).astype(np.float32)
    f = CombinedFeatures()
    alone = f(torch.from_numpy(short))
    padded = features_of(f, [short, long_])
    assert padded[0].shape == (7, 34, 3) and padded[1].shape == (12, 34, 3)
    torch.testing.assert_close(padded[0], alone)


def test_combined_layout_and_blocks():
    X = _random_pose(2, 5, seed=6).float()
    f = CombinedFeatures()
    out = f(X)
    assert out.shape == (2, 5, f.n_features, 3) and out.dtype == torch.float32
    assert f.n_features == len(f.names) == 10 + len(POSITION_VECTORS) + len(HAND_VECTORS) + len(ARM_VELOCITY_VECTORS) \
        + len(BONE_DIRECTIONS) == 34
    torch.testing.assert_close(out[..., :10, :], LimbDifference()(X))
    torch.testing.assert_close(out[..., 10:19, :], JointVectors()(X))
    torch.testing.assert_close(out[..., 24:, :], JointVectors("bones", unit=True)(X))
    assert f.names[19] == "wrist_r->wrist_l" and f.names[23] == "d(neck->wrist_r)" and f.names[-1] == "dir(root->neck)"
    xi_only = CombinedFeatures(positions=[], hands=[], velocities=[], directions=[])
    torch.testing.assert_close(xi_only(X), LimbDifference()(X))
    assert CombinedFeatures(directions=[]).n_features == 24
    assert CombinedFeatures(directions=[["root", "head"]]).names[-1] == "dir(root->head)"
    torch.testing.assert_close(f(X[1]), out[1])  # unbatched (T, 16, 3)
    assert CombinedFeatures(pairs=[], hands=[], velocities=[], directions=[]).n_features == 9


def test_errors():
    with pytest.raises(ValueError, match=r"elbow_x.*valid shared-skeleton joints: root"):
        JointVectors([["root", "elbow_x"]])
    with pytest.raises(ValueError, match="two joint names"):
        JointVectors([["root", "neck", "head"]])
    with pytest.raises(ValueError, match="two different"):
        JointVectors([["neck", "neck"]])
    with pytest.raises(ValueError, match="one of"):
        JointVectors("nope")
    with pytest.raises(ValueError, match="scale"):
        JointVelocities(scale=0)
    with pytest.raises(ValueError, match="every block is empty"):
        CombinedFeatures(pairs=[], positions=[], hands=[], velocities=[], directions=[])
    with pytest.raises(ValueError, match=r"\(B, T, 16, 3\)"):
        CombinedFeatures()(np.zeros((5, 20, 3)))


def test_register_and_config_keys():
    reg = Registries()
    from haul import features

    features.register(reg)
    assert reg.features.get("combined") is CombinedFeatures
    assert reg.features.get("joints") is JointVectors
    assert reg.features.get("joint_velocity") is JointVelocities
    assert reg.features.get("limb_diff") is LimbDifference
    # the features_schema keys (pairs, singularity_fix) are accepted by every extractor
    for cls in (CombinedFeatures, JointVectors, JointVelocities):
        assert cls(pairs=None, singularity_fix=True, dtype="float32", device="cpu").n_features > 0


def test_features_combined_config_composes():
    from hydra import compose, initialize_config_module

    from haul.registry import build_registries
    from haul.schema import register_configs

    register_configs()
    with initialize_config_module(config_module="haul.config", version_base=None):
        cfg = compose(config_name="config", overrides=["features=combined"])
    assert cfg.features.name == "combined"
    f = build_registries(load_plugins=False).features.create(cfg.features, "features", device="cpu")
    assert isinstance(f, CombinedFeatures) and f.n_features == len(f.names)
