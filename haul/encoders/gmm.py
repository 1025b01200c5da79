"""The ``gmm`` encoder: one Gaussian mixture per (sample, feature), the paper's Section III-B.

:class:`GMMEncoder` encodes every (sample, feature) sequence of points ``(t, ξ)`` by one GMM
and builds the representation of Eq. (6).  The mixtures are fitted by
:class:`haul.mixture.BatchedGMM` (batched EM over all ``B * F`` models at once); the
numerical design is described in :mod:`haul.mixture.em`.  :attr:`GMMEncoder.diagnostics_`
reports convergence and covariance fallbacks of the last fit (written to ``metrics.json`` as
``encoder_diagnostics`` by the main job).

This module also re-exports, for existing imports, :class:`BatchedGMM`, :func:`select_k_bic`
and the kernels that used to live here under their old private names.
"""
from __future__ import annotations

import logging
from typing import Any, Dict, Optional, Sequence, Union

import numpy as np
import torch

from haul.encoders.base import Encoder, sequence_points
from haul.schema import GMMEncoderConfig
from haul.mixture.em import COV_TYPES, INITS, BatchedGMM, select_k_bic
from haul.mixture.init import cluster_sums, kmeans, kmeans_trials, nearest_center, sample_indices, time_bins
from haul.mixture.kernels import (
    LOG_2PI,
    StandardFrame,
    TriIndex,
    as_dtype,
    gaussian_coefficients,
    quadratic_features,
    scale_from_var,
    tri_index,
)

log = logging.getLogger(__name__)

__all__ = ["BatchedGMM", "GMMEncoder", "select_k_bic", "register"]

TensorLike = Union[torch.Tensor, np.ndarray]

# Old private names, kept importable for code written against them (use haul.mixture).
_COV_TYPES, _INITS, _LOG_2PI = COV_TYPES, INITS, LOG_2PI
_as_dtype, _Tri, _tri, _Frame, _scale_from_var = as_dtype, TriIndex, tri_index, StandardFrame, scale_from_var
_features_t, _coefficients = quadratic_features, gaussian_coefficients
_nearest, _centroids, _n_trials, _sample, _kmeans, _time_bins = (
    nearest_center, cluster_sums, kmeans_trials, sample_indices, kmeans, time_bins,
)


def _safe_cholesky(cov: torch.Tensor, jitter0: float):
    """Old 3-tuple form ``(L, cov, jittered)`` of :func:`haul.mixture.jittered_cholesky`."""
    from haul.mixture.kernels import jittered_cholesky

    r = jittered_cholesky(cov, jitter0)
    return r.L, r.cov, r.jittered


_DEFAULTS = GMMEncoderConfig()


