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
