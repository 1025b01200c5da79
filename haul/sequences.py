"""Padding variable-length sequences into batches: the helper every stage shares."""
from __future__ import annotations

from typing import Optional, Sequence, Tuple, Union

import numpy as np
import torch

__all__ = ["pad_sequences"]

ArrayLike = Union[torch.Tensor, np.ndarray]


def _float_dtype(*tensors: torch.Tensor, dtype: Optional[torch.dtype] = None) -> torch.dtype:
    if dtype is not None:
        return dtype
    dts = [t.dtype for t in tensors]
    if all(d.is_floating_point for d in dts):
        out = dts[0]
        for d in dts[1:]:
            out = torch.promote_types(out, d)
        return out
    return torch.get_default_dtype()


def pad_sequences(
    sequences: Sequence[ArrayLike],
    *,
    dtype: Optional[torch.dtype] = None,
    device: Union[str, torch.device, None] = None,
) -> Tuple[torch.Tensor, torch.Tensor]:
    """Stack variable-length sequences into one zero-padded tensor.

    Parameters
    ----------
    sequences : sequence of Tensor or ndarray, each shape (T_i, ...)
        Same trailing shape for all.
    dtype : torch.dtype, optional
        Default: the promoted floating dtype of the inputs (default dtype for integers).
    device : str or torch.device, optional
        Default: the device of the first sequence.

    Returns
    -------
    padded : Tensor, shape (B, max T_i, ...)
    lengths : LongTensor, shape (B,)
    """
    seqs = [torch.as_tensor(s) for s in sequences]
    if not seqs:
        raise ValueError("pad_sequences: no sequences given")
    tail = seqs[0].shape[1:]
    for n, s in enumerate(seqs):
        if s.dim() < 1 or s.shape[1:] != tail:
            raise ValueError(f"sequence {n} has shape {tuple(s.shape)}; expected (T, {', '.join(map(str, tail))})")
        if s.shape[0] < 1:
            raise ValueError(f"sequence {n} is empty")
    dtype = _float_dtype(*seqs, dtype=dtype)
    device = torch.device(device) if device is not None else seqs[0].device
    lengths = torch.tensor([s.shape[0] for s in seqs], dtype=torch.long, device=device)
    out = torch.zeros((len(seqs), int(lengths.max())) + tuple(tail), dtype=dtype, device=device)
    for n, s in enumerate(seqs):
        out[n, : s.shape[0]] = s.to(device=device, dtype=dtype)
    return out, lengths
