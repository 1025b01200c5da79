"""Temporal alignment of variable-length sequences.

``dtw`` (:class:`~haul.align.dtw.DTWAligner`): batched Euclidean DTW to a reference sequence,
then linear resampling to a fixed length with normalised time stamps in [0, 1].

The DTW function itself is :func:`haul.align.dtw.dtw`; it is deliberately not re-exported
here, so that ``haul.align.dtw`` stays the module (``from haul.align import dtw`` then
``dtw.register(reg)``, as :mod:`haul.components` does).
"""
from haul.align.dtw import DTWAligner, pad_sequences, pairwise_dtw, resample


def register(reg) -> None:
    """Add the built-in aligners to ``reg.aligners``."""
    from haul.align import dtw

    dtw.register(reg)


__all__ = ["DTWAligner", "pad_sequences", "pairwise_dtw", "resample", "register"]
