"""The NAO embodiment: haul's own description, metadata, config, registration, and forward
kinematics against the reference NAO V5 URDF (pytorch-kinematics for both)."""
import math
import warnings

import numpy as np
import pytest
import torch
import yaml

from haul.robots import nao_description as desc
from haul.robots.nao import (COUPLING, IK_DEFAULTS, JOINTS, KEYPOINT_OFFSETS, KEYPOINTS, LIMB_LENGTHS, LIMITS,
                             NaoRobot, metadata)
from haul.skeleton.models import SHARED
from tests.conftest import REPO, shared_dir

torch.set_num_threads(1)

YAML = REPO / "haul" / "config" / "robot" / "nao.yaml"
REFERENCE = "reference/nao/nao_V50_core_nomesh.urdf"
#: Frames present in both descriptions at which forward kinematics must agree.
KEY_FRAMES = [
    "Neck", "Head", "gaze",
    "LShoulder", "LBicep", "LElbow", "LForeArm", "l_wrist", "l_gripper",
    "RShoulder", "RBicep", "RElbow", "RForeArm", "r_wrist", "r_gripper",
    "LPelvis", "LHip", "LThigh", "LTibia", "LAnklePitch", "l_ankle", "l_sole",
    "RPelvis", "RHip", "RThigh", "RTibia", "RAnklePitch", "r_ankle", "r_sole",
]


@pytest.fixture(scope="module")
def robot():
    return NaoRobot()


def _chain(text):
    import pytorch_kinematics as pk

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # <transmission> tags, if any
        return pk.build_chain_from_urdf(text)


# --- the description ------------------------------------------------------------------------
def test_description_has_the_26_body_joints_with_nao_axes():
    specs = desc.joint_specs()
    assert len(desc.JOINTS) == 26 and set(specs) == set(JOINTS) and len(JOINTS) == 26
    s = 1 / math.sqrt(2)
    np.testing.assert_allclose(specs["LHipYawPitch"].axis, (0, s, -s))
    np.testing.assert_allclose(specs["RHipYawPitch"].axis, (0, s, s))
    assert specs["RHipYawPitch"].mimic == "LHipYawPitch"
    for name, axis in (("HeadYaw", (0, 0, 1)), ("HeadPitch", (0, 1, 0)), ("LShoulderPitch", (0, 1, 0)),
                       ("LShoulderRoll", (0, 0, 1)), ("LElbowYaw", (1, 0, 0)), ("LElbowRoll", (0, 0, 1)),
                       ("LWristYaw", (1, 0, 0)), ("LHipRoll", (1, 0, 0)), ("LHipPitch", (0, 1, 0)),
                       ("LKneePitch", (0, 1, 0)), ("LAnklePitch", (0, 1, 0)), ("LAnkleRoll", (1, 0, 0))):
        assert specs[name].axis == axis, name
        other = "R" + name[1:] if name[0] == "L" else name
        assert specs[other].axis == axis, other
    # published dimensions
    assert specs["HeadYaw"].xyz == (0.0, 0.0, 0.1265)
    assert specs["RShoulderPitch"].xyz == (0.0, -0.098, 0.1)
    assert specs["LElbowYaw"].xyz == (0.105, 0.015, 0.0)
    assert specs["LWristYaw"].xyz == (0.05595, 0.0, 0.0)
    assert specs["RHipYawPitch"].xyz == (0.0, -0.05, -0.085)
    assert specs["LKneePitch"].xyz == (0.0, 0.0, -0.1) and specs["LAnklePitch"].xyz == (0.0, 0.0, -0.1029)
    # published limits (degrees converted exactly), right side mirrored
    r = math.radians
    assert (specs["RShoulderRoll"].lower, specs["RShoulderRoll"].upper) == (r(-76.0), r(18.0))
    assert (specs["RElbowRoll"].lower, specs["RElbowRoll"].upper) == (r(2.0), r(88.5))
    assert (specs["RHipRoll"].lower, specs["RHipRoll"].upper) == (r(-45.29), r(21.74))
    assert (specs["LKneePitch"].lower, specs["LKneePitch"].upper) == (r(-5.29), r(121.04))
    assert specs["LElbowYaw"].upper == r(119.5) < 2.0857  # 4-decimal radians lay outside the range


def test_limits_lie_within_the_reference_urdf(shared):
    import xml.etree.ElementTree as ET

    path = shared / "reference" / "nao" / "nao_V50_core_nomesh.urdf"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    specs = desc.joint_specs()
    seen = 0
    for j in ET.parse(path).getroot().iter("joint"):
        lim = j.find("limit")
        if lim is None or j.get("name") not in specs:
            continue
        s = specs[j.get("name")]
        seen += 1
        # the reference rounds to 6 significant digits (<= 5e-6 rad); the exporter clips into both
        assert abs(float(lim.get("lower")) - s.lower) <= 5e-6 and abs(float(lim.get("upper")) - s.upper) <= 5e-6, s.name
        assert s.velocity == pytest.approx(float(lim.get("velocity"))), s.name
    assert seen == 26


