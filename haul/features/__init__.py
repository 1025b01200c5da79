"""Feature extractors on shared-skeleton positions.

``limb_diff`` (:class:`~haul.features.limb_diff.LimbDifference`): the paper's Eq. (1)
limb-difference vectors ξ, shape ``(B, T, J, 3) -> (B, T, N, 3)``.
"""
from haul.features.limb_diff import DEFAULT_PAIRS, EXTENDED_PAIRS, LimbDifference


def register(reg) -> None:
    """Add the built-in feature extractors to ``reg.features``."""
    from haul.features import limb_diff

    limb_diff.register(reg)


__all__ = ["DEFAULT_PAIRS", "EXTENDED_PAIRS", "LimbDifference", "register"]
