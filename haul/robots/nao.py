"""The NAO H25 V5 embodiment (registry name ``nao``): metadata, forward kinematics and IK.

Metadata (mirrored in ``haul/config/robot/nao.yaml``):

* :data:`JOINTS` -- the 26 body joints in NAOqi's order (hands included; they do not move any
  keypoint and are held at ``ik.hand``);
* :data:`LIMITS` -- published joint limits (radians);
* :data:`COUPLING` -- ``RHipYawPitch`` follows ``LHipYawPitch`` (one motor on the real robot);
* :data:`KEYPOINTS` / :data:`KEYPOINT_OFFSETS` -- each shared-skeleton joint (``root``, ``spine``,
  ``neck``, ``head``, shoulders, elbows, wrists, hips, knees, ankles) as a point of a robot link;
* :data:`LIMB_LENGTHS` -- the robot's bone lengths along the shared skeleton (metres), used to
  scale human motion onto the robot (:meth:`NaoRobot.scale_human`).

:class:`NaoRobot` maps shared-skeleton joint positions ``(T, 16, 3)`` (haul's normalised body
frame: x forward, y left, z up, root at the origin, body height 1) to joint angles ``(T, n_joints)``:
:meth:`~NaoRobot.geometric_ik` (Eqs. 10-11), :meth:`~NaoRobot.refine` (batched Gauss-Newton on
pytorch-kinematics forward kinematics, within limits, smooth over frames), :meth:`~NaoRobot.ik`
(both).  :meth:`~NaoRobot.forward` gives the robot's shared-skeleton keypoints ``(T, 16, 3)``
in the torso frame.
"""
from __future__ import annotations

import math
import time
import warnings
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.robots.chain import ChainJoints
from haul.robots import ik as _ik
from haul.robots import nao_description as desc
from haul.skeleton.models import SHARED

Tensor = torch.Tensor
ArrayLike = Union[np.ndarray, Tensor, Sequence]

#: The 26 body joints, NAOqi order.
JOINTS: Tuple[str, ...] = desc.NAOQI_ORDER
#: Published joint limits (radians), joint -> (lower, upper).
LIMITS: Dict[str, Tuple[float, float]] = {j.name: (j.lower, j.upper) for j in desc.JOINTS}
#: Mechanical coupling: follower -> leader (equal angles).
COUPLING: Dict[str, str] = {"RHipYawPitch": "LHipYawPitch"}
#: Shared-skeleton joint -> robot link whose frame carries the keypoint.
KEYPOINTS: Dict[str, str] = {
    "root": "torso", "spine": "torso", "neck": "Neck", "head": "Head",
    "shoulder_l": "LShoulder", "elbow_l": "LElbow", "wrist_l": "l_wrist",
    "shoulder_r": "RShoulder", "elbow_r": "RElbow", "wrist_r": "r_wrist",
    "hip_l": "LHip", "knee_l": "LTibia", "ankle_l": "l_ankle",
    "hip_r": "RHip", "knee_r": "RTibia", "ankle_r": "r_ankle",
}
#: Keypoint position in its link's frame (metres); absent means the link origin.  The root is
#: the midpoint of the hip joints; the head point is the head centre at the top camera's height.
KEYPOINT_OFFSETS: Dict[str, Tuple[float, float, float]] = {
    "root": (0.0, 0.0, -0.085),
    "head": (0.0, 0.0, 0.06364),
}
#: Keypoints the refinement matches (relative to the torso).
IK_KEYPOINTS: Tuple[str, ...] = (
    "head", "elbow_l", "wrist_l", "elbow_r", "wrist_r", "knee_l", "ankle_l", "knee_r", "ankle_r",
)
#: Options of the IK stage (``ik`` in the config), with their defaults.
IK_DEFAULTS: Dict[str, Any] = {
    "iterations": 10,  # Gauss-Newton iterations of the refinement
    "smooth_weight": 1e-3,  # smoothness over frames, per rad^2 of joint change (m^2 / rad^2): damps singular passages
    "prior_weight": 1e-6,  # pull towards the geometric solution (m^2 / rad^2)
    "damping": 1e-5,  # Levenberg-Marquardt damping
    "feet": "ground",  # soles parallel to: ground (input z) | torso (torso horizontal plane)
    "hand": 0.0,  # LHand/RHand value (0 closed .. 1 open)
    "keypoints": list(IK_KEYPOINTS),
    "keypoint_weights": {},  # keypoint -> weight (default 1)
    "head_yaw": "zero",  # zero: HeadYaw 0 and HeadPitch from the neck-head line (no flips) | free: refined
    "continuity": 1.0,  # geometric mapping over time: ill-defined angles held, no limit switching (0: per frame)
    "smooth_solve": "exact",  # exact: smoothness solved over all frames at once (banded) | jacobi: per frame
    "max_step": 0.2,  # trust region: at most this many radians per joint per iteration (0: none)
    "max_jump": 0.3,  # a joint change between frames above this (rad) gets its smoothness raised, spreading it (0: off)
}
SMOOTH_SOLVES = ("exact", "jacobi")
FEET_MODES = ("ground", "torso")


