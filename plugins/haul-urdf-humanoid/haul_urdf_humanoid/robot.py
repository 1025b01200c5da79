"""A generic humanoid embodiment read from a URDF (registry name ``urdf_humanoid``).

:class:`UrdfHumanoid` has the interface of haul's :class:`haul.robots.nao.NaoRobot`: it maps
shared-skeleton joint positions ``(T, 16, 3)`` to joint angles ``(T, n_joints)``
(:meth:`~UrdfHumanoid.ik`) and back to keypoints (:meth:`~UrdfHumanoid.forward`), for any
URDF whose links can carry the shared skeleton's joints.

* **Kinematics**: pytorch-kinematics forward kinematics on the URDF; joint limits from the URDF
  (``limits.<joint>`` overrides; continuous joints get ``[-pi, pi]``).
* **Keypoints**: each shared-skeleton joint (``root``, ``spine``, ``neck``, ``head``,
  shoulders, elbows, wrists, hips, knees, ankles) is a point of a URDF link (``keypoints``,
  with ``keypoint_offsets`` in the link frame); the limb joints are required, the torso joints
  optional: an unmapped ``root`` is the midpoint of the hips, ``neck`` of the shoulders,
  ``spine`` of root and neck, and an unmapped ``head`` sits at the neck (and is not matched).
* **Limb lengths**: bone lengths of the shared skeleton from forward kinematics at the zero
  pose (zero clamped into the limits).
* **IK**: the human is scaled to the robot (:meth:`~UrdfHumanoid.scale_human`: the human's
  torso frame becomes the robot's, torso joints take the robot's positions, every limb bone keeps
  the human's direction with the robot's length), then all frames are refined at once by
  haul's generic projected Gauss-Newton (:class:`haul.robots.ik.KeypointRefiner`) within the
  joint limits, with a smoothness term over frames, starting from the zero pose
  (``init: zeros``) or frame by frame from the previous frame's solution (``init: previous``).
"""
from __future__ import annotations

import dataclasses
import time
import warnings
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.mixture import as_dtype
from haul.robots.chain import ChainJoints
from haul.robots import ik as _ik
from haul.skeleton.models import SHARED

from haul_urdf_humanoid.urdf_model import UrdfModel, read_urdf

Tensor = torch.Tensor
ArrayLike = Union[np.ndarray, Tensor, Sequence]

#: Default keypoint links: the naming convention of this plugin (override any of them).
DEFAULT_KEYPOINTS: Dict[str, Optional[str]] = {
    "root": "pelvis", "spine": "torso", "neck": "neck", "head": "head",
    "shoulder_l": "l_upper_arm", "elbow_l": "l_forearm", "wrist_l": "l_hand",
    "shoulder_r": "r_upper_arm", "elbow_r": "r_forearm", "wrist_r": "r_hand",
    "hip_l": "l_thigh", "knee_l": "l_shin", "ankle_l": "l_foot",
    "hip_r": "r_thigh", "knee_r": "r_shin", "ankle_r": "r_foot",
}
#: Shared-skeleton joints that may be left unmapped (``null``), and how they are then placed.
OPTIONAL_KEYPOINTS: Dict[str, Tuple[str, ...]] = {
    "root": ("hip_l", "hip_r"),  # midpoint
    "neck": ("shoulder_l", "shoulder_r"),
    "spine": ("root", "neck"),
    "head": ("neck",),  # at the neck: a zero-length bone, not matched by IK
}
REQUIRED_KEYPOINTS: Tuple[str, ...] = tuple(j for j in SHARED.joints if j not in OPTIONAL_KEYPOINTS)
INIT_MODES = ("zeros", "previous")


@dataclasses.dataclass(frozen=True)
class IKOptions:
    """The IK options of :class:`UrdfHumanoid` (flat keys of the robot config of the same names).

    See :class:`UrdfHumanoid` for their meaning; :meth:`parse` validates config values.
    """

    iterations: int = 50
    smooth_weight: float = 1e-4
    prior_weight: float = 0.0
    damping: float = 1e-4
    init: str = "zeros"
    restarts: int = 4
    tol: float = 1e-5

    @classmethod
    def parse(cls, **values: Any) -> "IKOptions":
        """Validated options from config values; ``ValueError`` naming the key otherwise."""
        out: Dict[str, Any] = {}
        for key in ("iterations", "smooth_weight", "prior_weight", "damping", "init", "restarts", "tol"):
            if key not in values:
                continue
            v = values[key]
            if key == "init":
                if v not in INIT_MODES:
                    raise ValueError(f"init: expected one of {', '.join(INIT_MODES)}, got {v!r}")
                out[key] = str(v)
                continue
            out[key] = _non_negative(key, v, integer=key in ("iterations", "restarts"))
        return cls(**out)


def _non_negative(key: str, value: Any, *, integer: bool = False) -> Union[int, float]:
    """``value`` as a number >= 0 (an int with ``integer``); ``ValueError`` naming ``key`` otherwise."""
    kind, conv = ("an integer", int) if integer else ("a number", float)
    try:
        out = conv(value)
    except (TypeError, ValueError):
        raise ValueError(f"{key}: expected {kind}, got {value!r}") from None
    if not out >= 0:
        raise ValueError(f"{key}: must be >= 0, got {value!r}")
    return out


