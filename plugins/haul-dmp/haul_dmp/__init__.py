"""haul-dmp: a haul plugin with a Dynamic Movement Primitive encoder (registry name ``dmp``)."""
from haul_dmp.dmp import (
    DMPEncoder,
    basis_centers_widths,
    design_matrix,
    euler_schedule,
    fit_weights,
    forcing_features,
    resample_demos,
    rollout_dmp,
)

__all__ = [
    "DMPEncoder",
    "basis_centers_widths",
    "design_matrix",
    "euler_schedule",
    "fit_weights",
    "forcing_features",
    "resample_demos",
    "rollout_dmp",
]