def _zero_pose_keypoints(keypoints: Mapping[str, str], offsets: Mapping[str, Sequence[float]]) -> Dict[str, np.ndarray]:
    pos = desc.zero_pose_positions()
    return {j: np.asarray(pos[link]) + np.asarray(offsets.get(j, (0.0, 0.0, 0.0)), dtype=float)
            for j, link in keypoints.items()}


def _limb_lengths(keypoints: Mapping[str, str], offsets: Mapping[str, Sequence[float]]) -> Dict[str, float]:
    p = _zero_pose_keypoints(keypoints, offsets)
    out = {}
    for j, parent in zip(SHARED.joints, SHARED.parents):
        if parent >= 0:
            out[j] = round(float(np.linalg.norm(p[j] - p[SHARED.joints[parent]])), 6)
    return out


#: Robot bone lengths (metres): shared joint -> length of the bone from its parent joint.
LIMB_LENGTHS: Dict[str, float] = _limb_lengths(KEYPOINTS, KEYPOINT_OFFSETS)


def metadata() -> Dict[str, Any]:
    """The robot's config keys with their default values (what ``nao.yaml`` holds)."""
    return {
        "name": "nao",
        "joints": list(JOINTS),
        "limits": {k: [float(v[0]), float(v[1])] for k, v in LIMITS.items()},
        "coupling": dict(COUPLING),
        "keypoints": dict(KEYPOINTS),
        "keypoint_offsets": {k: [float(x) for x in v] for k, v in KEYPOINT_OFFSETS.items()},
        "limb_lengths": dict(LIMB_LENGTHS),
        "ik": {k: (list(v) if isinstance(v, list) else (dict(v) if isinstance(v, dict) else v))
               for k, v in IK_DEFAULTS.items()},
        "speed": 1.0,
        "feasibility": dict(_feasibility_defaults()),
    }


def _feasibility_defaults() -> Dict[str, Any]:
    from haul.robots.feasibility import DEFAULTS

    return DEFAULTS


def _known(kind: str, names: Sequence[str]) -> str:
    return f"known {kind}: {', '.join(names)}"


def _check_joints(joints: Optional[Sequence[str]], specs) -> List[str]:
    """The ``joints`` option: known, each listed once."""
    names = list(JOINTS if joints is None else joints)
    for j in names:
        if j not in specs:
            raise ValueError(f"joints: unknown joint {j!r}; {_known('joints', JOINTS)}")
    if len(set(names)) != len(names):
        raise ValueError("joints: a joint is listed twice")
    return names


def _check_limits(limits: Optional[Mapping[str, Sequence[float]]], specs) -> Dict[str, Tuple[float, float]]:
    """:data:`LIMITS` with the ``limits`` option's [lower, upper] (radians) over it."""
    lim = dict(LIMITS)
    for j, v in dict(limits or {}).items():
        if j not in specs:
            raise ValueError(f"limits.{j}: unknown joint {j!r}; {_known('joints', JOINTS)}")
        try:
            lo, hi = (float(x) for x in v)
        except (TypeError, ValueError):
            raise ValueError(f"limits.{j}: expected [lower, upper] in radians, got {v!r}") from None
        if not lo <= hi:
            raise ValueError(f"limits.{j}: lower {lo} is above upper {hi}")
        lim[j] = (lo, hi)
    return lim


def _check_coupling(coupling: Optional[Mapping[str, str]], joint_names: Sequence[str], specs) -> Dict[str, str]:
    """The ``coupling`` option (follower -> leader): known joints, no chains, both in or both out."""
    out = dict(COUPLING if coupling is None else coupling)
    for f, lead in out.items():
        for key, j in ((f"coupling.{f}", f), (f"coupling.{f}", lead)):
            if j not in specs:
                raise ValueError(f"{key}: unknown joint {j!r}; {_known('joints', JOINTS)}")
        if lead in out:
            raise ValueError(f"coupling.{f}: the leader {lead!r} is itself a follower")
        if (f in joint_names) != (lead in joint_names):
            raise ValueError(f"coupling.{f}: {f!r} and its leader {lead!r} must both be in 'joints' or both absent")
    return out


