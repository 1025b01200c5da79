"""Euclidean dynamic time warping as a batched torch program, and a DTW temporal aligner.

:func:`dtw` aligns ``B`` pairs of padded sequences at once.  The cumulative cost

.. math:: D_{i,j} = C_{i,j} + \\min(D_{i-1,j-1}, D_{i-1,j}, D_{i,j-1}), \\quad D_{-1,-1} = 0,

with :math:`C_{i,j} = \\lVert x_i - y_j \\rVert_2`, is computed one anti-diagonal
``k = i + j`` at a time for every pair together (a wavefront): the only Python loop is over
the ``Tx + Ty - 1`` diagonals, each three tensor operations on zero-copy strided views of
one padded, batch-innermost cost buffer that becomes the cumulative cost in place.
Backtracking is batched the same way (one loop over path steps, all pairs together).

:class:`DTWAligner` (registry name ``dtw``) brings a set of variable-length sequences onto
the time axis of a reference sequence and resamples them to a fixed number of frames, the
paper's Section III-B temporal alignment before GMM encoding.  :func:`resample` is the
alignment-free linear resampling it uses, for reuse on test instances.

Step pattern: symmetric, unit weights (``symmetric1``); cost is the unnormalised sum of
Euclidean frame distances along the optimal path.  Ties prefer the diagonal, then ``i - 1``,
then ``j - 1``.  Inputs should be finite in their valid frames (fill gaps first, see
:mod:`haul.data.gaps`): a NaN gives that pair a NaN cost and a placeholder
(diagonal-first) path.  Padded frames beyond the lengths are ignored.
"""
from __future__ import annotations

from typing import List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.mixture.kernels import as_dtype
from haul.sequences import _float_dtype, pad_sequences  # pad_sequences: re-exported here

__all__ = ["dtw", "pairwise_dtw", "resample", "pad_sequences", "DTWAligner", "register"]

ArrayLike = Union[torch.Tensor, np.ndarray]
SeqInput = Union[ArrayLike, Sequence[ArrayLike]]
Window = Optional[Union[int, float]]

#: Reference choices of :class:`DTWAligner`.
REFERENCES = ("medoid", "first", "longest")


# ----------------------------------------------------------------------------------------------
# batching helpers
# ----------------------------------------------------------------------------------------------
def _lengths(lengths, B: int, T: int, device, name: str) -> torch.Tensor:
    if lengths is None:
        return torch.full((B,), T, dtype=torch.long, device=device)
    L = torch.as_tensor(lengths, device=device).long().reshape(-1)
    if L.shape[0] != B:
        raise ValueError(f"{name}: {L.shape[0]} lengths for a batch of {B}")
    if B and (int(L.min()) < 1 or int(L.max()) > T):
        raise ValueError(f"{name}: lengths must lie in [1, {T}], got min {int(L.min())}, max {int(L.max())}")
    return L


def _as_batch(X: SeqInput, lengths, name: str, *, dtype=None, device=None, ndim: int = 3):
    """``(B, T, ...)`` tensor and lengths from a padded tensor, one sequence or a list."""
    if isinstance(X, (list, tuple)):
        if lengths is not None:
            raise ValueError(f"{name}: lengths are taken from a list of sequences; do not pass them")
        return pad_sequences(X, dtype=dtype, device=device)
    X = torch.as_tensor(X)
    if device is not None:
        X = X.to(device)
    if X.dim() == ndim - 1:
        X = X.unsqueeze(0)
        if lengths is not None:
            lengths = torch.as_tensor(lengths).reshape(1)
    if X.dim() != ndim:
        raise ValueError(f"{name}: expected a tensor of {ndim} dimensions (B, T, ...), got shape {tuple(X.shape)}")
    X = X.to(_float_dtype(X, dtype=dtype))
    return X, _lengths(lengths, X.shape[0], X.shape[1], X.device, name)


def _band(Lx: torch.Tensor, Ly: torch.Tensor, window: Window) -> Tuple[torch.Tensor, torch.Tensor]:
    """Per-pair allowed range ``lo <= j - i <= hi`` of the Sakoe-Chiba band.

    The band is widened by the length difference, so the end cell is always reachable.
    """
    if isinstance(window, float) and 0 < window < 1:
        w = torch.ceil(window * torch.maximum(Lx, Ly).double()).long()
    else:
        if not float(window) >= 0 or float(window) != int(window):
            raise ValueError(f"window must be a whole number of frames >= 0 or a fraction in (0, 1), got {window}")
        w = torch.full_like(Lx, int(window))
    lo = -(w + (Lx - Ly).clamp_min(0))
    hi = w + (Ly - Lx).clamp_min(0)
    return lo, hi


