"""Inverse kinematics from shared-skeleton joint positions to NAO joint angles.

Two stages, both batched over frames:

1. **Geometric mapping** (the paper's Eqs. 10-11, Fig. 6).  The torso frame is built from the
   torso joints: ``Plane_torso`` is the plane fitted to RShoulder, LShoulder, Neck, Root, RHip
   and LHip (its normal is the forward axis); ``Plane_vertical`` is perpendicular to it through
   ``v(neck, root)`` (its normal is the left axis); ``Plane_horizontal`` is perpendicular to both
   through the root (its normal is the up axis).  In that frame, with the robot's own joint axes:

   * ShoulderPitch: angle of the upper arm in the sagittal plane, from ``Plane_horizontal``;
     ShoulderRoll: angle between the upper arm and ``Plane_vertical`` (minus the fixed angle of
     the robot's 15 mm elbow offset);
   * ElbowRoll: angle between ``v(shd, elb)`` and ``v(elb, wrist)``; ElbowYaw: angle between
     the planes ``p(nk, shd, elb)`` and ``p(shd, elb, wst)``, measured about the upper arm;
   * HipRoll: angle between the thigh ``v(hip, knee)`` and ``Plane_vertical``; HipPitch: angle
     of the thigh in the sagittal plane, from ``Plane_torso``; KneePitch: angle between
     ``v(hip, knee)`` and ``v(knee, ankle)``;
   * AnklePitch and AnkleRoll: the shared skeleton has no foot point, so the sole is made
     parallel to the ground (or to the torso's horizontal plane) -- the 2-DOF ankle aligns the
     sole normal exactly; HipYawPitch is 0 (refinement may change it);
   * HeadPitch: angle of ``v(neck, head)`` in the sagittal plane; HeadYaw: 0 (a yaw about the
     neck-head line is not observable from two points; refinement may change it).

   These formulas invert the robot's forward kinematics exactly for poses it can reach with
   HipYawPitch = 0 (see :func:`arm_angles`, :func:`leg_angles`).

2. **Refinement** (:class:`KeypointRefiner`): projected, damped Gauss-Newton on the joint angles
   of all frames at once, minimising the distance between the robot's keypoints (from
   pytorch-kinematics forward kinematics; Jacobians from its link transforms) and the human's
   keypoints scaled to the robot's limb lengths, plus a smoothness term over frames and a weak
   prior towards the geometric solution.  Every step is clamped into the joint limits, so the
   result never violates them.  The smoothness term couples neighbouring frames; each iteration
   solves the per-frame normal equations with the neighbours held at their current values
   (block Jacobi), which keeps one iteration a batched small solve.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

Tensor = torch.Tensor


# =============================================================================================
# small helpers
# =============================================================================================
def unit(v: Tensor, eps: float = 1e-9) -> Tensor:
    """``v / |v|`` along the last axis (zero vectors stay near zero)."""
    return v / v.norm(dim=-1, keepdim=True).clamp_min(eps)


def rot_x(a: Tensor) -> Tensor:
    """Rotations about x, shape ``a.shape + (3, 3)``."""
    c, s = torch.cos(a), torch.sin(a)
    o, z = torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([o, z, z, z, c, -s, z, s, c], dim=-1).reshape(a.shape + (3, 3))


def rot_y(a: Tensor) -> Tensor:
    """Rotations about y, shape ``a.shape + (3, 3)``."""
    c, s = torch.cos(a), torch.sin(a)
    o, z = torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([c, z, s, z, o, z, -s, z, c], dim=-1).reshape(a.shape + (3, 3))


def rot_z(a: Tensor) -> Tensor:
    """Rotations about z, shape ``a.shape + (3, 3)``."""
    c, s = torch.cos(a), torch.sin(a)
    o, z = torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([c, -s, z, s, c, z, z, z, o], dim=-1).reshape(a.shape + (3, 3))


def _mtv(R: Tensor, v: Tensor) -> Tensor:
    return (R.transpose(-1, -2) @ v.unsqueeze(-1)).squeeze(-1)


def unwrap(a: Tensor) -> Tensor:
    """Angles along the first axis (time) without 2 pi jumps, shape like ``a``."""
    if a.shape[0] < 2:
        return a
    d = a[1:] - a[:-1]
    d = torch.remainder(d + math.pi, 2 * math.pi) - math.pi
    return torch.cat([a[:1], a[:1] + torch.cumsum(d, dim=0)], dim=0)


def continuous_clamp(a: Tensor, lo: Tensor, hi: Tensor) -> Tensor:
    """Clamp angles ``a`` (T, ...) into ``[lo, hi]`` without flipping between the two limits.

    Angles already within the limits are kept; an angle out of range is clamped after
    unwrapping over time, so a motion that leaves the range across +-pi stays at the limit it
    left by instead of alternating between both limits.
    """
    inside = (a >= lo) & (a <= hi)
    return torch.where(inside, a, unwrap(a).clamp(lo, hi))


def gap_clamp(a: Tensor, lo: Tensor, hi: Tensor) -> Tuple[Tensor, Tensor]:
    """Nearest reachable value of angles ``a`` in ``[lo, hi]`` and how much it can be trusted.

    An angle lives on the circle; a joint whose range is shorter than ``2 pi`` leaves a gap
    ``(hi, lo + 2 pi)``.  An angle in the range is kept; one in the gap goes to the nearer
    limit, and its confidence falls from 1 at the limit to 0 at the middle of the gap, where
    the nearer limit switches sides (so a weighted smoothing over time, :func:`smooth_over_time`,
    passes that point continuously instead of jumping between the two limits).  Joints with a
    range of ``2 pi`` or more get the angle unwrapped over time and clamped, confidence 1.

    Parameters
    ----------
    a : Tensor, shape (T,)
        Angles (any representative), a time sequence.
    lo, hi : Tensor, shape () or (T,)
        Limits.

    Returns
    -------
    value : Tensor, shape (T,)
        Within ``[lo, hi]``.
    confidence : Tensor, shape (T,)
        In ``[0, 1]``.
    """
    two_pi = 2 * math.pi
    gap = two_pi - (hi - lo)
    if bool((torch.as_tensor(gap) <= 1e-9).all()):
        return unwrap(a).clamp(lo, hi), torch.ones_like(a)
    b = lo + torch.remainder(a - lo, two_pi)  # in [lo, lo + 2 pi)
    inside = b <= hi
    d_hi = (b - hi).clamp_min(0.0)  # into the gap past hi
    d_lo = (gap - d_hi).clamp_min(0.0)  # before lo (from the other side)
    value = torch.where(inside, b, torch.where(d_hi <= d_lo, hi + 0.0 * b, lo + 0.0 * b))
    conf = torch.where(inside, torch.ones_like(b), (1.0 - torch.minimum(d_hi, d_lo) / (0.5 * gap)).clamp(0.0, 1.0))
    return value, conf


def smooth_over_time(y: Tensor, weight: Tensor, smooth: float, *, prior: float = 1e-9) -> Tensor:
    """Confidence-weighted smoothing of a time sequence (exact, a banded solve).

    Minimises ``sum_t weight_t (x_t - y_t)^2 + smooth sum_t (x_{t+1} - 2 x_t + x_{t-1})^2 +
    prior sum_t (x_t - y_t)^2``: where ``weight`` is large the result follows ``y``; where it
    is near 0 (an angle that the pose does not define, e.g. the elbow yaw of a straight arm)
    the result is interpolated (linearly, and smoothly into the frames around it) between the
    well-defined frames, so it holds its course instead of following the noise of an
    undefined angle.  A second-difference penalty leaves linear motion (and the ends of the
    sequence) unbiased.

    Parameters
    ----------
    y, weight : Tensor, shape (T,)
    smooth : float
        Weight of the squared second difference over frames (same units as ``weight``).
    prior : float
        Keeps a sequence without any defined frame well-posed.

    Returns
    -------
    Tensor, shape (T,)
    """
    T = y.shape[0]
    if T < 4 or smooth <= 0:
        return y
    from scipy.linalg import solveh_banded

    w = weight.detach().double().cpu().numpy() + prior
    yy = y.detach().double().cpu().numpy()
    # D^T D for the second-difference operator D (T-2, T): a symmetric band of half-width 2
    d0 = np.full(T, 6.0)
    d0[[0, -1]] = 1.0
    d0[[1, -2]] = 5.0
    d1 = np.full(T - 1, -4.0)
    d1[[0, -1]] = -2.0
    ab = np.zeros((3, T))
    ab[0, 2:] = smooth
    ab[1, 1:] = smooth * d1
    ab[2] = w + smooth * d0
    x = solveh_banded(ab, w * yy, check_finite=False)
    return torch.as_tensor(x, dtype=y.dtype, device=y.device)


def continuous_angle(raw: Tensor, sensitivity: Tensor, lo: Tensor, hi: Tensor, smooth: float) -> Tensor:
    """A joint angle over time without jumps: nearest reachable (:func:`gap_clamp`), weighted
    by how well the pose defines it (``sensitivity``: squared displacement per radian, e.g.
    ``cos^2`` of the roll for the shoulder pitch), smoothed where it is ill-defined
    (:func:`smooth_over_time`), within ``[lo, hi]``.  ``smooth = 0``: :func:`continuous_clamp`.

    Parameters
    ----------
    raw, sensitivity : Tensor, shape (T,)
    lo, hi : Tensor, shape ()
    smooth : float

    Returns
    -------
    Tensor, shape (T,)
    """
    if smooth <= 0 or raw.shape[0] < 2:
        return continuous_clamp(raw, lo, hi)
    value, conf = gap_clamp(raw, lo, hi)
    return smooth_over_time(value, sensitivity * conf ** 2, smooth).clamp(lo, hi)


# =============================================================================================
# torso frame (Fig. 6) and scaling to the robot
# =============================================================================================
def torso_frame(
    positions: Tensor,
    *,
    root: int,
    neck: int,
    shoulders: Tuple[int, int],
    hips: Tuple[int, int],
) -> Tensor:
    """Torso frame per frame from the torso joints (the planes of the paper's Fig. 6).

    Parameters
    ----------
    positions : Tensor, shape (T, J, 3)
        Joint positions in any right-handed frame.
    root, neck : int
        Indices of the root and neck joints.
    shoulders, hips : (int, int)
        Indices of the (left, right) shoulders and hips.

    Returns
    -------
    R : Tensor, shape (T, 3, 3)
        Columns: forward (normal of ``Plane_torso``, fitted by least squares to the six torso
        joints), left (normal of ``Plane_vertical``), up (``v(root, neck)`` within
        ``Plane_torso``, normal of ``Plane_horizontal``), in the input coordinates.
    """
    idx = [shoulders[0], shoulders[1], neck, root, hips[0], hips[1]]
    pts = positions[:, idx]  # (T, 6, 3)
    c = pts - pts.mean(dim=1, keepdim=True)
    cov = c.transpose(1, 2) @ c  # (T, 3, 3)
    evals, evecs = torch.linalg.eigh(cov.double())
    normal = evecs[..., 0].to(positions.dtype)  # smallest eigenvalue: plane normal
    left_hint = (positions[:, shoulders[0]] - positions[:, shoulders[1]]) + (
        positions[:, hips[0]] - positions[:, hips[1]]
    )
    up = positions[:, neck] - positions[:, root]
    fwd_hint = torch.cross(left_hint, up, dim=-1)
    # a degenerate fit (collinear joints) falls back on the cross product of the hints
    degenerate = (evals[..., 1] < 1e-6 * evals[..., 2].clamp_min(1e-30)).unsqueeze(-1)
    normal = torch.where(degenerate, unit(fwd_hint), normal)
    sign = torch.where((normal * fwd_hint).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(normal.dtype)
    fwd = unit(normal * sign)
    up = unit(up - (up * fwd).sum(-1, keepdim=True) * fwd)
    left = torch.cross(up, fwd, dim=-1)
    return torch.stack([fwd, left, up], dim=-1)


def scale_to_lengths(
    positions: Tensor,
    parents: Sequence[int],
    lengths: Tensor,
    fixed: Tensor,
    fixed_mask: Tensor,
    rest_dirs: Tensor,
) -> Tensor:
    """Rebuild a skeleton with given bone lengths, keeping the bone directions.

    Parameters
    ----------
    positions : Tensor, shape (T, J, 3)
        Joint positions (torso frame).
    parents : sequence of int, length J
        Parent of each joint (``-1`` for the root); parents come before children.
    lengths : Tensor, shape (J,)
        Length of the bone from each joint's parent (ignored for fixed joints).
    fixed : Tensor, shape (J, 3)
        Positions of the joints that are rigid on the robot (torso joints).
    fixed_mask : Tensor of bool, shape (J,)
        Which joints take their position from ``fixed``.
    rest_dirs : Tensor, shape (J, 3)
        Unit bone directions used where a bone has zero length in ``positions``.

    Returns
    -------
    Tensor, shape (T, J, 3)
    """
    T, J, _ = positions.shape
    out: List[Optional[Tensor]] = [None] * J
    for j in range(J):
        if bool(fixed_mask[j]) or parents[j] < 0:
            out[j] = fixed[j].expand(T, 3)
            continue
        p = parents[j]
        v = positions[:, j] - positions[:, p]
        n = v.norm(dim=-1, keepdim=True)
        d = torch.where(n > 1e-9, v / n.clamp_min(1e-9), rest_dirs[j].expand(T, 3))
        out[j] = out[p] + lengths[j] * d
    return torch.stack(out, dim=1)


# =============================================================================================
# geometric mapping (Eqs. 10-11)
# =============================================================================================
def arm_angles(
    upper: Tensor,
    fore: Tensor,
    *,
    side: float,
    elbow_offset_angle: float,
    limits: Dict[str, Tuple[Tensor, Tensor]],
    yaw_eps: float = 0.02,
    smooth: float = 0.0,
) -> Tuple[Tensor, Tensor, Tensor, Tensor]:
    """ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll of one arm (Eq. 10), clamped to limits.

    NAO's arm: ``R = Ry(SP) Rz(SR)`` at the shoulder, the elbow at ``(0.105, ±0.015, 0)`` in
    that frame, then ``Rx(EY) Rz(ER)`` at the elbow and the forearm along x.

    Parameters
    ----------
    upper, fore : Tensor, shape (T, 3)
        Directions shoulder -> elbow and elbow -> wrist in the torso frame.
    side : float
        +1 for the left arm, -1 for the right.
    elbow_offset_angle : float
        ``atan2(±0.015, 0.105)``: the angle of the shoulder-elbow line in the bicep frame.
    limits : dict
        ``"ShoulderPitch"`` etc. -> (lower, upper) tensors for this side.
    yaw_eps : float
        Near a straight arm (elbow roll -> 0) the elbow yaw is undefined; it is blended
        smoothly towards 0 within ``sin|ElbowRoll| ~ yaw_eps`` (bias ``~(yaw_eps / sin|ER|)^2``
        elsewhere).  Not used with ``smooth > 0``.
    smooth : float
        0: every frame on its own (angles leaving their range across +-pi are clamped at the
        limit they left by).  > 0: the frames form a time sequence, and the shoulder pitch and
        elbow yaw are made continuous with :func:`continuous_angle`: weighted by how well the
        pose defines them (the pitch by ``cos^2`` of the arm's roll, undefined for an arm held
        sideways; the yaw by ``sin^2`` of the elbow roll, undefined for a straight arm), held
        (interpolated) where they are not, and kept at the nearest limit, continuously, where
        the arm leaves NAO's range.

    Returns
    -------
    SP, SR, EY, ER : Tensor, each shape (T,)
    """
    u, f = unit(upper), unit(fore)
    sr_plus = torch.asin(u[:, 1].clamp(-1.0, 1.0))
    sp_raw = torch.atan2(-u[:, 2], u[:, 0] + 1e-12)
    sp = continuous_angle(sp_raw, u[:, 0] ** 2 + u[:, 2] ** 2, *limits["ShoulderPitch"], smooth)
    sr = (sr_plus - elbow_offset_angle).clamp(*limits["ShoulderRoll"])
    # forearm in the bicep frame (after the clamped shoulder)
    b = _mtv(rot_y(sp) @ rot_z(sr), f)
    er_mag = torch.acos(b[:, 0].clamp(-1.0, 1.0))
    # (b_y, b_z) = sin(ER) (cos EY, sin EY); left ER < 0, right ER > 0
    s = -side
    byz = torch.sqrt(b[:, 1] ** 2 + b[:, 2] ** 2)
    er = (s * er_mag).clamp(*limits["ElbowRoll"])
    if smooth > 0 and b.shape[0] > 1:
        ey = continuous_angle(torch.atan2(s * b[:, 2], s * b[:, 1]), byz ** 2, *limits["ElbowYaw"], smooth)
    else:
        ey = torch.atan2(s * b[:, 2], s * b[:, 1] + yaw_eps ** 2 / (byz + yaw_eps))
        ey = continuous_clamp(ey, *limits["ElbowYaw"])
    return sp, sr, ey, er


def leg_angles(
    thigh: Tensor,
    shank: Tensor,
    *,
    limits: Dict[str, Tuple[Tensor, Tensor]],
    roll_blend: float = 0.02,
    smooth: float = 0.0,
) -> Tuple[Tensor, Tensor, Tensor]:
    """HipRoll, HipPitch, KneePitch of one leg (Eq. 11) with HipYawPitch = 0, clamped.

    NAO's leg: ``Rx(HR) Ry(HP)`` at the hip, the knee 0.1 below it, ``Ry(KP)`` at the knee.

    Parameters
    ----------
    thigh, shank : Tensor, shape (T, 3)
        Directions hip -> knee and knee -> ankle in the torso frame.
    limits : dict
        ``"HipRoll"``, ``"HipPitch"``, ``"KneePitch"`` -> (lower, upper) tensors.
    roll_blend : float
        Regularises the hip roll of a thigh lifted near the horizontal (0: exact inverse).
    smooth : float
        > 0: the hip pitch is made continuous over time (:func:`continuous_angle`), e.g. a
        thigh lifted beyond its range stays at the nearer limit without switching limits.

    Returns
    -------
    HR, HP, KP : Tensor, each shape (T,)
    """
    d, s = unit(thigh), unit(shank)
    # d = (-sin HP, sin HR cos HP, -cos HR cos HP), so tan HR = d_y / -d_z exactly; the roll is
    # singular for a thigh lifted to the horizontal (d_z -> 0), where it tends to the angle
    # between the thigh and Plane_vertical, asin(d_y), through the small ``roll_blend`` term
    hr = torch.atan2(d[:, 1], torch.sqrt(d[:, 2] ** 2 + roll_blend * d[:, 0] ** 2) + 1e-12)
    hr = hr.clamp(*limits["HipRoll"])
    # the pitch from the thigh with the roll undone: (-sin HP, ., -cos HP); a thigh above the
    # horizontal gives |HP| > pi/2, clamped to the limit on the side it came from
    dr = _mtv(rot_x(hr), d)
    hp = continuous_angle(torch.atan2(-dr[:, 0], -dr[:, 2]), torch.ones_like(dr[:, 0]), *limits["HipPitch"], smooth)
    kp = torch.acos((d * s).sum(-1).clamp(-1.0, 1.0)).clamp(*limits["KneePitch"])
    return hr, hp, kp


def ankle_angles(
    R_tibia: Tensor,
    up: Tensor,
    *,
    limits: Dict[str, Tuple[Tensor, Tensor]],
) -> Tuple[Tensor, Tensor]:
    """AnklePitch and AnkleRoll that make the sole normal point along ``up``.

    The ankle is ``Ry(AP) Rx(AR)`` after the tibia; its z axis is ``(sin AP cos AR, -sin AR,
    cos AP cos AR)`` in the tibia frame, so it reaches any direction ``v = R_tibia^T up``.

    Parameters
    ----------
    R_tibia : Tensor, shape (T, 3, 3)
        Orientation of the tibia frame (after the knee) in the torso frame.
    up : Tensor, shape (T, 3)
        Desired sole normal in the torso frame (the ground's up, or the torso's z).
    limits : dict
        ``"AnklePitch"``, ``"AnkleRoll"`` -> (lower, upper) tensors.

    Returns
    -------
    AP, AR : Tensor, each shape (T,)
    """
    v = unit(_mtv(R_tibia, up))
    ar = (-torch.asin(v[:, 1].clamp(-1.0, 1.0))).clamp(*limits["AnkleRoll"])
    ap = torch.atan2(v[:, 0], v[:, 2]).clamp(*limits["AnklePitch"])
    return ap, ar


def head_angles(neck_head: Tensor, *, limits: Dict[str, Tuple[Tensor, Tensor]]) -> Tuple[Tensor, Tensor]:
    """HeadYaw (0) and HeadPitch (angle of ``v(neck, head)`` in the sagittal plane), clamped.

    Parameters
    ----------
    neck_head : Tensor, shape (T, 3)
        Direction neck -> head in the torso frame.

    Returns
    -------
    HY, HP : Tensor, each shape (T,)
    """
    h = unit(neck_head)
    hp = torch.atan2(h[:, 0], h[:, 2]).clamp(*limits["HeadPitch"])
    hy = torch.zeros_like(hp).clamp(*limits["HeadYaw"])
    return hy, hp


# =============================================================================================
# refinement
# =============================================================================================
@dataclass
class IKReport:
    """What one refinement did.  Errors are Euclidean keypoint distances in metres.

    Attributes
    ----------
    error_before_mean, error_before_max : float
        Keypoint error of the warm start (the geometric solution).
    error_after_mean, error_after_max : float
        Keypoint error after refinement.
    violations_before, violations_after : int
        Joint values outside their limits (count over frames and joints), before and after.
    iterations : int
        Gauss-Newton iterations run.
    seconds : float
        Wall time of the refinement.
    per_keypoint_after : dict
        Mean error per keypoint after refinement.
    keypoints : list of str
        The keypoints the error is measured on.
    frames : int
        Number of frames.
    """

    error_before_mean: float
    error_before_max: float
    error_after_mean: float
    error_after_max: float
    violations_before: int
    violations_after: int
    iterations: int
    seconds: float
    per_keypoint_after: Dict[str, float] = field(default_factory=dict)
    keypoints: List[str] = field(default_factory=list)
    frames: int = 0

    def to_dict(self) -> Dict[str, object]:
        """Plain-Python view (for ``metrics.json``)."""
        return asdict(self)


class KeypointRefiner:
    """Batched projected Gauss-Newton over joint angles, for a pytorch-kinematics chain.

    Parameters
    ----------
    chain : pytorch_kinematics.Chain
        The robot; joint values are given in ``chain.get_joint_parameter_names()`` order.
    keypoint_frames : sequence of str
        Frame (link) of each keypoint, length K.
    keypoint_offsets : Tensor, shape (K, 3)
        Keypoint position in its link's frame.
    keypoint_joints : sequence of sequence of str
        For each keypoint, the revolute joints that move it.
    free : sequence of str
        Independent joints to optimise (n_free).
    coupled : dict
        ``follower -> leader`` (equal values, e.g. RHipYawPitch -> LHipYawPitch); the leader must
        be free.
    lower, upper : Tensor, shape (n_free,)
        Limits of the free joints.
    """

    def __init__(
        self,
        chain,
        keypoint_frames: Sequence[str],
        keypoint_offsets: Tensor,
        keypoint_joints: Sequence[Sequence[str]],
        free: Sequence[str],
        coupled: Dict[str, str],
        lower: Tensor,
        upper: Tensor,
    ) -> None:
        self.chain = chain
        dtype, device = lower.dtype, lower.device
        names = list(chain.get_joint_parameter_names())
        self.names = names
        self.free = list(free)
        followers = [f for f, lead in coupled.items() if lead in self.free]
        dofs = self.free + followers  # joints whose columns are computed
        self.dof_param = torch.tensor([names.index(n) for n in dofs], device=device)
        self.free_param = torch.tensor([names.index(n) for n in self.free], device=device)
        # joint -> frame index it moves (the joint's child frame)
        f2i = chain.frame_to_idx
        frame_of = {chain.find_frame(f).joint.name: i for f, i in f2i.items()}
        self.dof_frame = torch.tensor([frame_of[n] for n in dofs], device=device)
        axes = chain.axes.to(dtype=dtype, device=device)
        self.dof_axis = axes[torch.tensor([names.index(n) for n in dofs], device=device)]  # (D, 3)
        self.kp_frame = torch.tensor([f2i[f] for f in keypoint_frames], device=device)
        self.kp_offset = keypoint_offsets.to(dtype=dtype, device=device)
        K, D = len(keypoint_frames), len(dofs)
        mask = torch.zeros(K, D, dtype=dtype, device=device)
        for k, js in enumerate(keypoint_joints):
            for d, n in enumerate(dofs):
                if n in js:
                    mask[k, d] = 1.0
        self.mask = mask
        # dofs -> free (selection with the coupling): J_free = J_dof @ S, shape (D, n_free)
        S = torch.zeros(D, len(self.free), dtype=dtype, device=device)
        for d, n in enumerate(dofs):
            S[d, self.free.index(coupled.get(n, n) if n in followers else n)] = 1.0
        self.S = S
        self.follow_param = torch.tensor([names.index(f) for f in followers], device=device, dtype=torch.long)
        self.lead_free = torch.tensor([self.free.index(coupled[f]) for f in followers], device=device, dtype=torch.long)
        self.lower, self.upper = lower, upper
        self.dtype, self.device = dtype, device

    # ------------------------------------------------------------------------------------------
    def set_free(self, q: Tensor, x: Tensor) -> Tensor:
        """``q`` (B, n_params) with the free joints set to ``x`` (B, n_free) and followers coupled."""
        q = q.clone()
        q[:, self.free_param] = x
        if len(self.follow_param):
            q[:, self.follow_param] = x[:, self.lead_free]
        return q

    def keypoints(self, T_all: Tensor) -> Tensor:
        """Keypoint positions from the chain's transforms (F, B, 4, 4): shape (B, K, 3)."""
        Tk = T_all[self.kp_frame]  # (K, B, 4, 4)
        p = (Tk[..., :3, :3] @ self.kp_offset[:, None, :, None]).squeeze(-1) + Tk[..., :3, 3]
        return p.transpose(0, 1)

    def jacobian(self, T_all: Tensor, p: Tensor) -> Tensor:
        """Jacobian of the keypoints w.r.t. the free joints, shape (B, K*3, n_free).

        Column of a revolute joint with world axis ``a`` and origin ``o``: ``a x (p - o)``.
        """
        Td = T_all[self.dof_frame]  # (D, B, 4, 4)
        a = (Td[..., :3, :3] @ self.dof_axis[:, None, :, None]).squeeze(-1)  # (D, B, 3)
        o = Td[..., :3, 3]  # (D, B, 3)
        pk = p.transpose(0, 1)  # (K, B, 3)
        cols = torch.cross(a[None].expand(pk.shape[0], -1, -1, -1), pk[:, None] - o[None], dim=-1)  # (K, D, B, 3)
        cols = cols * self.mask[:, :, None, None]
        B = p.shape[0]
        J = cols.permute(2, 0, 3, 1).reshape(B, -1, cols.shape[1])  # (B, K*3, D)
        return J @ self.S

    def run(
        self,
        q0: Tensor,
        targets: Tensor,
        *,
        weights: Tensor,
        iterations: int = 12,
        smooth_weight: float = 1e-4,
        prior_weight: float = 1e-6,
        damping: float = 1e-5,
        tol: float = 1e-7,
        exact: bool = False,
        max_step: Optional[float] = None,
        max_jump: Optional[float] = None,
    ) -> Tuple[Tensor, int]:
        """Refine all frames at once.

        Minimises, over the free joints ``x_t`` (within limits),
        ``sum_t sum_k w_k |p_k(x_t) - target_tk|^2 + smooth_weight sum_t |x_{t+1} - x_t|^2
        + prior_weight sum_t |x_t - x0_t|^2``.

        Parameters
        ----------
        q0 : Tensor, shape (B, n_params)
            Warm start in the chain's joint order (also the prior); non-free joints are kept.
        targets : Tensor, shape (B, K, 3)
            Keypoint targets in the chain's base frame.
        weights : Tensor, shape (K,)
            Per-keypoint weights.
        iterations : int
            Maximum Gauss-Newton iterations.
        smooth_weight, prior_weight, damping : float
            Weights of the smoothness and prior terms (per rad^2, relative to m^2) and the
            Levenberg-Marquardt damping.
        tol : float
            Stop when the largest step is below this many radians.
        exact : bool
            Solve each Gauss-Newton step with the smoothness coupling of all frames at once
            (one banded solve of the block-tridiagonal normal equations, LAPACK ``pbsv``), so
            a frame cannot step into another branch than its neighbours; False: block Jacobi
            (each frame with its neighbours held at their current values).
        max_step : float, optional
            Trust region for a time sequence (``smooth_weight > 0``): a frame's step is scaled
            down so no joint moves more than this many radians in one iteration, so a frame
            does not leap into another branch (None: no limit).
        max_jump : float, optional
            With ``exact``: where a joint still changes by more than this many radians between
            two frames (e.g. the arm switching from one pitch limit to the other as the target
            passes behind the back), the smoothness weight of that pair of frames is raised
            (x4 per iteration, up to 1e4 x), so the change is spread over the frames around it:
            the solution degrades continuously instead of jumping (None: uniform weight).

        Returns
        -------
        q : Tensor, shape (B, n_params)
            Refined joint values (free joints within limits, followers coupled).
        iterations : int
            Iterations run.
        """
        B = q0.shape[0]
        n = len(self.free)
        x0 = q0[:, self.free_param].clamp(self.lower, self.upper)
        x = x0.clone()
        q = self.set_free(q0, x)
        w3 = weights.to(self.dtype).repeat_interleave(3)  # (K*3,)
        eye = torch.eye(n, dtype=self.dtype, device=self.device)
        # per-frame diagonal of the smoothness term: 1 neighbour at the ends, 2 inside
        nb = torch.full((B, 1), 2.0, dtype=self.dtype, device=self.device)
        if B > 0:
            nb[0] = 1.0
            nb[-1] = 1.0
        if B == 1:
            nb[0] = 0.0
        with _one_blas_thread(exact and smooth_weight > 0 and B > 1):
            return self._iterate(q, x, x0, targets, w3, eye, nb, iterations, smooth_weight, prior_weight, damping,
                                 tol, exact, max_step, max_jump)

    def _iterate(self, q, x, x0, targets, w3, eye, nb, iterations, smooth_weight, prior_weight, damping, tol,
                 exact, max_step, max_jump):
        B = q.shape[0]
        it = 0
        coupled = exact and smooth_weight > 0 and B > 1
        # per pair of neighbouring frames: the smoothness weight (raised where a jump remains)
        mu = torch.full((max(B - 1, 0), 1), float(smooth_weight), dtype=self.dtype, device=self.device)
        for it in range(1, iterations + 1):
            T_all = self.chain.forward_kinematics_tensor(q)
            p = self.keypoints(T_all)
            r = (p - targets).reshape(B, -1)  # (B, K*3)
            J = self.jacobian(T_all, p)  # (B, K*3, n)
            Jw = J * w3[None, :, None]
            H = Jw.transpose(1, 2) @ J  # (B, n, n)
            g = (Jw.transpose(1, 2) @ r.unsqueeze(-1)).squeeze(-1)  # (B, n)
            if coupled:
                dx = x[1:] - x[:-1]
                lap = torch.zeros_like(x)
                lap[1:] += mu * dx
                lap[:-1] -= mu * dx
                g = g + lap
                snb = torch.zeros_like(nb)
                snb[1:] += mu
                snb[:-1] += mu
                diag = snb + prior_weight + damping
            elif smooth_weight > 0 and B > 1:
                lap = torch.zeros_like(x)
                lap[1:] += x[1:] - x[:-1]
                lap[:-1] += x[:-1] - x[1:]
                g = g + smooth_weight * lap
                diag = (smooth_weight * nb + prior_weight + damping)  # (B, 1)
            else:
                diag = (smooth_weight * nb + prior_weight + damping)
            g = g + prior_weight * (x - x0)
            H = H + diag[:, :, None] * eye
            # projected Newton: joints at a limit that the gradient pushes outwards are held
            # there, and the step is solved for the others
            tight = 1e-6
            active = ((x <= self.lower + tight) & (g > 0)) | ((x >= self.upper - tight) & (g < 0))
            m = (~active).to(self.dtype)
            H = H * (m[:, :, None] * m[:, None, :]) + torch.diag_embed(1.0 - m)
            g = g * m
            if coupled:
                step = -_block_tridiagonal_solve(H, g, m, mu[:, 0])
            else:
                step = -torch.linalg.solve(H, g.unsqueeze(-1)).squeeze(-1)
            if max_step is not None and max_step > 0 and smooth_weight > 0 and B > 1:
                big = step.abs().amax(dim=1, keepdim=True)
                step = step * (max_step / big.clamp_min(max_step))
            x = torch.minimum(torch.maximum(x + step, self.lower), self.upper)
            q = self.set_free(q, x)
            if coupled and max_jump is not None and max_jump > 0:
                jump = (x[1:] - x[:-1]).abs().amax(dim=1, keepdim=True) > max_jump
                if bool(jump.any()):
                    mu = torch.where(jump, (4.0 * mu).clamp_max(1e4 * smooth_weight), mu)
                    continue
            if float(step.abs().max()) < tol:
                break
        return q, it


_BLAS = None


class _one_blas_thread:
    """Context: BLAS/LAPACK on one thread (a banded solve of this size is ~10x slower threaded)."""

    def __init__(self, active: bool) -> None:
        self.active = active
        self._ctx = None

    def __enter__(self):
        global _BLAS
        if self.active:
            try:
                from threadpoolctl import ThreadpoolController

                if _BLAS is None:
                    _BLAS = ThreadpoolController()
                self._ctx = _BLAS.limit(limits=1, user_api="blas")
                self._ctx.__enter__()
            except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
                self._ctx = None
        return self

    def __exit__(self, *exc) -> None:
        if self._ctx is not None:
            self._ctx.__exit__(*exc)


_BAND_CACHE: Dict[Tuple[int, int], Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}


def _block_tridiagonal_solve(H: Tensor, g: Tensor, m: Tensor, smooth) -> Tensor:
    """Solve the Gauss-Newton system of all frames with the smoothness coupling.

    The matrix is block tridiagonal: ``H[b]`` (already holding the smoothness diagonal) on the
    diagonal and ``-smooth * I`` (masked by the free joints ``m``) between neighbouring frames.
    Ordered frame by frame, it is a symmetric band matrix of half-bandwidth ``n``.

    Parameters
    ----------
    H : Tensor, shape (B, n, n)
    g : Tensor, shape (B, n)
    m : Tensor, shape (B, n)
        1 for joints that move this iteration, 0 for joints held at a limit.
    smooth : float or Tensor of shape (B - 1,)
        Weight of each pair of neighbouring frames.

    Returns
    -------
    Tensor, shape (B, n)
        ``A^{-1} g``.
    """
    from scipy.linalg import solveh_banded

    B, n = g.shape
    key = (B, n)
    if key not in _BAND_CACHE:
        r, c = np.triu_indices(n)
        rows = np.broadcast_to(n + r - c, (B, r.size))
        cols = np.arange(B)[:, None] * n + c[None, :]
        _BAND_CACHE[key] = (r, c, rows, cols)
    r, c, rows, cols = _BAND_CACHE[key]
    Hn = H.detach().double().cpu().numpy()
    mn = m.detach().double().cpu().numpy()
    ab = np.zeros((n + 1, B * n))
    ab[rows, cols] = Hn[:, r, c]
    sm = np.asarray(smooth.detach().double().cpu().numpy() if isinstance(smooth, Tensor) else smooth, dtype=np.float64)
    sm = np.broadcast_to(sm.reshape(-1, 1) if sm.ndim else sm, (B - 1, 1))
    ab[0, n:] = (-sm * mn[:-1] * mn[1:]).reshape(-1)
    x = solveh_banded(ab, g.detach().double().cpu().numpy().reshape(-1), check_finite=False)
    return torch.as_tensor(x.reshape(B, n), dtype=g.dtype, device=g.device)
