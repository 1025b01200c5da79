"""Encoders: one fitted model per (sample, feature) sequence -> fixed-length representations.

:mod:`haul.encoders.base` defines the :class:`Encoder` interface; :mod:`haul.encoders.gmm`
holds the batched GMM (:class:`BatchedGMM`) and the ``gmm`` encoder.  Importing registers
nothing; see each module's ``register(reg)``.
"""
from haul.encoders.base import Encoder, default_times, sequence_points
from haul.encoders.gmm import BatchedGMM, GMMEncoder, select_k_bic

__all__ = ["Encoder", "BatchedGMM", "GMMEncoder", "select_k_bic", "default_times", "sequence_points"]
