"""Batched wavefront DTW, the DTW aligner and linear resampling."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from haul.align.dtw import DTWAligner, dtw, pad_sequences, pairwise_dtw, resample
from haul.registry import Registries


def naive_dtw(x: np.ndarray, y: np.ndarray, w=None) -> float:
    """Textbook O(n m) Euclidean DTW with the same (length-widened) Sakoe-Chiba band."""
    n, m = len(x), len(y)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(n):
        for j in range(m):
            if w is not None and not (-w - max(0, n - m) <= j - i <= w + max(0, m - n)):
                continue
            c = float(np.sqrt(((x[i] - y[j]) ** 2).sum()))
            D[i + 1, j + 1] = c + min(D[i, j], D[i, j + 1], D[i + 1, j])
    return D[n, m]


def _random_pairs(B=8, T=25, D=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    Lx = torch.randint(2, T + 1, (B,), generator=g)
    Ly = torch.randint(2, T + 1, (B,), generator=g)
    Lx[0], Ly[0] = 1, T  # extreme shapes
    Lx[1], Ly[1] = T, 1
    X = torch.randn(B, T, D, generator=g, dtype=torch.float64)
    Y = torch.randn(B, T, D, generator=g, dtype=torch.float64)
    return X, Y, Lx, Ly


def _check_path(P: np.ndarray, n: int, m: int) -> None:
    assert tuple(P[0]) == (0, 0) and tuple(P[-1]) == (n - 1, m - 1)
    steps = {tuple(s) for s in np.diff(P, axis=0)}
    assert steps <= {(1, 1), (1, 0), (0, 1)}, steps


@pytest.mark.parametrize("window", [None, 0, 3, 0.25])
def test_equals_naive_dtw(window):
    X, Y, Lx, Ly = _random_pairs()
    cost, paths = dtw(X, Y, Lx, Ly, window=window)
    assert cost.shape == (8,) and cost.dtype == torch.float64 and len(paths) == 8
    for b in range(8):
        x, y = X[b, : Lx[b]].numpy(), Y[b, : Ly[b]].numpy()
        n, m = len(x), len(y)
        w = window if not isinstance(window, float) else math.ceil(window * max(n, m))
        ref = naive_dtw(x, y, w)
        assert cost[b].item() == pytest.approx(ref, rel=1e-12, abs=1e-12)
        P = paths[b].numpy()
        _check_path(P, n, m)
        if w is not None:
            d = P[:, 1] - P[:, 0]
            assert d.min() >= -w - max(0, n - m) and d.max() <= w + max(0, m - n)
        # the path really costs what DTW says
        along = np.sqrt(((x[P[:, 0]] - y[P[:, 1]]) ** 2).sum(-1)).sum()
        assert along == pytest.approx(ref, rel=1e-12)


def test_batched_equals_one_by_one_and_padding_ignored():
    X, Y, Lx, Ly = _random_pairs(seed=1)
    X2 = X.clone()
    for b in range(8):  # garbage in the padding must not matter
        X2[b, Lx[b]:] = 1e6
    cost, paths = dtw(X2.float(), Y.float(), Lx, Ly)
    for b in range(8):
        c1, p1 = dtw(X[b, : Lx[b]].float(), Y[b, : Ly[b]].float())  # (T, D): one pair
        assert c1.shape == (1,)
        torch.testing.assert_close(cost[b], c1[0])
        assert torch.equal(paths[b], p1[0])
    # list input
    c2, _ = dtw([X[b, : Lx[b]] for b in range(8)], [Y[b, : Ly[b]] for b in range(8)])
    torch.testing.assert_close(c2, cost.double(), rtol=1e-5, atol=1e-5)


def test_time_warped_copy_aligns_back():
    t = torch.linspace(0, 1, 120, dtype=torch.float64)
    base = torch.stack([torch.sin(2 * math.pi * t), torch.cos(3 * math.pi * t), t ** 2], -1)  # (120, 3)
    warp = torch.linspace(0, 1, 90, dtype=torch.float64) ** 1.6  # monotone time warp
    idx = torch.round(warp * 119).long()
    warped = base[idx]
    cost, paths = dtw(warped, base)
    # every warped frame is an exact copy of a base frame: the cost is only the frames
    # skipped by the warp, matched to their nearest neighbour on the path
    step = (base[1:] - base[:-1]).norm(dim=-1).max()
    assert cost[0] < 0.5 * 120 * step
    # aligning unrelated noise costs far more
    noise, _ = dtw(torch.randn(90, 3, dtype=torch.float64), base)
    assert cost[0] < 0.05 * noise[0]
    P = paths[0]
    assert (base[P[:, 1]] - warped[P[:, 0]]).norm(dim=-1).median() < 1e-12


def test_window_float_and_errors():
    X = torch.randn(2, 10, 3)
    with pytest.raises(ValueError, match="window"):
        dtw(X, X, window=-1)
    with pytest.raises(ValueError, match="lengths"):
        dtw(X, X, x_lengths=[11, 3])
    with pytest.raises(ValueError, match="features per frame"):
        dtw(X, torch.randn(2, 10, 4))
    c, _ = dtw(X, X, window=0)
    assert torch.all(c == 0)


def test_pairwise_dtw_symmetric():
    seqs = [torch.randn(n, 6, dtype=torch.float64) for n in (5, 9, 7, 12)]
    M = pairwise_dtw(seqs, max_cells=300)  # forces several chunks
    assert M.shape == (4, 4) and torch.equal(M, M.T) and torch.all(M.diagonal() == 0)
    assert M[0, 3].item() == pytest.approx(naive_dtw(seqs[0].numpy(), seqs[3].numpy()), rel=1e-12)
    Mn = pairwise_dtw(seqs, normalise=True)
    assert Mn[1, 2].item() == pytest.approx(M[1, 2].item() / 16, rel=1e-12)


def test_resample_linear():
    x = torch.arange(5, dtype=torch.float64).view(5, 1) * torch.tensor([1.0, -2.0], dtype=torch.float64)
    y = resample(x, 9)  # (T, D) -> (9, D): half steps
    torch.testing.assert_close(y[:, 0], torch.arange(9, dtype=torch.float64) / 2)
    torch.testing.assert_close(y[:, 1], -torch.arange(9, dtype=torch.float64))
    # batched with lengths; padding ignored; trailing (F, 3) kept
    seqs = [torch.randn(n, 4, 3, dtype=torch.float64) for n in (3, 8, 1)]
    P, L = pad_sequences(seqs)
    out = resample(P, 6, L)
    assert out.shape == (3, 6, 4, 3)
    for b, s in enumerate(seqs):
        torch.testing.assert_close(out[b], resample(s, 6))
        torch.testing.assert_close(out[b, 0], s[0])
        torch.testing.assert_close(out[b, -1], s[-1])
    assert torch.equal(resample(seqs, 6), out)
    # matches numpy's interp
    s = seqs[1][:, 0, 0].numpy()
    ref = np.interp(np.linspace(0, 7, 6), np.arange(8), s)
    np.testing.assert_allclose(out[1, :, 0, 0].numpy(), ref, rtol=1e-12)
    assert resample(x, 1).shape == (1, 2)
    with pytest.raises(ValueError):
        resample(x, 0)


@pytest.mark.parametrize("reference", ["medoid", "first", "longest"])
def test_aligner_shapes_and_times(reference):
    g = torch.Generator().manual_seed(2)
    seqs = [torch.randn(n, 5, 3, generator=g) for n in (30, 45, 38, 50)]
    al = DTWAligner(length=64, reference=reference)
    aligned, times = al.align(seqs)
    assert aligned.shape == (4, 64, 5, 3) and aligned.dtype == torch.float32
    assert times.shape == (4, 64)
    assert times.min() == 0 and times.max() == 1 and torch.all(times[:, 1:] > times[:, :-1])
    expect = {"first": 0, "longest": 3}.get(reference)
    if expect is not None:
        assert al.reference_index_ == expect
    else:
        assert al.pairwise_.shape == (4, 4)
        assert al.reference_index_ == int(al.pairwise_.sum(1).argmin())
    r = al.reference_index_
    # the reference aligned to itself is itself, resampled
    torch.testing.assert_close(aligned[r], resample(seqs[r], 64), rtol=1e-5, atol=1e-5)
    # (T, D) sequences give (B, length, D)
    a2, t2 = DTWAligner(length=20, window=0.3).align([s.reshape(len(s), -1).numpy() for s in seqs])
    assert a2.shape == (4, 20, 15) and t2.shape == (4, 20)


def test_aligner_recovers_warped_copies():
    t = torch.linspace(0, 1, 100, dtype=torch.float64)
    base = torch.stack([torch.sin(2 * math.pi * t), torch.cos(2 * math.pi * t), t], -1)
    seqs = [base]
    for n, gamma in ((70, 0.7), (130, 1.4), (90, 1.0)):
        u = torch.linspace(0, 1, n, dtype=torch.float64) ** gamma
        seqs.append(torch.stack([torch.sin(2 * math.pi * u), torch.cos(2 * math.pi * u), u], -1))
    al = DTWAligner(length=100, reference="first", dtype=torch.float64)
    aligned, _ = al.align(seqs)
    err = (aligned - base).norm(dim=-1)
    # DTW maps each reference frame to whole frames of a sequence (piecewise constant), so
    # the error is of the order of one frame step of the coarser sequence (~0.09 here)
    assert err.max() < 0.2 and err.mean(1).max() < 0.03
    plain = (resample(seqs, 100)[1:3] - base).norm(dim=-1).mean(1)  # no time alignment
    assert torch.all(err.mean(1)[1:3] < 0.25 * plain)
    # align_to: the same with an explicit reference
    a2, _ = al.align_to(seqs[1:], base)
    torch.testing.assert_close(a2, aligned[1:])


def test_aligner_errors_and_register():
    with pytest.raises(ValueError, match="reference"):
        DTWAligner(reference="mean")
    with pytest.raises(ValueError, match="length"):
        DTWAligner(length=0)
    reg = Registries()
    from haul.align import dtw as dtw_module

    dtw_module.register(reg)
    assert reg.aligners.get("dtw") is DTWAligner


def test_nan_gives_nan_cost_and_a_valid_path():
    X = torch.randn(3, 12, 2, dtype=torch.float64)
    Y = torch.randn(3, 9, 2, dtype=torch.float64)
    X[1, 4, 0] = float("nan")
    cost, paths = dtw(X, Y)
    assert torch.isnan(cost[1]) and torch.isfinite(cost[[0, 2]]).all()
    for P in paths:
        _check_path(P.numpy(), 12, 9)


def test_float32_cost_matches_float64():
    X, Y, Lx, Ly = _random_pairs(seed=3)
    Y[2, :5] = X[2, :5] + 1e-6  # near-identical frames: no cancellation trouble
    c64, p64 = dtw(X, Y, Lx, Ly)
    c32, p32 = dtw(X.float(), Y.float(), Lx, Ly)
    torch.testing.assert_close(c32.double(), c64, rtol=1e-5, atol=1e-5)
