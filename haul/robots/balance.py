"""Balance of a standing NAO: centre of mass, support polygon, legs planted on the ground.

* :class:`MassModel` -- the centre of mass of the robot (published link masses and centres of
  mass of :mod:`haul.robots.nao_description`) from the chain's link transforms.
* :func:`support_check` -- for joint angles alone: which feet carry the robot (the lower sole
  is the ground; the other one supports too when it lies flat within 5 mm of it), the support
  polygon (convex hull of the supporting soles, :data:`FOOT` each) and the signed distance of
  the CoM's ground projection to its edges (the *margin*, metres, positive inside).
* :func:`plant` -- the lower-body adaptation: the human's torso tilt and leg compression are
  kept, the feet stay planted at a fixed stance (soles flat, :data:`STANCE_Y` apart from the
  midline), the legs follow from an analytic 5-DOF leg IK (HipYawPitch 0), and the torso is
  shifted horizontally until the CoM projects onto the centre of the support region.  Where
  the human stands on one foot (one ankle clearly above the other) the robot stands on the
  corresponding foot: the CoM is moved over it first, then the swing leg follows the human's
  leg (blended in and out, kept above the ground).  Motions the robot cannot perform get a
  documented adaptation and a flag: feet that change place without a step (jumps, hops,
  locomotion) keep the stance; a torso lying (tilted beyond :data:`LYING_TILT_DEG`) is played
  upper-body only, torso upright, legs in the stance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np
import torch

from haul.robots import ik as _ik
from haul.robots import nao_description as desc
from haul.skeleton.models import SHARED

Tensor = torch.Tensor

#: Sole rectangle in the sole frame (metres): x from heel to toe, y half-width (haul's foot model).
FOOT = (-0.06, 0.10, 0.044)
#: Stance: soles at y = +-STANCE_Y under the hips, x = 0.
STANCE_Y = 0.05
#: Torso tilt (deg from vertical) beyond which a pose counts as lying.
LYING_TILT_DEG = 60.0
#: Largest torso tilt played with the feet planted (deg); more is scaled down.
MAX_TILT_DEG = 35.0
#: One human ankle above the other by this much (body heights) = standing on the lower foot.
LIFT_THRESHOLD = 0.04
#: Feet whose horizontal offset changes by more than this (body heights) moved without a step.
FOOT_MOVE_THRESHOLD = 0.12
#: A lifted sole keeps at least this height over the ground at every keyframe (metres), so the
#: interpolation between keyframes does not graze it.
SWING_CLEARANCE = 0.02
THIGH, TIBIA = 0.100, 0.1029
SOLE = desc.DIMENSIONS["sole"][2]  # -0.04511


class MassModel:
    """Centre of mass of the robot from a pytorch-kinematics chain's link transforms."""

    def __init__(self, robot) -> None:
        idx, m, c = [], [], []
        for link, i in robot.chain.frame_to_idx.items():
            mass, com, _ = desc.link_mass_properties(link)
            if mass > 0:
                idx.append(i)
                m.append(mass)
                c.append(com)
        self.frame_idx = torch.tensor(idx, dtype=torch.long, device=robot.device)
        self.mass = torch.tensor(m, dtype=robot.dtype, device=robot.device)
        self.com_local = torch.tensor(np.asarray(c), dtype=robot.dtype, device=robot.device)
        self.total = float(self.mass.sum())

    def com(self, T_all: Tensor) -> Tensor:
        """CoM in the torso frame, shape (B, 3), from transforms (F, B, 4, 4)."""
        Tk = T_all[self.frame_idx]  # (L, B, 4, 4)
        p = (Tk[..., :3, :3] @ self.com_local[:, None, :, None]).squeeze(-1) + Tk[..., :3, 3]
        return (self.mass[:, None, None] * p).sum(0) / self.total


def _corners() -> np.ndarray:
    x0, x1, hw = FOOT
    return np.array([[x0, -hw, 0, 1], [x0, hw, 0, 1], [x1, -hw, 0, 1], [x1, hw, 0, 1]], dtype=np.float64)


