"""Motion trajectory learning (paper Section III-D): GMR, incremental GMMs, generalisation.

* :func:`haul.trajectory.gmr.gmr` — batched Gaussian Mixture Regression on time (Eqs. 7-9),
  also exported here as :func:`gaussian_mixture_regression` (the package attribute ``gmr``
  stays the submodule, so ``import haul.trajectory.gmr`` and ``from haul.trajectory.gmr
  import gmr`` both mean what they say);
* :class:`~haul.trajectory.incremental.IncrementalGMM` — per-class models learnt one
  demonstration at a time by the direct-update method of Calinon & Billard (2007), with
  :func:`~haul.trajectory.incremental.align_demos` for the DTW alignment of a class;
* :func:`~haul.trajectory.generalisation.generalisation_curves` and
  :func:`~haul.trajectory.generalisation.reproduction_rmse` — the evaluation of Figs. 9, 10, 12.

Importing this package has no side effects (nothing is registered or computed).
"""
from haul.trajectory.generalisation import generalisation_curves, prepare_demos, reproduction_rmse
from haul.trajectory.gmr import gaussian_mixture_regression
from haul.trajectory.incremental import IncrementalGMM, align_demos, demo_points, direct_update

__all__ = [
    "gaussian_mixture_regression",
    "IncrementalGMM",
    "align_demos",
    "demo_points",
    "direct_update",
    "generalisation_curves",
    "prepare_demos",
    "reproduction_rmse",
]
