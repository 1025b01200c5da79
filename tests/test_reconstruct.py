"""haul.trajectory.reconstruct: ξ trajectories back to shared-skeleton joint positions."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from haul.features.limb_diff import DEFAULT_PAIRS, EXTENDED_PAIRS, LimbDifference
from haul.skeleton.models import MODELS, SHARED
from haul.skeleton.shared import normalise, to_shared
from haul.trajectory.reconstruct import (
    SkeletonChain,
    UnreachableJointsError,
    bone_index,
    frame_bone_lengths,
    joint_errors,
    mean_anchor_trajectory,
    mean_bone_lengths,
    mean_pose,
    reconstruct,
    resample,
    roundtrip_errors,
    upright_pose,
)

torch.set_num_threads(1)

FEATURES = LimbDifference()
FEATURES64 = LimbDifference(dtype=torch.float64)


def _normalised(records):
    return [normalise(to_shared(r.positions, MODELS[r.skeleton])) for r in records]


@pytest.fixture(scope="module")
def synthetic():
    from haul.data.synthetic import SyntheticSource

    recs = SyntheticSource(progress=False, n_subjects=2, n_reps=2, classes=["cheer_up", "squat"]).load()
    by = {}
    for r, x in zip(recs, _normalised(recs)):
        by.setdefault(r.label, []).append(x)
    return by


@pytest.fixture(scope="module")
def hdm05(shared_data):
    from haul.data.sources.mocap import Hdm05Source

    src = Hdm05Source(shared_data / "hdm05", downsample=4, min_frames=8, progress=False)
    files = [f for f in src.list_files() if "_squat1Reps_" in f.name][:4]
    if not files:
        pytest.skip("no HDM05 squat1Reps files")
    return _normalised(src.load(files))


# --- the chain ----------------------------------------------------------------------------------
def test_default_chain_anchors_the_chain_starts():
    chain = SkeletonChain()
    assert chain.anchor_bones == [("root", "spine"), ("neck", "shoulder_l"), ("neck", "shoulder_r"), ("root", "hip_l"), ("root", "hip_r")]
    assert len(chain.steps) == SHARED.n_joints - 1
    assert sorted(chain.xi_joints) == sorted(p[2] for p in DEFAULT_PAIRS)
    assert not chain.unused_pairs
    assert "elbow_l <- shoulder_l: xi[2]" in chain.describe()
    # parents are always placed first
    placed = {"root"}
    for s in chain.steps:
        assert s.parent in placed
        placed.add(s.joint)


def test_extended_chain_places_shoulders_from_xi():
    chain = SkeletonChain("extended")
    assert chain.anchor_bones == [("root", "spine"), ("root", "hip_l"), ("root", "hip_r")]
    assert {"shoulder_l", "shoulder_r"} <= set(chain.xi_joints)
    assert chain.n_features == len(EXTENDED_PAIRS)


def test_unreachable_joints_raise_a_clear_error():
    pairs = [p for p in DEFAULT_PAIRS if p != ("spine", "neck", "head")]
    with pytest.raises(UnreachableJointsError) as e:
        SkeletonChain(pairs)
    assert e.value.joints == ["head"]
    assert isinstance(e.value, ValueError)
    msg = str(e.value)
    assert "head" in msg and "[spine, neck, head]" in msg and "fill_from_anchor" in msg

    no_left_leg = [p for p in DEFAULT_PAIRS if p[1] not in ("hip_l", "knee_l")]
    with pytest.raises(UnreachableJointsError) as e:
        SkeletonChain(no_left_leg)
    assert e.value.joints == ["hip_l", "knee_l", "ankle_l"]
    assert "below unreachable" in str(e.value)
    with pytest.raises(ValueError, match="unreachable"):
        reconstruct(np.zeros((3, len(pairs), 3)), np.full(15, 0.1), None, pairs)


def test_fill_from_anchor_takes_missing_bones_from_the_anchor():
    pairs = [p for p in DEFAULT_PAIRS if p[1] not in ("hip_l", "knee_l")]
    chain = SkeletonChain(pairs, fill_from_anchor=True)
    fills = [(s.parent, s.joint) for s in chain.steps if s.fill]
    assert fills == [("root", "hip_l"), ("hip_l", "knee_l"), ("knee_l", "ankle_l")]
    pose = upright_pose(np.full(15, 0.1))
    xi = FEATURES64(pose[None])[:, [DEFAULT_PAIRS.index(p) for p in pairs]].numpy()
    out = reconstruct(xi, np.full(15, 0.1), pose, chain)
    np.testing.assert_allclose(out[0], pose, atol=1e-12)


def test_pairs_that_are_not_bone_chains_are_unused():
    pairs = list(DEFAULT_PAIRS) + [("shoulder_l", "neck", "shoulder_r"), ("root", "spine", "neck")]
    chain = SkeletonChain(pairs)
    assert [n for n, _ in chain.unused_pairs] == [10, 11]
    assert chain.anchor_bones == SkeletonChain().anchor_bones


# --- round trips --------------------------------------------------------------------------------
def _exact_roundtrip(x, features=FEATURES):
    xi = features(x)
    return reconstruct(xi.numpy(), frame_bone_lengths(x), x), x


def test_roundtrip_hdm05_exact_and_with_class_means(hdm05):
    for x in hdm05:
        P, _ = _exact_roundtrip(x)  # float32 features
        e = joint_errors(P, x)
        assert e["max"] < 1e-5, e
        assert P.dtype == np.float32 and P.shape == x.shape
    res = roundtrip_errors(hdm05)
    assert res["exact"]["max"] < 1e-12
    assert res["own_mean"]["mean"] < 2e-3  # MoCap bones are rigid; only the head is a mean of two joints
    # a fixed class-mean anchor posture and mean bone lengths: a few % of body height
    assert res["class_mean"]["mean"] < 0.08, res
    assert res["class_trajectory"]["mean"] < 0.08, res
    assert res["class_mean_circle"]["mean"] < 0.08, res
    assert res["upright"]["mean"] < 0.15, res


def test_roundtrip_synthetic(synthetic):
    for cls, X in synthetic.items():
        for x in X:
            P, _ = _exact_roundtrip(x)
            assert joint_errors(P, x)["max"] < 1e-5
        res = roundtrip_errors(X, anchors=("exact", "class_mean", "class_trajectory"))
        assert res["exact"]["max"] < 1e-12
        assert res["class_mean"]["mean"] < 0.06, (cls, res)
        assert res["class_trajectory"]["mean"] < 0.06, (cls, res)


def test_extended_pairs_roundtrip(synthetic):
    f = LimbDifference("extended", dtype=torch.float64)
    x = synthetic["cheer_up"][0]
    P = reconstruct(f(x).numpy(), frame_bone_lengths(x), x, "extended")
    assert joint_errors(P, x)["max"] < 1e-12


def test_circle_mode_is_exact_with_exact_anchors(synthetic):
    x = synthetic["squat"][0]
    P = reconstruct(FEATURES64(x).numpy(), frame_bone_lengths(x), x, anchor_mode="circle")
    assert joint_errors(P, x)["max"] < 1e-9
    with pytest.raises(ValueError, match="anchor_mode"):
        reconstruct(FEATURES64(x).numpy(), frame_bone_lengths(x), x, anchor_mode="spiral")


# --- batching, types, lengths -------------------------------------------------------------------
def test_batched_torch_matches_numpy(synthetic):
    X = [resample(x, 30) for x in synthetic["cheer_up"][:3]]
    Xb = torch.as_tensor(np.stack(X))
    xi = FEATURES64(Xb)
    L = mean_bone_lengths(X)
    A = mean_pose(X)
    out = reconstruct(xi, torch.as_tensor(L), torch.as_tensor(A))
    assert isinstance(out, torch.Tensor) and out.shape == (3, 30, 16, 3) and out.dtype == torch.float64
    for b in range(3):
        np.testing.assert_allclose(out[b].numpy(), reconstruct(xi[b].numpy(), L, A), atol=1e-12)
    # per-batch, per-frame lengths and anchors broadcast
    out2 = reconstruct(xi.numpy(), frame_bone_lengths(np.stack(X)), np.stack(X))
    np.testing.assert_allclose(out2, np.stack(X), atol=1e-10)


def test_output_bones_have_the_given_lengths(synthetic):
    x = synthetic["squat"][1]
    xi = FEATURES64(x).numpy()
    L = mean_bone_lengths([x]) * np.linspace(0.7, 1.4, 15)  # a "robot" with other proportions
    P = reconstruct(xi, L, mean_pose([x]), feature_lengths=mean_bone_lengths([x]))
    np.testing.assert_allclose(frame_bone_lengths(P), np.broadcast_to(L, (len(x), 15)), rtol=1e-10)


def test_uniformly_scaled_limbs_scale_the_motion(synthetic):
    x = synthetic["cheer_up"][1]
    xi = FEATURES64(x).numpy()
    L = frame_bone_lengths(x)
    # robot twice the size, features of the human: directions unchanged
    np.testing.assert_allclose(reconstruct(xi, 2.0 * L, x, feature_lengths=L), 2.0 * x, atol=1e-10)
    # ξ scales with the body
    np.testing.assert_allclose(reconstruct(2.0 * xi, 2.0 * L, 2.0 * x), 2.0 * x, atol=1e-10)


def test_singularity_fixed_xi_continues_the_limb_straight():
    L = np.full(15, 0.12)
    pose = upright_pose(L)  # arms and legs hang straight with equal limb lengths: ξ = 0 there
    raw = LimbDifference(singularity_fix=False, dtype=torch.float64)(pose[None])[0].numpy()
    fixed = FEATURES64(pose[None])[0].numpy()
    arm = DEFAULT_PAIRS.index(("shoulder_l", "elbow_l", "wrist_l"))
    assert np.allclose(raw[arm], 0.0) and np.linalg.norm(fixed[arm]) == pytest.approx(0.12)
    for xi in (raw, fixed):
        out = reconstruct(xi[None], L, pose)
        np.testing.assert_allclose(out[0], pose, atol=1e-12)
    # also when the output limbs are longer or shorter than the features' (no folding back)
    L2 = L * np.linspace(0.5, 1.5, 15)
    out = reconstruct(fixed[None], L2, pose, feature_lengths=L)
    np.testing.assert_allclose(out[0], upright_pose(L2), atol=1e-12)


def test_upright_pose_and_helpers():
    L = np.linspace(0.05, 0.3, 15)
    pose = upright_pose(L)
    assert pose.shape == (16, 3)
    np.testing.assert_allclose(frame_bone_lengths(pose), L)
    j = SHARED.index
    assert pose[j("head"), 2] > pose[j("neck"), 2] > pose[j("root"), 2] > pose[j("ankle_l"), 2]
    assert pose[j("shoulder_l"), 1] > 0 > pose[j("shoulder_r"), 1]
    assert bone_index("elbow_l") == SHARED.bones().tolist().index([j("shoulder_l"), j("elbow_l")])
    # None anchor = upright
    xi = FEATURES64(pose[None]).numpy()
    np.testing.assert_allclose(reconstruct(xi, L)[0], pose, atol=1e-12)

    seq = np.stack([pose, pose + 1.0, pose + 2.0])
    r = resample(seq, 5)
    assert r.shape == (5, 16, 3)
    np.testing.assert_allclose(r[[0, 2, 4]], seq)
    traj = mean_anchor_trajectory([seq, resample(seq, 7)], 4)
    assert traj.shape == (4, 16, 3)
    np.testing.assert_allclose(mean_pose([seq]), pose + 1.0)
    np.testing.assert_allclose(mean_bone_lengths([seq, seq[:1]]), L)


def test_shape_errors_are_clear():
    xi = np.zeros((5, 10, 3))
    with pytest.raises(ValueError, match=r"expected xi of shape \(T, 10, 3\)"):
        reconstruct(np.zeros((5, 9, 3)), np.full(15, 0.1))
    with pytest.raises(ValueError, match="15 entries"):
        reconstruct(xi, np.full(14, 0.1))
    with pytest.raises(ValueError, match="positive"):
        reconstruct(xi, np.zeros(15))
    with pytest.raises(ValueError, match="does not fit"):
        reconstruct(xi, np.full(15, 0.1), np.zeros((4, 16, 3)))
    with pytest.raises(ValueError, match="zero-length bone"):
        reconstruct(xi, np.full(15, 0.1), np.zeros((16, 3)))
    with pytest.raises(ValueError, match="anchor must be"):
        reconstruct(xi, np.full(15, 0.1), "mean")
