"""DTW alignment of a class's demonstrations, and the incremental trajectory model.

The incremental GMM itself (:class:`IncrementalGMM`, Calinon & Billard's direct update,
:func:`direct_update`, :func:`demo_points`) lives in :mod:`haul.mixture.incremental`; this
module keeps its historical import path and adds :func:`align_demos`.
"""
from __future__ import annotations

from typing import Sequence, Tuple, Union

import torch

from haul.mixture.incremental import STATE_VERSION, IncrementalGMM, TensorLike, demo_points, direct_update
from haul.mixture.kernels import as_dtype

__all__ = ["IncrementalGMM", "align_demos", "demo_points", "direct_update", "STATE_VERSION"]


def align_demos(
    demos: Sequence[TensorLike],
    length: int = 200,
    *,
    reference: str = "medoid",
    window=None,
    dtype: Union[torch.dtype, str] = torch.float32,
    device: Union[str, torch.device] = "cpu",
) -> Tuple[torch.Tensor, torch.Tensor]:
    """DTW-align the demonstrations of one class to a common reference.

    Parameters
    ----------
    demos : sequence of Tensor or ndarray, each shape (T_i, F, 3)
    length : int
        Frames of the aligned output.
    reference : {"medoid", "first", "longest"}
        Reference choice of :class:`haul.align.dtw.DTWAligner`.
    window : int or float, optional
        Sakoe-Chiba band.
    dtype, device
        Working dtype and device.

    Returns
    -------
    aligned : Tensor, shape (n, length, F, 3)
    times : Tensor, shape (n, length)
        Normalised time stamps ``linspace(0, 1, length)``.
    """
    from haul.align.dtw import DTWAligner  # local: keep the import graph light

    if len(demos) == 0:
        raise ValueError("align_demos: no demonstrations given")
    al = DTWAligner(length=length, window=window, reference=reference, dtype=as_dtype(dtype), device=device)
    return al.align([torch.as_tensor(d) for d in demos])


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)