#: Defaults of the IK options (the constructor's keywords of the same names).
IK_DEFAULTS: Dict[str, Any] = dataclasses.asdict(IKOptions())


def _known(kind: str, names: Sequence[str], limit: int = 40) -> str:
    names = list(names)
    more = f", ... ({len(names) - limit} more)" if len(names) > limit else ""
    return f"known {kind}: {', '.join(names[:limit])}{more}"


def _limit_overrides(limits: Optional[Mapping[str, Sequence[float]]], movable: Sequence[str]) -> Dict[str, Tuple[float, float]]:
    """The ``limits`` config key, validated: ``joint -> (lower, upper)``."""
    overrides: Dict[str, Tuple[float, float]] = {}
    for j, v in dict(limits or {}).items():
        if j not in movable:
            raise ValueError(f"limits.{j}: unknown or fixed joint {j!r}; {_known('movable joints', movable)}")
        try:
            lo, hi = (float(x) for x in v)
        except (TypeError, ValueError):
            raise ValueError(f"limits.{j}: expected [lower, upper], got {v!r}") from None
        if not lo <= hi:
            raise ValueError(f"limits.{j}: lower {lo} is above upper {hi}")
        overrides[j] = (lo, hi)
    return overrides


def _mimic_coupling(model: UrdfModel, joint_names: Sequence[str]) -> Dict[str, str]:
    """``follower -> leader`` of the URDF's mimic joints (equal values only: the refiner's coupling)."""
    movable = model.movable
    coupling: Dict[str, str] = {}
    for j in movable:
        info = model.joints[j]
        if info.mimic is None:
            continue
        if info.multiplier != 1.0 or info.offset != 0.0:
            raise ValueError(
                f"urdf: joint {j!r} mimics {info.mimic!r} with multiplier {info.multiplier} and offset "
                f"{info.offset}; only equal mimic joints (multiplier 1, offset 0) are supported"
            )
        if info.mimic not in movable or model.joints[info.mimic].mimic is not None:
            raise ValueError(f"urdf: joint {j!r} mimics {info.mimic!r}, which is fixed or itself a mimic joint")
        if (j in joint_names) != (info.mimic in joint_names):
            raise ValueError(f"joints: the mimic joint {j!r} and its leader {info.mimic!r} must both be listed or both left out")
        coupling[j] = info.mimic
    return coupling


