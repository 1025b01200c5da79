"""Missing-frame handling shared by every source."""
import logging

import numpy as np

from haul.data.gaps import clean_sequence, fill_gaps, frame_validity


def seq(T=30, J=4):
    t = 1.0 + np.arange(T, dtype=np.float32)[:, None, None]
    return np.broadcast_to(t, (T, J, 3)).copy()


def test_validity_flags_zero_and_nan_frames():
    x = seq()
    x[3] = 0
    x[5, 1, 2] = np.nan
    v = frame_validity(x)
    assert not v[3] and not v[5] and v.sum() == 28


def test_short_gap_interpolated_linearly():
    x = seq()
    x[10:13] = 0
    out, n = fill_gaps(x, frame_validity(x), max_gap=5)
    assert n == 3 and out.shape == x.shape
    np.testing.assert_allclose(out, seq())


def test_long_gap_keeps_longest_run_and_edges_trimmed():
    x = seq(40)
    x[:2] = 0
    x[10:25] = 0  # 15 frames: longer than max_gap
    out, n = fill_gaps(x, frame_validity(x), max_gap=5)
    assert n == 0 and out.shape[0] == 15  # frames 25..39
    np.testing.assert_allclose(out[0], 26.0)


def test_too_short_sequence_dropped_with_warning(caplog):
    x = seq(12)
    x[4:] = 0
    with caplog.at_level(logging.WARNING):
        out, info = clean_sequence(x, path="some/file.txt", max_gap=2, min_frames=10)
    assert out is None and info["missing_frames"] == 8
    assert "some/file.txt: dropped" in caplog.text


def test_all_missing_gives_empty():
    x = np.zeros((5, 3, 3), np.float32)
    out, n = fill_gaps(x, frame_validity(x), 3)
    assert out.shape[0] == 0 and n == 0


def test_gaps_filled_as_interpolating_each_coordinate_apart():
    """The gap frames are filled all at once; the values are np.interp's, coordinate by coordinate, bit for bit."""
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(300):
        T, J = int(rng.integers(3, 60)), int(rng.integers(1, 21))
        x = (rng.normal(size=(T, J, 3)) * rng.choice([1e-3, 1.0, 1e3])).astype(np.float32)
        x[rng.random(T) < rng.random()] = 0.0
        valid = frame_validity(x)
        out, n = fill_gaps(x, valid, max_gap=T)  # one run from the first valid frame to the last
        if not valid.any():
            assert out.shape[0] == 0
            continue
        lo, hi = np.flatnonzero(valid)[[0, -1]]
        seg, good = x[lo:hi + 1], np.flatnonzero(valid[lo:hi + 1])
        t = np.arange(hi + 1 - lo)
        ref = np.stack([np.interp(t, good, seg[good].reshape(len(good), -1)[:, c]) for c in range(3 * J)], 1)
        assert n == hi + 1 - lo - len(good)
        assert np.array_equal(out.reshape(len(t), -1), ref.astype(np.float32))
        checked += n > 0
    assert checked > 100


def test_interp_frames_is_np_interp_of_every_coordinate():
    """The one interpolation of gap filling and resampling: np.interp per coordinate, bit for bit,
    at sample times, between them and beyond both ends (clamped)."""
    from haul.data.resample import interp_frames, resample_even

    rng = np.random.default_rng(11)
    for T in (1, 2, 3, 17, 60):
        xp = np.cumsum(rng.random(T) + 0.01)
        fp = (rng.normal(size=(T, 4, 3)) * 100).astype(np.float32)
        x = np.concatenate([rng.uniform(xp[0] - 1, xp[-1] + 1, 40), xp])
        got = interp_frames(x, xp, fp)
        ref = np.stack([np.interp(x, xp, fp.reshape(T, -1)[:, c]) for c in range(12)], 1).reshape(len(x), 4, 3)
        assert got.shape == ref.shape and np.array_equal(got, ref)
        if T > 1:
            even = resample_even(xp, fp, 0.1)
            grid = xp[0] + 0.1 * np.arange(len(even))
            assert np.array_equal(even, np.stack([np.interp(grid, xp, fp.reshape(T, -1)[:, c]) for c in range(12)],
                                                 1).reshape(even.shape))


def test_span_sequence_keeps_a_persons_frames_from_first_to_last_and_leaves_long_gaps_without_a_skeleton():
    from haul.data.gaps import longest_run, span_sequence

    T = 40
    x = np.tile(np.arange(T, dtype=float)[:, None, None] + 1.0, (1, 2, 3))
    valid = np.ones(T, dtype=bool)
    valid[:4] = valid[36:] = False  # not there yet, gone
    valid[10:13] = False  # a short gap (3 frames): filled
    valid[20:30] = False  # a long one (10 frames): left without a skeleton
    seg, first, n = span_sequence(x, valid, max_gap=5)
    assert (len(seg), first, n) == (32, 4, 3)
    np.testing.assert_allclose(seg[10 - 4 : 13 - 4], x[10:13], atol=1e-5)  # linear, so exactly the ramp
    assert not seg[20 - 4 : 30 - 4].any() and seg[30 - 4].all() and seg.dtype == np.float32
    # a gap of exactly max_gap is filled, one more is not
    v = np.ones(12, dtype=bool)
    v[3:8] = False
    assert span_sequence(x[:12], v, 5)[2] == 5 and span_sequence(x[:12], v, 4)[2] == 0
    assert span_sequence(x, np.zeros(T, dtype=bool), 5)[0].shape == (0, 2, 3)
    # the longest run of fill_gaps: the first of two as long, None without a valid frame
    assert longest_run(valid, 5) == (4, 19) and longest_run(~np.ones(3, dtype=bool), 5) is None
