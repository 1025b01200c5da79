"""Gather a sweep's ``metrics.json`` files into the paper's Tables I/II layout.

    python -m haul.tables multirun/2026-12-14/12-00-00            # writes accuracy_table.{md,csv} there

Rows are modes (individual, batch), columns the number of Gaussian components K, cells the
test accuracy; one table per dataset (and per protocol when a sweep mixes them).
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Dict, List, Tuple

from haul.io import atomic_write_text, published_files

MODE_ORDER = {"individual": 0, "batch": 1}


def collect(root: Path) -> List[Dict]:
    """Every metrics.json under ``root`` that has an accuracy, as flat rows."""
    rows = []
    for p in published_files(root, "metrics.json"):  # through run-folder links, not version stores
        m = json.loads(p.read_text())
        if "accuracy" not in m:
            continue
        rows.append({
            "dataset": m.get("dataset"), "protocol": m.get("protocol", "split"), "mode": m.get("mode"),
            "encoder": m.get("representation", {}).get("encoder", "?"), "K": m.get("representation", {}).get("K"),
            "accuracy": float(m["accuracy"]), "test_instances": m.get("test_instances"),
            "classify_ms_per_activity": m.get("classify_ms_per_activity"), "run": str(p.parent),
        })
    return rows


def grids(rows: List[Dict]) -> List[Dict]:
    """One Tables I/II grid per (dataset, protocol, encoder): ``title``, ``ks`` (columns),
    ``modes`` (rows) and ``cells`` ``{(mode, K): row}`` (the row that gave the cell)."""
    groups: Dict[tuple, list] = defaultdict(list)
    for r in rows:
        groups[(str(r["dataset"]), str(r["protocol"]), str(r["encoder"]))].append(r)
    out = []
    for (ds, proto, enc), rs in sorted(groups.items()):
        out.append({"title": f"{ds} ({proto}, {enc}): test accuracy",
                    "ks": sorted({r["K"] for r in rs}, key=lambda k: (k is None, k or 0)),
                    "modes": sorted({r["mode"] for r in rs}, key=lambda m: (MODE_ORDER.get(m, 9), str(m))),
                    "cells": {(r["mode"], r["K"]): r for r in rs}})
    return out


def tables(rows: List[Dict]) -> Tuple[str, str]:
    """Markdown (one table per dataset/protocol/encoder) and CSV (one line per run)."""
    md = []
    for g in grids(rows):
        ks, cell = g["ks"], g["cells"]
        md.append(f"### {g['title']}")
        md.append("")
        md.append("| # of Gaussian components | " + " | ".join(str(k) for k in ks) + " |")
        md.append("|---|" + "---|" * len(ks))
        for m in g["modes"]:
            vals = [f"{100 * cell[(m, k)]['accuracy']:.2f}%" if (m, k) in cell else "—" for k in ks]
            md.append(f"| {str(m).capitalize()} mode | " + " | ".join(vals) + " |")
        md.append("")
    buf = io.StringIO()
    fields = ["dataset", "protocol", "encoder", "mode", "K", "accuracy", "test_instances", "classify_ms_per_activity", "run"]
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    for r in sorted(rows, key=lambda r: (str(r["dataset"]), str(r["protocol"]), MODE_ORDER.get(r["mode"], 9), r["K"] or 0)):
        w.writerow(r)
    return "\n".join(md), buf.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m haul.tables", description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir", type=Path, help="a Hydra multirun folder (searched recursively)")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: sweep_dir)")
    a = ap.parse_args(argv)
    if not a.sweep_dir.is_dir():
        print(f"haul.tables: error: {a.sweep_dir} is not a folder", file=sys.stderr)
        return 2
    rows = collect(a.sweep_dir)
    if not rows:
        print(f"haul.tables: error: no metrics.json with an accuracy under {a.sweep_dir}", file=sys.stderr)
        return 2
    md, csv_text = tables(rows)
    out = a.out or a.sweep_dir
    atomic_write_text(out / "accuracy_table.md", md + "\n")
    atomic_write_text(out / "accuracy_table.csv", csv_text)
    print(md)
    print(f"written: {out / 'accuracy_table.md'}, {out / 'accuracy_table.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
