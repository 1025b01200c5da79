"""Encoders with one universal model (``fit_universal``, e.g. ``encoder=fisher``) in the recognizer.

Such an encoder is fitted on the *training* samples of a fold only and then encodes every
sample (training and test) with that one model; a saved model keeps it to label new data.
"""
from __future__ import annotations

from typing import Optional, Sequence

from haul.align.dtw import pad_sequences


def fit_universal(encoder, samples: Sequence) -> None:
    """Fit ``encoder``'s universal model on the frames of ``samples`` (:class:`haul.recognition.Sample`)."""
    X, lengths = pad_sequences([s.xi for s in samples])
    times, _ = pad_sequences([s.times for s in samples])
    encoder.fit_universal(X, lengths, times)


def universal_encoder(rec, samples: Sequence, fit_on: Optional[Sequence[int]]):
    """A universal encoder fitted on ``samples[fit_on]``; with ``fit_on=None`` the recognizer's
    stored one (fitted by an earlier call), else one fitted on all ``samples``."""
    if fit_on is None and rec.encoder_ is not None:
        return rec.encoder_
    enc = rec.new_encoder()
    fit_universal(enc, samples if fit_on is None else [samples[int(i)] for i in fit_on])
    return enc
