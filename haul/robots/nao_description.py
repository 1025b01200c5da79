"""haul's own kinematic description of the NAO H25 V5 humanoid, written from published dimensions.

The robot is described by two tables, :data:`JOINTS` (26 revolute joints: head, arms with the
hand joints, legs) and :data:`FIXED_FRAMES` (``gaze``, ``l_sole``, ``r_sole``, ``l_gripper`` ...),
built from the published NAO V5 dimensions (:data:`DIMENSIONS`, metres) and joint limits
(:data:`LIMITS`, radians, left side; the right side is mirrored).  :func:`urdf_text` writes a
mesh-free URDF from them: simple box/cylinder/sphere visuals and approximate inertias (published
link masses, inertia of the visual primitive about its centre).  The torso is the base link.

Conventions (those of the real robot and of Aldebaran's documentation): x forward, y left, z up
in the torso frame at zero angles; pitch joints turn about y, roll joints about x, yaw joints
about z (the elbow yaw and wrist yaw turn about the forearm's x axis).  The two HipYawPitch
joints turn about axes tilted 45 degrees in the y-z plane, ``(0, 1, -1)/sqrt(2)`` on the left and
``(0, 1, 1)/sqrt(2)`` on the right; they are one motor on the real robot, so RHipYawPitch always
equals LHipYawPitch.  URDF readers such as pytorch-kinematics ignore ``<mimic>`` tags, so the
coupling is written as a ``<mimic>`` tag for documentation only and enforced by
:class:`haul.robots.nao.NaoRobot`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

#: Published NAO V5 dimensions (metres), left side; the right side has y mirrored.
DIMENSIONS: Dict[str, Tuple[float, float, float]] = {
    "neck": (0.0, 0.0, 0.1265),  # torso -> HeadYaw
    "shoulder": (0.0, 0.098, 0.100),  # torso -> LShoulderPitch
    "elbow": (0.105, 0.015, 0.0),  # LShoulderRoll -> LElbowYaw (upper arm 0.105, elbow offset y 0.015)
    "wrist": (0.05595, 0.0, 0.0),  # LElbowRoll -> LWristYaw
    "hand": (0.05775, 0.0, -0.01231),  # LWristYaw -> hand (gripper) frame
    "hip": (0.0, 0.050, -0.085),  # torso -> LHipYawPitch
    "knee": (0.0, 0.0, -0.100),  # LHipPitch -> LKneePitch (thigh)
    "ankle": (0.0, 0.0, -0.1029),  # LKneePitch -> LAnklePitch (tibia)
    "sole": (0.0, 0.0, -0.04511),  # LAnkleRoll -> sole
    "gaze": (0.05871, 0.0, 0.06364),  # HeadPitch -> top camera (Aldebaran's published position)
}

#: Published joint limits in degrees (Aldebaran's NAO H25 V5 joint documentation), left side for
#: the paired joints; the right side mirrors the roll joints (``[-hi, -lo]``) and the elbow roll.
#: RAnklePitch has its own published range.  :data:`LIMITS` converts them exactly
#: (``math.radians``): the reference URDF's 6-digit radians agree to 1e-6, while 4-decimal radians
#: (e.g. 2.0857 for 119.5 deg = 2.085668 rad) would lie outside the robot's range.
LIMITS_DEG: Dict[str, Tuple[float, float]] = {
    "HeadYaw": (-119.5, 119.5),
    "HeadPitch": (-38.5, 29.5),
    "LShoulderPitch": (-119.5, 119.5),
    "LShoulderRoll": (-18.0, 76.0),
    "LElbowYaw": (-119.5, 119.5),
    "LElbowRoll": (-88.5, -2.0),
    "LWristYaw": (-104.5, 104.5),
    "LHipYawPitch": (-65.62, 42.44),
    "LHipRoll": (-21.74, 45.29),
    "LHipPitch": (-88.0, 27.73),
    "LKneePitch": (-5.29, 121.04),
    "LAnklePitch": (-68.15, 52.86),
    "LAnkleRoll": (-22.79, 44.06),
    "RAnklePitch": (-67.97, 53.40),
}

#: Published joint limits (radians), exactly :data:`LIMITS_DEG` converted; the hands are
#: openings 0..1.
LIMITS: Dict[str, Tuple[float, float]] = {
    **{k: (math.radians(lo), math.radians(hi)) for k, (lo, hi) in LIMITS_DEG.items()},
    "LHand": (0.0, 1.0),
}

#: Published link masses (kg) of NAO H25 V5, by link stem (``L``/``R`` or ``l_``/``r_`` added).
MASSES: Dict[str, float] = {
    "torso": 1.04956, "Neck": 0.07842, "Head": 0.60533,
    "Shoulder": 0.09304, "Bicep": 0.15777, "Elbow": 0.06483, "ForeArm": 0.07761, "wrist": 0.18533,
    "Pelvis": 0.06981, "Hip": 0.14053, "Thigh": 0.38968, "Tibia": 0.30142, "AnklePitch": 0.13416,
    "ankle": 0.17184,
}

#: Effort (N m) and velocity (rad/s) limits written to the URDF, by joint stem.
_ACTUATORS: Dict[str, Tuple[float, float]] = {
    "HeadYaw": (1.547, 8.26797), "HeadPitch": (1.532, 7.19407),
    "ShoulderPitch": (1.329, 8.26797), "ShoulderRoll": (1.7835, 7.19407), "ElbowYaw": (1.547, 8.26797),
    "ElbowRoll": (1.532, 7.19407), "WristYaw": (0.4075, 24.6229), "Hand": (0.292, 8.33),
    "HipYawPitch": (3.348, 4.16174), "HipRoll": (3.348, 4.16174), "HipPitch": (3.023, 6.40239),
    "KneePitch": (3.023, 6.40239), "AnklePitch": (3.023, 6.40239), "AnkleRoll": (3.348, 4.16174),
}

_S = 1.0 / math.sqrt(2.0)

Vec3 = Tuple[float, float, float]


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint: it moves ``child`` relative to ``parent``.

    ``xyz`` is the child frame's origin in the parent frame at zero angle; the rotation about
    ``axis`` (child-frame coordinates) is applied at that origin.
    """

    name: str
    parent: str
    child: str
    xyz: Vec3
    axis: Vec3
    lower: float
    upper: float
    effort: float
    velocity: float
    mimic: Optional[str] = None