def _check_keypoints(keypoints: Optional[Mapping[str, str]], keypoint_offsets: Optional[Mapping[str, Sequence[float]]],
                     all_links: Sequence[str]):
    """:data:`KEYPOINTS` and :data:`KEYPOINT_OFFSETS` with the ``keypoints`` / ``keypoint_offsets`` options over them."""
    kps = dict(KEYPOINTS)
    for j, link in dict(keypoints or {}).items():
        if j not in SHARED.joints:
            raise ValueError(f"keypoints.{j}: unknown shared-skeleton joint; {_known('joints', SHARED.joints)}")
        if link not in all_links:
            raise ValueError(f"keypoints.{j}: unknown link {link!r}; {_known('links', all_links)}")
        kps[j] = str(link)
    offs = {k: tuple(v) for k, v in KEYPOINT_OFFSETS.items()}
    for j, v in dict(keypoint_offsets or {}).items():
        if j not in SHARED.joints:
            raise ValueError(f"keypoint_offsets.{j}: unknown shared-skeleton joint; {_known('joints', SHARED.joints)}")
        try:
            xyz = tuple(float(x) for x in v)
        except (TypeError, ValueError):
            xyz = ()
        if len(xyz) != 3:
            raise ValueError(f"keypoint_offsets.{j}: expected [x, y, z] in metres, got {v!r}")
        offs[j] = xyz
    return kps, offs


def _check_limb_lengths(limb_lengths: Optional[Mapping[str, float]], model: Mapping[str, float]) -> None:
    """The ``limb_lengths`` option must agree (1 mm) with the kinematic model's ``model`` lengths."""
    for j, v in dict(limb_lengths or {}).items():
        if j not in model:
            raise ValueError(
                f"limb_lengths.{j}: not a shared-skeleton bone (named by its child joint); "
                f"{_known('bones', list(model))}"
            )
        try:
            fv = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"limb_lengths.{j}: expected metres, got {v!r}") from None
        if abs(fv - model[j]) > 1e-3:
            raise ValueError(
                f"limb_lengths.{j}: {fv} m disagrees with the kinematic model "
                f"({model[j]} m from the keypoints' links and offsets)"
            )


def _check_ik_options(ik: Optional[Mapping[str, Any]]) -> Dict[str, Any]:
    """:data:`IK_DEFAULTS` with the ``ik`` options over them, each checked."""
    opts = {k: (list(v) if isinstance(v, list) else (dict(v) if isinstance(v, dict) else v))
            for k, v in IK_DEFAULTS.items()}
    for k, v in dict(ik or {}).items():
        if k not in IK_DEFAULTS:
            raise ValueError(f"ik.{k}: unknown option; {_known('options', list(IK_DEFAULTS))}")
        opts[k] = v
    if opts["head_yaw"] not in ("zero", "free"):
        raise ValueError(f"ik.head_yaw: expected zero or free, got {opts['head_yaw']!r}")
    if opts["feet"] not in FEET_MODES:
        raise ValueError(f"ik.feet: expected one of {', '.join(FEET_MODES)}, got {opts['feet']!r}")
    for k in ("iterations",):
        if int(opts[k]) < 0:
            raise ValueError(f"ik.{k}: must be >= 0, got {opts[k]!r}")
    if opts["smooth_solve"] not in SMOOTH_SOLVES:
        raise ValueError(f"ik.smooth_solve: expected one of {', '.join(SMOOTH_SOLVES)}, got {opts['smooth_solve']!r}")
    for k in ("smooth_weight", "prior_weight", "damping", "continuity", "max_step", "max_jump"):
        if float(opts[k]) < 0:
            raise ValueError(f"ik.{k}: must be >= 0, got {opts[k]!r}")
    opts["keypoints"] = list(opts["keypoints"])
    for k in opts["keypoints"]:
        if k not in SHARED.joints:
            raise ValueError(f"ik.keypoints: unknown shared-skeleton joint {k!r}; {_known('joints', SHARED.joints)}")
    opts["keypoint_weights"] = dict(opts["keypoint_weights"] or {})
    for k, w in opts["keypoint_weights"].items():
        if k not in opts["keypoints"]:
            raise ValueError(f"ik.keypoint_weights.{k}: not one of ik.keypoints ({', '.join(opts['keypoints'])})")
        if float(w) < 0:
            raise ValueError(f"ik.keypoint_weights.{k}: must be >= 0, got {w!r}")
    return opts


