"""Motion-trajectory learning (paper Section III-D): per-class incremental GMMs, GMR, joints.

All instances of a class (across subjects, the paper's setting) are DTW-aligned to their medoid
and learned demo by demo with the direct-update method; GMR conditioned on time generates the
generalised ξ trajectory with its covariance, and :func:`haul.trajectory.reconstruct.reconstruct`
turns it into shared-skeleton joint positions with the mean human's bone lengths.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch

from haul.errors import ConfigError, HaulError
from haul.model_io import TRAJECTORY_FORMAT  # its format tag, beside every file kind's
from haul.schema import AlignerConfig, TrajectoryConfig
from haul.trajectory.incremental import IncrementalGMM, align_demos
from haul.trajectory.reconstruct import mean_anchor_trajectory, mean_bone_lengths, reconstruct

TRAJECTORY_VERSION = 2  # 1 held numpy arrays (a pickle); 2 tensors and plain data only


class TrajectoryLearner:
    """One incremental GMM per class over the features of its aligned demonstrations.

    Parameters
    ----------
    K : int
        Components per feature model.
    length : int
        Frames of the aligned demonstrations and of the generated trajectory.
    pairs : list of [str, str, str]
        The feature pairs (to reconstruct joints from ξ).
    covariance : {"paper", "total"}
        GMR covariance (Eq. 9, or the law of total covariance).
    reg_covar, tol, max_iter, init, random_state, dtype, device
        Passed to :class:`haul.trajectory.incremental.IncrementalGMM`.
    """

    def __init__(self, K: int = TrajectoryConfig.K, *, length: int = AlignerConfig.length, pairs=None,
                 covariance: str = TrajectoryConfig.covariance, reg_covar: float = TrajectoryConfig.reg_covar,
                 tol: float = TrajectoryConfig.tol, max_iter: int = TrajectoryConfig.max_iter,
                 init: str = TrajectoryConfig.init, random_state: int = 0, dtype=torch.float32, device="cpu") -> None:
        self.K, self.length, self.pairs, self.covariance = int(K), int(length), pairs, covariance
        self.gmm_options = dict(reg_covar=reg_covar, tol=tol, max_iter=max_iter, init=init,
                                random_state=random_state, dtype=dtype, device=device)
        self.models: Dict[str, IncrementalGMM] = {}
        self.anchors: Dict[str, np.ndarray] = {}
        self.update_ms: Dict[str, List[float]] = {}
        self.n_demos: Dict[str, int] = {}
        self.bone_lengths: Optional[np.ndarray] = None
        self.aligned: Dict[str, torch.Tensor] = {}

    def learn(self, xi_by_class: Dict[str, Sequence[torch.Tensor]], pos_by_class: Dict[str, Sequence[np.ndarray]]):
        """Learn every class demo by demo.

        Parameters
        ----------
        xi_by_class : dict of str to list of Tensor, each shape (T_i, F, 3)
        pos_by_class : dict of str to list of ndarray, each shape (T_i, 16, 3)
            Normalised shared-skeleton positions of the same demos (bone lengths, anchors).
        """
        self.bone_lengths = mean_bone_lengths([p for ps in pos_by_class.values() for p in ps])
        for label, demos in sorted(xi_by_class.items()):
            aligned, times = align_demos(list(demos), self.length, device=self.gmm_options["device"])
            model = IncrementalGMM(self.K, **self.gmm_options)
            ms = []
            for j in range(aligned.shape[0]):
                t0 = time.perf_counter()
                model.partial_fit(aligned[j], times[j])
                ms.append(1000.0 * (time.perf_counter() - t0))
            self.models[label] = model
            self.aligned[label] = aligned  # (n, L, F, 3), kept for pictures; not saved
            self.update_ms[label] = ms[1:] if len(ms) > 1 else ms  # the first call is a plain fit
            self.n_demos[label] = int(aligned.shape[0])
            self.anchors[label] = mean_anchor_trajectory(list(pos_by_class[label]), self.length)
        return self

    @property
    def classes(self) -> List[str]:
        return sorted(self.models)

    def check_action(self, action: Optional[str]) -> List[str]:
        """The classes to generate: all, or the one named (an unknown name lists the known ones)."""
        if action is None:
            return self.classes
        if action not in self.models:
            raise ConfigError("action", f"no learned model for {action!r}; known: {', '.join(self.classes)}")
        return [action]

    def generate(self, label: str) -> Dict[str, np.ndarray]:
        """Generalised trajectory of one class.

        Returns
        -------
        dict with
            ``times`` (L,), ``xi_mean`` (L, F, 3), ``xi_cov`` (L, F, 3, 3), ``joints`` (L, 16, 3)
            (normalised shared-skeleton positions, body height 1).
        """
        self.check_action(label)
        t = torch.linspace(0.0, 1.0, self.length)
        mean, cov = self.models[label].predict_trajectory(t, covariance=self.covariance)  # (F, L, 3)
        xi = mean.permute(1, 0, 2).detach().cpu().numpy()
        joints = reconstruct(xi, self.bone_lengths, self.anchors[label], pairs=self.pairs or "default")
        return {"times": t.numpy(), "xi_mean": xi, "xi_cov": cov.permute(1, 0, 2, 3).detach().cpu().numpy(),
                "joints": np.asarray(joints, dtype=np.float32)}

    # -- persistence ---------------------------------------------------------------------
    def state(self) -> Dict:
        return {"format": TRAJECTORY_FORMAT, "version": TRAJECTORY_VERSION, "encoder": "gmm",
                "config": {"K": self.K, "length": self.length, "pairs": self.pairs, "covariance": self.covariance,
                           **{k: v for k, v in self.gmm_options.items() if k not in ("dtype", "device")}},
                "models": {c: m.state_dict() for c, m in self.models.items()},
                "anchors": {c: torch.from_numpy(np.asarray(a)) for c, a in self.anchors.items()},
                "bone_lengths": None if self.bone_lengths is None else torch.from_numpy(np.asarray(self.bone_lengths)),
                "n_demos": self.n_demos}

    def save(self, path: Path) -> Path:
        """Write :meth:`state` as tensors and plain data (see :mod:`haul.model_io`)."""
        from haul.model_io import save_tensors

        return save_tensors(path, self.state())

    @classmethod
    def load(cls, path: Path) -> "TrajectoryLearner":
        """Read :meth:`save`'s file (:func:`haul.model_io.read_plain`: JSON and ``.npy``, no pickle)."""
        from haul.model_io import load_tensors

        path = Path(path)
        if not path.is_file():
            raise ConfigError("model", f"{path} does not exist; expected trajectories.pt from a haul run folder")
        s = load_tensors(path, what="haul trajectory file", fmt=TRAJECTORY_FORMAT, version=TRAJECTORY_VERSION,
                         required=("encoder", "config", "models", "anchors", "bone_lengths", "n_demos"))
        if s.get("encoder") != "gmm":
            raise HaulError(f"{path}: trajectories of encoder {s.get('encoder')!r}; this loader reads 'gmm' models")
        try:
            self = cls(**dict(s["config"]))
            self.models = {c: IncrementalGMM.from_state_dict(st) for c, st in s["models"].items()}
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise HaulError(f"{path}: damaged haul trajectory file ({type(exc).__name__}: {exc})") from None
        self.anchors = {c: np.asarray(a) for c, a in s["anchors"].items()}
        self.bone_lengths = None if s["bone_lengths"] is None else np.asarray(s["bone_lengths"])
        self.n_demos = {c: int(n) for c, n in s["n_demos"].items()}
        return self
