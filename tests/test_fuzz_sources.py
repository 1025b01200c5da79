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
