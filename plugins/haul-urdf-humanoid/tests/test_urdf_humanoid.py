"""The urdf_humanoid robot plugin: a small box humanoid written for the test, its forward
kinematics, IK of its own keypoints, joint limits, bad configs, the entry point and the config."""
import importlib.resources
import math
import os
import subprocess
import sys

import pytest
import torch

try:
    import haul_urdf_humanoid  # noqa: F401
except ImportError:  # not installed: skip here, fail in CI
    if os.environ.get("CI"):
        raise
    pytest.skip("the haul-urdf-humanoid plugin is not installed (pip install -e plugins/haul-urdf-humanoid)",
                allow_module_level=True)

from haul.skeleton.models import SHARED  # noqa: E402
from haul_urdf_humanoid.robot import DEFAULT_KEYPOINTS, IK_DEFAULTS, UrdfHumanoid  # noqa: E402

torch.set_num_threads(1)

# dimensions of the test robot (metres)
SHOULDER_Y, SHOULDER_Z = 0.12, 0.22  # shoulder joints in the torso frame (torso 0.08 above the pelvis)
UPPER_ARM, FOREARM = 0.15, 0.13
HIP_Y, HIP_Z = 0.06, -0.03
THIGH, SHIN = 0.2, 0.2
NECK_Z = 0.24


def _link(name, size=None, xyz="0 0 0"):
    vis = f'<visual><origin xyz="{xyz}"/><geometry><box size="{size}"/></geometry></visual>' if size else ""
    return f'<link name="{name}">{vis}</link>'


def _joint(name, jtype, parent, child, xyz, axis=None, limit=None, mimic=None):
    s = (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
         f'<origin xyz="{xyz}" rpy="0 0 0"/>')
    if axis:
        s += f'<axis xyz="{axis}"/>'
    if limit:
        s += f'<limit lower="{limit[0]}" upper="{limit[1]}" effort="10" velocity="5"/>'
    if mimic:
        s += f'<mimic joint="{mimic[0]}" multiplier="{mimic[1]}" offset="0"/>'
    return s + "</joint>"


def humanoid_urdf(no_limits=(), mimic=None):
    """A box humanoid: torso, head yaw, arms (shoulder pitch/roll, elbow), legs (hip pitch/roll,
    knee), REP-103 axes (x forward, y left, z up), link names of the plugin's default mapping."""
    links = [_link("pelvis", "0.1 0.16 0.06"), _link("torso", "0.1 0.2 0.25", "0 0 0.1"), _link("neck"),
             _link("head", "0.12 0.12 0.14", "0 0 0.08")]
    joints = [_joint("spine_fixed", "fixed", "pelvis", "torso", "0 0 0.08"),
              _joint("neck_fixed", "fixed", "torso", "neck", f"0 0 {NECK_Z}"),
              _joint("head_yaw", "revolute", "neck", "head", "0 0 0.03", "0 0 1", (-1.5, 1.5))]
    for side, s in (("l", 1), ("r", -1)):
        links += [_link(f"{side}_shoulder"), _link(f"{side}_upper_arm", "0.04 0.04 0.15", "0 0 -0.075"),
                  _link(f"{side}_forearm", "0.035 0.035 0.13", "0 0 -0.065"), _link(f"{side}_hand", "0.03 0.05 0.05"),
                  _link(f"{side}_hip"), _link(f"{side}_thigh", "0.05 0.05 0.2", "0 0 -0.1"),
                  _link(f"{side}_shin", "0.045 0.045 0.2", "0 0 -0.1"), _link(f"{side}_foot", "0.12 0.06 0.02")]
        roll = (-0.3, 2.0) if s > 0 else (-2.0, 0.3)
        hip_roll = (-0.4, 0.8) if s > 0 else (-0.8, 0.4)
        joints += [
            _joint(f"{side}_shoulder_pitch", "revolute", "torso", f"{side}_shoulder", f"0 {s * SHOULDER_Y} {SHOULDER_Z}",
                   "0 1 0", (-2.5, 1.0)),
            _joint(f"{side}_shoulder_roll", "revolute", f"{side}_shoulder", f"{side}_upper_arm", "0 0 0", "1 0 0", roll),
            _joint(f"{side}_elbow", "revolute", f"{side}_upper_arm", f"{side}_forearm", f"0 0 {-UPPER_ARM}", "0 1 0",
                   (-2.3, 0.0)),
            _joint(f"{side}_wrist_fixed", "fixed", f"{side}_forearm", f"{side}_hand", f"0 0 {-FOREARM}"),
            _joint(f"{side}_hip_pitch", "revolute", "pelvis", f"{side}_hip", f"0 {s * HIP_Y} {HIP_Z}", "0 1 0", (-1.8, 0.6)),
            _joint(f"{side}_hip_roll", "revolute", f"{side}_hip", f"{side}_thigh", "0 0 0", "1 0 0", hip_roll),
            _joint(f"{side}_knee", "revolute", f"{side}_thigh", f"{side}_shin", f"0 0 {-THIGH}", "0 1 0", (0.0, 2.2),
                   mimic=("l_knee", mimic) if (mimic is not None and side == "r") else None),
            _joint(f"{side}_ankle_fixed", "fixed", f"{side}_shin", f"{side}_foot", f"0 0 {-SHIN}"),
        ]
    text = '<?xml version="1.0"?>\n<robot name="mini_humanoid">\n' + "\n".join(links + joints) + "\n</robot>\n"
    for j in no_limits:  # drop the <limit> of these joints
        head, rest = text.split(f'<joint name="{j}"', 1)
        body, tail = rest.split("</joint>", 1)
        body = body[:body.index("<limit")] + body[body.index("/>", body.index("<limit")) + 2:]
        text = head + f'<joint name="{j}"' + body + "</joint>" + tail
    return text


