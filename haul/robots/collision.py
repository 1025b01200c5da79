"""Self-collision of the NAO: a capsule/box model of its links, checked with FCL, and a correction.

The model (:data:`SHAPES`) follows the published dimensions of :mod:`haul.robots.nao_description`:
the torso a box 0.075 x 0.14 x 0.2 m, the head a sphere of radius 0.06 m, upper arms, forearms,
hands, thighs and tibias capsules along the bones, the feet boxes 0.16 x 0.088 m.  Only pairs
that can touch without sharing a joint are checked (:data:`PAIRS`: forearms and hands against
the torso, head, legs and the other arm; upper arms against the head; the two legs against each
other).

* :class:`SelfCollision` -- :meth:`~SelfCollision.check` counts colliding frames with
  python-fcl (``fcl.collide`` on every pair that a conservative broad phase -- bounding spheres,
  or the exact distance of two capsules' segments -- finds within reach, every frame); :meth:`~SelfCollision.correct` pushes
  colliding frames apart: a differentiable penetration of the same shapes (segment-segment
  distances; the torso box as a rounded box) is minimised over the arm and head joints (and a
  lifted leg's), with a pull towards the original angles and their frame-to-frame changes, by
  a few batched Gauss-Newton-like gradient steps (torch autograd through pytorch-kinematics).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

Tensor = torch.Tensor

#: name -> (link, kind, params): capsule (radius, p0, p1) in the link frame; box (size, centre).
SHAPES: Dict[str, Tuple[str, str, tuple]] = {
    "torso": ("torso", "box", ((0.075, 0.14, 0.2), (-0.005, 0.0, 0.03))),
    "head": ("Head", "capsule", (0.06, (0.0, 0.0, 0.055), (0.0, 0.0, 0.055))),
}
for _s, _y in (("L", 1.0), ("R", -1.0)):
    _l = _s.lower()
    SHAPES.update({
        f"{_s}upperarm": (f"{_s}Bicep", "capsule", (0.025, (0.02, 0.0, 0.0), (0.09, _y * 0.013, 0.0))),
        f"{_s}forearm": (f"{_s}ForeArm", "capsule", (0.022, (0.0, 0.0, 0.0), (0.05595, 0.0, 0.0))),
        f"{_s}hand": (f"{_l}_wrist", "capsule", (0.022, (0.0, 0.0, -0.006), (0.06, 0.0, -0.006))),
        f"{_s}thigh": (f"{_s}Thigh", "capsule", (0.03, (0.0, 0.0, -0.015), (0.0, 0.0, -0.1))),
        f"{_s}tibia": (f"{_s}Tibia", "capsule", (0.028, (0.0, 0.0, 0.0), (0.0, 0.0, -0.1029))),
        f"{_s}foot": (f"{_l}_ankle", "box", ((0.16, 0.088, 0.03), (0.02, 0.0, -0.03))),
    })


def _pairs() -> List[Tuple[str, str]]:
    out: List[Tuple[str, str]] = []
    for s, o in (("L", "R"), ("R", "L")):
        for part in ("forearm", "hand"):
            for other in ("torso", "head", f"{s}thigh", f"{o}thigh", f"{s}tibia", f"{o}tibia"):
                out.append((s + part, other))
        out.append((s + "upperarm", "head"))
    for a in ("upperarm", "forearm", "hand"):
        for b in ("upperarm", "forearm", "hand"):
            out.append(("L" + a, "R" + b))
    for a in ("thigh", "tibia", "foot"):
        for b in ("thigh", "tibia", "foot"):
            out.append(("L" + a, "R" + b))
    return out


#: Checked pairs (shapes that can touch without sharing a joint).
PAIRS: List[Tuple[str, str]] = _pairs()


def _capsule_tf(p0, p1) -> Tuple[np.ndarray, np.ndarray, float]:
    """Fixed transform (R, t) of an fcl capsule (along its z, centred) for segment p0-p1."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    L = float(np.linalg.norm(d))
    t = 0.5 * (p0 + p1)
    if L < 1e-9:
        return np.eye(3), t, 0.0
    z = d / L
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1), t, L


