"""A real NAO can do the exported motions: speed/acceleration limits and retiming (toppra),
self-collision (python-fcl), balance (CoM over the support polygon, planted legs) and the gate."""

import numpy as np
import pytest
import torch

from haul.robots import balance, timing
from haul.robots.collision import SHAPES, SelfCollision
from haul.robots.feasibility import DEFAULTS, Feasibility, check_options
from haul.robots.nao import JOINTS, LIMITS, NaoRobot
from haul.skeleton.models import MOCAP31
from haul.skeleton.shared import normalise, to_shared

torch.set_num_threads(1)
LO = np.array([LIMITS[n][0] for n in JOINTS])
HI = np.array([LIMITS[n][1] for n in JOINTS])


@pytest.fixture(scope="module")
def robot():
    return NaoRobot()


@pytest.fixture(scope="module")
def collider(robot):
    return SelfCollision(robot)


def _human(cls):
    from haul.data.synthetic import SyntheticSource

    rec = SyntheticSource(progress=False, n_subjects=1, n_reps=1, layout="mocap31", classes=[cls]).load()[0]
    return normalise(to_shared(rec.positions, MOCAP31)), float(rec.fps)


def _sines(T=120, fps=30.0, freq=2.0, amp=0.9):
    t = np.arange(T) / fps
    return np.clip((LO + HI) / 2 + amp * (HI - LO) / 2 * np.sin(2 * np.pi * freq * t)[:, None], LO, HI)


# --- speed and acceleration -----------------------------------------------------------------
def test_acceleration_limits_are_positive_and_documented_caps():
    a = timing.acceleration_limits(JOINTS)
    v = timing.velocity_limits(JOINTS)
    assert a.shape == (26,) and np.all(a > 0)
    assert np.all(a <= v / timing.RISE_TIME_S + 1e-9)
    # legs carry the body: far lower limits than the arms
    assert a[JOINTS.index("LAnklePitch")] < a[JOINTS.index("LShoulderPitch")] / 4
    assert v[JOINTS.index("LShoulderPitch")] == pytest.approx(8.26797)


def test_too_fast_trajectory_is_detected_and_retimed():
    q = _sines()
    t = np.arange(len(q)) / 30.0
    before = timing.check(JOINTS, q, t, lower=LO, upper=HI)
    assert before.velocity_violations > 0 and before.jumps > 0 and not before.ok()
    Q, fps, rep = timing.retime(JOINTS, q, 30.0, lower=LO, upper=HI)
    after = timing.check(JOINTS, Q, np.arange(len(Q)) / fps, lower=LO, upper=HI)
    assert after.ok(), after
    assert rep.retimed_duration_s > 2 * rep.original_duration_s
    np.testing.assert_allclose(Q[0], q[0]) and np.testing.assert_allclose(Q[-1], q[-1])


def test_speed_option_slows_everything():
    q = _sines(freq=0.1, amp=0.2)  # slow enough already
    _, _, r1 = timing.retime(JOINTS, q, 30.0)
    _, _, r5 = timing.retime(JOINTS, q, 30.0, speed=0.5)
    assert r1.retimed_duration_s < 1.3 * r1.original_duration_s
    assert r5.retimed_duration_s >= 2 * r5.original_duration_s - 1e-6
    with pytest.raises(ValueError, match="speed"):
        timing.retime(JOINTS, q, 30.0, speed=0)


def test_check_counts_position_and_acceleration_violations():
    q = np.tile((LO + HI) / 2, (10, 1))
    q[5, 0] = HI[0] + 1e-3
    r = timing.check(JOINTS, q, np.arange(10) / 30.0, lower=LO, upper=HI)
    assert r.position_violations == 1 and r.acceleration_violations > 0


# --- self-collision ---------------------------------------------------------------------------
def test_arm_through_the_torso_is_detected_and_corrected(robot, collider):
    g = torch.Generator().manual_seed(0)
    q = torch.zeros(1500, robot.n_joints)
    arm = [robot.joint_names.index(n) for n in ("LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll")]
    lo, hi = robot.lower[arm], robot.upper[arm]
    q[:, arm] = lo + (hi - lo) * torch.rand(1500, 4, generator=g)
    q[:, robot.joint_names.index("RShoulderPitch")] = 1.5  # right arm down, out of the way
    q[:, robot.joint_names.index("RShoulderRoll")] = -0.3
    wrist = robot.transforms(q)["l_wrist"][:, :3, 3].numpy()
    (sx, sy, sz), (cx, cy, cz) = SHAPES["torso"][2]
    deep = ((np.abs(wrist[:, 0] - cx) < sx / 2 - 0.01) & (np.abs(wrist[:, 1] - cy) < sy / 2 - 0.01)
            & (np.abs(wrist[:, 2] - cz) < sz / 2 - 0.01))
    assert deep.sum() >= 3  # the sample holds poses with the hand inside the torso
    hit, per = collider.colliding(q)
    assert hit[deep].all()
    assert not collider.colliding(torch.zeros(1, robot.n_joints))[0].any()  # arms forward: free
    fixed = collider.correct(q[deep], np.ones(int(deep.sum()), dtype=bool))
    assert collider.check(fixed).colliding_frames == 0
    assert robot.limit_violations(fixed) == 0