# ----------------------------------------------------------------------------------------------
# DTW
# ----------------------------------------------------------------------------------------------
def _cost_padded(
    X: torch.Tensor,
    Y: torch.Tensor,
    Lx: Optional[torch.Tensor] = None,
    Ly: Optional[torch.Tensor] = None,
    chunk_cells: int = 2**19,
) -> torch.Tensor:
    """Cost matrices in the padded batch-last layout of the forward pass.

    Returns ``P`` of shape (Tx + 1, Ty + 1, B), contiguous: ``P[i + 1, j + 1, b] =
    ||X[b, i] - Y[b, j]||`` for ``i < Lx[b]``, ``j < Ly[b]``; border row/column ``inf``
    except ``P[0, 0] = 0`` (that is ``D[-1, -1] = 0``).  Consecutive pairs are processed in
    chunks of about ``chunk_cells`` cells, each cropped to its longest lengths (so padding
    costs little when the batch is sorted by length); cells beyond a pair's lengths are left
    unspecified.  See :func:`cost_matrix` for the arithmetic.
    """
    B, Tx, _ = X.shape
    Ty = Y.shape[1]
    out = torch.empty((Tx + 1, Ty + 1, B), dtype=X.dtype, device=X.device)
    out[0] = float("inf")
    out[:, 0] = float("inf")
    out[0, 0] = 0.0
    lx_all = [Tx] * B if Lx is None else Lx.tolist()
    ly_all = [Ty] * B if Ly is None else Ly.tolist()
    s = 0
    while s < B:
        # grow the chunk while its cropped size stays within chunk_cells
        e, mx, my = s + 1, lx_all[s], ly_all[s]
        while e < B and max(mx, lx_all[e]) * max(my, ly_all[e]) * (e - s + 1) <= chunk_cells:
            mx, my = max(mx, lx_all[e]), max(my, ly_all[e])
            e += 1
        x, y = X[s:e, :mx], Y[s:e, :my]
        if X.dtype == torch.float64:
            c = torch.cdist(x, y, compute_mode="donot_use_mm_for_euclid_dist")
        else:
            x, y = x.double(), y.double()
            m = y.mean(1, keepdim=True)
            x, y = x - m, y - m
            c = torch.baddbmm((y * y).sum(-1).unsqueeze(1), x, y.transpose(1, 2), alpha=-2.0)
            c.add_((x * x).sum(-1).unsqueeze(2)).clamp_min_(0.0).sqrt_()
        out[1 : mx + 1, 1 : my + 1, s:e] = c.permute(1, 2, 0)
        s = e
    return out


def cost_matrix(X: torch.Tensor, Y: torch.Tensor, *, chunk_cells: int = 2**19) -> torch.Tensor:
    """Euclidean frame-to-frame distances.

    Parameters
    ----------
    X : Tensor, shape (B, Tx, D)
    Y : Tensor, shape (B, Ty, D)
    chunk_cells : int
        Cells per chunk of pairs (bounds the float64 temporaries and keeps them in cache).

    Returns
    -------
    C : Tensor, shape (B, Tx, Ty)
        ``C[b, i, j] = ||X[b, i] - Y[b, j]||`` in the dtype of ``X`` (a view of the
        batch-last storage that :func:`dtw` works on).

    Notes
    -----
    float64 inputs use direct differences (exact to rounding).  Other dtypes use the Gram
    expansion ``|x|^2 + |y|^2 - 2 x.y`` (a batched matrix product, about twice as fast as
    direct differences here) computed in float64 after centring each pair on the mean of
    ``Y``, so the result is exact to the output dtype's rounding, also for near-identical
    frames.
    """
    return _cost_padded(X, Y, chunk_cells=chunk_cells)[1:, 1:].permute(2, 0, 1)