def test_urdf_is_mesh_free_torso_based_and_readable():
    text = desc.urdf_text()
    assert "<mesh" not in text and "<?xml" not in text
    chain = _chain(text)
    assert chain.get_frame_names(exclude_fixed=False)[0] == "torso"
    assert set(chain.get_joint_parameter_names()) == set(JOINTS)
    for n, (lo, hi) in zip(chain.get_joint_parameter_names(), zip(chain.low.tolist(), chain.high.tolist())):
        assert lo == pytest.approx(LIMITS[n][0], abs=1e-6) and hi == pytest.approx(LIMITS[n][1], abs=1e-6)
    assert {"l_sole", "r_sole", "gaze", "l_gripper", "r_gripper"} <= set(chain.get_frame_names(exclude_fixed=False))


def test_write_urdf_round_trips(tmp_path):
    p = desc.write_urdf(tmp_path / "nao.urdf", visuals=False)
    assert p.read_text() == desc.urdf_text(visuals=False) and "<visual>" not in p.read_text()


@pytest.mark.shared
def test_forward_kinematics_agrees_with_reference_urdf():
    ref_path = shared_dir() / REFERENCE
    if not ref_path.is_file():
        pytest.skip(f"reference NAO URDF not available: {ref_path} is absent (set HAUL_SHARED to the shared folder)")
    ours = _chain(desc.urdf_text())
    ref = _chain(ref_path.read_bytes())  # bytes: the file has an XML declaration
    names, rnames = ours.get_joint_parameter_names(), ref.get_joint_parameter_names()
    assert set(names) == set(rnames)
    g = torch.Generator().manual_seed(0)
    N = 256
    q = ours.low + (ours.high - ours.low) * torch.rand(N, len(names), generator=g)
    q[:, names.index("RHipYawPitch")] = q[:, names.index("LHipYawPitch")]  # the coupling (mimic is ignored)
    qr = q[:, [names.index(n) for n in rnames]]
    To, Tr = ours.forward_kinematics(q), ref.forward_kinematics(qr)
    worst = {}
    for f in KEY_FRAMES:
        a, b = To[f].get_matrix(), Tr[f].get_matrix()  # ref: base_link -> torso is the identity
        worst[f] = float((a[:, :3, 3] - b[:, :3, 3]).norm(dim=-1).max())
        assert float((a[:, :3, :3] - b[:, :3, :3]).abs().max()) < 1e-4, f
    assert max(worst.values()) < 1e-3, worst
    # everything but r_gripper (the reference's hand offset z -0.01213 is a typo for -0.01231) is exact
    assert max(v for k, v in worst.items() if k != "r_gripper") < 1e-5, worst


# --- metadata and config ----------------------------------------------------------------------
def test_yaml_mirrors_the_module_metadata():
    cfg = yaml.safe_load(YAML.read_text())
    assert cfg.pop("defaults") == ["nao_schema", "_self_"]  # typed by haul.schema.NaoConfig
    meta = metadata()
    assert cfg["name"] == "nao"
    assert set(cfg) == set(meta)
    assert cfg["joints"] == meta["joints"] == list(JOINTS)
    assert {k: tuple(v) for k, v in cfg["limits"].items()} == LIMITS
    assert cfg["coupling"] == COUPLING and cfg["keypoints"] == KEYPOINTS == meta["keypoints"]
    assert {k: tuple(v) for k, v in cfg["keypoint_offsets"].items()} == KEYPOINT_OFFSETS
    assert cfg["limb_lengths"] == LIMB_LENGTHS
    assert set(cfg["ik"]) == set(IK_DEFAULTS)
    assert set(cfg["keypoints"]) == set(SHARED.joints)
    # the config, as plain keywords, builds the robot (registry.create passes all but the name)
    r = NaoRobot(**{k: v for k, v in cfg.items() if k != "name"})
    assert r.n_joints == 26


