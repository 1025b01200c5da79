"""Feature extractors on shared-skeleton positions.

All map shared-skeleton positions ``(B, T, 16, 3)`` to 3-D vectors ``(B, T, N, 3)``:

``limb_diff`` (:class:`~haul.features.limb_diff.LimbDifference`): the paper's Eq. (1)
limb-difference vectors ξ.

``joints`` (:class:`~haul.features.joints.JointVectors`): relative joint positions
``p_b - p_a`` (or unit directions); ``joint_velocity``
(:class:`~haul.features.joints.JointVelocities`): their per-frame velocities.

``combined`` (:class:`~haul.features.combined.CombinedFeatures`): ξ, root-relative joint
positions, the hand-to-hand vector and arm velocities in one stack.
"""
from haul.features.combined import CombinedFeatures
from haul.features.joints import JointVectors, JointVelocities
from haul.features.limb_diff import DEFAULT_PAIRS, EXTENDED_PAIRS, LimbDifference


def register(reg) -> None:
    """Add the built-in feature extractors to ``reg.features``."""
    from haul.features import combined, joints, limb_diff

    limb_diff.register(reg)
    joints.register(reg)
    combined.register(reg)


__all__ = ["DEFAULT_PAIRS", "EXTENDED_PAIRS", "CombinedFeatures", "JointVectors", "JointVelocities", "LimbDifference",
           "register"]
