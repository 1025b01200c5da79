"""Motion-trajectory learning as an estimator: demonstrations of one motion in, its generalisation out."""
from __future__ import annotations

from typing import Dict, Optional, Sequence

import numpy as np
import torch
from sklearn.base import BaseEstimator

from haul.estimators._config import APP_GROUPS, as_records, group_config
from haul.schema import AlignerConfig, TrajectoryConfig

_LABEL = "motion"


class TrajectoryLearner(BaseEstimator):
    """One incremental GMM per limb-difference feature over (time, ξ), learned demo by demo;
    GMR on time generates the generalised motion as shared-skeleton joint positions.

    The app's ``trajectories`` stage for one class, with its defaults (from
    :class:`haul.schema.TrajectoryConfig` and :class:`haul.schema.AlignerConfig`).

    Parameters
    ----------
    K, length, covariance, reg_covar, tol, max_iter, init
        As :class:`haul.imitation.TrajectoryLearner` (components per feature model, frames of
        the aligned demos and of the output, GMR covariance ``paper``/``total``, EM settings).
    skeleton : str
        Layout of array demos (``kinect20``, ``mocap31``, ``shared``, ...).
    random_state : int
    dtype : {"float32", "float64"}
    device : str

    Attributes
    ----------
    learner_ : haul.imitation.TrajectoryLearner
        The fitted per-class model (one class).
    n_demos_ : int
    """

    def __init__(self, *, K: int = TrajectoryConfig.K, length: int = AlignerConfig.length,
                 covariance: str = TrajectoryConfig.covariance, reg_covar: float = TrajectoryConfig.reg_covar,
                 tol: float = TrajectoryConfig.tol, max_iter: int = TrajectoryConfig.max_iter,
                 init: str = TrajectoryConfig.init, skeleton: str = "kinect20", random_state: int = 0,
                 dtype: str = "float32", device: str = "cpu") -> None:
        self.K = K
        self.length = length
        self.covariance = covariance
        self.reg_covar = reg_covar
        self.tol = tol
        self.max_iter = max_iter
        self.init = init
        self.skeleton = skeleton
        self.random_state = random_state
        self.dtype = dtype
        self.device = device

    @classmethod
    def from_config(cls, cfg, **params) -> "TrajectoryLearner":
        """The estimator of the app's ``trajectory`` group (with ``aligner.length``, ``seed``, ``device``)."""
        t = cfg.trajectory
        kw = dict(K=int(t.K), length=int(cfg.aligner.length), covariance=str(t.covariance),
                  reg_covar=float(t.reg_covar), tol=float(t.tol), max_iter=int(t.max_iter), init=str(t.init),
                  random_state=int(cfg.seed), device=str(cfg.device))
        kw.update(params)
        return cls(**kw)

    def _preprocess(self, demos: Sequence):
        """Normalised shared-skeleton positions and ξ of each demo."""
        from omegaconf import OmegaConf

        from haul.features.limb_diff import LimbDifference
        from haul.preprocess import features_of, shared_positions
        from haul.registry import get_registries

        scfg = OmegaConf.create(group_config("skeleton", APP_GROUPS["skeleton"]))
        pos = shared_positions(as_records(demos, self.skeleton), get_registries(), scfg)
        ext = LimbDifference(device=self.device)
        return pos, features_of(ext, pos), [list(p) for p in ext.pairs]

    def per_class_learner(self, pairs=None):
        """An unfitted :class:`haul.imitation.TrajectoryLearner` (all classes) with these settings.

        Parameters
        ----------
        pairs : list of [str, str, str], optional
            The ξ feature pairs; default the paper's.
        """
        from haul.imitation import TrajectoryLearner as PerClass
        from haul.mixture import as_dtype

        dtype = as_dtype(self.dtype)
        return PerClass(int(self.K), length=int(self.length), pairs=pairs, covariance=self.covariance,
                        reg_covar=float(self.reg_covar), tol=float(self.tol), max_iter=int(self.max_iter),
                        init=str(self.init), random_state=int(self.random_state), dtype=dtype, device=self.device)

    def fit(self, demos: Sequence, y=None) -> "TrajectoryLearner":
        """Learn from all demos at once: aligned to their medoid, then absorbed one by one (as the app).

        Parameters
        ----------
        demos : sequence of SkeletonRecord, or of ndarray each shape (T_i, J, 3)

        Returns
        -------
        self
        """
        pos, xi, pairs = self._preprocess(demos)
        self.learner_ = self.per_class_learner(pairs).learn({_LABEL: xi}, {_LABEL: pos})
        self._frames = sum(p.shape[0] for p in pos)
        self.n_demos_ = len(pos)
        return self

    def partial_fit(self, demo, y=None) -> "TrajectoryLearner":
        """Absorb one more demonstration (the first call fits the initial model on it).

        The demo is DTW-aligned to the mean of the aligned demos seen so far and added to the
        model's sufficient statistics (Calinon & Billard's direct update); the anchor trajectory and
        bone lengths become running means.

        Parameters
        ----------
        demo : SkeletonRecord or ndarray, shape (T, J, 3)

        Returns
        -------
        self
        """
        if not hasattr(self, "learner_"):
            return self.fit([demo])
        from haul.trajectory.incremental import align_demos
        from haul.trajectory.reconstruct import mean_anchor_trajectory, mean_bone_lengths

        (pos,), (xi,), _ = self._preprocess([demo])
        lr = self.learner_
        ref = lr.aligned[_LABEL].mean(0)
        aligned, times = align_demos([ref, xi], lr.length, reference="first", device=self.device)
        lr.models[_LABEL].partial_fit(aligned[1], times[1])
        lr.aligned[_LABEL] = torch.cat([lr.aligned[_LABEL], aligned[1:].to(lr.aligned[_LABEL].dtype)])
        n, T = self.n_demos_, pos.shape[0]
        lr.anchors[_LABEL] = (lr.anchors[_LABEL] * n + mean_anchor_trajectory([pos], lr.length)) / (n + 1)
        lr.bone_lengths = (lr.bone_lengths * self._frames + mean_bone_lengths([pos]) * T) / (self._frames + T)
        self._frames += T
        self.n_demos_ = lr.n_demos[_LABEL] = n + 1
        return self

    def generate(self) -> Dict[str, np.ndarray]:
        """The generalised motion.

        Returns
        -------
        dict with
            ``times`` (L,), ``xi_mean`` (L, F, 3), ``xi_cov`` (L, F, 3, 3) and ``joints``
            (L, 16, 3): normalised shared-skeleton positions (body height 1, body frame x forward,
            y left, z up), ready for :meth:`haul.RobotRetargeter.retarget`.
        """
        if not hasattr(self, "learner_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("TrajectoryLearner is not fitted yet: call fit() or partial_fit() first")
        return self.learner_.generate(_LABEL)

    def score(self, demos: Sequence, y=None) -> float:
        """Mean log-likelihood per point of the demos (aligned to the model's demos) under the model."""
        from haul.trajectory.incremental import align_demos

        _, xi, _ = self._preprocess(demos)
        ref = self.learner_.aligned[_LABEL].mean(0)
        lls = []
        for x in xi:
            aligned, times = align_demos([ref, x], self.learner_.length, reference="first", device=self.device)
            lls.append(float(self.learner_.models[_LABEL].log_likelihood(aligned[1], times[1]).mean()))
        return float(np.mean(lls))