@dataclass(frozen=True)
class FixedSpec:
    """A frame fixed to ``parent`` at ``xyz``."""

    name: str
    parent: str
    child: str
    xyz: Vec3


def _mirror(v: Vec3) -> Vec3:
    return (v[0], -v[1], v[2])


def _limits(name: str) -> Tuple[float, float]:
    if name in LIMITS:
        return LIMITS[name]
    stem = name[1:]
    lo, hi = LIMITS["L" + stem]
    if name.startswith("R") and stem in ("ShoulderRoll", "ElbowRoll", "HipRoll", "AnkleRoll"):
        return (-hi, -lo)
    return (lo, hi)


def _joint(name: str, parent: str, child: str, xyz: Vec3, axis: Vec3, mimic: Optional[str] = None) -> JointSpec:
    lo, hi = _limits(name)
    stem = name if name.startswith("Head") else name[1:]
    effort, velocity = _ACTUATORS[stem]
    return JointSpec(name, parent, child, tuple(float(x) for x in xyz), axis, lo, hi, effort, velocity, mimic)


def _build_tables() -> Tuple[List[JointSpec], List[FixedSpec]]:
    d = DIMENSIONS
    X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    zero = (0.0, 0.0, 0.0)
    joints: List[JointSpec] = [
        _joint("HeadYaw", "torso", "Neck", d["neck"], Z),
        _joint("HeadPitch", "Neck", "Head", zero, Y),
    ]
    fixed: List[FixedSpec] = [FixedSpec("gaze_joint", "Head", "gaze", d["gaze"])]
    for side, s in (("L", 1.0), ("R", -1.0)):
        m = (lambda v: v) if s > 0 else _mirror
        low = side.lower()
        joints += [
            _joint(f"{side}ShoulderPitch", "torso", f"{side}Shoulder", m(d["shoulder"]), Y),
            _joint(f"{side}ShoulderRoll", f"{side}Shoulder", f"{side}Bicep", zero, Z),
            _joint(f"{side}ElbowYaw", f"{side}Bicep", f"{side}Elbow", m(d["elbow"]), X),
            _joint(f"{side}ElbowRoll", f"{side}Elbow", f"{side}ForeArm", zero, Z),
            _joint(f"{side}WristYaw", f"{side}ForeArm", f"{low}_wrist", d["wrist"], X),
            _joint(f"{side}Hand", f"{low}_wrist", f"{low}_gripper", d["hand"], X),
        ]
    for side, s in (("L", 1.0), ("R", -1.0)):
        m = (lambda v: v) if s > 0 else _mirror
        low = side.lower()
        hyp_axis = (0.0, _S, -_S) if s > 0 else (0.0, _S, _S)
        joints += [
            _joint(f"{side}HipYawPitch", "torso", f"{side}Pelvis", m(d["hip"]), hyp_axis,
                   mimic="LHipYawPitch" if side == "R" else None),
            _joint(f"{side}HipRoll", f"{side}Pelvis", f"{side}Hip", zero, X),
            _joint(f"{side}HipPitch", f"{side}Hip", f"{side}Thigh", zero, Y),
            _joint(f"{side}KneePitch", f"{side}Thigh", f"{side}Tibia", d["knee"], Y),
            _joint(f"{side}AnklePitch", f"{side}Tibia", f"{side}AnklePitch", d["ankle"], Y),
            _joint(f"{side}AnkleRoll", f"{side}AnklePitch", f"{low}_ankle", zero, X),
        ]
        fixed.append(FixedSpec(f"{side}Leg_effector_fixedjoint", f"{low}_ankle", f"{low}_sole", d["sole"]))
    return joints, fixed