def test_limb_lengths_are_the_published_ones():
    assert LIMB_LENGTHS["elbow_l"] == pytest.approx(math.hypot(0.105, 0.015), abs=1e-6)
    assert LIMB_LENGTHS["wrist_r"] == pytest.approx(0.05595)
    assert LIMB_LENGTHS["knee_l"] == pytest.approx(0.100) and LIMB_LENGTHS["ankle_r"] == pytest.approx(0.1029)
    assert LIMB_LENGTHS["hip_l"] == pytest.approx(0.05) and LIMB_LENGTHS["neck"] == pytest.approx(0.1265)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"joints": ["HeadYaw", "Elbow"]}, "joints"),
        ({"limits": {"LKnee": [0, 1]}}, "limits.LKnee"),
        ({"limits": {"LKneePitch": [1, 0]}}, "limits.LKneePitch"),
        ({"coupling": {"RHipYawPitch": "LHip"}}, "coupling.RHipYawPitch"),
        ({"keypoints": {"elbow_l": "LElbw"}}, "keypoints.elbow_l"),
        ({"keypoints": {"finger_l": "LElbow"}}, "keypoints.finger_l"),
        ({"keypoint_offsets": {"head": [0, 0]}}, "keypoint_offsets.head"),
        ({"limb_lengths": {"elbow_l": 0.2}}, "limb_lengths.elbow_l"),
        ({"limb_lengths": {"forearm": 0.05}}, "limb_lengths.forearm"),
        ({"ik": {"iters": 3}}, "ik.iters"),
        ({"ik": {"feet": "air"}}, "ik.feet"),
        ({"ik": {"keypoints": ["head", "toe"]}}, "ik.keypoints"),
        ({"ik": {"keypoint_weights": {"root": 1.0}}}, "ik.keypoint_weights.root"),
    ],
)
def test_bad_config_names_the_key(kwargs, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        NaoRobot(**kwargs)


def test_registration_and_registry_errors_name_the_key():
    from haul.errors import ConfigError
    from haul.registry import Registries
    from haul.robots import register

    reg = Registries()
    register(reg)
    assert reg.robots.get("nao") is NaoRobot
    cfg = yaml.safe_load(YAML.read_text())
    cfg.pop("defaults")  # Hydra's defaults list; composition removes it
    r = reg.robots.create(cfg, "robot", dtype=torch.float64, device="cpu")
    assert isinstance(r, NaoRobot) and r.dtype == torch.float64
    cfg["keypoints"]["wrist_r"] = "RWrist"
    with pytest.raises(ConfigError, match=r"config key 'robot'.*keypoints\.wrist_r: unknown link 'RWrist'"):
        reg.robots.create(cfg, "robot")


# --- forward kinematics of NaoRobot -----------------------------------------------------------
def test_zero_pose_keypoints(robot):
    p = robot.forward(torch.zeros(robot.n_joints))
    assert p.shape == (16, 3)
    at = {j: p[i].tolist() for i, j in enumerate(robot.keypoint_names)}
    np.testing.assert_allclose(at["root"], (0, 0, -0.085), atol=1e-7)
    np.testing.assert_allclose(at["neck"], (0, 0, 0.1265), atol=1e-7)
    np.testing.assert_allclose(at["shoulder_r"], (0, -0.098, 0.1), atol=1e-7)
    np.testing.assert_allclose(at["elbow_l"], (0.105, 0.113, 0.1), atol=1e-7)
    np.testing.assert_allclose(at["wrist_l"], (0.16095, 0.113, 0.1), atol=1e-6)
    np.testing.assert_allclose(at["ankle_r"], (0, -0.05, -0.2879), atol=1e-6)


def test_forward_couples_hip_yaw_pitch_and_is_differentiable(robot):
    q = torch.zeros(3, robot.n_joints)
    q[:, robot.joint_names.index("LHipYawPitch")] = -0.5
    a = robot.forward(q)
    q2 = q.clone()
    q2[:, robot.joint_names.index("RHipYawPitch")] = 0.3  # ignored: follows LHipYawPitch
    np.testing.assert_allclose(robot.forward(q2), a)
    params = robot.to_params(q2)
    assert params[0, robot.param_names.index("RHipYawPitch")] == pytest.approx(-0.5)
    # symmetric legs: the tilted axes mirror each other
    i = robot.keypoint_names.index
    np.testing.assert_allclose(a[:, i("knee_l")] * torch.tensor([1, -1, 1]), a[:, i("knee_r")], atol=1e-6)
    qg = torch.zeros(2, robot.n_joints, requires_grad=True)
    robot.forward(qg)[:, i("wrist_l")].sum().backward()
    assert qg.grad is not None and float(qg.grad.abs().sum()) > 0


def test_joint_subset_and_limits_override():
    r = NaoRobot(joints=["LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll"],
                 limits={"LShoulderPitch": [-1.0, 1.0]})
    assert r.n_joints == 4 and r.upper[0] == pytest.approx(1.0)
    q = r.clamp(torch.full((2, 4), 3.0))
    assert r.limit_violations(q) == 0 and q[0, 0] == pytest.approx(1.0)
    assert r.forward(q).shape == (2, 16, 3)
    assert set(r.refine_joints) == set(r.joint_names)