def _check_speed(speed) -> float:
    """The ``speed`` option: a positive finite number."""
    try:
        out = float(speed)
    except (TypeError, ValueError):
        raise ValueError(f"speed: expected a positive number, got {speed!r}") from None
    if not (out > 0 and math.isfinite(out)):
        raise ValueError(f"speed: must be a positive number (1: original speed, 0.5: half), got {speed!r}")
    return out


class NaoRobot(ChainJoints):
    """NAO H25 V5: forward kinematics, human-to-robot scaling and inverse kinematics.

    Parameters
    ----------
    joints : sequence of str, optional
        Joints of the joint-angle vectors, in order (default :data:`JOINTS`, all 26).  Joints
        left out are held at 0 (hands at ``ik.hand``) and not optimised.
    limits : mapping, optional
        ``joint -> [lower, upper]`` (radians) overriding :data:`LIMITS`.
    coupling : mapping, optional
        ``follower -> leader`` (default :data:`COUPLING`); the follower always takes the
        leader's value.
    keypoints : mapping, optional
        ``shared joint -> link`` overriding :data:`KEYPOINTS`.
    keypoint_offsets : mapping, optional
        ``shared joint -> [x, y, z]`` in the link frame, replacing :data:`KEYPOINT_OFFSETS`
        for the joints given.
    limb_lengths : mapping, optional
        ``shared joint -> metres``: checked against the kinematic model (a mismatch over 1 mm is
        an error); informative otherwise.
    ik : mapping, optional
        IK options, see :data:`IK_DEFAULTS`.
    speed : float
        At most this fraction of the original speed when the motion is retimed for the robot
        (1: never faster than the generated timing; 0.5: everything at least twice as slow).
    feasibility : mapping, optional
        Options of the feasibility stage (:data:`haul.robots.feasibility.DEFAULTS`).
    name : str, optional
        Must be ``"nao"`` when given (the registry strips it).
    dtype : torch.dtype
    device : str or torch.device

    Raises
    ------
    ValueError
        For unknown joints, links, keypoints or options, naming the config key
        (e.g. ``keypoints.elbow_l: unknown link 'LElbw'``).
    """

    def __init__(
        self,
        joints: Optional[Sequence[str]] = None,
        limits: Optional[Mapping[str, Sequence[float]]] = None,
        coupling: Optional[Mapping[str, str]] = None,
        keypoints: Optional[Mapping[str, str]] = None,
        keypoint_offsets: Optional[Mapping[str, Sequence[float]]] = None,
        limb_lengths: Optional[Mapping[str, float]] = None,
        ik: Optional[Mapping[str, Any]] = None,
        speed: float = 1.0,
        feasibility: Optional[Mapping[str, Any]] = None,
        *,
        name: Optional[str] = None,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
    ) -> None:
        import pytorch_kinematics  # noqa: F401  (fail before the checks when it is missing)

        if name is not None and name != "nao":
            raise ValueError(f"name: NaoRobot is the 'nao' robot, got {name!r}")
        from haul.mixture import as_dtype  # the one dtype parser

        self.dtype, self.device = as_dtype(dtype), torch.device(device)
        specs = desc.joint_specs()
        self.joint_names: List[str] = _check_joints(joints, specs)
        self.limits: Dict[str, Tuple[float, float]] = _check_limits(limits, specs)
        self.coupling: Dict[str, str] = _check_coupling(coupling, self.joint_names, specs)
        kps, offs = _check_keypoints(keypoints, keypoint_offsets, desc.link_names())
        self.keypoint_names: List[str] = list(SHARED.joints)
        self.keypoint_links: Dict[str, str] = kps
        self.keypoint_offsets: Dict[str, Tuple[float, float, float]] = offs
        self.limb_lengths: Dict[str, float] = _limb_lengths(kps, offs)
        _check_limb_lengths(limb_lengths, self.limb_lengths)
        self.ik_options: Dict[str, Any] = _check_ik_options(ik)
        from haul.robots.feasibility import check_options

        self.speed = _check_speed(speed)
        self.feasibility_options: Dict[str, Any] = check_options(feasibility)
        self._build_chain()
        self._build_refiner()

    def _build_chain(self) -> None:
        """The kinematic chain (pytorch-kinematics), joint limits and keypoint frames as tensors."""
        import pytorch_kinematics as pk

        self.urdf: str = desc.urdf_text()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chain = pk.build_chain_from_urdf(self.urdf)
        self.chain = chain.to(dtype=self.dtype, device=self.device)
        self.param_names: List[str] = list(self.chain.get_joint_parameter_names())
        pidx = {n: i for i, n in enumerate(self.param_names)}
        self._pidx = pidx
        self._out_param = torch.tensor([pidx[j] for j in self.joint_names], device=self.device, dtype=torch.long)
        lo = torch.tensor([self.limits[n][0] for n in self.param_names], dtype=self.dtype, device=self.device)
        hi = torch.tensor([self.limits[n][1] for n in self.param_names], dtype=self.dtype, device=self.device)
        for f, lead in self.coupling.items():  # the follower's limits bind the leader too
            a, b = pidx[f], pidx[lead]
            lo[b] = lo[a] = torch.maximum(lo[a], lo[b])
            hi[b] = hi[a] = torch.minimum(hi[a], hi[b])
        self._lo, self._hi = lo, hi
        self.lower: Tensor = lo[self._out_param]
        self.upper: Tensor = hi[self._out_param]
        default = torch.zeros(len(self.param_names), dtype=self.dtype, device=self.device)
        for h in ("LHand", "RHand"):
            default[pidx[h]] = float(self.ik_options["hand"])
        self._default = torch.minimum(torch.maximum(default, lo), hi)
        self._follow = torch.tensor([pidx[f] for f in self.coupling], dtype=torch.long, device=self.device)
        self._lead = torch.tensor([pidx[l] for l in self.coupling.values()], dtype=torch.long, device=self.device)

        # keypoint frames and offsets, all 16 shared joints
        self._kp_frames = [self.keypoint_links[j] for j in self.keypoint_names]
        self._kp_offsets = torch.tensor([self.keypoint_offsets.get(j, (0.0, 0.0, 0.0)) for j in self.keypoint_names],
                                        dtype=self.dtype, device=self.device)
        self._kp_frame_idx = torch.tensor([self.chain.frame_to_idx[f] for f in self._kp_frames],
                                          dtype=torch.long, device=self.device)
        self._zero_kp = self.forward(torch.zeros(1, len(self.joint_names), dtype=self.dtype, device=self.device))[0]

    # =========================================================================================
    # joint vectors
    # =========================================================================================
    @property
    def n_joints(self) -> int:
        """Length of a joint-angle vector (``len(joint_names)``)."""
        return len(self.joint_names)

    # =========================================================================================
    # forward kinematics
    # =========================================================================================
    def _keypoints_from(self, T_all: Tensor) -> Tensor:
        Tk = T_all[self._kp_frame_idx]  # (K, B, 4, 4)
        p = (Tk[..., :3, :3] @ self._kp_offsets[:, None, :, None]).squeeze(-1) + Tk[..., :3, 3]
        return p.transpose(0, 1)

    def transforms(self, q: ArrayLike) -> Dict[str, Tensor]:
        """Pose of every link in the torso frame.

        Parameters
        ----------
        q : array-like, shape (T, n_joints)

        Returns
        -------
        dict
            Link name -> Tensor of shape (T, 4, 4).
        """
        T_all = self._fk(self.to_params(q))
        return {name: T_all[i] for name, i in self.chain.frame_to_idx.items()}

    # =========================================================================================
    # human -> robot
    # =========================================================================================
    def torso_frame(self, positions: ArrayLike) -> Tensor:
        """The human's torso frame (Fig. 6) per frame.

        Parameters
        ----------
        positions : array-like, shape (T, 16, 3)

        Returns
        -------
        Tensor, shape (T, 3, 3)
            Columns forward, left, up in the input coordinates (the torso's orientation, for a
            floating-base display).
        """
        P = self._positions(positions)
        i = SHARED.index
        return _ik.torso_frame(P, root=i("root"), neck=i("neck"),
                               shoulders=(i("shoulder_l"), i("shoulder_r")), hips=(i("hip_l"), i("hip_r")))

    def scale_human(self, positions: ArrayLike, *, return_frame: bool = False):
        """Human joint positions scaled to the robot's limb lengths, in the robot's torso frame.

        The human's torso frame (Fig. 6) becomes the robot's torso frame; the torso joints
        (root, spine, neck, shoulders, hips) take the robot's positions and every limb bone
        (neck-head, shoulder-elbow-wrist, hip-knee-ankle) keeps the human's direction with the
        robot's length (:attr:`limb_lengths`).

        Parameters
        ----------
        positions : array-like, shape (T, 16, 3)
            Shared-skeleton positions (any scale; e.g. haul's normalised body frame).
        return_frame : bool
            Also return the torso frame (see :meth:`torso_frame`).

        Returns
        -------
        scaled : Tensor, shape (T, 16, 3)
            Metres, robot torso frame (the robot's :meth:`forward` frame).
        R : Tensor, shape (T, 3, 3)
            Only with ``return_frame``.
        """
        P = self._positions(positions)
        R = self.torso_frame(P)
        local = (P - P[:, SHARED.index("root"):SHARED.index("root") + 1]) @ R  # coordinates in the torso frame
        S = _ik.scale_to_lengths(local, SHARED.parents, self._lengths, self._zero_kp, self._fixed_mask, self._rest_dirs)
        return (S, R) if return_frame else S

    # =========================================================================================
    # inverse kinematics
    # =========================================================================================
    def _limits_of(self, side: str, stems: Sequence[str]) -> Dict[str, Tuple[Tensor, Tensor]]:
        out = {}
        for s in stems:
            n = s if s.startswith("Head") else side + s
            i = self._pidx[n]
            out[s] = (self._lo[i], self._hi[i])
        return out

    def _up(self, R: Optional[Tensor], T: int) -> Tensor:
        if self.ik_options["feet"] == "torso" or R is None:
            return torch.tensor([0.0, 0.0, 1.0], dtype=self.dtype, device=self.device).expand(T, 3)
        return R[:, 2, :]  # the input's z axis in torso coordinates

    def _set(self, params: Tensor, name: str, value: Tensor) -> None:
        params[:, self._pidx[name]] = value

    def _ankles(self, params: Tensor, T_all: Tensor, up: Tensor) -> Tensor:
        params = params.clone()
        for side, tib in (("L", "LTibia"), ("R", "RTibia")):
            R_t = T_all[self.chain.frame_to_idx[tib]][:, :3, :3]
            ap, ar = _ik.ankle_angles(R_t, up, limits=self._limits_of(side, ("AnklePitch", "AnkleRoll")))
            for n, v in ((side + "AnklePitch", ap), (side + "AnkleRoll", ar)):
                if n in self.joint_names:
                    self._set(params, n, v)
        return params

    def geometric_ik(self, positions: ArrayLike) -> Tensor:
        """Joint angles from joint positions by the geometric mapping of Eqs. 10-11.

        Parameters
        ----------
        positions : array-like, shape (T, 16, 3)
            Shared-skeleton positions (haul's normalised body frame, z up), a time sequence:
            with ``ik.continuity > 0`` the shoulder pitch, elbow yaw and hip pitch are
            continuous over time (held where the pose leaves them undefined, at the nearest
            limit where it leaves NAO's range, see :func:`haul.robots.ik.continuous_angle`);
            with 0, each frame on its own (angles that leave their range across +-pi are
            clamped at the limit they left by).

        Returns
        -------
        Tensor, shape (T, n_joints)
            Within the joint limits; HipYawPitch and HeadYaw are 0, wrists 0, hands ``ik.hand``,
            ankles keep the soles parallel to the ground (``ik.feet``).

        Notes
        -----
        HeadYaw is not observable from the neck and head points alone; the refinement may set
        it, and the head point has two solutions ``(yaw, pitch)`` and ``(yaw +- pi, -pitch)``,
        so the refined head may switch between them where the head passes upright.
        """
        S, R = self.scale_human(positions, return_frame=True)
        i = SHARED.index
        T = S.shape[0]
        mu = float(self.ik_options["continuity"])
        params = self._default.expand(T, -1).clone()
        d = self.param_names
        for side, s in (("L", 1.0), ("R", -1.0)):
            t = side.lower()
            sp, sr, ey, er = _ik.arm_angles(
                S[:, i(f"elbow_{t}")] - S[:, i(f"shoulder_{t}")],
                S[:, i(f"wrist_{t}")] - S[:, i(f"elbow_{t}")],
                side=s, elbow_offset_angle=self._elbow_offset[side],
                limits=self._limits_of(side, ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll")),
                smooth=mu,
            )
            hr, hp, kp = _ik.leg_angles(
                S[:, i(f"knee_{t}")] - S[:, i(f"hip_{t}")],
                S[:, i(f"ankle_{t}")] - S[:, i(f"knee_{t}")],
                limits=self._limits_of(side, ("HipRoll", "HipPitch", "KneePitch")),
                smooth=mu,
            )
            for n, v in (("ShoulderPitch", sp), ("ShoulderRoll", sr), ("ElbowYaw", ey), ("ElbowRoll", er),
                         ("HipRoll", hr), ("HipPitch", hp), ("KneePitch", kp)):
                self._set(params, side + n, v)
        hy, hp = _ik.head_angles(S[:, i("head")] - S[:, i("neck")], limits=self._limits_of("", ("HeadYaw", "HeadPitch")))
        self._set(params, "HeadYaw", hy)
        self._set(params, "HeadPitch", hp)
        # joints outside the configured set keep their defaults
        keep = torch.ones(len(d), dtype=torch.bool, device=self.device)
        keep[self._out_param] = False
        params[:, keep] = self._default[keep]
        params = self._couple(params)
        params = self._ankles(params, self._fk(params), self._up(R, T))
        params = torch.minimum(torch.maximum(params, self._lo), self._hi)
        return self.from_params(params)

    def _build_refiner(self) -> None:
        i = SHARED.index
        n_params = len(self.param_names)
        # which joints move which keypoint: numerically, from the Jacobian at random poses
        g = torch.Generator(device="cpu").manual_seed(0)
        B = 16
        lo, hi = self._lo.cpu(), self._hi.cpu()
        qr = (lo + (hi - lo) * torch.rand(B, n_params, generator=g, dtype=self.dtype)).to(self.device)
        qr = self._couple(qr)
        frames = self._kp_frames
        ancestors = [desc.ancestor_joints(f) for f in frames]
        movable = [n for n in self.param_names if n in self.joint_names]
        probe = _ik.KeypointRefiner(
            self.chain, frames, self._kp_offsets, ancestors,
            free=[n for n in movable if n not in self.coupling], coupled=self.coupling,
            lower=self._lo[[self._pidx[n] for n in movable if n not in self.coupling]],
            upper=self._hi[[self._pidx[n] for n in movable if n not in self.coupling]],
        )
        T_all = self._fk(qr)
        J = probe.jacobian(T_all, probe.keypoints(T_all))  # (B, K*3, n_free)
        moves = J.abs().reshape(B, len(frames), 3, -1).amax(dim=(0, 2)) > 1e-7  # (K, n_free)
        self._fixed_mask = ~moves.any(dim=1)  # keypoints rigid on the torso
        lengths = torch.zeros(SHARED.n_joints, dtype=self.dtype, device=self.device)
        rest = torch.zeros(SHARED.n_joints, 3, dtype=self.dtype, device=self.device)
        for j, name in enumerate(SHARED.joints):
            p = SHARED.parents[j]
            if p >= 0:
                v = self._zero_kp[j] - self._zero_kp[p]
                lengths[j] = v.norm()
                rest[j] = v / v.norm().clamp_min(1e-9)
        self._lengths, self._rest_dirs = lengths, rest
        self._elbow_offset = {}
        for side in ("L", "R"):
            xyz = desc.joint_specs()[f"{side}ElbowYaw"].xyz
            self._elbow_offset[side] = math.atan2(xyz[1], xyz[0])
        # the refinement: IK keypoints, joints that move them
        kp_names = self.ik_options["keypoints"]
        kidx = [i(k) for k in kp_names]
        free = [probe.free[c] for c in range(len(probe.free)) if bool(moves[kidx, c].any())]
        self._ik_kidx = torch.tensor(kidx, dtype=torch.long, device=self.device)
        w = self.ik_options["keypoint_weights"]
        self._ik_weights = torch.tensor([float(w.get(k, 1.0)) for k in kp_names], dtype=self.dtype, device=self.device)
        self.refine_joints: List[str] = free
        self._refiner = _ik.KeypointRefiner(
            self.chain, [frames[k] for k in kidx], self._kp_offsets[kidx], [ancestors[k] for k in kidx],
            free=free, coupled=self.coupling,
            lower=self._lo[[self._pidx[n] for n in free]], upper=self._hi[[self._pidx[n] for n in free]],
        )

    def refine(
        self,
        q0: ArrayLike,
        positions: ArrayLike,
        *,
        iterations: Optional[int] = None,
        smooth_weight: Optional[float] = None,
        prior_weight: Optional[float] = None,
        damping: Optional[float] = None,
    ) -> Tuple[Tensor, _ik.IKReport]:
        """Refine joint angles so the robot's keypoints match the scaled human's, for all frames.

        Minimises the squared distance between the robot's keypoints (``ik.keypoints``: head,
        elbows, wrists, knees, ankles; torso frame) and :meth:`scale_human` of ``positions``,
        plus ``smooth_weight`` times the squared joint change between frames and
        ``prior_weight`` times the squared distance to ``q0``, by projected Gauss-Newton
        (batched over frames, every step clamped into the limits).  The ankles are then set so
        the soles are parallel to the ground (``ik.feet``).

        Parameters
        ----------
        q0 : array-like, shape (T, n_joints)
            Warm start, e.g. :meth:`geometric_ik`.
        positions : array-like, shape (T, 16, 3)
            Shared-skeleton positions (as for :meth:`geometric_ik`).
        iterations, smooth_weight, prior_weight, damping : optional
            Override the ``ik`` options.

        Returns
        -------
        q : Tensor, shape (T, n_joints)
            Refined angles, within limits.
        report : IKReport
            Keypoint errors (metres) before/after, limit violations before/after, iterations,
            seconds.
        """
        t0 = time.perf_counter()
        o = self.ik_options
        iterations = int(o["iterations"] if iterations is None else iterations)
        S, R = self.scale_human(positions, return_frame=True)
        q0 = self._as_tensor(q0)
        if q0.ndim != 2 or q0.shape != (S.shape[0], self.n_joints):
            raise ValueError(f"q0 must have shape ({S.shape[0]}, {self.n_joints}), got {tuple(q0.shape)}")
        violations_before = self.limit_violations(q0)
        targets = S[:, self._ik_kidx]
        params0 = self.to_params(q0)
        err0 = self._errors(self._fk(params0), targets)
        params, its = self._refiner.run(
            params0, targets, weights=self._ik_weights, iterations=iterations,
            smooth_weight=float(o["smooth_weight"] if smooth_weight is None else smooth_weight),
            prior_weight=float(o["prior_weight"] if prior_weight is None else prior_weight),
            damping=float(o["damping"] if damping is None else damping),
            exact=o["smooth_solve"] == "exact", max_step=float(o["max_step"]) or None,
            max_jump=float(o["max_jump"]) or None,
        )
        params = torch.minimum(torch.maximum(params, self._lo), self._hi)
        if self.ik_options["head_yaw"] == "zero" and "HeadYaw" in self.joint_names:
            # a yaw about the neck-head line is not observable from two points: left free, it
            # drifts and flips between (yaw, pitch) and (yaw -+ pi, -pitch) where the head is
            # upright; keep the geometric solution (yaw 0, pitch from the neck-head line)
            for n in ("HeadYaw", "HeadPitch"):
                params[:, self._pidx[n]] = params0[:, self._pidx[n]]
        T_all = self._fk(params)
        params = self._ankles(params, T_all, self._up(R, S.shape[0]))
        params = self._couple(torch.minimum(torch.maximum(params, self._lo), self._hi))
        q = self.from_params(params)
        err1 = self._errors(T_all, targets)  # ankles and wrists move no IK keypoint
        names = self.ik_options["keypoints"]
        report = _ik.IKReport(
            error_before_mean=float(err0.mean()), error_before_max=float(err0.max()),
            error_after_mean=float(err1.mean()), error_after_max=float(err1.max()),
            violations_before=violations_before, violations_after=self.limit_violations(q),
            iterations=its, seconds=time.perf_counter() - t0,
            per_keypoint_after={n: float(err1[:, k].mean()) for k, n in enumerate(names)},
            keypoints=list(names), frames=int(S.shape[0]),
        )
        return q, report

    def ik(self, positions: ArrayLike, **kwargs) -> Tuple[Tensor, _ik.IKReport]:
        """:meth:`geometric_ik` then :meth:`refine` (keyword options as for :meth:`refine`).

        Parameters
        ----------
        positions : array-like, shape (T, 16, 3)

        Returns
        -------
        q : Tensor, shape (T, n_joints)
        report : IKReport
        """
        return self.refine(self.geometric_ik(positions), positions, **kwargs)

    def keypoint_error(self, q: ArrayLike, positions: ArrayLike) -> Tensor:
        """Distance (metres) between the robot's IK keypoints and the scaled human's.

        Parameters
        ----------
        q : array-like, shape (T, n_joints)
        positions : array-like, shape (T, 16, 3)

        Returns
        -------
        Tensor, shape (T, K)
            One column per ``ik.keypoints`` entry.
        """
        S = self.scale_human(positions)
        return self._errors(self._fk(self.to_params(q)), S[:, self._ik_kidx])

    def feasible(self, q: ArrayLike, positions: ArrayLike, fps: float, label: Optional[str] = None):
        """Adapt IK angles ``q`` (T, n) of ``positions`` (T, 16, 3) to what a standing NAO can do.

        Balance, self-collision, velocity/acceleration limits (``speed``, ``feasibility``
        options); see :mod:`haul.robots.feasibility`.  ``label`` is the class name (matched
        against ``feasibility.airborne_classes``).

        Returns
        -------
        q : ndarray, shape (T', n)
            Keyframes to export at ``fps_out``.
        fps_out : float
        report : dict
            ``ok``, ``flags``, checks before/after, durations, keypoint errors.
        """
        from haul.robots.feasibility import Feasibility

        if getattr(self, "_feasibility", None) is None:
            self._feasibility = Feasibility(self, self.feasibility_options, speed=self.speed)
        return self._feasibility.run(q, positions, fps, label=label)

    def __repr__(self) -> str:
        return f"NaoRobot(n_joints={self.n_joints}, dtype={self.dtype}, device={self.device})"