class GMMEncoder(Encoder):
    """One GMM per (sample, feature) over the points ``(t, ξ)`` (paper, Section III-B).

    Parameters
    ----------
    K : int
        Components per GMM.
    random_state : int
        Seed of the k-means++ initialisation.
    dtype : torch.dtype or str
        Working dtype (float32 or float64).
    device : str or torch.device
    covariance_type : {"full", "diag"}
    reg_covar : float
        Added to every covariance's diagonal (data units: normalised time and ξ).
    tol : float
    max_iter : int
    init : {"kmeans++", "time_bins"}
    n_init : int
    representation : sequence of str
        Default ``parts`` of :meth:`representation`.
    batch_size : int, optional
        Models fitted together by :class:`BatchedGMM` (bounds memory: about
        ``batch_size * T * (K + 16)`` working values); default 1024 on the CPU, 32768 on GPUs.

    Representation layout
    ---------------------
    Feature-major: for feature ``f = 0..F-1``, for every part in ``parts`` (in the order
    given), the part's values of the ``K`` components in time order:

    * ``"means"`` — ``K x 4`` values ``t_k, μ_k(x), μ_k(y), μ_k(z)`` (Eq. 6; ``4 K`` per feature);
    * ``"priors"`` — ``K`` mixture weights ``π_k``;
    * ``"covariances"`` — ``K x 10`` upper-triangular terms of ``Σ_k`` in row-major order
      ``(0,0), (0,1), (0,2), (0,3), (1,1), (1,2), (1,3), (2,2), (2,3), (3,3)`` with index 0 = time.
    """

    name = "gmm"
    parts = ("means", "priors", "covariances")

    def __init__(
        self,
        K: int = _DEFAULTS.K,
        *,
        random_state: Optional[int] = 0,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
        covariance_type: str = _DEFAULTS.covariance_type,
        reg_covar: float = _DEFAULTS.reg_covar,
        tol: float = _DEFAULTS.tol,
        max_iter: int = _DEFAULTS.max_iter,
        init: str = _DEFAULTS.init,
        n_init: int = _DEFAULTS.n_init,
        representation: Sequence[str] = tuple(_DEFAULTS.representation),
        batch_size: Optional[int] = _DEFAULTS.batch_size,
        **options: Any,
    ) -> None:
        super().__init__(K, random_state=random_state, dtype=dtype, device=device, **options)
        self.covariance_type = covariance_type
        self.reg_covar = float(reg_covar)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.init = init
        self.n_init = int(n_init)
        self.default_parts = tuple(representation)
        self._check_parts(self.default_parts)
        self.batch_size = None if batch_size is None else int(batch_size)
        self._gmm: Optional[BatchedGMM] = None
        BatchedGMM(self.K, **self._gmm_options())  # validate the options now

    def _gmm_options(self) -> Dict[str, Any]:
        return dict(
            covariance_type=self.covariance_type,
            reg_covar=self.reg_covar,
            tol=self.tol,
            max_iter=self.max_iter,
            init=self.init,
            n_init=self.n_init,
            random_state=self.random_state,
            dtype=self.dtype,
            device=self.device,
            batch_size=self.batch_size,
        )

    def config(self) -> Dict[str, Any]:
        cfg = super().config()
        cfg.update(
            covariance_type=self.covariance_type,
            reg_covar=self.reg_covar,
            tol=self.tol,
            max_iter=self.max_iter,
            init=self.init,
            n_init=self.n_init,
            representation=list(self.default_parts),
            batch_size=self.batch_size,
        )
        return cfg

    # ---------------------------------------------------------------------------- fitting
    def fit_many(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None) -> "GMMEncoder":
        """Fit one GMM per (sample, feature): ``B * F`` models in batched calls.

        Parameters
        ----------
        X : Tensor, shape (B, T, F, 3)
            Feature vectors ξ of ``B`` samples padded to ``T`` frames.
        lengths : Tensor of int, shape (B,)
            Valid frames of each sample.
        times : Tensor, shape (B, T), optional
            Normalised time of every frame; default ``linspace(0, 1, lengths[b])``.

        Returns
        -------
        self
        """
        P, mask, (B, F) = sequence_points(X, lengths, times, dtype=self.dtype, device=self.device)
        self._gmm = BatchedGMM(self.K, **self._gmm_options()).fit(P, mask)
        self.n_samples_, self.n_features_ = B, F
        d = self._gmm.diagnostics()
        if d["failed_models"]:
            log.warning("gmm encoder: %d of %d GMMs needed a covariance fallback (jittered or replaced "
                        "covariances); see encoder_diagnostics", d["failed_models"], d["models"])
        if d["not_converged"]:
            log.info("gmm encoder: %d of %d GMMs did not converge in max_iter=%d", d["not_converged"], d["models"],
                     self.max_iter)
        return self

    @property
    def diagnostics_(self) -> Dict[str, Any]:
        """Convergence and covariance fallbacks of the ``B * F`` fitted GMMs.

        See :meth:`haul.mixture.BatchedGMM.diagnostics` (plain ints and floats, JSON-ready);
        the main job writes it to ``metrics.json`` as ``encoder_diagnostics``.
        """
        return self.gmm.diagnostics()

    @property
    def gmm(self) -> BatchedGMM:
        """The fitted :class:`BatchedGMM` of all ``B * F`` models (row ``b * F + f``)."""
        if self._gmm is None:
            raise RuntimeError("GMMEncoder is not fitted yet: call fit_many() first")
        return self._gmm

    @property
    def weights_(self) -> torch.Tensor:
        """Tensor, shape (B, F, K)."""
        return self.gmm.weights_.reshape(self.n_samples_, self.n_features_, self.K)

    @property
    def means_(self) -> torch.Tensor:
        """Tensor, shape (B, F, K, 4): ``(t, ξ)`` means, time-sorted."""
        return self.gmm.means_.reshape(self.n_samples_, self.n_features_, self.K, -1)

    @property
    def covariances_(self) -> torch.Tensor:
        """Tensor, shape (B, F, K, 4, 4)."""
        D = self.gmm.means_.shape[-1]
        return self.gmm.covariances_.reshape(self.n_samples_, self.n_features_, self.K, D, D)

    # ---------------------------------------------------------------------- representation
    def part_size(self, part: str) -> int:
        """Values per feature of one part (``D = 4``)."""
        D = 4
        return {"means": self.K * D, "priors": self.K, "covariances": self.K * D * (D + 1) // 2}[part]

    def representation(self, parts: Optional[Sequence[str]] = None) -> torch.Tensor:
        """The fixed-length vector of every sample (layout in the class docstring).

        Parameters
        ----------
        parts : sequence of str, optional
            Any of ``"means"``, ``"priors"``, ``"covariances"``; default the constructor's
            ``representation``.

        Returns
        -------
        Tensor, shape (B, R) with ``R = representation_size(parts)``
        """
        parts = self.default_parts if parts is None else tuple(parts)
        self._check_parts(parts)
        B, F, K = self.n_samples_, self.n_features_, self.K
        blocks = []
        for p in parts:
            if p == "means":
                blocks.append(self.means_.reshape(B, F, -1))
            elif p == "priors":
                blocks.append(self.weights_)
            else:
                cov = self.covariances_
                blocks.append(tri_index(cov.shape[-1], cov.device).upper(cov).reshape(B, F, -1))
        return torch.cat(blocks, dim=-1).reshape(B, -1)

    # ---------------------------------------------------------------------------- scoring
    def log_likelihood(
        self,
        X: TensorLike,
        lengths: TensorLike,
        times: Optional[TensorLike] = None,
        *,
        models: Optional[TensorLike] = None,
    ) -> torch.Tensor:
        """Mean log-likelihood per point of every (sample, feature) under fitted GMMs.

        Parameters
        ----------
        X : Tensor, shape (B', T, F, 3)
        lengths : Tensor of int, shape (B',)
        times : Tensor, shape (B', T), optional
        models : Tensor of int64, shape (B',), optional
            Which fitted sample's models score each sample; default ``arange(B')`` (model
            ``b`` scores sample ``b``, which needs ``B' = B``).

        Returns
        -------
        Tensor, shape (B', F), float64 (0 for a sample of length 0)
        """
        P, mask, (B2, F) = sequence_points(X, lengths, times, dtype=self.dtype, device=self.device)
        if F != self.n_features_:
            raise ValueError(f"X has {F} features, the encoder was fitted on {self.n_features_}")
        if models is None:
            if B2 != self.n_samples_:
                raise ValueError(f"X has {B2} samples for {self.n_samples_} fitted ones; pass models=")
            models = torch.arange(B2, device=self.device)
        m = torch.as_tensor(models, dtype=torch.long, device=self.device).flatten()
        if m.numel() != B2:
            raise ValueError(f"models has {m.numel()} entries for {B2} samples")
        rows = (m[:, None] * F + torch.arange(F, device=self.device)[None]).flatten()
        return self.gmm.score(P, mask, models=rows).reshape(B2, F)

    # ----------------------------------------------------------------------- persistence
    def state_dict(self) -> Dict[str, Any]:
        """Plain tensors (on the CPU) and the config; see :meth:`Encoder.state_dict`."""
        state = super().state_dict()
        if self._gmm is not None:
            g = self._gmm
            state["tensors"] = {
                "weights": self.weights_.detach().cpu().clone(),
                "means": self.means_.detach().cpu().clone(),
                "covariances": self.covariances_.detach().cpu().clone(),
                "converged": g.converged_.reshape(self.n_samples_, self.n_features_).cpu().clone(),
                "n_iter": g.n_iter_.reshape(self.n_samples_, self.n_features_).cpu().clone(),
                "lower_bound": g.lower_bound_.reshape(self.n_samples_, self.n_features_).cpu().clone(),
                "n_points": g.n_points_.reshape(self.n_samples_, self.n_features_).cpu().clone(),
                "n_jitter": g.n_jitter_.reshape(self.n_samples_, self.n_features_).cpu().clone(),
                "n_cov_failed": g.n_cov_failed_.reshape(self.n_samples_, self.n_features_).cpu().clone(),
                "stopped": g.stopped_.reshape(self.n_samples_, self.n_features_).cpu().clone(),
            }
        return state

    def load_state_dict(self, state: Dict[str, Any]) -> "GMMEncoder":
        """Restore fitted parameters saved by :meth:`state_dict` (config must match)."""
        self._check_state(state)
        t = state.get("tensors")
        if t is None:
            self._gmm = None
            return self
        B, F, K, D = t["means"].shape
        if K != self.K:
            raise ValueError(f"state has K={K}, this encoder K={self.K}")
        g = BatchedGMM.from_parameters(
            t["weights"].reshape(B * F, K),
            t["means"].reshape(B * F, K, D),
            t["covariances"].reshape(B * F, K, D, D),
            **self._gmm_options(),
        )
        g.converged_ = t["converged"].reshape(-1).to(g.device)
        g.n_iter_ = t["n_iter"].reshape(-1).to(g.device)
        g.lower_bound_ = t["lower_bound"].reshape(-1).to(g.device, torch.float64)
        # diagnostics (absent from files written before they existed: nothing known)
        for key, attr, dt in (("n_points", "n_points_", torch.float64), ("n_jitter", "n_jitter_", torch.long),
                              ("n_cov_failed", "n_cov_failed_", torch.long), ("stopped", "stopped_", torch.bool)):
            if key in t:
                setattr(g, attr, t[key].reshape(-1).to(g.device, dt))
        self._gmm = g
        self.n_samples_, self.n_features_ = B, F
        return self


def register(reg) -> None:
    """Add the ``gmm`` encoder to ``reg`` (a :class:`haul.registry.Registries`)."""
    reg.encoders.add("gmm", GMMEncoder)
