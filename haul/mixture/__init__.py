"""haul.mixture — batched Gaussian mixtures: EM, the incremental GMM, GMR and their kernels.

Public API (shapes in each docstring, batch first):

* :class:`BatchedGMM` — EM for ``B`` independent GMMs at once (``fit``, ``score_samples``,
  ``predict_proba``, ``score``, ``bic``, ``diagnostics``); :func:`select_k_bic`.
* :class:`IncrementalGMM` and :func:`direct_update` — Calinon & Billard's direct-update
  incremental learning of one mixture per feature; :func:`demo_points`.
* :func:`gmr` — batched Gaussian Mixture Regression (conditional mean and covariance).
* Kernels (:mod:`haul.mixture.kernels`, :mod:`haul.mixture.init`): :func:`as_dtype`,
  :func:`as_device`, :class:`StandardFrame`, :class:`TriIndex`, :func:`quadratic_features`,
  :func:`gaussian_coefficients` (and :func:`diagonal_features` / :func:`diagonal_coefficients`
  for diagonal covariances), :func:`jittered_cholesky` (the one Cholesky policy: jitter,
  then fall back, always counted — never raised), :func:`kmeans` (k-means++ and Lloyd),
  :func:`time_bins`.

Example
-------
>>> import torch
>>> from haul.mixture import BatchedGMM
>>> X = torch.randn(100, 200, 4)                 # 100 data sets of 200 points in 4-D
>>> g = BatchedGMM(5, random_state=0).fit(X)
>>> g.means_.shape, g.diagnostics()["converged"]
(torch.Size([100, 5, 4]), 100)
"""
from haul.mixture.em import COV_TYPES, INITS, BatchedGMM, select_k_bic, summarize_diagnostics
from haul.mixture.gmr import COVARIANCES, gmr
from haul.mixture.incremental import STATE_VERSION, IncrementalGMM, demo_points, direct_update
from haul.mixture.init import kmeans, kmeans_trials, nearest_center, sample_indices, time_bins
from haul.mixture.kernels import (
    LOG_2PI,
    CholeskyResult,
    StandardFrame,
    TriIndex,
    as_device,
    as_dtype,
    default_jitter,
    diagonal_coefficients,
    diagonal_features,
    dtype_name,
    gaussian_coefficients,
    jittered_cholesky,
    quadratic_features,
    stable_exp_floor,
    tri_index,
)

__all__ = [
    "BatchedGMM",
    "COVARIANCES",
    "COV_TYPES",
    "CholeskyResult",
    "INITS",
    "IncrementalGMM",
    "LOG_2PI",
    "STATE_VERSION",
    "StandardFrame",
    "TriIndex",
    "as_device",
    "as_dtype",
    "default_jitter",
    "demo_points",
    "diagonal_coefficients",
    "diagonal_features",
    "direct_update",
    "dtype_name",
    "gaussian_coefficients",
    "gmr",
    "jittered_cholesky",
    "kmeans",
    "kmeans_trials",
    "nearest_center",
    "quadratic_features",
    "sample_indices",
    "select_k_bic",
    "stable_exp_floor",
    "summarize_diagnostics",
    "time_bins",
    "tri_index",
]