@pytest.fixture(scope="module")
def urdf_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("urdf") / "mini_humanoid.urdf"
    p.write_text(humanoid_urdf())
    return p


@pytest.fixture(scope="module")
def robot(urdf_path):
    return UrdfHumanoid(urdf_path, keypoint_offsets={"head": [0.0, 0.0, 0.08]})


def random_poses(robot, T, seed=0):
    g = torch.Generator().manual_seed(seed)
    return robot.lower + (robot.upper - robot.lower) * torch.rand(T, robot.n_joints, generator=g)


def smooth_trajectory(robot, T=80, seed=0, inner=0.8):
    g = torch.Generator().manual_seed(seed)
    mid, half = (robot.lower + robot.upper) / 2, inner * (robot.upper - robot.lower) / 2
    t = torch.linspace(0, 1, T)[:, None]
    f = 0.5 + torch.rand(robot.n_joints, generator=g)
    ph = 2 * math.pi * torch.rand(robot.n_joints, generator=g)
    return mid + half * torch.sin(2 * math.pi * f * t + ph)


# --- the model --------------------------------------------------------------------------------
def test_joints_limits_and_limb_lengths_come_from_the_urdf(robot):
    assert robot.n_joints == 13 and robot.joint_names[0] == "head_yaw" and robot.joints == robot.joint_names
    assert robot.limits["l_knee"] == (0.0, 2.2) and robot.limits["r_shoulder_roll"] == (-2.0, 0.3)
    assert robot.lower.shape == robot.upper.shape == (13,)
    L = robot.limb_lengths
    assert L["elbow_l"] == pytest.approx(UPPER_ARM) and L["wrist_r"] == pytest.approx(FOREARM)
    assert L["knee_l"] == pytest.approx(THIGH) and L["ankle_r"] == pytest.approx(SHIN)
    assert L["spine"] == pytest.approx(0.08) and L["neck"] == pytest.approx(NECK_Z)
    assert L["shoulder_l"] == pytest.approx(math.hypot(SHOULDER_Y, NECK_Z - SHOULDER_Z), abs=1e-6)
    assert L["hip_r"] == pytest.approx(math.hypot(HIP_Y, HIP_Z), abs=1e-6)
    # the head yaw moves no keypoint (the head point is on its axis): not refined
    assert "head_yaw" not in robot.refine_joints and len(robot.refine_joints) == 12
    assert robot.ik_keypoints == ["elbow_l", "wrist_l", "elbow_r", "wrist_r", "knee_l", "ankle_l", "knee_r", "ankle_r"]
    assert "<robot" in robot.urdf and robot.describe()["urdf"] == str(robot.urdf_path)


