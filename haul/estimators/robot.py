"""Retargeting to a robot as an estimator-style object: human joint positions in, joint angles out."""
from __future__ import annotations

from typing import Any, Mapping, Optional

import numpy as np
from sklearn.base import BaseEstimator

from haul.estimators._config import APP_GROUPS


class RobotRetargeter(BaseEstimator):
    """Inverse kinematics from shared-skeleton joint positions to a robot's joint angles.

    Parameters
    ----------
    robot : str
        Registry name (``nao``, or a plugin's such as ``urdf_humanoid``).
    options : dict, optional
        The ``robot`` config group's keys (e.g. ``{"ik": {"iterations": 20}}``); default the
        robot class's own defaults (for ``nao`` those of haul/config/robot/nao.yaml).
    dtype : {"float32", "float64"}
    device : str

    Attributes
    ----------
    robot_ : the robot (``joint_names``, ``limits``, ``ik``, ``forward``)
    joint_names_ : list of str
        Columns of :meth:`retarget`'s output.
    report_ : dict
        The last IK report (keypoint error before/after refinement, limit violations).
    """

    def __init__(self, robot: str = APP_GROUPS["robot"], *, options: Optional[Mapping[str, Any]] = None,
                 dtype: str = "float32", device: str = "cpu") -> None:
        self.robot = robot
        self.options = options
        self.dtype = dtype
        self.device = device

    def fit(self, X=None, y=None) -> "RobotRetargeter":
        """Build the robot (nothing is learned); returns self."""
        from haul.registry import get_registries

        node = {"name": self.robot, **dict(self.options or {})}
        self.robot_ = get_registries().robots.create(node, "robot", dtype=self.dtype, device=self.device)
        self.joint_names_ = list(self.robot_.joint_names)
        return self

    def retarget(self, positions) -> np.ndarray:
        """Joint angles that put the robot's keypoints on the human's (scaled to the robot).

        Parameters
        ----------
        positions : ndarray, shape (L, 16, 3)
            Normalised shared-skeleton positions (as :meth:`haul.TrajectoryLearner.generate`
            returns under ``joints``).

        Returns
        -------
        ndarray, shape (L, n_joints), float32
            Radians, columns in :attr:`joint_names_` order.
        """
        if not hasattr(self, "robot_"):
            self.fit()
        P = np.asarray(positions, dtype=np.float32)
        if P.ndim != 3 or P.shape[1:] != (16, 3):
            raise ValueError(f"positions must have shape (L, 16, 3), got {P.shape}")
        q, report = self.robot_.ik(P)
        self.report_ = report.to_dict()
        return q.detach().cpu().numpy().astype(np.float32)
