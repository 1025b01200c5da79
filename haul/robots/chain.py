"""Joint-vector bookkeeping shared by robots built on a pytorch-kinematics chain.

A robot exposes joint vectors ``q`` of shape ``(T, n_joints)`` in its own joint order, while the
chain takes full parameter vectors ``(T, n_params)``; joints the robot does not expose keep a
default, and coupled (mimic) joints copy their leaders.
"""
from __future__ import annotations

from typing import Union

import numpy as np
import torch
from torch import Tensor

from haul.skeleton.models import SHARED

ArrayLike = Union[Tensor, np.ndarray]


class ChainJoints:
    """Mixin for robots on a pytorch-kinematics ``chain``.

    A subclass sets ``chain``, ``dtype``, ``device``, ``n_joints``, ``lower`` and ``upper``
    (Tensors, shape (n_joints,)), ``_default`` (Tensor, shape (n_params,)), ``_out_param``
    (index of each exposed joint in the parameter vector) and ``_follow`` / ``_lead`` (indices of
    coupled joints and of their leaders), and implements ``_keypoints_from(T_all) -> (T, 16, 3)``
    (keypoints from the chain's link transforms) with ``_ik_kidx`` (keypoints used by the IK).
    """

    def _as_tensor(self, x: ArrayLike) -> Tensor:
        if isinstance(x, Tensor):
            return x.to(dtype=self.dtype, device=self.device)
        return torch.as_tensor(np.asarray(x), dtype=self.dtype, device=self.device)

    def _couple(self, params: Tensor) -> Tensor:
        if len(self._follow):
            params = params.clone()
            params[:, self._follow] = params[:, self._lead]
        return params

    def to_params(self, q: ArrayLike) -> Tensor:
        """Joint vectors ``(T, n_joints)`` -> the chain's parameter vectors ``(T, n_params)``.

        Joints not in :attr:`joint_names` take their defaults; coupled joints copy their leaders.
        """
        q = self._as_tensor(q)
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise ValueError(f"joint angles must have shape (T, {self.n_joints}), got {tuple(q.shape)}")
        params = self._default.expand(q.shape[0], -1).clone()
        params[:, self._out_param] = q
        return self._couple(params)

    def from_params(self, params: Tensor) -> Tensor:
        """The chain's parameter vectors ``(T, n_params)`` -> joint vectors ``(T, n_joints)``."""
        return params[:, self._out_param]

    def clamp(self, q: ArrayLike) -> Tensor:
        """``q`` (T, n_joints) clamped into the joint limits (coupling applied)."""
        q = self.from_params(self.to_params(q))
        return torch.minimum(torch.maximum(q, self.lower), self.upper)

    def limit_violations(self, q: ArrayLike, tol: float = 1e-6) -> int:
        """Number of joint values of ``q`` (T, n_joints) outside the limits by more than ``tol``."""
        q = self._as_tensor(q)
        return int(((q < self.lower - tol) | (q > self.upper + tol)).sum())

    def _fk(self, params: Tensor) -> Tensor:
        return self.chain.forward_kinematics_tensor(params)

    def forward(self, q: ArrayLike) -> Tensor:
        """Robot keypoints for joint angles.

        Parameters
        ----------
        q : array-like, shape (T, n_joints) or (n_joints,)
            Joint angles in :attr:`joint_names` order (coupled joints follow their leaders).
            Differentiable (pytorch-kinematics' analytical backward).

        Returns
        -------
        Tensor, shape (T, 16, 3) or (16, 3)
            The shared-skeleton keypoints in the robot's frame (metres).
        """
        q = self._as_tensor(q)
        single = q.ndim == 1
        if single:
            q = q[None]
        p = self._keypoints_from(self._fk(self.to_params(q)))
        return p[0] if single else p

    def _errors(self, T_all: Tensor, targets: Tensor) -> Tensor:
        p = self._keypoints_from(T_all)[:, self._ik_kidx]
        return (p - targets).norm(dim=-1)  # (T, K)

    def _positions(self, positions: ArrayLike) -> Tensor:
        """Shared-skeleton positions (T, 16, 3) as a checked, finite tensor."""
        P = self._as_tensor(positions)
        if P.ndim != 3 or P.shape[1:] != (SHARED.n_joints, 3):
            raise ValueError(
                f"positions must be shared-skeleton joint positions of shape (T, {SHARED.n_joints}, 3), "
                f"got {tuple(P.shape)}"
            )
        if not torch.isfinite(P).all():
            raise ValueError("positions contain NaN or infinite values")
        return P