# --- balance ------------------------------------------------------------------------------------
def test_polygon_margin_of_a_square():
    sq = np.array([[[0, 0], [1, 0], [1, 1], [0, 1]]], dtype=float)
    assert balance.polygon_margin(sq, np.array([[0.5, 0.25]]))[0] == pytest.approx(0.25)
    assert balance.polygon_margin(sq, np.array([[1.5, 0.5]]))[0] == pytest.approx(-0.5)


def test_leg_ik_inverts_the_leg(robot):
    g = torch.Generator().manual_seed(1)
    n = 50
    q = torch.zeros(n, robot.n_joints)
    for s in "L":
        for j, (a, b) in {"HipRoll": (-0.3, 0.4), "HipPitch": (-1.0, 0.3), "KneePitch": (0.2, 1.8)}.items():
            q[:, robot.joint_names.index(s + j)] = a + (b - a) * torch.rand(n, generator=g)
    T = robot.transforms(q)
    ankle = T["l_ankle"][:, :3, 3].double()
    lo = {k: robot._lo[robot._pidx["L" + k]].double() for k in ("HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")}
    hi = {k: robot._hi[robot._pidx["L" + k]].double() for k in lo}
    up = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(n, 3)
    sol = balance.leg_ik(torch.tensor([0.0, 0.05, -0.085], dtype=torch.float64).expand(n, 3), ankle, up, lo, hi)
    for k in ("HipRoll", "HipPitch", "KneePitch"):
        np.testing.assert_allclose(sol[k].numpy(), q[:, robot.joint_names.index("L" + k)].double().numpy(), atol=1e-4)


def test_support_check_sees_an_unbalanced_pose(robot):
    q = torch.zeros(2, robot.n_joints)
    for s in "LR":  # both ankles pitched: the body leans far over the toes
        q[1, robot.joint_names.index(s + "AnklePitch")] = -0.9
    rep = balance.support_check(robot, q)
    assert rep.support == ["double", "double"]
    assert rep.margin[0] > 0.05 and rep.margin[1] < 0


@pytest.mark.parametrize("cls", ["kick_front", "squat"])
def test_planted_legs_keep_the_com_over_the_support(robot, cls):
    P, fps = _human(cls)
    q, _ = robot.ik(P)
    res = balance.plant(robot, q, P)
    rep = balance.support_check(robot, res.q)
    assert rep.margin.min() >= 0.01
    assert robot.limit_violations(res.q) == 0
    if cls == "kick_front":
        assert sum(s != "double" for s in res.support) > 10  # single support over the stance foot


# --- the whole stage and its gate ---------------------------------------------------------------
def test_feasible_motion_passes_every_check(robot):
    P, fps = _human("jumping_jack")
    q, _ = robot.ik(P)
    Q, fps_out, rep = robot.feasible(q, P, fps, label="jumping_jack")
    a = rep["after"]
    assert rep["ok"], rep["flags"]
    for k in ("position_violations", "velocity_violations", "acceleration_violations", "jumps", "colliding_frames",
              "com_margin_violations"):
        assert a[k] == 0, k
    assert a["com_margin_min_m"] >= 0.01
    assert rep["before"]["velocity_violations"] > 0  # the human's jumping jack is too fast for NAO
    assert rep["duration_retimed_s"] > rep["duration_original_s"]
    assert any("jump" in f["reason"] for f in rep["flags"])  # flagged, never silently adapted
    assert Q.shape[1] == robot.n_joints and np.all(Q >= LO - 1e-6) and np.all(Q <= HI + 1e-6)


def test_gate_flags_what_it_could_not_fix(robot):
    P, fps = _human("wave_right")
    q, _ = robot.ik(P)
    fz = Feasibility(robot, {"enabled": False})
    Q, _, rep = fz.run(q, P, fps * 4)  # four times too fast, nothing adapted
    assert not rep["ok"]
    assert rep["after"]["velocity_violations"] > 0
    assert any(f["check"] == "gate" for f in rep["flags"])


def test_options_are_checked():
    assert set(check_options(None)) == set(DEFAULTS)
    with pytest.raises(ValueError, match=r"feasibility\.retme"):
        check_options({"retme": False})
    with pytest.raises(ValueError, match=r"feasibility\.com_margin_m"):
        check_options({"com_margin_m": -1})
    with pytest.raises(ValueError, match="speed"):
        NaoRobot(speed=0)