def _accumulate(P: torch.Tensor, Lx: torch.Tensor, Ly: torch.Tensor, window: Window) -> torch.Tensor:
    """Wavefront forward pass, in place.

    ``P`` is the padded batch-last cost of :func:`_cost_padded`, shape (Tx + 1, Ty + 1, B);
    it is overwritten with the cumulative cost ``D`` (``P[i + 1, j + 1] = D[i, j]``; inf
    outside the band; cells beyond a pair's lengths hold values no valid cell depends on,
    since ``D[i, j]`` only depends on cells ``(i', j')`` with ``i' <= i``, ``j' <= j``).
    Each anti-diagonal is a zero-copy strided view of shape (n, B), batch contiguous, and
    its three predecessors are views of the two previous diagonals.

    Returns
    -------
    cost : Tensor, shape (B,)
        ``D[Lx - 1, Ly - 1]`` of each pair.
    """
    Tx, Ty, B = P.shape[0] - 1, P.shape[1] - 1, P.shape[2]
    dev = P.device
    glo, ghi = -(Tx - 1), Ty - 1
    if window is not None:
        lo, hi = _band(Lx, Ly, window)
        d = torch.arange(Ty, device=dev).view(1, Ty, 1) - torch.arange(Tx, device=dev).view(Tx, 1, 1)
        P[1:, 1:].masked_fill_((d < lo.view(1, 1, B)) | (d > hi.view(1, 1, B)), float("inf"))
        glo, ghi = max(glo, int(lo.min())), min(ghi, int(hi.max()))
    base = P.storage_offset()
    row = (Ty + 1) * B  # stride of i in P
    step = Ty * B  # from padded (i + 1, j + 1) to (i + 2, j)
    for k in range(int((Lx + Ly).max()) - 1):
        # cells (i, k - i) inside the matrix and inside the union of the bands
        i0 = max(0, k - Ty + 1, -((ghi - k) // 2))  # ceil((k - ghi) / 2)
        i1 = min(k, Tx - 1, (k - glo) // 2)
        if i1 < i0:
            continue
        n = i1 - i0 + 1
        off = base + (i0 + 1) * row + (k - i0 + 1) * B  # padded (i0 + 1, k - i0 + 1)
        cur = P.as_strided((n, B), (step, 1), off)
        up = P.as_strided((n, B), (step, 1), off - row)  # D[i - 1, j]
        left = P.as_strided((n, B), (step, 1), off - B)  # D[i, j - 1]
        diag = P.as_strided((n, B), (step, 1), off - row - B)  # D[i - 1, j - 1]
        cur.add_(torch.minimum(torch.minimum(diag, up), left))
    return P[Lx, Ly, torch.arange(B, device=dev)]


def _backtrack(P: torch.Tensor, Lx: torch.Tensor, Ly: torch.Tensor, cost: torch.Tensor) -> List[torch.Tensor]:
    """Batched backtracking on the padded cumulative cost ``P`` (Tx + 1, Ty + 1, B).

    Every pair starts at its end cell and moves to the least of its three predecessors
    (ties: diagonal, then ``i - 1``, then ``j - 1``, the order the forward pass minimised
    in) until it reaches ``(0, 0)``; the inf border keeps paths inside the matrix.
    """
    Tx, Ty, B = P.shape[0] - 1, P.shape[1] - 1, P.shape[2]
    dev = P.device
    bad = ~torch.isfinite(cost)
    if bool(bad.any()):  # unreachable / NaN pairs: any valid path (diagonal first)
        P[1:, 1:, bad] = 0.0
    flat = P.reshape(-1)
    row = (Ty + 1) * B
    bi = torch.arange(B, device=dev)
    offs = torch.tensor([row + B, row, B], device=dev)  # diag, up, left
    origin = row + B + bi  # padded (1, 1), i.e. cell (0, 0)
    p = Lx * row + Ly * B + bi  # padded (Lx, Ly)
    S = int((Lx + Ly).max()) - 1  # longest possible path
    hist = torch.empty((S, B), dtype=torch.long, device=dev)
    for s in range(S):
        hist[s] = p
        if s == S - 1:
            break
        c = flat[p.unsqueeze(1) - offs].argmin(1)
        p = p - offs[c] * (p != origin)
    n = (hist != origin).sum(0) + 1
    cell = torch.div(hist, B, rounding_mode="floor")
    ij = torch.stack((torch.div(cell, Ty + 1, rounding_mode="floor") - 1, cell % (Ty + 1) - 1), -1).cpu()
    return [ij[: int(n_b), b].flip(0) for b, n_b in enumerate(n.tolist())]


def dtw(
    X: SeqInput,
    Y: SeqInput,
    x_lengths: Optional[ArrayLike] = None,
    y_lengths: Optional[ArrayLike] = None,
    *,
    window: Window = None,
    return_paths: bool = True,
) -> Tuple[torch.Tensor, Optional[List[torch.Tensor]]]:
    """Euclidean DTW of ``B`` pairs of sequences at once.

    Parameters
    ----------
    X : Tensor or ndarray, shape (B, Tx, D); or (Tx, D); or a list of (Tx_b, D)
        First sequence of each pair, zero-padded beyond ``x_lengths``.
    Y : Tensor or ndarray, shape (B, Ty, D); or (Ty, D); or a list of (Ty_b, D)
        Second sequence of each pair.
    x_lengths, y_lengths : array-like of int, shape (B,), optional
        Valid frames per pair; default the full padded length.
    window : int or float, optional
        Sakoe-Chiba band: cell ``(i, j)`` is allowed when
        ``-w - max(0, Lx - Ly) <= j - i <= w + max(0, Ly - Lx)`` (widened by the length
        difference so the end cell stays reachable).  An int is ``w`` in frames; a float in
        (0, 1) is a fraction of ``max(Lx, Ly)`` (rounded up).  ``None``: no constraint.
    return_paths : bool
        Also backtrack the warping paths (costs about a third more time, no extra memory).

    Returns
    -------
    cost : Tensor, shape (B,)
        Sum of ``||x_i - y_j||`` along each optimal path, in the promoted floating dtype of
        the inputs.
    paths : list of LongTensor, each shape (P_b, 2), or None
        Index pairs ``(i, j)`` of each warping path, from ``(0, 0)`` to
        ``(Lx_b - 1, Ly_b - 1)``, each step ``(1, 1)``, ``(1, 0)`` or ``(0, 1)``; on the CPU.

    Notes
    -----
    Memory is one ``(Tx + 1) * (Ty + 1) * B`` buffer of the working dtype (the padded
    batch-last cost matrix, which the forward pass overwrites with the cumulative cost and
    the backtracking reads); split very large batches (see :func:`pairwise_dtw`).  Pairs are
    processed internally in order of length; results come back in the input order.
    """
    X, Lx = _as_batch(X, x_lengths, "dtw X")
    Y, Ly = _as_batch(Y, y_lengths, "dtw Y", device=X.device)
    if X.shape[0] != Y.shape[0]:
        raise ValueError(f"dtw: X holds {X.shape[0]} sequences but Y holds {Y.shape[0]}")
    if X.shape[2] != Y.shape[2]:
        raise ValueError(f"dtw: X has {X.shape[2]} features per frame but Y has {Y.shape[2]}")
    dt = _float_dtype(X, Y)
    X, Y = X.to(dt), Y.to(dt)
    if X.shape[0] == 0:
        return torch.zeros(0, dtype=dt, device=X.device), ([] if return_paths else None)
    # work in order of length, so that the cost chunks crop away most of the padding
    order = torch.argsort(Lx * (int(Ly.max()) + 1) + Ly, stable=True)
    sort = not bool((order == torch.arange(order.shape[0], device=order.device)).all())
    if sort:
        X, Y, Lx, Ly = X[order], Y[order], Lx[order], Ly[order]
    P = _cost_padded(X, Y, Lx, Ly)  # (Tx + 1, Ty + 1, B): batch innermost, inf border
    cost = _accumulate(P, Lx, Ly, window)
    paths = _backtrack(P, Lx, Ly, cost) if return_paths else None
    if sort:
        cost = torch.empty_like(cost).index_copy_(0, order, cost)
        if paths is not None:
            out: List[Optional[torch.Tensor]] = [None] * len(paths)
            for k, b in enumerate(order.tolist()):
                out[b] = paths[k]
            paths = out  # type: ignore[assignment]
    return cost, paths


def pairwise_dtw(
    sequences: SeqInput,
    lengths: Optional[ArrayLike] = None,
    *,
    window: Window = None,
    normalise: bool = False,
    max_cells: int = 2**25,
) -> torch.Tensor:
    """DTW cost between every two sequences, batched over the pairs.

    Parameters
    ----------
    sequences : Tensor, shape (N, T, D), with ``lengths``; or a list of (T_n, D)
    lengths : array-like of int, shape (N,), optional
    window : int or float, optional
        As in :func:`dtw`.
    normalise : bool
        Divide each cost by ``Lx + Ly`` (the cost per step of the longest possible path), so
        long sequences are not penalised for their length.
    max_cells : int
        Upper bound on cost-matrix cells per batched :func:`dtw` call (memory control).

    Returns
    -------
    M : Tensor, shape (N, N)
        Symmetric, zero diagonal.
    """
    S, L = _as_batch(sequences, lengths, "pairwise_dtw")
    N, T = S.shape[:2]
    M = torch.zeros((N, N), dtype=S.dtype, device=S.device)
    a, b = torch.triu_indices(N, N, offset=1, device=S.device)
    per = max(1, max_cells // max(1, T * T))
    for s in range(0, a.shape[0], per):
        ia, ib = a[s : s + per], b[s : s + per]
        c, _ = dtw(S[ia], S[ib], L[ia], L[ib], window=window, return_paths=False)
        if normalise:
            c = c / (L[ia] + L[ib]).to(c.dtype)
        M[ia, ib] = c
        M[ib, ia] = c
    return M


# ----------------------------------------------------------------------------------------------
# resampling and alignment
# ----------------------------------------------------------------------------------------------
def resample(
    seq: SeqInput, length: int, lengths: Optional[ArrayLike] = None, *, batched: Optional[bool] = None
) -> torch.Tensor:
    """Linearly interpolate sequences to a fixed number of frames.

    Frame ``m`` of the output samples the input at fractional frame
    ``m * (L - 1) / (length - 1)``, so the first and last frames are kept exactly.

    Parameters
    ----------
    seq : list of Tensor or ndarray, each (T_b, ...); or Tensor or ndarray, shape (T, ...)
        for one sequence, or shape (B, T, ...) for a padded batch (with ``lengths`` or
        ``batched=True``)
    length : int
        Output frames, >= 1 (``1`` keeps the first frame).
    lengths : array-like of int, shape (B,), optional
        Valid frames of a padded batch; implies ``batched``; default ``T`` for every row.
    batched : bool, optional
        Whether a tensor ``seq`` is a batch ``(B, T, ...)``.  Default: ``True`` for a list or
        when ``lengths`` is given, else ``False`` (one ``(T, ...)`` sequence).

    Returns
    -------
    out : Tensor, shape (B, length, ...); (length, ...) for one unbatched sequence
        Floating dtype of the input (default dtype for integers).
    """
    length = int(length)
    if length < 1:
        raise ValueError(f"resample: length must be >= 1, got {length}")
    if isinstance(seq, (list, tuple)):
        if lengths is not None:
            raise ValueError("resample: lengths are taken from a list of sequences; do not pass them")
        X, L = pad_sequences(seq)
        single = False
    else:
        X = torch.as_tensor(seq)
        X = X if X.is_floating_point() else X.to(torch.get_default_dtype())
        single = not (batched if batched is not None else lengths is not None)
        if single:
            if lengths is not None:
                raise ValueError("resample: lengths given for an unbatched sequence (batched=False)")
            X = X.unsqueeze(0)
        if X.dim() < 2:
            raise ValueError(f"resample: expected (B, T, ...) sequences, got shape {tuple(X.shape)}")
        L = _lengths(lengths, X.shape[0], X.shape[1], X.device, "resample")
    B, T = X.shape[:2]
    tail = X.shape[2:]
    flat = X.reshape(B, T, -1)
    if length == 1:
        u = torch.zeros((B, 1), dtype=flat.dtype, device=X.device)
    else:
        frac = torch.linspace(0.0, 1.0, length, dtype=torch.float64, device=X.device)
        u = (frac.unsqueeze(0) * (L - 1).unsqueeze(1).double()).to(flat.dtype)  # (B, length)
    last = (L - 1).unsqueeze(1)
    i0 = torch.minimum(torch.floor(u).long().clamp_(min=0), last)
    i1 = torch.minimum(i0 + 1, last)
    w = (u - i0.to(u.dtype)).unsqueeze(-1)
    F = flat.shape[-1]
    x0 = flat.gather(1, i0.unsqueeze(-1).expand(B, length, F))
    x1 = flat.gather(1, i1.unsqueeze(-1).expand(B, length, F))
    out = (x0 + w * (x1 - x0)).reshape((B, length) + tuple(tail))
    return out[0] if single else out


def _average_onto_reference(X: torch.Tensor, paths: List[torch.Tensor], Lr: int) -> torch.Tensor:
    """Mean of each sequence's frames aligned to each reference frame.

    ``X`` (B, T, D); ``paths[b]`` (P_b, 2) indices (i in X[b], j in reference) -> (B, Lr, D).
    """
    B, T, D = X.shape
    sizes = [p.shape[0] for p in paths]
    P = torch.cat(paths).to(X.device)
    bidx = torch.repeat_interleave(torch.arange(B, device=X.device), torch.tensor(sizes, device=X.device))
    src = X[bidx, P[:, 0]]  # (sum P_b, D)
    dst = bidx * Lr + P[:, 1]
    out = torch.zeros((B * Lr, D), dtype=X.dtype, device=X.device).index_add_(0, dst, src)
    cnt = torch.bincount(dst, minlength=B * Lr).to(X.dtype).clamp_min(1)
    return (out / cnt.unsqueeze(1)).view(B, Lr, D)


class DTWAligner:
    """Align variable-length sequences to a reference with DTW and resample to fixed length.

    Parameters
    ----------
    length : int
        Frames of the aligned output.
    window : int or float, optional
        Sakoe-Chiba band of :func:`dtw` (frames, or a fraction in (0, 1) of the longer length).
    reference : {"medoid", "first", "longest"}
        Which of the given sequences is the reference: the one with the least total
        length-normalised DTW cost ``cost / (Lx + Ly)`` to all others (computed batched over
        all pairs), the first one, or the longest (first of equals).
    dtype : torch.dtype
        Working and output dtype.
    device : str or torch.device

    Attributes
    ----------
    reference_index_ : int
        Index of the reference in the last :meth:`align` call.
    reference_ : Tensor, shape (L_ref, ...)
        The reference sequence of the last call.
    costs_ : Tensor, shape (B,)
        DTW cost of each sequence to the reference.
    paths_ : list of LongTensor, each (P_b, 2)
        Warping paths ``(frame of sequence b, frame of reference)``.
    pairwise_ : Tensor, shape (B, B) or None
        Normalised pairwise costs when ``reference="medoid"``.

    Examples
    --------
    >>> al = DTWAligner(length=100)
    >>> aligned, times = al.align([torch.randn(80, 10, 3), torch.randn(120, 10, 3)])
    >>> aligned.shape, times.shape
    (torch.Size([2, 100, 10, 3]), torch.Size([2, 100]))
    """

    def __init__(
        self,
        length: int = 200,
        window: Window = None,
        reference: str = "medoid",
        dtype: torch.dtype = torch.float32,
        device: Union[str, torch.device] = "cpu",
    ) -> None:
        if int(length) < 1:
            raise ValueError(f"dtw aligner: length must be >= 1, got {length}")
        if reference not in REFERENCES:
            raise ValueError(f"dtw aligner: reference must be one of {REFERENCES}, got {reference!r}")
        if window is not None and (float(window) < 0):
            raise ValueError(f"dtw aligner: window must be >= 0, got {window}")
        self.length = int(length)
        self.window = window
        self.reference = reference
        self.dtype = as_dtype(dtype)
        self.device = torch.device(device)
        self.reference_index_: Optional[int] = None
        self.reference_: Optional[torch.Tensor] = None
        self.costs_: Optional[torch.Tensor] = None
        self.paths_: Optional[List[torch.Tensor]] = None
        self.pairwise_: Optional[torch.Tensor] = None

    def __repr__(self) -> str:
        return f"DTWAligner(length={self.length}, window={self.window}, reference={self.reference!r})"

    def times(self, batch: int = 1) -> torch.Tensor:
        """Normalised time stamps of the output frames.

        Returns
        -------
        Tensor, shape (batch, length)
            ``linspace(0, 1, length)`` per row.
        """
        t = torch.linspace(0.0, 1.0, self.length, dtype=self.dtype, device=self.device)
        if self.length == 1:
            t = torch.zeros(1, dtype=self.dtype, device=self.device)
        return t.unsqueeze(0).expand(batch, self.length).clone()

    def _prepare(self, sequences: SeqInput, lengths) -> Tuple[torch.Tensor, torch.Tensor, Tuple[int, ...]]:
        if isinstance(sequences, (list, tuple)):
            X, L = pad_sequences(sequences, dtype=self.dtype, device=self.device)
        else:
            X = torch.as_tensor(sequences).to(device=self.device, dtype=self.dtype)
            if X.dim() < 3:
                raise ValueError(
                    f"dtw aligner: expected a list of (T_i, F, 3) / (T_i, D) sequences or a padded "
                    f"(B, T, ...) tensor, got shape {tuple(X.shape)}"
                )
            L = _lengths(lengths, X.shape[0], X.shape[1], X.device, "dtw aligner")
        if X.dim() < 3:  # list of (T_i,) scalars
            X = X.unsqueeze(-1)
        tail = tuple(X.shape[2:])
        return X.reshape(X.shape[0], X.shape[1], -1), L, tail

    def _choose_reference(self, X: torch.Tensor, L: torch.Tensor) -> int:
        self.pairwise_ = None
        if self.reference == "first" or X.shape[0] == 1:
            return 0
        if self.reference == "longest":
            return int(torch.argmax(L))  # first of equals
        M = pairwise_dtw(X, L, window=self.window, normalise=True)
        self.pairwise_ = M
        return int(torch.argmin(M.sum(1)))

    def align(self, sequences: SeqInput, lengths: Optional[ArrayLike] = None) -> Tuple[torch.Tensor, torch.Tensor]:
        """Pick a reference among the sequences, align all to it and resample.

        Parameters
        ----------
        sequences : list of Tensor or ndarray, each (T_i, F, 3) or (T_i, D); or a padded
            Tensor, shape (B, T, F, 3) or (B, T, D), with ``lengths``
        lengths : array-like of int, shape (B,), optional
            Valid frames of a padded tensor.

        Returns
        -------
        aligned : Tensor, shape (B, length, F, 3) or (B, length, D)
            Sequence ``b`` on the reference's time axis (the mean of its frames that DTW maps
            to each reference frame), linearly resampled to ``length`` frames.
        times : Tensor, shape (B, length)
            Normalised time in [0, 1] of each output frame.
        """
        X, L, tail = self._prepare(sequences, lengths)
        r = self._choose_reference(X, L)
        return self._align(X, L, tail, X[r, : int(L[r])], r)

    def align_to(
        self, sequences: SeqInput, reference: ArrayLike, lengths: Optional[ArrayLike] = None
    ) -> Tuple[torch.Tensor, torch.Tensor]:
        """Align sequences to a given reference (e.g. test instances to a training reference).

        Parameters
        ----------
        sequences : as in :meth:`align`
        reference : Tensor or ndarray, shape (L_ref, F, 3) or (L_ref, D)
            Same trailing shape as the sequences.
        lengths : array-like of int, shape (B,), optional

        Returns
        -------
        aligned : Tensor, shape (B, length, F, 3) or (B, length, D)
        times : Tensor, shape (B, length)
        """
        X, L, tail = self._prepare(sequences, lengths)
        ref = torch.as_tensor(reference).to(device=self.device, dtype=self.dtype)
        ref = ref.reshape(ref.shape[0], -1) if ref.dim() >= 1 and ref.shape[0] >= 1 else ref
        if ref.dim() != 2 or ref.shape[1] != X.shape[2]:
            raise ValueError(
                f"dtw aligner: reference of shape {tuple(torch.as_tensor(reference).shape)} does not match "
                f"sequence frames of shape {tail}"
            )
        return self._align(X, L, tail, ref, None)

    def _align(self, X, L, tail, ref, r):
        B = X.shape[0]
        Lr = ref.shape[0]
        Y = ref.unsqueeze(0).expand(B, Lr, ref.shape[1])
        cost, paths = dtw(X, Y, L, torch.full_like(L, Lr), window=self.window)
        on_ref = _average_onto_reference(X, paths, Lr)  # (B, Lr, D)
        out = resample(on_ref, self.length, batched=True)
        self.reference_index_ = r
        self.reference_ = ref.reshape((Lr,) + tail)
        self.costs_ = cost
        self.paths_ = paths
        return out.reshape((B, self.length) + tail), self.times(B)

    __call__ = align


def register(reg) -> None:
    """Add :class:`DTWAligner` to ``reg.aligners`` as ``dtw``."""
    reg.aligners.add("dtw", DTWAligner)