def polygon_margin(points: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Signed distance (positive inside) of ``p`` to the convex hull of ``points``, per frame.

    Parameters
    ----------
    points : ndarray, shape (T, N, 2)
        Polygon vertices (any order; repeated points are fine).
    p : ndarray, shape (T, 2)

    Returns
    -------
    ndarray, shape (T,)
        The distance to the nearest hull edge, positive when ``p`` is inside.
    """
    T, N, _ = points.shape
    i, j = np.nonzero(~np.eye(N, dtype=bool))
    a, b = points[:, i], points[:, j]  # (T, E, 2)
    e = b - a
    L = np.linalg.norm(e, axis=-1)
    rel = points[:, None, :, :] - a[:, :, None, :]  # (T, E, N, 2)
    cr = e[:, :, None, 0] * rel[..., 1] - e[:, :, None, 1] * rel[..., 0]
    hull = (cr >= -1e-12 * np.maximum(L[..., None], 1e-12)).all(-1) & (L > 1e-9)  # all on the left
    q = p[:, None, :] - a
    d = (e[..., 0] * q[..., 1] - e[..., 1] * q[..., 0]) / np.maximum(L, 1e-12)
    return np.where(hull, d, np.inf).min(axis=1)


@dataclass
class SupportReport:
    """Per-frame support of joint angles: ``margin`` (T,) metres and ``support`` (T,) labels."""

    margin: np.ndarray
    support: List[str]

    def summary(self) -> Dict[str, object]:
        m = self.margin
        return {"com_margin_min_m": float(m.min()) if len(m) else None,
                "frames_double_support": int(sum(s == "double" for s in self.support)),
                "frames_single_support": int(sum(s in ("left", "right") for s in self.support))}


def support_check(robot, q, *, mass: Optional[MassModel] = None, flat_tol: float = 0.005,
                  stance: Optional[List[str]] = None) -> SupportReport:
    """CoM margin over the support polygon for joint angles ``q`` (T, n) alone.

    ``stance`` (per frame ``left``/``right``/``double``, e.g. the plan of :func:`plant`) names
    the foot that is the ground (``double``: the left one); without it the ground is the sole
    plane the other sole lies highest above.  The other sole supports too when all its corners
    are within ``flat_tol`` of that plane; a sole below the ground by more than ``flat_tol``
    gives a negative margin (the depth).
    """
    mass = mass or MassModel(robot)
    with torch.no_grad():
        T_all = robot._fk(robot.to_params(q))
        com = mass.com(T_all).double().cpu().numpy()
    f2i = robot.chain.frame_to_idx
    S = {s: T_all[f2i[f"{s}_sole"]].double().cpu().numpy() for s in ("l", "r")}
    inv = {s: np.linalg.inv(S[s]) for s in S}
    C = _corners()
    h_r_in_l = (inv["l"] @ S["r"] @ C.T)[:, 2].min(axis=1)  # lowest right-sole corner over the left sole plane
    h_l_in_r = (inv["r"] @ S["l"] @ C.T)[:, 2].min(axis=1)
    if stance is None:
        ground_r = h_l_in_r > h_r_in_l  # the ground is the sole the other one lies highest above
    else:
        if len(stance) != len(com):
            raise ValueError(f"stance: one label per frame expected ({len(com)}), got {len(stance)}")
        ground_r = np.array([s == "right" for s in stance])
    below = np.where(ground_r, h_l_in_r, h_r_in_l)  # the other sole's lowest corner over the ground
    G = np.where(ground_r[:, None, None], inv["r"], inv["l"])
    O = np.where(ground_r[:, None, None], S["l"], S["r"])
    oc = G @ O @ C.T  # (T, 4, 4): the other sole's corners in the ground frame
    both = np.abs(oc[:, 2]).max(axis=1) < flat_tol
    c = (G @ np.concatenate([com, np.ones((len(com), 1))], axis=1)[:, :, None])[:, :2, 0]
    own = np.broadcast_to(C[None, :, :2], (len(com), 4, 2))
    other = np.where(both[:, None, None], oc[:, :2].transpose(0, 2, 1), own)  # single support: repeats
    margins = polygon_margin(np.concatenate([own, other], axis=1), c)
    margins = np.where(below < -flat_tol, np.minimum(margins, below), margins)  # a sole under the ground
    labels = ["double" if b else ("right" if g else "left") for b, g in zip(both, ground_r)]
    return SupportReport(margins, labels)


# =============================================================================================
# planted legs
# =============================================================================================
def leg_ik(hip: Tensor, ankle: Tensor, up: Tensor, lo: Dict[str, Tensor], hi: Dict[str, Tensor]):
    """Analytic leg IK (HipYawPitch 0): angles that put the ankle at ``ankle`` with a flat sole.

    Parameters
    ----------
    hip, ankle : Tensor, shape (B, 3)
        Hip joint centre and ankle target in the torso frame.
    up : Tensor, shape (B, 3)
        Sole normal (the ground's up) in the torso frame.
    lo, hi : dict
        Limits by stem (``HipRoll``, ``HipPitch``, ``KneePitch``, ``AnklePitch``, ``AnkleRoll``).

    Returns
    -------
    dict stem -> Tensor (B,), clamped into the limits
    """
    d = ankle - hip
    L = d.norm(dim=-1).clamp(1e-6, THIGH + TIBIA - 1e-6)
    ck = ((L ** 2 - THIGH ** 2 - TIBIA ** 2) / (2 * THIGH * TIBIA)).clamp(-1.0, 1.0)
    kp = torch.acos(ck)
    hr = torch.atan2(d[:, 1], -d[:, 2])
    dz = -torch.sin(hr) * d[:, 1] + torch.cos(hr) * d[:, 2]
    wx, wz = -TIBIA * torch.sin(kp), -THIGH - TIBIA * torch.cos(kp)
    hp = torch.atan2(d[:, 0], dz) - torch.atan2(wx, wz)
    hp = torch.remainder(hp + math.pi, 2 * math.pi) - math.pi
    out = {"HipRoll": hr, "HipPitch": hp, "KneePitch": kp}
    out = {k: v.clamp(lo[k], hi[k]) for k, v in out.items()}
    R_tib = _ik.rot_x(out["HipRoll"]) @ _ik.rot_y(out["HipPitch"] + out["KneePitch"])
    ap, ar = _ik.ankle_angles(R_tib, up, limits={k: (lo[k], hi[k]) for k in ("AnklePitch", "AnkleRoll")})
    out["AnklePitch"], out["AnkleRoll"] = ap, ar
    return out


def _tilt_rotation(R: Tensor, max_tilt: float) -> Tuple[Tensor, Tensor]:
    """Torso orientation in a heading-aligned world (yaw removed), tilt capped; and the tilt (rad)."""
    left = R[:, :, 1]
    psi = torch.atan2(-left[:, 0], left[:, 1])
    Rw = _ik.rot_z(-psi) @ R
    up = Rw[:, :, 2]
    tilt = torch.acos(up[:, 2].clamp(-1.0, 1.0))
    axis = torch.cross(torch.tensor([0.0, 0.0, 1.0], dtype=R.dtype).expand_as(up), up, dim=-1)
    n = axis.norm(dim=-1, keepdim=True)
    capped = tilt.clamp(max=max_tilt)
    # rotate back by the excess tilt about the same axis (Rodrigues)
    k = axis / n.clamp_min(1e-9)
    ang = (capped - tilt)[:, None, None]
    K = torch.zeros(R.shape[0], 3, 3, dtype=R.dtype)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 0] = -k[:, 2], k[:, 1], k[:, 2]
    K[:, 1, 2], K[:, 2, 0], K[:, 2, 1] = -k[:, 0], -k[:, 1], k[:, 0]
    Rot = torch.eye(3, dtype=R.dtype) + torch.sin(ang) * K + (1 - torch.cos(ang)) * (K @ K)
    return Rot @ Rw, tilt


def _ramp_targets(single: np.ndarray, side: np.ndarray, k: int) -> np.ndarray:
    """CoM target y per frame: the stance foot's y in single support, 0 in double support,
    ramped over ``k`` frames before and after each single-support phase."""
    T = len(single)
    y = np.where(single, side * STANCE_Y, 0.0)
    out = y.copy()
    for t in range(T):
        if single[t]:
            continue
        # nearest single-support frames before and after
        w = 0.0
        best = 0.0
        for dt in range(1, k + 1):
            for u in (t - dt, t + dt):
                if 0 <= u < T and single[u]:
                    wt = 1.0 - (dt - 1) / k
                    if wt > w:
                        w, best = wt, y[u]
        out[t] = w * best
    return out


def _lowpass(x: np.ndarray, sigma: float) -> np.ndarray:
    """Zero-phase Gaussian low-pass along the first axis (``sigma`` frames; 0: unchanged)."""
    if sigma <= 0 or len(x) < 3:
        return np.asarray(x)
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(np.asarray(x, dtype=np.float64), sigma, axis=0, mode="nearest")


@dataclass
class PlantResult:
    q: Tensor
    support: List[str]  # planned support per frame: double | left | right
    flags: List[Dict[str, str]]
    tilt_max_deg: float
    adaptation: str


_LEG_DOFS = ("HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")


def _debounced(single: np.ndarray, min_frames: int = 3) -> np.ndarray:
    """``single`` (T,) with every run of True shorter than ``min_frames`` frames set False (noise)."""
    T = single.shape[0]
    run = np.zeros(T, dtype=bool)
    t0 = 0
    while t0 < T:
        t1 = t0
        while t1 < T and single[t1] == single[t0]:
            t1 += 1
        run[t0:t1] = single[t0] and (t1 - t0) >= min_frames
        t0 = t1
    return run


def _lying_frames(P: Tensor, tilt_deg: np.ndarray) -> np.ndarray:
    """Frames (T,) where the torso and the legs are far from vertical (a bend keeps the legs vertical)."""
    i = SHARED.index
    legs = P[:, [i("ankle_l"), i("ankle_r")]].mean(1) - P[:, [i("hip_l"), i("hip_r")]].mean(1)
    leg_tilt = np.degrees(torch.acos((-legs[:, 2] / legs.norm(dim=-1).clamp_min(1e-9)).clamp(-1, 1)).numpy())
    return (tilt_deg > LYING_TILT_DEG) & (leg_tilt > LYING_TILT_DEG)


def _human_support(P: Tensor, lift_threshold: float, single_support: bool):
    """The human legs' compression and support.

    Returns
    -------
    rL, rR : ndarray, shape (T,)
        Hip-ankle distance over the leg length.
    single : ndarray of bool, shape (T,)
        Single-support frames (lifts of 3 frames or more).
    side : ndarray, shape (T,)
        The stance (lower) foot: +1 left, -1 right.
    moved : bool
        The feet change place while both are on the ground.
    """
    i = SHARED.index

    def leg(t):
        hip, knee, ank = P[:, i(f"hip_{t}")], P[:, i(f"knee_{t}")], P[:, i(f"ankle_{t}")]
        full = (knee - hip).norm(dim=-1) + (ank - knee).norm(dim=-1)
        return ank, ((ank - hip).norm(dim=-1) / full.clamp_min(1e-6)).numpy()
    ankL, rL = leg("l")
    ankR, rR = leg("r")
    dz = (ankL[:, 2] - ankR[:, 2]).numpy()
    single = _debounced(np.abs(dz) > lift_threshold) & bool(single_support)
    side = np.where(dz < 0, 1.0, -1.0)  # stance: the lower foot (left = +1)
    sep = (ankL - ankR)[:, :2].numpy()
    ds = ~single
    moved = False
    if ds.sum() >= 2:
        dev = np.linalg.norm(sep[ds] - np.median(sep[ds], axis=0), axis=1)
        moved = float(dev.max()) > FOOT_MOVE_THRESHOLD
    return rL, rR, single, side, moved


def _posture_flags(flags: List[Dict[str, str]], lying: bool, lying_frames: np.ndarray, moved: bool,
                   tilt_deg: np.ndarray, max_tilt_deg: float) -> str:
    """Append the lying / moving-feet / tilt flags to ``flags``; return the adaptation text."""
    adaptation = "feet planted, CoM over the support"
    if lying:
        flags.append({"check": "balance", "reason": f"the human lies (torso tilted > {LYING_TILT_DEG:g} deg in "
                      f"{100 * np.mean(lying_frames):.0f}% of frames, legs too): NAO cannot lie down and get up "
                      "safely; played upper body only, torso upright, legs in the stance"})
        adaptation = "upper body only, legs in stance"
    elif moved:
        flags.append({"check": "balance", "reason": "the feet change place while both are on the ground (a jump, hop or "
                      "steps): NAO keeps its feet at the stance; single-support phases are played on the spot"})
        adaptation = "feet kept at the stance"
    if bool((tilt_deg > max_tilt_deg).any()) and not lying:
        flags.append({"check": "balance", "reason": f"torso tilt up to {tilt_deg.max():.0f} deg capped at "
                      f"{max_tilt_deg:g} deg (feet planted)"})
    return adaptation


def _smooth_frames(Rw: Tensor, smooth: float) -> Tensor:
    """Low-pass the torso frames (T, 3, 3) (up and forward axes) and re-orthonormalise them."""
    up = torch.tensor(_lowpass(Rw[:, :, 2].numpy(), smooth), dtype=torch.float64)
    fwd = torch.tensor(_lowpass(Rw[:, :, 0].numpy(), smooth), dtype=torch.float64)
    up = _ik.unit(up)
    left = _ik.unit(torch.cross(up, fwd, dim=-1))
    return torch.stack([torch.cross(left, up, dim=-1), left, up], dim=-1)


def _swing_blend(single: np.ndarray, ramp_frames: int) -> Tensor:
    """Swing blend (T,): 0 at the last double-support frame, 1 after ``ramp_frames`` frames of lift."""
    T = single.shape[0]
    gap = np.full(T, ramp_frames, dtype=float)
    last = -10 ** 9
    for t in range(T):
        last = t if not single[t] else last
        gap[t] = min(gap[t], t - last)
    last = 10 ** 9
    for t in range(T - 1, -1, -1):
        last = t if not single[t] else last
        gap[t] = min(gap[t], last - t)
    return torch.tensor(np.clip(gap / max(ramp_frames, 1), 0.0, 1.0), dtype=torch.float64)


def _leg_geometry(robot):
    """Hip and planted-ankle points and the leg joints' limits, per side ("L", "R")."""
    hips = {s: torch.tensor([0.0, sy * STANCE_Y, -0.085], dtype=torch.float64) for s, sy in (("L", 1.0), ("R", -1.0))}
    ankle_w = {s: torch.tensor([0.0, sy * STANCE_Y, -SOLE], dtype=torch.float64) for s, sy in (("L", 1.0), ("R", -1.0))}
    lo = {s: {k: robot._lo[robot._pidx[s + k]].double() for k in _LEG_DOFS} for s in "LR"}
    hi = {s: {k: robot._hi[robot._pidx[s + k]].double() for k in _LEG_DOFS} for s in "LR"}
    return hips, ankle_w, lo, hi


def _torso_height(p: Tensor, Rw: Tensor, dist: Tensor, hips, ankle_w, stances) -> Tensor:
    """Torso height (T,) at which every planted leg reaches its ankle at the wanted distance."""
    z = torch.full((p.shape[0],), float("inf"), dtype=torch.float64)
    for s, planted in stances:
        hw = p + (Rw @ hips[s])
        hd = (ankle_w[s][:2] - hw[:, :2]).norm(dim=-1)
        zs = ankle_w[s][2] - (Rw @ hips[s])[:, 2] + torch.sqrt((dist ** 2 - hd ** 2).clamp_min(1e-8))
        z = torch.where(planted, torch.minimum(z, zs), z)
    return z


def _solve_legs(qb: Tensor, col, p: Tensor, Rw: Tensor, up_t: Tensor, geometry, stances, swing_q, alpha: Tensor):
    """Analytic leg IK into ``qb`` (in place): planted legs reach their ankles, swing legs blend in."""
    hips, ankle_w, lo, hi = geometry
    T = p.shape[0]
    for s, planted in stances:
        a_t = (Rw.transpose(1, 2) @ (ankle_w[s] - p)[:, :, None]).squeeze(-1)
        sol = leg_ik(hips[s].expand(T, 3), a_t, up_t, lo[s], hi[s])
        for k, v in sol.items():
            # the swing leg follows the human's, blended in and out of the planted pose; it
            # never rolls inwards of its planted roll (towards the stance leg)
            sw = swing_q[s][k]
            if k == "HipRoll":
                sw = torch.maximum(sw, v) if s == "L" else torch.minimum(sw, v)
            qb[:, col[s + k]] = torch.where(planted, v, alpha * sw + (1 - alpha) * v)
    qb[:, col["LHipYawPitch"]] = 0.0  # the analytic legs assume it (one motor for both legs)
    qb[:, col["RHipYawPitch"]] = 0.0


def _sole_checks(robot, T_all, p: Tensor, Rw: Tensor, ankle_w, stances, C3: Tensor):
    """``low`` (T,): a swing sole below SWING_CLEARANCE over the ground; ``miss`` (T,): a planted
    sole that is not where it should be (a leg joint at its limit, e.g. the ankle in a deep squat)."""
    T = p.shape[0]
    low = torch.zeros(T, dtype=torch.bool)
    for s, planted in stances:
        S = T_all[robot.chain.frame_to_idx[f"{s.lower()}_sole"]].double()
        corners = (S[:, None, :3, :3] @ C3[None, :, :, None]).squeeze(-1) + S[:, None, :3, 3]
        zc = p[:, None, 2] + (corners @ Rw.transpose(1, 2))[..., 2]  # world heights (T, 4)
        low |= (~planted) & (zc.min(dim=1).values < SWING_CLEARANCE)
    miss = torch.zeros(T, dtype=torch.bool)
    for s, planted in stances:
        S = T_all[robot.chain.frame_to_idx[f"{s.lower()}_sole"]].double()
        pos_w = p + (Rw @ S[:, :3, 3:]).squeeze(-1)
        n_w = (Rw @ S[:, :3, 2:3]).squeeze(-1)
        off = (pos_w - (ankle_w[s] + torch.tensor([0.0, 0.0, SOLE], dtype=torch.float64))).norm(dim=-1)
        miss |= planted & ((off > 0.002) | (n_w[:, 2] < math.cos(math.radians(1.0))))
    return low, miss


def _balance_legs(robot, mass, qb: Tensor, col, p: Tensor, Rw: Tensor, dist: Tensor, stances, swing_q,
                  alpha: Tensor, xtarget: float, ytarget: Tensor, smooth: float) -> None:
    """Iterate leg IK, torso height and torso shift until the CoM is over the target (``qb``, ``p`` in place)."""
    dt = robot.dtype
    Lmax = THIGH + TIBIA
    geometry = _leg_geometry(robot)
    up_t = Rw.transpose(1, 2)[:, :, 2]  # world up in torso coordinates
    C3 = torch.tensor(_corners()[:, :3], dtype=torch.float64)
    for it in range(12):
        p[:, 2] = _torso_height(p, Rw, dist, geometry[0], geometry[1], stances)
        _solve_legs(qb, col, p, Rw, up_t, geometry, stances, swing_q, alpha)
        with torch.no_grad():
            T_all = robot._fk(robot.to_params(qb.to(dt)))
            c_t = mass.com(T_all).double()
            low, miss = _sole_checks(robot, T_all, p, Rw, geometry[1], stances, C3)
            # a low swing sole: less of the human's leg there; a missed planted sole: raise the torso
            alpha = torch.where(low, 0.5 * alpha, alpha)
            if bool(miss.any()):
                raised = torch.where(miss, dist + 0.03 * Lmax, dist).clamp(max=0.95 * Lmax)
                dist = torch.maximum(dist, torch.tensor(_lowpass(raised.numpy(), smooth)))
        c_w = p + (Rw @ c_t[:, :, None]).squeeze(-1)
        err = torch.stack([xtarget - c_w[:, 0], ytarget - c_w[:, 1]], dim=-1)
        p[:, :2] = torch.tensor(_lowpass((p[:, :2] + err).numpy(), smooth), dtype=torch.float64)
        if float(err.abs().max()) < 1e-3 and not bool(low.any()) and not bool(miss.any()):
            break


def plant(robot, q: Tensor, positions, *, lift_threshold: float = LIFT_THRESHOLD,
          max_tilt_deg: float = MAX_TILT_DEG, ramp_frames: int = 6, smooth: float = 2.0,
          single_support: bool = True, mass: Optional[MassModel] = None) -> PlantResult:
    """Adapt the legs of ``q`` (T, n) so the feet stay planted and the CoM over the support.

    Parameters
    ----------
    robot : NaoRobot
    q : Tensor, shape (T, n)
        Joint angles from the IK (arms, head and swing legs are kept).
    positions : array-like, shape (T, 16, 3)
        The human motion the IK followed (haul's normalised body frame, z up).
    smooth : float
        Gaussian low-pass (sigma, frames) of the leg compression, torso tilt and torso shift.
    single_support : bool
        False: both feet always stay planted (e.g. for a hop).

    Returns
    -------
    PlantResult
    """
    mass = mass or MassModel(robot)
    names = robot.joint_names
    need = [s + j for s in "LR" for j in ("HipYawPitch",) + _LEG_DOFS]
    if any(n not in names for n in need):
        return PlantResult(q, ["unknown"] * q.shape[0], [{"check": "balance", "reason": "leg joints not all in robot.joints: balance not adapted"}], 0.0, "none")
    P = robot._positions(positions).to(torch.float64)
    T = P.shape[0]
    R = robot.torso_frame(P).to(torch.float64)
    flags: List[Dict[str, str]] = []
    Rw, tilt = _tilt_rotation(R, math.radians(max_tilt_deg))
    tilt_deg = np.degrees(tilt.numpy())
    lying_frames = _lying_frames(P, tilt_deg)
    lying = float(np.mean(lying_frames)) > 0.1
    rL, rR, single, side, moved = _human_support(P, lift_threshold, single_support)
    adaptation = _posture_flags(flags, lying, lying_frames, moved, tilt_deg, max_tilt_deg)
    if lying:
        single[:] = False
        Rw = torch.eye(3, dtype=torch.float64).expand(T, 3, 3).clone()
        rL = rR = np.full(T, 0.97)
    # leg compression -> hip-ankle distance of the robot
    comp = np.where(single, np.where(side > 0, rL, rR), np.minimum(rL, rR))
    # standing straight is NAO's bent-knee stance (0.95 of the leg), squats go down to 0.6; the
    # inputs are low-passed (Gaussian, ``smooth`` frames) so the legs do not jitter
    dist = torch.tensor(_lowpass(np.clip(comp, 0.6, 0.95), smooth) * (THIGH + TIBIA), dtype=torch.float64)
    deep = comp < 0.6
    if not lying and float(np.mean(deep)) > 0.1:
        flags.append({"check": "balance", "reason": f"the legs bend deeper than NAO can while balanced (sitting or a deep "
                      f"squat, {100 * np.mean(deep):.0f}% of frames): NAO squats at most to 0.6 of its leg length"})
        adaptation += "; squat limited to 0.6 leg length"
    if smooth > 0:
        Rw = _smooth_frames(Rw, smooth)
    ytarget = torch.tensor(_ramp_targets(single, side, ramp_frames), dtype=torch.float64)
    xtarget = 0.5 * (FOOT[0] + FOOT[1])
    stances = (("L", torch.tensor(~single | (side > 0))), ("R", torch.tensor(~single | (side < 0))))
    qb = q.detach().to(torch.float64).clone()
    col = {n: k for k, n in enumerate(names)}
    if lying:
        qb[:, [col[s + "HipYawPitch"] for s in "LR"]] = 0.0
    p = torch.zeros(T, 3, dtype=torch.float64)
    p[:, 0] = xtarget
    p[:, 1] = ytarget
    swing_q = {s: {k: qb[:, col[s + k]].clone() for k in _LEG_DOFS} for s in "LR"}
    _balance_legs(robot, mass, qb, col, p, Rw, dist, stances, swing_q, _swing_blend(single, ramp_frames),
                  xtarget, ytarget, smooth)
    return PlantResult(qb.to(robot.dtype), ["double" if not s else ("left" if d > 0 else "right") for s, d in zip(single, side)],
                       flags, float(tilt_deg.max()), adaptation)
