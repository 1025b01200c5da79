"""Batched Gaussian Mixture Regression (paper Section III-D, Eqs. 7-9): see :mod:`haul.mixture.gmr`.

This module keeps the historical import path ``haul.trajectory.gmr``; the implementation is
:func:`haul.mixture.gmr`.
"""
from haul.mixture.gmr import COVARIANCES, gaussian_mixture_regression, gmr

__all__ = ["gmr", "gaussian_mixture_regression", "COVARIANCES"]
