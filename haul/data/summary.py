"""Dataset summary: instances per class and subject, frames, missing frames."""
from __future__ import annotations

from collections import Counter, defaultdict
from typing import Dict, List

import numpy as np

from haul.data.dataset import Dataset


def summarise(ds: Dataset) -> Dict:
    """Machine-readable summary (goes into ``metrics.json`` under ``dataset_summary``)."""
    per = defaultdict(Counter)
    frames = defaultdict(int)
    missing = defaultdict(int)
    for r in ds.records:
        per[r.label][r.subject] += 1
        frames[r.label] += r.n_frames
        missing[r.label] += int(r.meta.get("missing_frames", 0))
    lengths = np.array([r.n_frames for r in ds.records]) if ds.records else np.zeros(0)
    return {
        "name": ds.name,
        "instances": len(ds),
        "classes": ds.classes,
        "subjects": ds.subjects,
        "instances_per_class_subject": {c: dict(sorted(per[c].items())) for c in ds.classes},
        "frames_per_class": {c: frames[c] for c in ds.classes},
        "missing_frames_per_class": {c: missing[c] for c in ds.classes},
        "frames_total": int(lengths.sum()),
        "frames_min": int(lengths.min()) if len(lengths) else 0,
        "frames_median": float(np.median(lengths)) if len(lengths) else 0.0,
        "frames_max": int(lengths.max()) if len(lengths) else 0,
        "missing_frames_total": int(sum(missing.values())),
        "dropped": list(ds.dropped),
        "fps": sorted({float(r.fps) for r in ds.records}),
        "skeletons": sorted({r.skeleton for r in ds.records}),
    }


def format_summary(s: Dict) -> str:
    """A plain-text table: one row per class, one column per subject, plus frame counts."""
    subjects: List[str] = s["subjects"]
    w = max([5] + [len(c) for c in s["classes"]])
    head = f"{'class':<{w}} " + " ".join(f"{x:>4}" for x in subjects) + f" {'total':>6} {'frames':>8} {'missing':>8}"
    lines = [
        f"dataset {s['name']}: {s['instances']} instances, {len(s['classes'])} classes, "
        f"{len(subjects)} subjects, {s['frames_total']} frames (min {s['frames_min']}, "
        f"median {s['frames_median']:.0f}, max {s['frames_max']}), {s['missing_frames_total']} missing frames filled, "
        f"{len(s['dropped'])} sequences dropped",
        head,
        "-" * len(head),
    ]
    for c in s["classes"]:
        row = s["instances_per_class_subject"][c]
        lines.append(
            f"{c:<{w}} " + " ".join(f"{row.get(x, 0):>4}" for x in subjects)
            + f" {sum(row.values()):>6} {s['frames_per_class'][c]:>8} {s['missing_frames_per_class'][c]:>8}"
        )
    totals = [sum(s["instances_per_class_subject"][c].get(x, 0) for c in s["classes"]) for x in subjects]
    lines.append(f"{'total':<{w}} " + " ".join(f"{t:>4}" for t in totals) + f" {s['instances']:>6}")
    return "\n".join(lines)
