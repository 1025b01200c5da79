"""Property-based fuzzing of every file source with corrupted copies of real files.

Each example copies the real inputs of one source into a fresh folder (see ``tests/fuzzing.py``),
corrupts one file with one or two mutations drawn by hypothesis, and loads it.  The property:
the load gives sane records (right shapes, finite float32 within ``dataset.max_coord``, strictly
increasing frame times) OR raises haul's own error with a one-line message of at most 300
characters that names the file (and its line where one applies).  Crashes, silently wrong
records and hangs fail the test.  ``experiments/fuzz_sources.py`` runs the same cases at scale.
"""
from __future__ import annotations

import itertools
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.fuzzing import MUTATIONS, SOURCES, run_case

pytestmark = pytest.mark.shared

_COUNTER = itertools.count()
mutation_lists = st.lists(
    st.tuples(st.sampled_from(sorted(MUTATIONS)), st.integers(0, 2**31 - 1)), min_size=1, max_size=2
)


@pytest.mark.parametrize("source", SOURCES)
def test_corrupted_real_files_load_sane_or_fail_cleanly(source, shared_data, tmp_path_factory):
    if source == "csv":
        pytest.importorskip("haul_csv.source", reason="the haul-csv plugin is not installed")
    base = tmp_path_factory.mktemp(f"fz_{source}")

    @settings(max_examples=50, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(mutations=mutation_lists, seed=st.integers(0, 2**31 - 1))
    def check(mutations, seed):
        root = Path(base) / str(next(_COUNTER))
        out, desc = run_case(source, shared_data, root, mutations, seed, timeout=30.0)
        assert out.kind in ("sane", "error"), f"{out.kind}: {desc}: {out.detail}"

    check()


def test_every_mutation_is_exercised_on_every_source(shared_data, tmp_path):
    """Each mutation once per source, with a fixed seed: none crashes or loads garbage."""
    pytest.importorskip("haul_csv.source", reason="the haul-csv plugin is not installed")
    bad = []
    for k, (source, name) in enumerate(itertools.product(SOURCES, sorted(MUTATIONS))):
        out, desc = run_case(source, shared_data, tmp_path / str(k), [(name, k)], k, timeout=30.0)
        if out.kind not in ("sane", "error"):
            bad.append(f"{source} {desc}: {out.kind}: {out.detail}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("columns,timestamps,bodies", [(3, False, False), (4, False, False), (3, True, False),
                                                      (3, True, True)])
def test_corrupted_real_frames_on_standard_input_parse_sane_or_fail_cleanly(columns, timestamps, bodies, shared_data):
    """``task=stream input=-``'s parser on a real MSR Action3D take written one frame per line
    (``x y z`` or ``x y z c`` per joint, after the frame's time with ``timestamps`` and a body id
    with ``bodies``: two bodies taking turns, as a bridge would pipe them) and corrupted: every
    frame it gives is (20, 3) in metres within the bound, or marked untracked with ``nan``, the
    times increase (each body's; all of them never decrease) and the body ids are integers;
    else haul's own one-line error naming ``<stdin>`` and a line of the input."""
    import io
    import re

    import numpy as np

    from haul.data.sanity import MAX_COORD
    from haul.errors import DataFormatError
    from haul.tasks.stream import stdin_frames
    from tests.fuzzing import MAX_MESSAGE, MUTATIONS

    rows = np.loadtxt(shared_data / "msr-action3d" / "a02_s02_e01_skeleton3D.txt").reshape(-1, 20, 4)
    text = "".join((f"{(k // 2) / 15:.4f} " if timestamps else "") + (f"{(1, 72057594037931101)[k % 2]} " if bodies else "")
                   + " ".join(f"{v:.6f}" for v in f[:, :columns].reshape(-1)) + "\n" for k, f in enumerate(rows)).encode()

    @settings(max_examples=150, deadline=None, derandomize=True, database=None)
    @given(mutations=mutation_lists)
    def check(mutations):
        import numpy.random as npr

        data = text
        for name, seed in mutations:
            data = MUTATIONS[name](data, npr.default_rng(seed))
        n_lines = data.count(b"\n") + data.count(b"\r") + 1

        def ours(exc):
            msg = str(exc)
            m = re.match(r"<stdin>:(\d+): ", msg)
            assert m and 1 <= int(m.group(1)) <= n_lines and len(msg) <= MAX_MESSAGE and "\n" not in msg, msg
            return int(m.group(1))

        def read(**kw):
            stream = io.TextIOWrapper(io.BytesIO(data), encoding="utf-8", errors="replace")  # as _live reads stdin
            return list(stdin_frames(stream, 20, columns=columns, min_state=0.0, timestamps=timestamps, bodies=bodies, **kw))

        skipped = []  # stream.bad_lines=skip, a live session's default: the bad lines left out, the rest as sane
        sane(read(on_bad=lambda exc: skipped.append(ours(exc))))
        assert skipped == sorted(set(skipped))
        if timestamps:  # and a time far back taken as the sensor's clock restarting (stream.clock_restart)
            def restarted(line, before, t):
                assert 1 <= line <= n_lines and t < before - 1.0, (line, before, t)

            sane(read(on_bad=ours, restart=1.0, on_restart=restarted))
        try:
            frames = read()
        except DataFormatError as exc:
            assert ours(exc) == skipped[0]  # the first line skipped is the line refused
            return
        assert not skipped
        sane(frames)

    def sane(frames):
        ids = [item[-2] for item in frames] if bodies else [None] * len(frames)
        assert all(b is None or (b.isdigit() and b == str(int(b))) for b in ids)
        if timestamps:
            times = np.array([item[0] for item in frames])
            assert np.isfinite(times).all() and (np.diff(times) >= 0).all()
            for b in set(ids):
                assert (np.diff(times[[i == b for i in ids]]) > 0).all()
        frames = [item[-1] for item in frames] if (timestamps or bodies) else frames
        for f in frames:
            assert f.shape == (20, 3) and f.dtype == np.float64
            assert np.isnan(f).any() or (np.isfinite(f).all() and np.abs(f).max() <= MAX_COORD)

    check()