@dataclass
class CollisionReport:
    frames: int
    colliding_frames: int
    pairs: Dict[str, int] = field(default_factory=dict)  # "a|b" -> colliding frames

    def to_dict(self) -> Dict[str, object]:
        return {"frames": self.frames, "colliding_frames": self.colliding_frames, "pairs": dict(self.pairs)}


def _seg_closest(p0: Tensor, p1: Tensor, q0: Tensor, q1: Tensor) -> Tensor:
    """Distance between segments (…, 3) p0-p1 and q0-q1 (closest parameters not differentiated)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = (d1 * d1).sum(-1).clamp_min(1e-12)
    e = (d2 * d2).sum(-1).clamp_min(1e-12)
    f = (d2 * r).sum(-1)
    with torch.no_grad():
        b = (d1 * d2).sum(-1)
        c = (d1 * r).sum(-1)
        den = (a * e - b * b).clamp_min(1e-12)
        s = ((b * f - c * e) / den).clamp(0, 1)
        t = ((b * s + f) / e).clamp(0, 1)
        s = ((b * t - c) / a).clamp(0, 1)
    return ((p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)).norm(dim=-1)


def _seg_dist_np(p0, p1, q0, q1) -> np.ndarray:
    """Distance between segments p0-p1 and q0-q1, each (T, 3), per row (broad phase)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.maximum((d1 * d1).sum(-1), 1e-12)
    e = np.maximum((d2 * d2).sum(-1), 1e-12)
    f = (d2 * r).sum(-1)
    b = (d1 * d2).sum(-1)
    c = (d1 * r).sum(-1)
    s = np.clip((b * f - c * e) / np.maximum(a * e - b * b, 1e-12), 0, 1)
    t = np.clip((b * s + f) / e, 0, 1)
    s = np.clip((b * t - c) / a, 0, 1)
    return np.linalg.norm((p0 + s[:, None] * d1) - (q0 + t[:, None] * d2), axis=-1)


