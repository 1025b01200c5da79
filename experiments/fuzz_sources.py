"""Fuzz every file source with corrupted copies of real files and print a table of outcomes.

For each source (msr, msr_action3d, utkinect, hdm05, cmu, csv, ntu_rgbd) it builds ``--n`` variants: the
real input files of that source (from ``$HAUL_SHARED/data``; UTKinect and CSV files are written
from real MSR Action3D frames), one of them corrupted by one to three mutations of
``tests/fuzzing.py`` (truncation, byte flips, deleted / duplicated / swapped lines, huge, NaN and
inf numbers, foreign characters and encodings, CR / CRLF / CRCRLF endings, empty and header-only
files, numbers scaled by 1000).  Each variant is loaded with a per-variant timeout and sorted into

    sane | clean error | bad error | crash | silently wrong | hang

(see ``tests/fuzzing.py``).  The goal is 0 in the last four columns.

Usage::

    /work/bin/hpy experiments/fuzz_sources.py --n 300 [--sources msr cmu] [--seed 0] [--out /tmp/fuzz.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.conftest import shared_dir  # noqa: E402
from tests.fuzzing import MUTATIONS, SOURCES, run_case  # noqa: E402

COLUMNS = [("sane", "loaded-sane"), ("error", "clean error"), ("bad_error", "bad error"), ("crash", "crash"),
           ("wrong", "silently wrong"), ("hang", "hang")]


def variants(n: int, seed: int):
    """``n`` (mutations, case seed) pairs, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    names = sorted(MUTATIONS)
    for _ in range(n):
        k = int(rng.choice([1, 1, 1, 2, 3]))
        muts = [(names[int(rng.integers(len(names)))], int(rng.integers(2**31))) for _ in range(k)]
        yield muts, int(rng.integers(2**31))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="variants per source")
    ap.add_argument("--sources", nargs="*", default=list(SOURCES))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=20.0, help="seconds per variant before it counts as a hang")
    ap.add_argument("--out", type=Path, default=None, help="JSON file for the table and the non-clean cases")
    args = ap.parse_args(argv)
    data = shared_dir() / "data"
    if not data.is_dir():
        print(f"fuzz_sources: {data} is absent (set HAUL_SHARED)", file=sys.stderr)
        return 2
    table, bad, by_mutation = {}, [], Counter()
    t0 = time.time()
    for source in args.sources:
        counts = Counter()
        with tempfile.TemporaryDirectory(prefix="hfz") as tmp:
            for i, (muts, seed) in enumerate(tqdm(list(variants(args.n, args.seed)), desc=source, leave=False)):
                root = Path(tmp) / f"{i}"
                out, desc = run_case(source, data, root, muts, seed, args.timeout)
                counts[out.kind] += 1
                by_mutation[(muts[0][0], out.kind)] += 1
                if out.kind not in ("sane", "error"):
                    bad.append({"source": source, "case": desc, "outcome": out.kind, "detail": out.detail})
        table[source] = {k: counts.get(k, 0) for k, _ in COLUMNS}
    width = max(len(s) for s in table) + 2
    print(f"{'source':<{width}}" + "".join(f"{label:>16}" for _, label in COLUMNS) + f"{'variants':>10}")
    for source, row in table.items():
        print(f"{source:<{width}}" + "".join(f"{row[k]:>16}" for k, _ in COLUMNS) + f"{sum(row.values()):>10}")
    print(f"({time.time() - t0:.0f} s, seed {args.seed}, timeout {args.timeout:g} s per variant)")
    for b in bad[:30]:
        print(f"  {b['outcome']}: {b['source']} {b['case']}: {b['detail']}")
    if args.out:
        args.out.write_text(json.dumps({"table": table, "non_clean": bad, "seed": args.seed, "n": args.n}, indent=1))
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
