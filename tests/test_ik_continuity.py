"""Continuous IK (issue 11, part 1): no frame-to-frame jumps through singularities or out of reach."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from haul.robots import ik as ikm
from haul.robots.nao import NaoRobot
from tests.test_ik import _pose

#: the IK before it was made continuous: each frame on its own, block-Jacobi smoothing
PER_FRAME = {"continuity": 0.0, "smooth_solve": "jacobi", "max_step": 0.0, "smooth_weight": 1e-4}


@pytest.fixture(scope="module")
def robots():
    torch.set_num_threads(1)
    return NaoRobot(), NaoRobot(ik=PER_FRAME)


def _seq(frames):
    return np.concatenate([_pose(**f) for f in frames])


def _max_step(r, q, name):
    i = r.joint_names.index(name)
    return float((q[1:, i] - q[:-1, i]).abs().max())


def test_straight_arm_elbow_yaw_is_held(robots):
    new, old = robots
    rng = np.random.default_rng(0)
    frames = []
    for t in range(120):
        # bent in a fixed plane, then nearly straight (the bend's direction is noise), then bent again
        mag = 0.12 if t < 40 or t >= 80 else 0.02
        ang = math.pi + 0.3 if mag > 0.05 else rng.uniform(-math.pi, math.pi)  # inwards: yaw mid-range
        frames.append(dict(elbow_l=(0.3, 0, 0), wrist_l=(0.25, mag * math.cos(ang), mag * math.sin(ang))))
    P = _seq(frames)
    q_old, _ = old.ik(P)
    q_new, rep = new.ik(P)
    assert _max_step(old, q_old, "LElbowYaw") > 0.3  # the per-frame IK follows the undefined yaw
    assert _max_step(new, q_new, "LElbowYaw") < 0.05
    for name in ("LShoulderPitch", "LShoulderRoll"):  # (the elbow roll follows the bend, which steps at 40 and 80)
        assert _max_step(new, q_new, name) < 0.1, name
    assert rep.error_after_mean < 3e-3 and new.limit_violations(q_new) == 0


def test_arm_through_the_sideways_gimbal_has_no_pitch_flip(robots):
    new, old = robots
    frames = []
    for t in np.linspace(0, math.pi, 90):
        # down -> sideways -> up in the frontal plane, slightly behind it: pitch is undefined sideways
        d = np.array([-0.03, math.sin(t), -math.cos(t)])
        d = 0.3 * d / np.linalg.norm(d)
        frames.append(dict(elbow_l=tuple(d), wrist_l=tuple(0.8 * d)))
    P = _seq(frames)
    q_old, _ = old.ik(P)
    q_new, rep = new.ik(P)
    assert _max_step(old, q_old, "LShoulderPitch") > 1.0
    assert float((q_new[1:] - q_new[:-1]).abs().max()) < 0.5
    assert new.limit_violations(q_new) == 0


def test_arm_circling_behind_the_back_degrades_continuously(robots):
    new, old = robots
    frames = []
    for t in np.linspace(0, 2 * math.pi, 240):
        # a full circle in the sagittal plane: behind the back it leaves NAO's pitch range (+-119.5 deg)
        d = 0.3 * np.array([math.cos(t), 0.05, math.sin(t)])
        frames.append(dict(elbow_l=tuple(d), wrist_l=tuple(0.8 * d)))
    P = _seq(frames)
    q_old, _ = old.ik(P)
    q_new, rep = new.ik(P)
    assert _max_step(old, q_old, "LShoulderPitch") > 2.0  # switches between the two limits
    assert float((q_new[1:] - q_new[:-1]).abs().max()) < 0.7  # was a 4.17 rad switch of limits
    assert new.limit_violations(q_new) == 0
    # where the arm is reachable (in front), the robot follows it
    err = new.keypoint_error(q_new, P)
    i = new.ik_options["keypoints"].index("wrist_l")
    front = np.cos(np.linspace(0, 2 * math.pi, 240)) > 0.3
    assert float(err[torch.as_tensor(front), i].mean()) < 0.01


def test_out_of_reach_pose_gives_the_nearest_limit_continuously():
    lo, hi = torch.tensor(-2.0), torch.tensor(2.0)
    raw = torch.linspace(1.5, 2 * math.pi - 1.5, 101)  # through the gap (2, 2 pi - 2) and out again
    v, c = ikm.gap_clamp(raw, lo, hi)
    assert float(v.min()) >= -2.0 and float(v.max()) <= 2.0
    assert v[20] == pytest.approx(2.0) and v[80] == pytest.approx(-2.0)  # nearest limit on each side
    assert float(c[50]) == pytest.approx(0.0, abs=0.03) and float(c[20]) > 0.5
    x = ikm.continuous_angle(raw, torch.ones_like(raw), lo, hi, smooth=1.0)
    assert float((x[1:] - x[:-1]).abs().max()) < 0.5  # the switch of limits is spread, not a jump
    assert float(x.min()) >= -2.0 and float(x.max()) <= 2.0


def test_smoothing_over_time_follows_defined_frames_and_bridges_undefined_ones():
    y = torch.linspace(0, 3, 30, dtype=torch.float64)
    w = torch.ones(30, dtype=torch.float64)
    w[10:20] = 0.0
    y_noisy = y.clone()
    y_noisy[10:20] = torch.tensor([3.0, -3.0] * 5, dtype=torch.float64)  # garbage where undefined
    x = ikm.smooth_over_time(y_noisy, w, 1.0)
    np.testing.assert_allclose(x.numpy(), y.numpy(), atol=1e-6)  # linear motion is not biased


def test_exact_smoothness_solve_matches_a_dense_solve():
    g = torch.Generator().manual_seed(0)
    B, n = 7, 4
    A = torch.randn(B, n, n, generator=g, dtype=torch.float64)
    H = A @ A.transpose(1, 2) + 0.5 * torch.eye(n, dtype=torch.float64)
    mu = 0.3
    nb = torch.full((B, 1, 1), 2.0, dtype=torch.float64)
    nb[0] = nb[-1] = 1.0
    H = H + mu * nb * torch.eye(n, dtype=torch.float64)
    m = torch.ones(B, n, dtype=torch.float64)
    m[2, 1] = 0.0  # a joint held at a limit
    Hm = H * (m[:, :, None] * m[:, None, :]) + torch.diag_embed(1.0 - m)
    rhs = torch.randn(B, n, generator=g, dtype=torch.float64) * m
    full = torch.zeros(B * n, B * n, dtype=torch.float64)
    for b in range(B):
        full[b * n:(b + 1) * n, b * n:(b + 1) * n] = Hm[b]
        if b + 1 < B:
            off = torch.diag(-mu * m[b] * m[b + 1])
            full[b * n:(b + 1) * n, (b + 1) * n:(b + 2) * n] = off
            full[(b + 1) * n:(b + 2) * n, b * n:(b + 1) * n] = off
    want = torch.linalg.solve(full, rhs.reshape(-1)).reshape(B, n)
    got = ikm._block_tridiagonal_solve(Hm, rhs, m, mu)
    np.testing.assert_allclose(got.numpy(), want.numpy(), atol=1e-9)