def test_forward_kinematics(robot):
    p0 = robot.forward(torch.zeros(13))
    assert p0.shape == (16, 3)
    i = SHARED.index
    torch.testing.assert_close(p0[i("wrist_l")], torch.tensor([0.0, SHOULDER_Y, 0.08 + SHOULDER_Z - UPPER_ARM - FOREARM]))
    torch.testing.assert_close(p0[i("ankle_r")], torch.tensor([0.0, -HIP_Y, HIP_Z - THIGH - SHIN]))
    q = torch.zeros(2, 13)
    q[1, robot.joint_names.index("l_elbow")] = -math.pi / 2  # forearm forward
    p = robot.forward(q)
    assert p.shape == (2, 16, 3)
    torch.testing.assert_close(p[1, i("wrist_l")] - p[1, i("elbow_l")], torch.tensor([FOREARM, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"shape \(T, 13\)"):
        robot.forward(torch.zeros(3, 5))


def test_scale_human_gives_robot_lengths_and_is_invariant(robot):
    q = smooth_trajectory(robot, T=20)
    P = robot.forward(q)
    S = robot.scale_human(P)
    torch.testing.assert_close(S, P, atol=1e-5, rtol=0)  # the robot's own motion scales to itself
    # a larger human, turned and moved, scales to the same robot keypoints
    c, s = math.cos(0.7), math.sin(0.7)
    R = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    H = 3.0 * P @ R.T + torch.tensor([1.0, -2.0, 0.5])
    torch.testing.assert_close(robot.scale_human(H), S, atol=1e-5, rtol=0)
    for j, parent in zip(SHARED.joints, SHARED.parents):
        if parent >= 0:
            d = (S[:, SHARED.index(j)] - S[:, parent]).norm(dim=-1)
            torch.testing.assert_close(d, torch.full_like(d, robot.limb_lengths[j]), atol=1e-5, rtol=0)


# --- inverse kinematics ------------------------------------------------------------------------
def test_ik_recovers_the_robots_own_keypoints_from_random_poses(robot):
    q = random_poses(robot, 100, seed=1)
    P = robot.forward(q)
    qi, rep = robot.ik(P, smooth_weight=0.0)
    e = (robot.forward(qi) - P).norm(dim=-1)
    assert float(e.mean()) < 1e-4 and float(e.max()) < 1e-3, (float(e.mean()), float(e.max()))
    assert rep.violations_after == 0 and robot.limit_violations(qi) == 0
    assert rep.error_after_max < 1e-3 and rep.error_before_mean > 0.05 and rep.frames == 100
    assert set(rep.to_dict()["per_keypoint_after"]) == set(robot.ik_keypoints) == set(robot.ik_options["keypoints"])
    # NaoRobot's refine(q0, positions) order; iterations=0 keeps the warm start
    q1, rep1 = robot.refine(qi, P, iterations=0)
    torch.testing.assert_close(q1, qi)
    assert rep1.error_before_mean == pytest.approx(rep1.error_after_mean)


@pytest.mark.parametrize("init", ["zeros", "previous"])
def test_ik_tracks_a_smooth_trajectory(robot, init):
    q = smooth_trajectory(robot, T=60, seed=2)
    P = robot.forward(q)
    qi, rep = robot.ik(P, init=init)
    assert qi.shape == (60, 13) and torch.isfinite(qi).all()
    assert rep.error_after_max < 1e-3, rep
    assert rep.violations_after == 0
    assert float((qi[1:] - qi[:-1]).abs().max()) < 0.3  # no jumps between frames
    # the refined joints come back (the head yaw is not observable and stays at 0)
    r = [robot.joint_names.index(n) for n in robot.refine_joints]
    assert float((qi[:, r] - q[:, r]).abs().max()) < 1e-2


def test_ik_stays_within_limits_for_unreachable_targets(robot, urdf_path):
    # keypoints of poses beyond the limits (forward does not clamp)
    q = random_poses(robot, 40, seed=3) * 1.6
    assert robot.limit_violations(q) > 0
    qi, rep = robot.ik(robot.forward(q), q0=q)
    assert rep.violations_before > 0 and rep.violations_after == 0
    assert bool(((qi >= robot.lower) & (qi <= robot.upper)).all())
    # configured limits replace the URDF's and bind too
    narrow = UrdfHumanoid(urdf_path, limits={"l_knee": [0.0, 0.5], "r_elbow": [-0.4, 0.0]})
    assert narrow.limits["l_knee"] == (0.0, 0.5)
    qn, _ = narrow.ik(robot.forward(random_poses(robot, 40, seed=4)))
    k, e = narrow.joint_names.index("l_knee"), narrow.joint_names.index("r_elbow")
    assert float(qn[:, k].max()) <= 0.5 + 1e-6 and float(qn[:, e].min()) >= -0.4 - 1e-6
    assert narrow.limit_violations(qn) == 0


def test_ik_on_synthetic_human_motion(robot):
    from haul.data.synthetic import SyntheticSource
    from haul.skeleton.models import MOCAP31
    from haul.skeleton.shared import normalise, to_shared

    (rec,) = SyntheticSource(progress=False, n_subjects=1, n_reps=1, layout="mocap31", classes=["walk_in_place"]).load()
    P = normalise(to_shared(rec.positions, MOCAP31))
    q, rep = robot.ik(P)
    assert q.shape == (len(P), 13) and rep.violations_after == 0
    assert rep.error_after_mean < 0.01 and rep.error_after_mean < rep.error_before_mean, rep
    assert float((q[1:] - q[:-1]).abs().max()) < 0.5


def test_optional_keypoints_are_derived(urdf_path):
    r = UrdfHumanoid(urdf_path, keypoints={"root": None, "spine": None, "neck": None, "head": None})
    p = r.forward(random_poses(r, 5))
    i = SHARED.index
    torch.testing.assert_close(p[:, i("root")], (p[:, i("hip_l")] + p[:, i("hip_r")]) / 2)
    torch.testing.assert_close(p[:, i("neck")], (p[:, i("shoulder_l")] + p[:, i("shoulder_r")]) / 2)
    torch.testing.assert_close(p[:, i("spine")], (p[:, i("root")] + p[:, i("neck")]) / 2)
    torch.testing.assert_close(p[:, i("head")], p[:, i("neck")])
    qi, rep = r.ik(p, smooth_weight=0.0)
    assert rep.error_after_max < 1e-3


def test_base_link_changes_the_frame(urdf_path, robot):
    r = UrdfHumanoid(urdf_path, base_link="torso", keypoint_offsets={"head": [0.0, 0.0, 0.08]})
    q = random_poses(r, 10, seed=5)
    torch.testing.assert_close(r.forward(q), robot.forward(q) - torch.tensor([0.0, 0.0, 0.08]))
    qi, rep = r.ik(r.forward(q), smooth_weight=0.0)
    assert rep.error_after_max < 1e-3


def test_mimic_joints_follow_their_leader(tmp_path):
    p = tmp_path / "mimic.urdf"
    p.write_text(humanoid_urdf(mimic=1.0))
    r = UrdfHumanoid(p)
    assert r.coupling == {"r_knee": "l_knee"} and "r_knee" not in r.refine_joints
    q = torch.zeros(1, 13)
    q[0, r.joint_names.index("l_knee")] = 1.0
    assert float(r.to_params(q)[0, r.param_names.index("r_knee")]) == 1.0
    p.write_text(humanoid_urdf(mimic=2.0))
    with pytest.raises(ValueError, match=r"^urdf: joint 'r_knee' mimics 'l_knee' with multiplier 2"):
        UrdfHumanoid(p)


# --- errors -------------------------------------------------------------------------------------
def test_bad_configs_are_value_errors_naming_the_key(tmp_path, urdf_path):
    with pytest.raises(ValueError, match=r"^urdf: no URDF given"):
        UrdfHumanoid(None)
    with pytest.raises(ValueError, match=r"^urdf: no URDF given"):
        UrdfHumanoid("???")
    with pytest.raises(ValueError, match=r"^urdf: file not found: .*missing\.urdf"):
        UrdfHumanoid(tmp_path / "missing.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ValueError, match=r"^urdf: .*bad\.urdf does not parse as XML"):
        UrdfHumanoid(bad)
    bad.write_text("<sdf><model/></sdf>")
    with pytest.raises(ValueError, match=r"^urdf: .*expected <robot>"):
        UrdfHumanoid(bad)
    bad.write_text(humanoid_urdf().replace('<child link="l_hand"/>', '<child link="l_palm"/>'))
    with pytest.raises(ValueError, match=r"^urdf: .*joint 'l_wrist_fixed' names unknown child link 'l_palm'"):
        UrdfHumanoid(bad)
    with pytest.raises(ValueError, match=r"^keypoints\.elbow_l: unknown link 'l_elbw'.*known links: pelvis"):
        UrdfHumanoid(urdf_path, keypoints={"elbow_l": "l_elbw"})
    with pytest.raises(ValueError, match=r"^keypoints\.elbow: unknown shared-skeleton joint"):
        UrdfHumanoid(urdf_path, keypoints={"elbow": "l_forearm"})
    with pytest.raises(ValueError, match=r"^keypoints\.wrist_r: required"):
        UrdfHumanoid(urdf_path, keypoints={"wrist_r": None})
    with pytest.raises(ValueError, match=r"^base_link: unknown link 'chest'"):
        UrdfHumanoid(urdf_path, base_link="chest")
    with pytest.raises(ValueError, match=r"^limits\.l_kne: unknown"):
        UrdfHumanoid(urdf_path, limits={"l_kne": [0, 1]})
    with pytest.raises(ValueError, match=r"^limits\.l_knee: lower 1\.0 is above upper 0\.0"):
        UrdfHumanoid(urdf_path, limits={"l_knee": [1, 0]})
    with pytest.raises(ValueError, match=r"^joints: unknown joint 'knee'"):
        UrdfHumanoid(urdf_path, joints=["knee"])
    with pytest.raises(ValueError, match=r"^init: expected one of zeros, previous"):
        UrdfHumanoid(urdf_path, init="random")
    with pytest.raises(ValueError, match=r"^keypoint_offsets\.head: expected \[x, y, z\]"):
        UrdfHumanoid(urdf_path, keypoint_offsets={"head": [0, 1]})
    with pytest.raises(ValueError, match=r"^ik_keypoints: 'nose'"):
        UrdfHumanoid(urdf_path, ik_keypoints=["nose"])
    with pytest.raises(ValueError, match=r"^name: "):
        UrdfHumanoid(urdf_path, name="nao")


def test_joints_missing_limits_are_errors_unless_configured(tmp_path):
    p = tmp_path / "nolimits.urdf"
    p.write_text(humanoid_urdf(no_limits=("l_knee",)))
    with pytest.raises(ValueError, match=r"^urdf: revolute joint 'l_knee' has no limits .*limits\.l_knee="):
        UrdfHumanoid(p)
    r = UrdfHumanoid(p, limits={"l_knee": [0.0, 2.0]})
    assert r.limits["l_knee"] == (0.0, 2.0)


# --- plugin, config, app --------------------------------------------------------------------------
def _config():
    import yaml

    return yaml.safe_load((importlib.resources.files("haul_urdf_humanoid.conf.robot") / "urdf_humanoid.yaml").read_text())


def test_entry_point_registers_the_robot(urdf_path):
    from omegaconf import OmegaConf

    from haul.errors import ConfigError
    from haul.registry import build_registries

    reg = build_registries()
    assert "urdf_humanoid" in reg.robots
    assert reg.robots.entry("urdf_humanoid").origin == "plugin 'urdf_humanoid'"
    assert reg.robots.get("urdf_humanoid") is UrdfHumanoid
    assert ("urdf_humanoid", "haul_urdf_humanoid.plugin:register") in reg.plugins
    assert "urdf_humanoid" not in build_registries(load_plugins=False).robots
    # the shipped config instantiates through the registry as the main job does
    cfg = OmegaConf.create(_config())
    cfg.urdf = str(urdf_path)
    r = reg.robots.create(cfg, "robot", dtype=torch.float64, device="cpu")
    assert isinstance(r, UrdfHumanoid) and r.dtype == torch.float64
    cfg.keypoints.knee_l = "l_knie"
    with pytest.raises(ConfigError, match=r"config key 'robot': urdf_humanoid: keypoints\.knee_l: unknown link 'l_knie'"):
        reg.robots.create(cfg, "robot", dtype=torch.float32, device="cpu")


def test_shipped_config_mirrors_the_defaults():
    cfg = _config()
    assert cfg["name"] == "urdf_humanoid" and cfg["urdf"] == "???" and cfg["base_link"] is None
    assert cfg["keypoints"] == DEFAULT_KEYPOINTS
    for k, v in IK_DEFAULTS.items():
        assert cfg[k] == v, k


def test_app_composes_the_robot_option(tmp_path, urdf_path):
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    env.pop("HAUL_CONFIG_DIR", None)
    p = subprocess.run([sys.executable, "-m", "haul", "robot=urdf_humanoid", f"robot.urdf={urdf_path}",
                        "robot.keypoints.spine=null", "+robot.keypoint_offsets.head=[0.0,0.0,0.08]", "--cfg", "job"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    import yaml

    robot = yaml.safe_load(p.stdout)["robot"]
    assert robot["name"] == "urdf_humanoid" and robot["urdf"] == str(urdf_path)
    assert robot["keypoints"]["spine"] is None and robot["keypoint_offsets"] == {"head": [0.0, 0.0, 0.08]}
    kwargs = {k: v for k, v in robot.items() if k != "name"}
    assert UrdfHumanoid(**kwargs).keypoint_links["spine"] is None