class SelfCollision:
    """Self-collision checks (python-fcl) and corrections (torch) for a :class:`NaoRobot`.

    Parameters
    ----------
    robot : NaoRobot
    pairs : sequence of (str, str), optional
        Shape pairs to check (default :data:`PAIRS`).
    margin : float
        Clearance (metres) the correction aims for beyond contact.
    """

    def __init__(self, robot, pairs: Optional[Sequence[Tuple[str, str]]] = None, margin: float = 0.01) -> None:
        import fcl

        self.robot = robot
        self.pairs = list(PAIRS if pairs is None else pairs)
        self.margin = float(margin)
        f2i = robot.chain.frame_to_idx
        self._fcl = fcl
        self.objects, self.offsets, self.frame, self.bound = {}, {}, {}, {}
        for name, (link, kind, prm) in SHAPES.items():
            self.frame[name] = f2i[link]
            if kind == "capsule":
                r, p0, p1 = prm
                R, t, L = _capsule_tf(p0, p1)
                geom = fcl.Capsule(r, L) if L > 0 else fcl.Sphere(r)
            else:
                size, c = prm
                R, t = np.eye(3), np.asarray(c, float)
                geom = fcl.Box(*size)
            self.offsets[name] = (R, t)
            # bounding-sphere radius about the shape's centre (broad phase)
            self.bound[name] = (0.5 * L + r) if kind == "capsule" else 0.5 * float(np.linalg.norm(size))
            self.objects[name] = fcl.CollisionObject(geom, fcl.Transform())
        self._req = fcl.CollisionRequest()
        # torch geometry of the capsules / boxes for the correction
        dt, dev = robot.dtype, robot.device
        self._caps = {n: (SHAPES[n][2][0], torch.tensor(SHAPES[n][2][1], dtype=dt, device=dev),
                          torch.tensor(SHAPES[n][2][2], dtype=dt, device=dev))
                      for n in SHAPES if SHAPES[n][1] == "capsule"}
        self._caps_np = {n: (float(SHAPES[n][2][0]), np.asarray(SHAPES[n][2][1], float), np.asarray(SHAPES[n][2][2], float))
                         for n in SHAPES if SHAPES[n][1] == "capsule"}
        self._boxes = {n: (torch.tensor(SHAPES[n][2][0], dtype=dt, device=dev) / 2,
                           torch.tensor(SHAPES[n][2][1], dtype=dt, device=dev))
                       for n in SHAPES if SHAPES[n][1] == "box"}

    # ------------------------------------------------------------------------------------------
    def _transforms(self, q) -> np.ndarray:
        with torch.no_grad():
            T_all = self.robot._fk(self.robot.to_params(q))
        return T_all.double().cpu().numpy()  # (F, T, 4, 4)

    def colliding(self, q) -> Tuple[np.ndarray, Dict[str, np.ndarray]]:
        """Per frame whether any pair collides (T,), and per pair the colliding frames."""
        fcl = self._fcl
        T_all = self._transforms(q)
        T = T_all.shape[1]
        per: Dict[str, np.ndarray] = {f"{a}|{b}": np.zeros(T, dtype=bool) for a, b in self.pairs}
        any_ = np.zeros(T, dtype=bool)
        # broad phase: bounding spheres of every shape, all frames at once
        centre = {}
        for n in {n for p in self.pairs for n in p}:
            M = T_all[self.frame[n]]
            centre[n] = M[:, :3, :3] @ self.offsets[n][1] + M[:, :3, 3]
        seg = {}
        for n in centre:
            if n in self._caps_np:
                r, p0, p1 = self._caps_np[n]
                M = T_all[self.frame[n]]
                seg[n] = (r, M[:, :3, :3] @ p0 + M[:, :3, 3], M[:, :3, :3] @ p1 + M[:, :3, 3])
        cand = {}
        for a, b in self.pairs:
            if a in seg and b in seg:  # two capsules: their segments' distance decides who fcl sees
                ra, a0, a1 = seg[a]
                rb, b0, b1 = seg[b]
                near = _seg_dist_np(a0, a1, b0, b1) < ra + rb + 1e-3
            elif (a in seg) != (b in seg):  # a capsule and a box: separating axes of the box
                near = self._capsule_box_near(T_all, *((a, b) if a in seg else (b, a)), seg)
            else:  # two boxes: bounding spheres
                near = np.linalg.norm(centre[a] - centre[b], axis=1) < self.bound[a] + self.bound[b]
            if near.any():
                cand[(a, b)] = near
        res = fcl.CollisionResult()
        placed = set()
        for t in np.nonzero(np.any(list(cand.values()), axis=0))[0] if cand else []:
            placed.clear()
            for (a, b), near in cand.items():
                if not near[t]:
                    continue
                for n in (a, b):
                    if n not in placed:
                        M = T_all[self.frame[n], t]
                        R, o = self.offsets[n]
                        self.objects[n].setTransform(fcl.Transform(M[:3, :3] @ R, M[:3, :3] @ o + M[:3, 3]))
                        placed.add(n)
                res.is_collision = False
                if fcl.collide(self.objects[a], self.objects[b], self._req, res) > 0:
                    per[f"{a}|{b}"][t] = True
                    any_[t] = True
        return any_, per

    def _capsule_box_near(self, T_all: np.ndarray, cap: str, box: str, seg) -> np.ndarray:
        """Frames (T,) where capsule ``cap`` may touch box ``box``: False only where one of the
        box's face axes separates them (the capsule's extent along it, radius included, misses
        the box's slab), so no contact is ever discarded; FCL decides the rest."""
        r, p0, p1 = seg[cap]
        M = T_all[self.frame[box]]
        R, o = self.offsets[box]
        Rb = M[:, :3, :3] @ R  # box axes in the torso frame, (T, 3, 3)
        cb = M[:, :3, :3] @ o + M[:, :3, 3]
        half = 0.5 * np.asarray(SHAPES[box][2][0], float)
        e0 = np.einsum("tji,tj->ti", Rb, p0 - cb)
        e1 = np.einsum("tji,tj->ti", Rb, p1 - cb)
        lo = np.minimum(e0, e1) - r - 1e-3
        hi = np.maximum(e0, e1) + r + 1e-3
        return ~((lo > half) | (hi < -half)).any(axis=1)

    def check(self, q) -> CollisionReport:
        """Count self-colliding frames of ``q`` (T, n) with FCL."""
        any_, per = self.colliding(q)
        return CollisionReport(int(len(any_)), int(any_.sum()), {k: int(v.sum()) for k, v in per.items() if v.any()})

    # ------------------------------------------------------------------------------------------
    def _penetration(self, T_all: Tensor, pairs: Sequence[Tuple[str, str]]) -> Tensor:
        """Sum over pairs of relu(margin - distance)^2, per frame (T,) (differentiable)."""
        def seg(n):
            r, p0, p1 = self._caps[n]
            M = T_all[self.frame[n]]
            R, t = M[:, :3, :3], M[:, :3, 3]
            return r, (R @ p0) + t, (R @ p1) + t
        total = torch.zeros(T_all.shape[1], dtype=T_all.dtype, device=T_all.device)
        for a, b in pairs:
            if a in self._boxes:
                a, b = b, a
            if a not in self._caps:
                continue
            ra, a0, a1 = seg(a)
            if b in self._caps:
                rb, b0, b1 = seg(b)
                d = _seg_closest(a0, a1, b0, b1) - ra - rb
            else:
                half, c = self._boxes[b]
                M = T_all[self.frame[b]]
                R, t = M[:, :3, :3], M[:, :3, 3]
                w = torch.linspace(0, 1, 7, dtype=T_all.dtype, device=T_all.device)
                pts = a0[:, None] + w[None, :, None] * (a1 - a0)[:, None]  # (T, 7, 3)
                loc = ((pts - t[:, None]) @ R) - c  # box frame
                qd = loc.abs() - half
                outside = qd.clamp_min(0).norm(dim=-1)
                inside = qd.max(dim=-1).values.clamp_max(0)
                d = (outside + inside).min(dim=1).values - ra
            total = total + torch.relu(self.margin - d) ** 2
        return total

    def correct(self, q: Tensor, frames: Optional[np.ndarray] = None, *, movable: Optional[Sequence[str]] = None,
                iterations: int = 60, lr: float = 0.05, smooth: float = 1e-3, prior: float = 1e-4,
                dilate: int = 3) -> Tensor:
        """Push colliding frames apart by moving ``movable`` joints (default: arms and head).

        Parameters
        ----------
        q : Tensor, shape (T, n)
        frames : ndarray of bool, shape (T,), optional
            Frames to correct (default: those :meth:`colliding` finds), dilated by ``dilate``
            frames so the correction blends in and out.
        movable : sequence of str, optional
            Joints the correction may move.

        Returns
        -------
        Tensor, shape (T, n)
            Within the joint limits.
        """
        robot = self.robot
        if frames is None:
            frames, _ = self.colliding(q)
        frames = np.asarray(frames, dtype=bool)
        if not frames.any():
            return q
        sel = frames.copy()
        for k in range(1, dilate + 1):
            sel[k:] |= frames[:-k]
            sel[:-k] |= frames[k:]
        names = robot.joint_names
        if movable is None:
            movable = [n for n in names if n.startswith(("Head", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist", "RWrist"))]
        cols = torch.tensor([names.index(n) for n in movable], dtype=torch.long)
        idx = torch.tensor(np.nonzero(sel)[0], dtype=torch.long)
        q = q.detach().clone()
        q0 = q[idx][:, cols].clone()
        x = q0.clone().requires_grad_(True)
        lo, hi = robot.lower[cols], robot.upper[cols]
        opt = torch.optim.Adam([x], lr=lr)
        contiguous = (idx[1:] - idx[:-1]) == 1
        for _ in range(iterations):
            qq = q[idx].clone()
            qq[:, cols] = x
            T_all = robot._fk(robot.to_params(qq))
            pen = self._penetration(T_all, self.pairs)
            dx = (x[1:] - x[:-1]) - (q0[1:] - q0[:-1])
            loss = 1e4 * pen.sum() + prior * ((x - q0) ** 2).sum() + smooth * ((dx ** 2).sum(-1) * contiguous).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            with torch.no_grad():
                x.copy_(torch.minimum(torch.maximum(x, lo), hi))
            if float(pen.detach().max()) == 0.0:
                break
        q[idx[:, None], cols[None, :]] = x.detach()
        return q