_JOINT_LIST, _FIXED_LIST = _build_tables()

#: The 26 revolute joints, in the order of the tables (head, arms, legs).
JOINTS: Tuple[JointSpec, ...] = tuple(_JOINT_LIST)
#: Fixed frames: the top camera ``gaze`` and the soles ``l_sole``/``r_sole``.
FIXED_FRAMES: Tuple[FixedSpec, ...] = tuple(_FIXED_LIST)
#: NAOqi's body joint order (``ALMotion`` "Body"): the default joint order of :class:`NaoRobot`.
NAOQI_ORDER: Tuple[str, ...] = (
    "HeadYaw", "HeadPitch",
    "LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw", "LHand",
    "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
    "RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll",
    "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw", "RHand",
)
#: The base link.
BASE_LINK = "torso"


def joint_specs() -> Dict[str, JointSpec]:
    """Joint name -> :class:`JointSpec`."""
    return {j.name: j for j in JOINTS}


def link_names() -> List[str]:
    """Every link, the base first."""
    return [BASE_LINK] + [j.child for j in JOINTS] + [f.child for f in FIXED_FRAMES]


def link_parents() -> Dict[str, Tuple[str, Optional[str], Vec3]]:
    """Link -> (parent link, joint name or None for a fixed frame, origin in the parent)."""
    out: Dict[str, Tuple[str, Optional[str], Vec3]] = {}
    for j in JOINTS:
        out[j.child] = (j.parent, j.name, j.xyz)
    for f in FIXED_FRAMES:
        out[f.child] = (f.parent, None, f.xyz)
    return out


def ancestor_joints(link: str) -> List[str]:
    """Revolute joints between the base and ``link`` (nearest the base first)."""
    parents = link_parents()
    chain: List[str] = []
    while link != BASE_LINK:
        parent, joint, _ = parents[link]
        if joint is not None:
            chain.append(joint)
        link = parent
    return chain[::-1]


def zero_pose_positions() -> Dict[str, Tuple[float, float, float]]:
    """Origin of every link in the torso frame at zero joint angles (all joints are revolute)."""
    parents = link_parents()
    out: Dict[str, Tuple[float, float, float]] = {BASE_LINK: (0.0, 0.0, 0.0)}

    def pos(link: str) -> Tuple[float, float, float]:
        if link not in out:
            parent, _, xyz = parents[link]
            p = pos(parent)
            out[link] = (p[0] + xyz[0], p[1] + xyz[1], p[2] + xyz[2])
        return out[link]

    for name in link_names():
        pos(name)
    return out