class UrdfHumanoid(ChainJoints):
    """A humanoid robot from a URDF: forward kinematics, human-to-robot scaling and IK.

    Parameters
    ----------
    urdf : str or Path
        Path to the ``.urdf`` file (relative to the working directory), or URDF text.
    base_link : str, optional
        The link whose frame the keypoints and IK targets are expressed in (default: the
        URDF's root link).  Joints between the root and the base link are held at zero.
    keypoints : mapping, optional
        ``shared joint -> link name`` overriding :data:`DEFAULT_KEYPOINTS`; ``null`` leaves
        an optional joint (root, spine, neck, head) unmapped.
    keypoint_offsets : mapping, optional
        ``shared joint -> [x, y, z]``: the keypoint in its link's frame (default the origin).
    joints : sequence of str, optional
        Joints of the joint-angle vectors, in order (default: every revolute, continuous and
        prismatic joint in URDF order).  Joints left out are held at zero (clamped into limits).
    limits : mapping, optional
        ``joint -> [lower, upper]`` overriding (or supplying) the URDF's limits.
    iterations : int
        Gauss-Newton iterations of the refinement.
    smooth_weight : float
        Smoothness over frames, per rad^2 of joint change between neighbouring frames (m^2/rad^2).
    prior_weight : float
        Pull towards the warm start (m^2/rad^2).
    damping : float
        Levenberg-Marquardt damping.
    init : {"zeros", "previous"}
        Warm start: the zero pose for all frames (one batched refinement), or frame by frame
        from the previous frame's solution (the first from zeros), followed by one batched
        smoothing pass.
    restarts : int
        Further warm starts (fixed pseudo-random poses within the limits) refined besides the
        zero pose or ``q0``; each frame keeps its best solution (with ``init="previous"`` only
        the first frame uses them).  0 turns them off.
    tol : float
        Stop when the largest step is below this many radians.
    ik_keypoints : sequence of str, optional
        Keypoints the refinement matches (default: every mapped keypoint that a joint moves).
    keypoint_weights : mapping, optional
        ``keypoint -> weight`` (default 1).
    name : str, optional
        Must be ``"urdf_humanoid"`` when given.
    dtype : torch.dtype or str
    device : str or torch.device

    Raises
    ------
    ValueError
        Naming the config key: ``urdf: ...`` (missing, unreadable or invalid URDF, a joint
        without limits), ``keypoints.<joint>: unknown link ...``, ``limits.<joint>: ...``,
        ``base_link: ...``, ``joints: ...``, and the IK options.
    """

    def __init__(
        self,
        urdf: Optional[str] = None,
        base_link: Optional[str] = None,
        keypoints: Optional[Mapping[str, Optional[str]]] = None,
        keypoint_offsets: Optional[Mapping[str, Sequence[float]]] = None,
        joints: Optional[Sequence[str]] = None,
        limits: Optional[Mapping[str, Sequence[float]]] = None,
        iterations: int = IK_DEFAULTS["iterations"],
        smooth_weight: float = IK_DEFAULTS["smooth_weight"],
        prior_weight: float = IK_DEFAULTS["prior_weight"],
        damping: float = IK_DEFAULTS["damping"],
        init: str = IK_DEFAULTS["init"],
        restarts: int = IK_DEFAULTS["restarts"],
        tol: float = IK_DEFAULTS["tol"],
        ik_keypoints: Optional[Sequence[str]] = None,
        keypoint_weights: Optional[Mapping[str, float]] = None,
        *,
        name: Optional[str] = None,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
    ) -> None:
        # the config keys stay flat (the robot's YAML); the steps below each own one group
        if name is not None and name != "urdf_humanoid":
            raise ValueError(f"name: UrdfHumanoid is the 'urdf_humanoid' robot, got {name!r}")
        self.dtype, self.device = as_dtype(dtype), torch.device(device)
        self._read_model(urdf, base_link)
        self._set_joints(joints, limits)
        self._set_keypoints(keypoints, keypoint_offsets)
        options = IKOptions.parse(iterations=iterations, smooth_weight=smooth_weight, prior_weight=prior_weight,
                                  damping=damping, init=init, restarts=restarts, tol=tol)
        for key, value in dataclasses.asdict(options).items():
            setattr(self, key, value)
        self._build_chain()
        self._build_keypoint_map()
        T0 = self._fk(self._default[None])
        self._T_base0 = T0[self._base_idx, 0]  # base pose in the root frame at the zero pose
        self._zero_kp = self._keypoints_from(T0)[0]  # (16, 3), base frame
        self._build_refiner(ik_keypoints, keypoint_weights)

    # =========================================================================================
    # construction steps (each validates its own config keys)
    # =========================================================================================
    def _read_model(self, urdf: Optional[str], base_link: Optional[str]) -> None:
        """``urdf`` and ``base_link``: :attr:`model`, :attr:`urdf`, :attr:`urdf_path`, :attr:`base_link`."""
        model: UrdfModel = read_urdf(urdf)
        self.model = model
        self.urdf: str = model.text
        self.urdf_path: Optional[str] = None if model.source == "<text>" else model.source
        self.base_link: str = model.root if base_link is None else str(base_link)
        if self.base_link not in model.links:
            raise ValueError(f"base_link: unknown link {self.base_link!r}; {_known('links', model.links)}")

    def _set_joints(self, joints: Optional[Sequence[str]], limits: Optional[Mapping[str, Sequence[float]]]) -> None:
        """``joints`` and ``limits``: :attr:`joint_names`, :attr:`limits`, :attr:`coupling`."""
        model, movable = self.model, self.model.movable
        self.joint_names: List[str] = list(movable if joints is None else [str(j) for j in joints])
        for j in self.joint_names:
            if j not in model.joints:
                raise ValueError(f"joints: unknown joint {j!r}; {_known('movable joints', movable)}")
            if j not in movable:
                raise ValueError(f"joints: {j!r} is a fixed joint; {_known('movable joints', movable)}")
        if len(set(self.joint_names)) != len(self.joint_names):
            raise ValueError("joints: a joint is listed twice")
        overrides = _limit_overrides(limits, movable)
        lim: Dict[str, Tuple[float, float]] = {}
        for j in movable:
            v = overrides.get(j) or model.urdf_limits(j)
            if v is None:
                t = model.joints[j].type
                raise ValueError(
                    f"urdf: {t} joint {j!r} has no limits (<limit lower=... upper=...>) in {model.source}; "
                    f"add them to the URDF or set limits.{j}=[lower,upper]"
                )
            if not v[0] <= v[1]:
                raise ValueError(f"urdf: joint {j!r} has lower limit {v[0]} above upper {v[1]} in {model.source}")
            lim[j] = (float(v[0]), float(v[1]))
        self.limits: Dict[str, Tuple[float, float]] = lim
        self.coupling: Dict[str, str] = _mimic_coupling(model, self.joint_names)

    def _set_keypoints(self, keypoints: Optional[Mapping[str, Optional[str]]],
                       keypoint_offsets: Optional[Mapping[str, Sequence[float]]]) -> None:
        """``keypoints`` and ``keypoint_offsets``: :attr:`keypoint_links`, :attr:`keypoint_offsets`,
        :attr:`mapped_keypoints`."""
        model = self.model
        kps: Dict[str, Optional[str]] = dict(DEFAULT_KEYPOINTS)
        for j, link in dict(keypoints or {}).items():
            if j not in SHARED.joints:
                raise ValueError(f"keypoints.{j}: unknown shared-skeleton joint; {_known('joints', SHARED.joints)}")
            kps[j] = None if link is None else str(link)
        for j, link in kps.items():
            if link is None:
                if j not in OPTIONAL_KEYPOINTS:
                    raise ValueError(f"keypoints.{j}: required (a link of the URDF); only "
                                     f"{', '.join(OPTIONAL_KEYPOINTS)} may be null")
                continue
            if link not in model.links:
                raise ValueError(f"keypoints.{j}: unknown link {link!r} in {model.source}; {_known('links', model.links)}")
        offs: Dict[str, Tuple[float, float, float]] = {}
        for j, v in dict(keypoint_offsets or {}).items():
            if j not in SHARED.joints:
                raise ValueError(f"keypoint_offsets.{j}: unknown shared-skeleton joint; {_known('joints', SHARED.joints)}")
            if kps.get(j) is None:
                raise ValueError(f"keypoint_offsets.{j}: the keypoint is not mapped to a link (keypoints.{j} is null)")
            try:
                xyz = tuple(float(x) for x in v)
            except (TypeError, ValueError):
                xyz = ()
            if len(xyz) != 3:
                raise ValueError(f"keypoint_offsets.{j}: expected [x, y, z] in metres, got {v!r}")
            offs[j] = xyz  # type: ignore[assignment]
        self.keypoint_names: List[str] = list(SHARED.joints)
        self.keypoint_links: Dict[str, Optional[str]] = kps
        self.keypoint_offsets: Dict[str, Tuple[float, float, float]] = offs
        self.mapped_keypoints: List[str] = [j for j in SHARED.joints if kps[j] is not None]

    def _build_chain(self) -> None:
        """The pytorch-kinematics chain, its parameter order and the limits as tensors."""
        import pytorch_kinematics as pk

        model, movable, lim = self.model, self.model.movable, self.limits
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                chain = pk.build_chain_from_urdf(self.urdf)
        except Exception as exc:  # pytorch-kinematics' own parser
            raise ValueError(f"urdf: pytorch-kinematics cannot read {model.source}: {exc}") from None
        self.chain = chain.to(dtype=self.dtype, device=self.device)
        self.param_names: List[str] = list(self.chain.get_joint_parameter_names())
        if set(self.param_names) != set(movable):  # a mismatch means the two readers disagree
            raise ValueError(f"urdf: pytorch-kinematics reads joints {self.param_names} from {model.source}, "
                             f"expected {movable}")
        pidx = {n: i for i, n in enumerate(self.param_names)}
        self._pidx = pidx
        self._out_param = self._index([pidx[j] for j in self.joint_names])
        lo = torch.tensor([lim[n][0] for n in self.param_names], dtype=self.dtype, device=self.device)
        hi = torch.tensor([lim[n][1] for n in self.param_names], dtype=self.dtype, device=self.device)
        for f, lead in self.coupling.items():  # the follower's limits bind the leader too
            a, b = pidx[f], pidx[lead]
            lo[b] = lo[a] = torch.maximum(lo[a], lo[b])
            hi[b] = hi[a] = torch.minimum(hi[a], hi[b])
            if bool(lo[a] > hi[a]):
                raise ValueError(f"urdf: the mimic joint {f!r} and its leader {lead!r} have disjoint limits")
        self._lo, self._hi = lo, hi
        self.lower: Tensor = lo[self._out_param]
        self.upper: Tensor = hi[self._out_param]
        self._default = torch.zeros(len(self.param_names), dtype=self.dtype, device=self.device).clamp(lo, hi)
        self._follow = self._index([pidx[f] for f in self.coupling])
        self._lead = self._index([pidx[l] for l in self.coupling.values()])

    def _build_keypoint_map(self) -> None:
        """Keypoint frames and offsets; the 16 shared joints as a fixed linear combination of the
        mapped keypoints (identity rows for mapped joints, midpoints for derived ones)."""
        f2i = self.chain.frame_to_idx
        self._kp_frames = [self.keypoint_links[j] for j in self.mapped_keypoints]
        self._kp_frame_idx = self._index([f2i[f] for f in self._kp_frames])
        self._kp_offsets = torch.tensor([self.keypoint_offsets.get(j, (0.0, 0.0, 0.0)) for j in self.mapped_keypoints],
                                        dtype=self.dtype, device=self.device)
        rows: Dict[str, Tensor] = {}
        M = len(self.mapped_keypoints)
        for k, j in enumerate(self.mapped_keypoints):
            rows[j] = torch.zeros(M, dtype=self.dtype, device=self.device)
            rows[j][k] = 1.0
        for j, srcs in OPTIONAL_KEYPOINTS.items():
            if j not in rows:
                rows[j] = sum(rows[s] for s in srcs) / len(srcs)
        self._combine = torch.stack([rows[j] for j in SHARED.joints])  # (16, M)
        self._base_idx = f2i[self.base_link]
        self._base_joints = self.model.ancestor_joints(self.base_link)

    def _index(self, values: Sequence[int]) -> Tensor:
        return torch.tensor(list(values), dtype=torch.long, device=self.device)

    # =========================================================================================
    # joint vectors
    # =========================================================================================
    @property
    def n_joints(self) -> int:
        """Length of a joint-angle vector (``len(joint_names)``)."""
        return len(self.joint_names)

    @property
    def joints(self) -> List[str]:
        """The joints of a joint-angle vector, in order (same as :attr:`joint_names`)."""
        return list(self.joint_names)

    # =========================================================================================
    # forward kinematics
    # =========================================================================================
    def _to_base(self, T_all: Tensor) -> Tensor:
        """Transforms (F, B, 4, 4) in the root frame -> in the base link's frame."""
        if self._base_idx == 0:
            return T_all
        return torch.linalg.inv(T_all[self._base_idx])[None] @ T_all

    def _mapped_from(self, T_all: Tensor) -> Tensor:
        """Mapped keypoints (B, M, 3) in the frame of ``T_all``."""
        Tk = T_all[self._kp_frame_idx]  # (M, B, 4, 4)
        p = (Tk[..., :3, :3] @ self._kp_offsets[:, None, :, None]).squeeze(-1) + Tk[..., :3, 3]
        return p.transpose(0, 1)

    def _keypoints_from(self, T_all: Tensor) -> Tensor:
        """All 16 shared-skeleton keypoints (B, 16, 3) in the base frame."""
        p = self._mapped_from(self._to_base(T_all))
        return torch.einsum("jm,bmd->bjd", self._combine, p)

    def transforms(self, q: ArrayLike) -> Dict[str, Tensor]:
        """Pose of every link in the base link's frame: link name -> Tensor (T, 4, 4)."""
        T_all = self._to_base(self._fk(self.to_params(q)))
        return {name: T_all[i] for name, i in self.chain.frame_to_idx.items()}

    # =========================================================================================
    # human -> robot
    # =========================================================================================
    @staticmethod
    def _torso_frame(P: Tensor) -> Tensor:
        i = SHARED.index
        return _ik.torso_frame(P, root=i("root"), neck=i("neck"),
                               shoulders=(i("shoulder_l"), i("shoulder_r")), hips=(i("hip_l"), i("hip_r")))

    def torso_frame(self, positions: ArrayLike) -> Tensor:
        """The robot base's orientation in the input coordinates, per frame, shape (T, 3, 3).

        The human's torso frame (columns forward, left, up; :func:`haul.robots.ik.torso_frame`)
        composed with the robot's own torso frame at the zero pose, so that ``R @ p`` takes a
        point ``p`` of the base frame to the input's axes (for a floating-base display).
        """
        P = self._positions(positions)
        return self._torso_frame(P) @ self._robot_torso.T

    def scale_human(self, positions: ArrayLike, *, return_frame: bool = False):
        """Human joint positions scaled to the robot's limb lengths, in the robot's base frame.

        The human's torso frame is aligned with the robot's torso frame at the zero pose; the
        joints rigid on the base (torso joints) take the robot's positions and every other bone
        keeps the human's direction with the robot's length (:attr:`limb_lengths`).

        Parameters
        ----------
        positions : array-like, shape (T, 16, 3)
            Shared-skeleton positions (any scale; e.g. haul's normalised body frame).
        return_frame : bool
            Also return :meth:`torso_frame`.

        Returns
        -------
        scaled : Tensor, shape (T, 16, 3)
            Metres, base frame (the frame of :meth:`forward`).
        R : Tensor, shape (T, 3, 3)
            Only with ``return_frame``.
        """
        P = self._positions(positions)
        Rh = self._torso_frame(P)
        r = SHARED.index("root")
        local = (P - P[:, r:r + 1]) @ Rh  # human torso-frame coordinates (forward, left, up)
        in_base = local @ self._robot_torso.T + self._zero_kp[r]  # the robot's base frame
        S = _ik.scale_to_lengths(in_base, SHARED.parents, self._lengths, self._zero_kp, self._fixed_mask,
                                 self._rest_dirs)
        return (S, Rh @ self._robot_torso.T) if return_frame else S

    # =========================================================================================
    # inverse kinematics
    # =========================================================================================
    def _build_refiner(self, ik_keypoints: Optional[Sequence[str]], keypoint_weights: Optional[Mapping[str, float]]) -> None:
        base = set(self._base_joints)
        candidates = [n for n in self.param_names if n in self.joint_names and n not in self.coupling
                      and n not in base and self.model.joints[n].type != "prismatic"]
        ancestors = [self.model.ancestor_joints(f) for f in self._kp_frames]
        moves = self._probe_moves(candidates, ancestors)  # (M, n_cand)
        moving = moves.any(dim=1)  # (M,)
        self._set_rest_geometry(moving)
        # the refinement: IK keypoints and the joints that move them
        kp_names, w = self._ik_keypoint_options(ik_keypoints, keypoint_weights, moving)
        mk = [self.mapped_keypoints.index(k) for k in kp_names]
        self.ik_keypoints: List[str] = kp_names
        self._ik_kidx = torch.tensor([SHARED.index(k) for k in kp_names], dtype=torch.long, device=self.device)
        self._ik_weights = torch.tensor([float(w.get(k, 1.0)) for k in kp_names], dtype=self.dtype, device=self.device)
        free = [candidates[c] for c in range(len(candidates)) if mk and bool(moves[mk, c].any())]
        self.refine_joints: List[str] = free
        A = moves[mk][:, [candidates.index(n) for n in free]] if (mk and free) else torch.zeros(len(mk), 0, dtype=torch.bool)
        self._set_ik_groups(A, free)
        if free and kp_names:
            fidx = [self._pidx[n] for n in free]
            self._refiner = _ik.KeypointRefiner(
                self.chain, [self._kp_frames[k] for k in mk], self._kp_offsets[mk], [ancestors[k] for k in mk],
                free=free, coupled=self.coupling, lower=self._lo[fidx], upper=self._hi[fidx],
            )
        else:
            self._refiner = None

    def _probe_moves(self, candidates: List[str], ancestors: List[List[str]]) -> Tensor:
        """Which candidate joint moves which mapped keypoint, shape (M, n_cand): numerically, from
        the Jacobian at fixed pseudo-random poses within the limits."""
        M = len(self.mapped_keypoints)
        if not candidates:
            return torch.zeros(M, 0, dtype=torch.bool, device=self.device)
        g = torch.Generator(device="cpu").manual_seed(0)
        B = 16
        base = set(self._base_joints)
        lo, hi = self._lo.cpu(), self._hi.cpu()
        qr = (lo + (hi - lo) * torch.rand(B, len(self.param_names), generator=g, dtype=self.dtype)).to(self.device)
        qr[:, [self._pidx[n] for n in base]] = self._default[[self._pidx[n] for n in base]]
        qr = self._couple(qr)
        cidx = [self._pidx[n] for n in candidates]
        probe = _ik.KeypointRefiner(self.chain, self._kp_frames, self._kp_offsets, ancestors,
                                    free=candidates, coupled=self.coupling,
                                    lower=self._lo[cidx], upper=self._hi[cidx])
        T_all = self._fk(qr)
        J = probe.jacobian(T_all, probe.keypoints(T_all))  # (B, M*3, n_cand)
        return J.abs().reshape(B, M, 3, -1).amax(dim=(0, 2)) > 1e-7

    def _set_rest_geometry(self, moving: Tensor) -> None:
        """The joints rigid on the base, bone lengths and rest directions at the zero pose, and
        the robot's own torso frame there (what :meth:`scale_human` maps the human onto)."""
        used = self._combine.abs() > 0  # (16, M)
        self._fixed_mask = ~(used & moving[None]).any(dim=1)  # every source keypoint fixed
        lengths = torch.zeros(SHARED.n_joints, dtype=self.dtype, device=self.device)
        rest = torch.zeros(SHARED.n_joints, 3, dtype=self.dtype, device=self.device)
        for j in range(SHARED.n_joints):
            p = SHARED.parents[j]
            if p >= 0:
                v = self._zero_kp[j] - self._zero_kp[p]
                lengths[j] = v.norm()
                rest[j] = v / v.norm().clamp_min(1e-9)
        self._lengths, self._rest_dirs = lengths, rest
        self.limb_lengths: Dict[str, float] = {
            SHARED.joints[j]: round(float(lengths[j]), 6) for j in range(SHARED.n_joints) if SHARED.parents[j] >= 0
        }
        # the robot's own torso frame at the zero pose (human torso axes -> base axes)
        self._robot_torso = self._torso_frame(self._zero_kp[None])[0]  # columns fwd, left, up in base coords

    def _ik_keypoint_options(self, ik_keypoints: Optional[Sequence[str]], keypoint_weights: Optional[Mapping[str, float]],
                             moving: Tensor) -> Tuple[List[str], Dict[str, Any]]:
        """The ``ik_keypoints`` (default: every mapped keypoint a joint moves) and
        ``keypoint_weights`` config keys, validated."""
        default_ik = [j for k, j in enumerate(self.mapped_keypoints) if bool(moving[k])]
        kp_names = list(default_ik if ik_keypoints is None else [str(k) for k in ik_keypoints])
        for k in kp_names:
            if k not in self.mapped_keypoints:
                raise ValueError(f"ik_keypoints: {k!r} is not a mapped keypoint; "
                                 f"{_known('keypoints', self.mapped_keypoints)}")
        if len(set(kp_names)) != len(kp_names):
            raise ValueError("ik_keypoints: a keypoint is listed twice")
        w = dict(keypoint_weights or {})
        for k, v in w.items():
            if k not in kp_names:
                raise ValueError(f"keypoint_weights.{k}: not one of the IK keypoints ({', '.join(kp_names)})")
            _non_negative(f"keypoint_weights.{k}", v)
        return kp_names, w

    def _set_ik_groups(self, A: Tensor, free: List[str]) -> None:
        """Independent parts of the body (:attr:`ik_groups`): connected components of the graph
        "joint moves keypoint" ``A`` (K IK keypoints x free joints), and their one-hot tables."""
        K = A.shape[0]
        group = list(range(K))

        def find(a: int) -> int:
            while group[a] != a:
                group[a] = group[group[a]]
                a = group[a]
            return a

        for c in range(A.shape[1]):
            ks = [k for k in range(K) if bool(A[k, c])]
            for k in ks[1:]:
                group[find(k)] = find(ks[0])
        roots = sorted({find(k) for k in range(K)})
        self.ik_groups: List[Dict[str, List[str]]] = []
        Gk = torch.zeros(len(roots), K, dtype=self.dtype, device=self.device)
        Gp = torch.zeros(len(roots), len(self.param_names), dtype=self.dtype, device=self.device)
        for ci, rt in enumerate(roots):
            ks = [k for k in range(K) if find(k) == rt]
            js = [free[c] for c in range(len(free)) if bool(A[ks, c].any())]
            js += [f for f, lead in self.coupling.items() if lead in js]
            Gk[ci, ks] = 1.0
            Gp[ci, [self._pidx[n] for n in js]] = 1.0
            self.ik_groups.append({"keypoints": [self.ik_keypoints[k] for k in ks], "joints": js})
        self._group_of_kp, self._group_of_param = Gk, Gp

    def _targets_root(self, targets: Tensor) -> Tensor:
        """IK targets (T, K, 3) in the base frame -> the chain's root frame (base joints held)."""
        if self._base_idx == 0:
            return targets
        R, t = self._T_base0[:3, :3], self._T_base0[:3, 3]
        return targets @ R.T + t

    def _warm_start(self, q0: Optional[ArrayLike], T: int) -> Tensor:
        if q0 is None:
            return self._default.expand(T, -1).clone()
        q0 = self._as_tensor(q0)
        if q0.ndim == 1:
            q0 = q0[None]
        if q0.ndim != 2 or q0.shape[1] != self.n_joints or q0.shape[0] not in (1, T):
            raise ValueError(f"q0 must have shape ({T}, {self.n_joints}), (1, {self.n_joints}) or "
                             f"({self.n_joints},), got {tuple(q0.shape)}")
        params = self.to_params(q0.expand(T, -1))
        # the joints between the root and the base link are held at their defaults
        if self._base_joints:
            bi = [self._pidx[n] for n in self._base_joints]
            params[:, bi] = self._default[bi]
        return params

    def _multi_start(self, params0: Tensor, targets: Tensor, restarts: int, *, smooth_weight: float,
                     prior_weight: float, **kw) -> Tuple[Tensor, int]:
        """Refine from ``params0`` and from ``restarts`` fixed pseudo-random poses within the limits.

        Each frame keeps, for each independent part of the body (:attr:`ik_groups`: keypoints
        and the joints that move them, e.g. one limb each), the start whose solution matches that
        part's keypoints best; with smoothing and several starts, a short batched pass then
        couples the chosen frames.
        """
        B = params0.shape[0]
        best, its = self._refiner.run(params0, targets, smooth_weight=smooth_weight, prior_weight=prior_weight, **kw)
        if restarts <= 0:
            return best, its
        w = self._ik_weights
        G = self._group_of_kp  # (C, K) one-hot

        def cost(params: Tensor) -> Tensor:  # (B, C)
            p = self._refiner.keypoints(self._fk(params))
            return (((p - targets) ** 2).sum(-1) * w) @ G.T

        best_cost = cost(best)
        g = torch.Generator(device="cpu").manual_seed(12345)
        lo, hi = self._refiner.lower.cpu(), self._refiner.upper.cpu()
        for _ in range(restarts):
            x = (lo + (hi - lo) * torch.rand(1, len(lo), generator=g, dtype=self.dtype)).to(self.device)
            start = self._refiner.set_free(params0, x.expand(B, -1))
            cand, n = self._refiner.run(start, targets, smooth_weight=smooth_weight, prior_weight=0.0, **kw)
            c = cost(cand)
            better = c < best_cost - 1e-12  # (B, C)
            take = better.to(self.dtype) @ self._group_of_param  # (B, n_params): 1 where the part improved
            best = torch.where(take > 0.5, cand, best)
            best_cost = torch.where(better, c, best_cost)
            its = max(its, n)
        best = self._couple(best)
        if smooth_weight > 0 and B > 1:
            best, _ = self._refiner.run(best, targets, smooth_weight=smooth_weight, prior_weight=prior_weight,
                                        **{**kw, "iterations": max(1, min(int(kw["iterations"]), 5))})
        return best, its

    def refine(
        self,
        q0: Optional[ArrayLike],
        positions: ArrayLike,
        *,
        init: Optional[str] = None,
        restarts: Optional[int] = None,
        iterations: Optional[int] = None,
        smooth_weight: Optional[float] = None,
        prior_weight: Optional[float] = None,
        damping: Optional[float] = None,
    ) -> Tuple[Tensor, _ik.IKReport]:
        """Joint angles whose keypoints match the scaled human's, for all frames.

        Minimises ``sum_t sum_k w_k |p_k(q_t) - target_tk|^2 + smooth_weight sum_t |q_{t+1} -
        q_t|^2 + prior_weight sum_t |q_t - q0_t|^2`` within the joint limits
        (:class:`haul.robots.ik.KeypointRefiner`), the targets being :meth:`scale_human` of
        ``positions`` at :attr:`ik_keypoints`.

        The argument order is :meth:`haul.robots.nao.NaoRobot.refine`'s.

        Parameters
        ----------
        q0 : array-like, shape (T, n_joints), (1, n_joints) or (n_joints,), or None
            Warm start; one vector (e.g. the last frame of the previous chunk) is used for every
            frame with ``init="zeros"`` and for the first frame with ``init="previous"``.
            None: the zero pose.
        positions : array-like, shape (T, 16, 3)
        init : {"zeros", "previous"}, optional
            Overrides :attr:`init`.
        restarts : int, optional
            Overrides :attr:`restarts`.
        iterations, smooth_weight, prior_weight, damping : optional
            Override the options of the same names.

        Returns
        -------
        q : Tensor, shape (T, n_joints)
            Within limits.
        report : haul.robots.ik.IKReport
            Keypoint errors (metres) of the warm start and of the result, limit violations,
            iterations, seconds.
        """
        t0 = time.perf_counter()
        init = self.init if init is None else init
        if init not in INIT_MODES:
            raise ValueError(f"init: expected one of {', '.join(INIT_MODES)}, got {init!r}")
        its_max = self.iterations if iterations is None else int(iterations)
        sw = self.smooth_weight if smooth_weight is None else float(smooth_weight)
        pw = self.prior_weight if prior_weight is None else float(prior_weight)
        dmp = self.damping if damping is None else float(damping)
        S = self.scale_human(positions)
        T = S.shape[0]
        targets = S[:, self._ik_kidx]
        params0 = self._warm_start(q0, T)
        violations_before = self.limit_violations(self.from_params(params0))
        params0 = torch.minimum(torch.maximum(params0, self._lo), self._hi)
        err0 = self._errors(self._fk(params0), targets)
        its = 0
        params = params0
        if self._refiner is not None and T > 0 and its_max > 0:
            tr = self._targets_root(targets)
            kw = dict(weights=self._ik_weights, iterations=its_max, damping=dmp, tol=self.tol)
            n_starts = self.restarts if restarts is None else int(restarts)
            if init == "previous":
                params, its = self._frame_by_frame(params0, tr, n_starts, smooth_weight=sw, prior_weight=pw, **kw)
            else:
                params, its = self._multi_start(params0, tr, n_starts, smooth_weight=sw, prior_weight=pw, **kw)
        params = self._couple(torch.minimum(torch.maximum(params, self._lo), self._hi))
        q = self.from_params(params)
        err1 = self._errors(self._fk(params), targets)
        report = _ik.IKReport(
            error_before_mean=float(err0.mean()) if err0.numel() else 0.0,
            error_before_max=float(err0.max()) if err0.numel() else 0.0,
            error_after_mean=float(err1.mean()) if err1.numel() else 0.0,
            error_after_max=float(err1.max()) if err1.numel() else 0.0,
            violations_before=violations_before, violations_after=self.limit_violations(q),
            iterations=its, seconds=time.perf_counter() - t0,
            per_keypoint_after={n: float(err1[:, k].mean()) for k, n in enumerate(self.ik_keypoints)} if T else {},
            keypoints=list(self.ik_keypoints), frames=int(T),
        )
        return q, report

    def _frame_by_frame(self, params0: Tensor, tr: Tensor, restarts: int, *, smooth_weight: float,
                        prior_weight: float, **kw) -> Tuple[Tensor, int]:
        """``init="previous"``: frame by frame, each from the previous frame's solution (the
        smoothness weight pulls towards it; the first frame also tries the restarts), then one
        batched pass couples the frames."""
        T = tr.shape[0]
        prev, its = self._multi_start(params0[:1], tr[:1], restarts, smooth_weight=0.0, prior_weight=prior_weight, **kw)
        rows = [prev]
        for t in range(1, T):
            qt, n = self._refiner.run(prev, tr[t:t + 1], smooth_weight=0.0, prior_weight=smooth_weight, **kw)
            rows.append(qt)
            prev = qt
            its = max(its, n)
        params = torch.cat(rows, dim=0)
        if T > 1 and smooth_weight > 0:
            params, _ = self._refiner.run(params, tr, smooth_weight=smooth_weight, prior_weight=prior_weight,
                                          **{**kw, "iterations": max(1, min(int(kw["iterations"]), 5))})
        return params, its

    def ik(self, positions: ArrayLike, q0: Optional[ArrayLike] = None, **kwargs) -> Tuple[Tensor, _ik.IKReport]:
        """Joint angles for shared-skeleton positions: :meth:`scale_human`, then :meth:`refine`.

        Parameters
        ----------
        positions : array-like, shape (T, 16, 3)
        q0 : array-like, optional
            Warm start (see :meth:`refine`).
        **kwargs
            ``init``, ``restarts``, ``iterations``, ``smooth_weight``, ``prior_weight``, ``damping``.

        Returns
        -------
        q : Tensor, shape (T, n_joints)
        report : haul.robots.ik.IKReport
        """
        return self.refine(q0, positions, **kwargs)

    def keypoint_error(self, q: ArrayLike, positions: ArrayLike) -> Tensor:
        """Distance (metres) between the robot's IK keypoints and the scaled human's, shape (T, K)."""
        S = self.scale_human(positions)
        return self._errors(self._fk(self.to_params(q)), S[:, self._ik_kidx])

    @property
    def ik_options(self) -> Dict[str, Any]:
        """The IK options (as :attr:`haul.robots.nao.NaoRobot.ik_options`): ``iterations``,
        ``smooth_weight``, ``prior_weight``, ``damping``, ``init``, ``restarts``, ``tol``,
        ``keypoints`` (:attr:`ik_keypoints`) and ``keypoint_weights``."""
        return {"iterations": self.iterations, "smooth_weight": self.smooth_weight,
                "prior_weight": self.prior_weight, "damping": self.damping, "init": self.init,
                "restarts": self.restarts, "tol": self.tol, "keypoints": list(self.ik_keypoints),
                "keypoint_weights": {k: float(w) for k, w in zip(self.ik_keypoints, self._ik_weights.tolist())}}

    def describe(self) -> Dict[str, Any]:
        """Plain-Python summary: URDF, base link, joints, limits, keypoints, limb lengths, IK options."""
        return {
            "name": "urdf_humanoid",
            "urdf": self.urdf_path or "<text>",
            "robot": self.model.name,
            "base_link": self.base_link,
            "joints": list(self.joint_names),
            "limits": {k: [v[0], v[1]] for k, v in self.limits.items()},
            "coupling": dict(self.coupling),
            "keypoints": dict(self.keypoint_links),
            "keypoint_offsets": {k: list(v) for k, v in self.keypoint_offsets.items()},
            "limb_lengths": dict(self.limb_lengths),
            "ik_keypoints": list(self.ik_keypoints),
            "refine_joints": list(self.refine_joints),
            "ik": self.ik_options,
        }

    def __repr__(self) -> str:
        return (f"UrdfHumanoid({self.model.name!r}, n_joints={self.n_joints}, base_link={self.base_link!r}, "
                f"dtype={self.dtype}, device={self.device})")
