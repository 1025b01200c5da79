"""haul-hmm: a batched Gaussian hidden Markov model encoder for haul (registry name ``hmm``)."""
from haul_hmm.hmm import BatchedHMM, HMMEncoder

__all__ = ["BatchedHMM", "HMMEncoder"]