# --- visuals and inertias ----------------------------------------------------------------------
# (shape, size, xyz, rpy) per link stem, left side; size: box (x, y, z), cylinder (radius, length),
# sphere (radius,).
_HALF_PI = math.pi / 2
_VISUALS: Dict[str, Tuple[str, Tuple[float, ...], Vec3, Vec3]] = {
    "torso": ("box", (0.075, 0.14, 0.2), (-0.005, 0.0, 0.03), (0.0, 0.0, 0.0)),
    "Neck": ("cylinder", (0.015, 0.03), (0.0, 0.0, -0.012), (0.0, 0.0, 0.0)),
    "Head": ("sphere", (0.06,), (0.0, 0.0, 0.055), (0.0, 0.0, 0.0)),
    "Shoulder": ("sphere", (0.02,), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "Bicep": ("cylinder", (0.025, 0.09), (0.05, 0.0075, 0.0), (0.0, _HALF_PI, 0.0)),
    "Elbow": ("sphere", (0.02,), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "ForeArm": ("cylinder", (0.022, 0.05), (0.028, 0.0, 0.0), (0.0, _HALF_PI, 0.0)),
    "wrist": ("box", (0.07, 0.04, 0.04), (0.035, 0.0, -0.006), (0.0, 0.0, 0.0)),
    "gripper": ("sphere", (0.005,), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "Pelvis": ("sphere", (0.02,), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "Hip": ("sphere", (0.025,), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "Thigh": ("cylinder", (0.03, 0.1), (0.0, 0.0, -0.05), (0.0, 0.0, 0.0)),
    "Tibia": ("cylinder", (0.028, 0.1029), (0.0, 0.0, -0.05145), (0.0, 0.0, 0.0)),
    "AnklePitch": ("sphere", (0.02,), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "ankle": ("box", (0.16, 0.088, 0.02), (0.02, 0.0, -0.035), (0.0, 0.0, 0.0)),
}


def _stem(link: str) -> Tuple[str, float]:
    """Visual/mass key of a link and the sign of its side (+1 left, -1 right)."""
    if link in ("torso", "Neck", "Head"):
        return link, 1.0
    if link[:2] in ("l_", "r_"):
        return link[2:], 1.0 if link[0] == "l" else -1.0
    if link[0] in "LR" and link[1:] in _VISUALS:
        return link[1:], 1.0 if link[0] == "L" else -1.0
    return link, 1.0


def _inertia(shape: str, size: Sequence[float], mass: float) -> Tuple[float, float, float]:
    if shape == "box":
        x, y, z = size
        return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)
    if shape == "cylinder":
        r, h = size
        a = mass * (3 * r * r + h * h) / 12
        return (a, a, mass * r * r / 2)
    r = size[0]
    return (2 * mass * r * r / 5,) * 3


def link_mass_properties(link: str) -> Tuple[float, Tuple[float, float, float], Tuple[float, float, float]]:
    """(mass kg, centre of mass in the link frame, principal inertias kg m^2) of a link.

    Published masses (:data:`MASSES`); the centre of mass and inertia are those of the link's
    simple shape (the URDF's ``<inertial>``).  Frame links (soles, gaze, grippers) have mass 0.
    """
    stem, side = _stem(link)
    mass = MASSES.get(stem)
    vis = _VISUALS.get(stem)
    if mass is None or vis is None:
        return 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    shape, size, xyz, rpy = vis
    ix, iy, iz = _inertia(shape, size, mass)
    if shape == "cylinder" and rpy[1]:  # cylinder along x
        ix, iz = iz, ix
    return mass, (xyz[0], side * xyz[1], xyz[2]), (ix, iy, iz)


def _f(x: float) -> str:
    return f"{x:.6g}" if x != 0 else "0"


def _v(v: Sequence[float]) -> str:
    return " ".join(_f(float(x)) for x in v)


def _link_xml(link: str, visuals: bool) -> str:
    stem, side = _stem(link)
    mass = MASSES.get(stem)
    vis = _VISUALS.get(stem)
    if vis is None or mass is None:  # frame links (gaze, soles, grippers): tiny inertia
        mass_xml = ('<inertial><mass value="1e-05"/>'
                    '<inertia ixx="1e-09" ixy="0" ixz="0" iyy="1e-09" iyz="0" izz="1e-09"/></inertial>')
    else:
        shape, size, xyz, rpy = vis
        xyz = (xyz[0], side * xyz[1], xyz[2])
        ix, iy, iz = _inertia(shape, size, mass)
        if shape == "cylinder" and rpy[1]:  # cylinder along x
            ix, iz = iz, ix
        mass_xml = (f'<inertial><origin xyz="{_v(xyz)}" rpy="0 0 0"/><mass value="{_f(mass)}"/>'
                    f'<inertia ixx="{_f(ix)}" ixy="0" ixz="0" iyy="{_f(iy)}" iyz="0" izz="{_f(iz)}"/></inertial>')
    body = [mass_xml]
    vis = _VISUALS.get(stem)
    if visuals and vis is not None:
        shape, size, xyz, rpy = vis
        xyz = (xyz[0], side * xyz[1], xyz[2])
        if shape == "box":
            geom = f'<box size="{_v(size)}"/>'
        elif shape == "cylinder":
            geom = f'<cylinder radius="{_f(size[0])}" length="{_f(size[1])}"/>'
        else:
            geom = f'<sphere radius="{_f(size[0])}"/>'
        body.append(f'<visual><origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/><geometry>{geom}</geometry>'
                    f'<material name="nao_grey"/></visual>')
    return f'  <link name="{link}">\n    ' + "\n    ".join(body) + "\n  </link>"


def urdf_text(*, visuals: bool = True, name: str = "haul_nao_h25_v5") -> str:
    """The URDF of haul's NAO H25 V5 model, as a string (no XML declaration).

    Parameters
    ----------
    visuals : bool
        Add simple box/cylinder/sphere visuals (no meshes).
    name : str
        The ``<robot name=...>``.

    Returns
    -------
    str
        URDF text readable by ``pytorch_kinematics.build_chain_from_urdf`` and dartpy's
        ``DartLoader``.  Joints carry ``<limit>`` (published ranges); RHipYawPitch carries a
        ``<mimic joint="LHipYawPitch"/>`` tag that most readers ignore.
    """
    parts = [f'<robot name="{name}">',
             '  <!-- haul: NAO H25 V5 from published dimensions and joint limits; no meshes. -->',
             '  <material name="nao_grey"><color rgba="0.85 0.85 0.85 1"/></material>']
    for link in link_names():
        parts.append(_link_xml(link, visuals))
    for j in JOINTS:
        mimic = f'\n    <mimic joint="{j.mimic}" multiplier="1" offset="0"/>' if j.mimic else ""
        parts.append(
            f'  <joint name="{j.name}" type="revolute">\n'
            f'    <parent link="{j.parent}"/>\n    <child link="{j.child}"/>\n'
            f'    <origin xyz="{_v(j.xyz)}" rpy="0 0 0"/>\n    <axis xyz="{_v(j.axis)}"/>\n'
            f'    <limit lower="{j.lower:.10g}" upper="{j.upper:.10g}" effort="{_f(j.effort)}" '
            f'velocity="{_f(j.velocity)}"/>{mimic}\n  </joint>'
        )
    for f in FIXED_FRAMES:
        parts.append(
            f'  <joint name="{f.name}" type="fixed">\n'
            f'    <parent link="{f.parent}"/>\n    <child link="{f.child}"/>\n'
            f'    <origin xyz="{_v(f.xyz)}" rpy="0 0 0"/>\n  </joint>'
        )
    parts.append("</robot>\n")
    return "\n".join(parts)


def write_urdf(path: Union[str, Path], **kwargs) -> Path:
    """Write :func:`urdf_text` to ``path`` (for simulators that read a file) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(urdf_text(**kwargs), encoding="utf-8")
    return path
