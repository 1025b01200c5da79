"""Inverse kinematics of the NAO: the geometric mapping (Eqs. 10-11), the scaling of human motion
onto the robot, and the batched refinement (robot's own poses, synthetic human motion)."""
import math
import time

import numpy as np
import pytest
import torch

from haul.robots import ik as ikm
from haul.robots.nao import NaoRobot
from haul.skeleton.models import MOCAP31, SHARED
from haul.skeleton.shared import normalise, to_shared

torch.set_num_threads(1)
J = SHARED.index


@pytest.fixture(scope="module")
def robot():
    return NaoRobot()


def smooth_trajectory(robot, T=120, seed=0, inner=0.8, zero=()):
    """Smooth joint trajectories (sums of slow sinusoids) within ``inner`` of each range."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.lower, robot.upper
    mid, half = (lo + hi) / 2, inner * (hi - lo) / 2
    t = torch.linspace(0, 1, T)[:, None]
    n = robot.n_joints
    f = 0.5 + 1.5 * torch.rand(2, n, generator=g)
    ph = 2 * math.pi * torch.rand(2, n, generator=g)
    s = 0.6 * torch.sin(2 * math.pi * f[0] * t + ph[0]) + 0.4 * torch.sin(2 * math.pi * f[1] * t + ph[1])
    q = mid + half * s
    for name in zero:
        q[:, robot.joint_names.index(name)] = 0.0
    return robot.clamp(q)


def human_motion(classes=("wave_right", "squat", "walk_in_place", "sit_down")):
    from haul.data.synthetic import SyntheticSource

    recs = SyntheticSource(progress=False, n_subjects=1, n_reps=1, layout="mocap31", classes=list(classes)).load()
    return [(r.label, normalise(to_shared(r.positions, MOCAP31))) for r in recs]


# --- torso frame and scaling ------------------------------------------------------------------
def test_torso_frame_of_the_robot_is_the_identity(robot):
    q = smooth_trajectory(robot, T=10)
    R = robot.torso_frame(robot.forward(q))
    np.testing.assert_allclose(R, torch.eye(3).expand(10, 3, 3), atol=1e-5)


def test_torso_frame_follows_the_torso_planes():
    # a torso leaning forward by 30 degrees about y
    a = math.radians(30)
    Ry = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    robot = NaoRobot()
    P = robot.forward(torch.zeros(1, robot.n_joints)) @ Ry.T
    R = robot.torso_frame(P)[0]
    np.testing.assert_allclose(R, Ry, atol=1e-5)
    np.testing.assert_allclose(R.T @ R, torch.eye(3), atol=1e-5)


def test_scale_human_has_robot_lengths_and_is_scale_and_heading_invariant(robot):
    (_, P), = human_motion(("wave_right",))
    S = robot.scale_human(P)
    assert S.shape == P.shape
    for j, name in enumerate(SHARED.joints):
        p = SHARED.parents[j]
        if p >= 0:
            np.testing.assert_allclose((S[:, j] - S[:, p]).norm(dim=-1), robot.limb_lengths[name], atol=1e-5)
    zero = robot.forward(torch.zeros(robot.n_joints))
    for name in ("root", "spine", "neck", "shoulder_l", "shoulder_r", "hip_l", "hip_r"):
        np.testing.assert_allclose(S[:, J(name)], zero[J(name)].expand(len(S), 3), atol=1e-6)
    c, s = math.cos(1.2), math.sin(1.2)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float32)
    moved = 1.7 * P @ Rz.T + np.array([0.3, -2.0, 0.1], dtype=np.float32)
    np.testing.assert_allclose(robot.scale_human(moved), S, atol=2e-5)


# --- geometric mapping (Eqs. 10-11) -------------------------------------------------------------
def _pose(**joints):
    """A shared-skeleton pose from a few named limb directions on a human-sized torso."""
    base = {
        "root": (0, 0, 0), "spine": (0, 0, 0.2), "neck": (0, 0, 0.5), "head": (0, 0, 0.65),
        "shoulder_l": (0, 0.2, 0.45), "shoulder_r": (0, -0.2, 0.45), "hip_l": (0, 0.1, -0.05), "hip_r": (0, -0.1, -0.05),
    }
    down = {"elbow": (0, 0, -0.3), "wrist": (0, 0, -0.25), "knee": (0, 0, -0.45), "ankle": (0, 0, -0.42)}
    P = dict(base)
    for side in "lr":
        for limb, start in (("elbow", "shoulder"), ("wrist", "elbow"), ("knee", "hip"), ("ankle", "knee")):
            v = np.asarray(joints.get(f"{limb}_{side}", down[limb]), dtype=float)
            P[f"{limb}_{side}"] = tuple(np.asarray(P[f"{start}_{side}"]) + v)
    if "head" in joints:
        P["head"] = tuple(np.asarray(P["neck"]) + np.asarray(joints["head"]))
    return np.array([[P[j] for j in SHARED.joints]], dtype=np.float32)


def _angles(robot, q):
    return {n: float(q[0, i]) for i, n in enumerate(robot.joint_names)}


def test_geometric_arm_angles_follow_nao_conventions(robot):
    d = math.atan2(0.015, 0.105)  # the elbow offset's angle
    a = _angles(robot, robot.geometric_ik(_pose()))  # arms hanging, legs straight
    assert a["LShoulderPitch"] == pytest.approx(math.pi / 2, abs=1e-3)
    assert a["RShoulderPitch"] == pytest.approx(math.pi / 2, abs=1e-3)
    assert a["LShoulderRoll"] == pytest.approx(max(-d, -0.3142), abs=1e-3)
    assert a["RShoulderRoll"] == pytest.approx(d, abs=1e-3)
    # a straight arm: the forearm continues the shoulder-elbow line, which is the elbow offset's
    # angle away from the bicep's x axis
    assert a["LElbowRoll"] == pytest.approx(-d, abs=1e-3) and a["RElbowRoll"] == pytest.approx(d, abs=1e-3)
    for n in ("LHipRoll", "LHipPitch", "RHipRoll", "RHipPitch", "LHipYawPitch", "HeadYaw", "HeadPitch"):
        assert a[n] == pytest.approx(0.0, abs=1e-3), n
    assert a["LKneePitch"] == pytest.approx(0.0, abs=1e-3)
    # left arm forward, forearm bent up by 90 degrees; right arm raised sideways by 45 degrees
    a = _angles(robot, robot.geometric_ik(_pose(elbow_l=(0.3, 0, 0), wrist_l=(0, 0, 0.25),
                                                 elbow_r=(0, -0.21, -0.21), wrist_r=(0, -0.17, -0.17))))
    assert a["LShoulderPitch"] == pytest.approx(0.0, abs=1e-3)
    assert a["LShoulderRoll"] == pytest.approx(-d, abs=1e-3)
    assert a["LElbowRoll"] == pytest.approx(-math.pi / 2, abs=0.03)  # limit -1.5446
    assert a["RShoulderPitch"] == pytest.approx(math.pi / 2, abs=1e-3)
    assert a["RShoulderRoll"] == pytest.approx(-math.pi / 4 + d, abs=1e-3)
    # a forward-lifted thigh with the shank hanging: hip flexion and a 90-degree knee
    a = _angles(robot, robot.geometric_ik(_pose(knee_l=(0.45 * math.cos(0.6), 0, -0.45 * math.sin(0.6)),
                                                ankle_l=(0, 0, -0.42), head=(0.1, 0, 0.1))))
    assert a["LHipPitch"] == pytest.approx(-(math.pi / 2 - 0.6), abs=1e-3)
    assert a["LKneePitch"] == pytest.approx(math.pi / 2 - 0.6, abs=1e-3)
    assert a["LHipRoll"] == pytest.approx(0.0, abs=1e-3)
    assert a["HeadPitch"] == pytest.approx(0.5149, abs=1e-4)  # 45 degrees nod, clamped at the limit
    # soles flat on the ground: ankle pitch undoes hip + knee pitch
    assert a["LAnklePitch"] == pytest.approx(-(a["LHipPitch"] + a["LKneePitch"]), abs=1e-3)


def test_geometric_ik_inverts_forward_kinematics_without_hip_yaw(robot):
    q = smooth_trajectory(robot, T=150, zero=("LHipYawPitch", "RHipYawPitch", "HeadYaw", "LWristYaw", "RWristYaw"))
    # keep the elbows bent and the knees flexed (elbow yaw / hip roll are well defined there)
    for name, lo in (("LElbowRoll", -0.3), ("RElbowRoll", 0.3), ("LKneePitch", 0.1), ("RKneePitch", 0.1)):
        i = robot.joint_names.index(name)
        q[:, i] = torch.clamp(q[:, i], max=lo) if lo < 0 else torch.clamp(q[:, i], min=lo)
    P = robot.forward(q)
    q0 = robot.geometric_ik(P)
    assert q0.shape == q.shape and robot.limit_violations(q0) == 0
    err = robot.keypoint_error(q0, P)
    assert float(err.mean()) < 1e-3 and float(err.max()) < 5e-3
    for name in ("LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "RShoulderPitch", "RShoulderRoll",
                 "RElbowYaw", "RElbowRoll", "LKneePitch", "RKneePitch", "HeadPitch"):
        i = robot.joint_names.index(name)
        assert float((q0[:, i] - q[:, i]).abs().max()) < 0.03, name


def test_geometric_ik_is_vectorised_and_continuous():
    r = NaoRobot()
    x = torch.linspace(0, 2 * math.pi, 400)
    # the left forearm circles around a straight arm's axis: no flips between the yaw limits
    poses = np.concatenate([_pose(elbow_l=(0.3, 0, 0), wrist_l=(0.2, 0.1 * math.cos(t), 0.1 * math.sin(t)))
                            for t in x.tolist()])
    q = r.geometric_ik(poses)
    ey = q[:, r.joint_names.index("LElbowYaw")]
    assert float((ey[1:] - ey[:-1]).abs().max()) < 0.1


def test_unwrap_and_continuous_clamp():
    a = torch.tensor([2.8, 3.1, -3.1, -2.8, -2.0])
    u = ikm.unwrap(a)
    np.testing.assert_allclose(u[:4], [2.8, 3.1, 2 * math.pi - 3.1, 2 * math.pi - 2.8], atol=1e-6)
    c = ikm.continuous_clamp(a, torch.tensor(-2.5), torch.tensor(2.5))
    np.testing.assert_allclose(c, [2.5, 2.5, 2.5, 2.5, -2.0], atol=1e-6)


# --- refinement -----------------------------------------------------------------------------
def test_head_yaw_zero_gives_no_head_branch_flips(robot):
    # a head turning through upright: free, the refinement may flip (yaw, pitch) <-> (yaw +- pi, -pitch)
    q = smooth_trajectory(robot, T=120, seed=5, zero=("HeadYaw",))
    P = robot.forward(q)
    qr, _ = robot.ik(P)
    i = robot.joint_names.index("HeadYaw")
    assert float(qr[:, i].abs().max()) == 0.0
    step = (qr[1:] - qr[:-1]).abs().max()
    assert float(step) < 0.5



def test_refinement_recovers_the_robots_own_motion(robot):
    q = smooth_trajectory(robot, T=200, seed=3)
    P = robot.forward(q)
    q0 = robot.geometric_ik(P)
    qr, rep = robot.refine(q0, P)
    assert qr.shape == q.shape and rep.frames == 200
    assert rep.violations_after == 0 and robot.limit_violations(qr) == 0
    assert rep.error_after_mean < 0.5 * rep.error_before_mean
    assert rep.error_after_mean < 2e-3, rep
    # the hip yaw-pitch (not given by the geometric mapping) is found, coupled
    i, k = robot.joint_names.index("LHipYawPitch"), robot.joint_names.index("RHipYawPitch")
    assert torch.equal(qr[:, i], qr[:, k])
    assert float((qr[:, i] - q[:, i]).abs().mean()) < 0.05


def test_refinement_of_independent_random_poses_without_smoothing():
    robot = NaoRobot(ik={"head_yaw": "free"})  # random poses turn the head: let the refinement find it
    g = torch.Generator().manual_seed(7)
    q = robot.clamp(robot.lower + (robot.upper - robot.lower) * torch.rand(300, robot.n_joints, generator=g))
    P = robot.forward(q)
    qr, rep = robot.ik(P, smooth_weight=0.0, iterations=15)
    err = robot.keypoint_error(qr, P)
    assert rep.error_after_mean < 5e-4 and float(err.quantile(0.95)) < 1e-3, rep
    assert rep.error_after_mean == pytest.approx(float(err.mean()), rel=1e-4)


def test_refinement_on_synthetic_human_motion(robot):
    for label, P in human_motion():
        q0 = robot.geometric_ik(P)
        q, rep = robot.refine(q0, P)
        assert torch.isfinite(q).all() and q.shape == (len(P), 26)
        assert rep.violations_after == 0 and bool(((q >= robot.lower) & (q <= robot.upper)).all())
        # the refinement also damps fast passages near singularities (ik.smooth_weight, ik.max_jump),
        # so it may give up a little keypoint accuracy there, never much
        assert rep.error_after_mean < 1.1 * rep.error_before_mean, (label, rep)
        assert rep.error_after_mean < 0.01, (label, rep)  # metres on a 0.57 m robot
        # smooth output: no frame-to-frame jump, also where the waving arm passes the shoulder singularity
        assert float((q[1:] - q[:-1]).abs().max()) < 0.4, label
        d = rep.to_dict()
        assert set(d["per_keypoint_after"]) == set(robot.ik_options["keypoints"])


def test_feet_stay_flat_on_the_ground(robot):
    (_, P), = human_motion(("walk_in_place",))
    q, _ = robot.ik(P)
    S, R = robot.scale_human(P, return_frame=True)
    up = R[:, 2, :]  # world z in the torso frame
    for sole in ("l_sole", "r_sole"):
        z = robot.transforms(q)[sole][:, :3, 2]
        cos = (z * up).sum(-1)
        assert float(cos.min()) > math.cos(math.radians(5)), sole
    r = NaoRobot(ik={"feet": "torso"})
    q, _ = r.ik(P)
    z = r.transforms(q)["l_sole"][:, :3, 2]
    assert float(z[:, 2].min()) > math.cos(math.radians(5))


def test_report_counts_violations_of_the_warm_start(robot):
    q = smooth_trajectory(robot, T=20)
    P = robot.forward(q)
    bad = q.clone()
    bad[:, robot.joint_names.index("LKneePitch")] = 3.0
    _, rep = robot.refine(bad, P)
    assert rep.violations_before == 20 and rep.violations_after == 0


def test_iterations_zero_keeps_the_warm_start_on_keypoints(robot):
    (_, P), = human_motion(("sit_down",))
    q0 = robot.geometric_ik(P)
    q, rep = robot.refine(q0, P, iterations=0)
    assert rep.error_after_mean == pytest.approx(rep.error_before_mean, rel=1e-5)


def test_bad_inputs_are_value_errors(robot):
    with pytest.raises(ValueError, match=r"shape \(T, 16, 3\)"):
        robot.geometric_ik(np.zeros((5, 15, 3)))
    with pytest.raises(ValueError, match="NaN"):
        robot.geometric_ik(np.full((5, 16, 3), np.nan))
    with pytest.raises(ValueError, match="q0 must have shape"):
        robot.refine(torch.zeros(4, 26), robot.forward(torch.zeros(5, 26)))


def test_float64_and_200_frames_are_fast():
    r = NaoRobot(dtype=torch.float64)
    q = smooth_trajectory(r, T=200, seed=5)
    P = r.forward(q)
    r.ik(P)  # warm up
    t = time.perf_counter()
    qr, rep = r.ik(P)
    assert qr.dtype == torch.float64 and rep.error_after_mean < 2e-3
    assert time.perf_counter() - t < 2.0  # generous: the benchmark measures the 300 ms floor
