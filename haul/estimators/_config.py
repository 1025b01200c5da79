"""Config nodes for the estimators, built from the structured-config dataclasses of haul.schema."""
from __future__ import annotations

import dataclasses
from typing import Any, Dict, Mapping, Optional, Sequence

import numpy as np

from haul.schema import SCHEMAS

#: The app's choice of option per config group (``haul/config/config.yaml``'s defaults list;
#: tests/test_estimators.py checks the two agree).
APP_GROUPS = {"skeleton": "shared", "features": "combined", "aligner": "dtw", "encoder": "fisher",
              "classifier": "linear_svm", "mode": "individual", "robot": "nao"}


def option_defaults(group: str, name: str) -> Dict[str, Any]:
    """The schema defaults of option ``name`` of ``group`` (``{"name": name}`` for an option
    without a schema of its own, e.g. a plugin's: its class's keyword defaults then apply)."""
    by_name = {(g, n): node for g, n, node in SCHEMAS}
    node = by_name.get((group, f"{name}_schema"))
    if node is None:
        base = by_name.get((group, f"{group}_schema"))
        if base is not None and getattr(base(), "name", None) == name:
            node = base
    if node is None:
        return {"name": name}
    out = dataclasses.asdict(node())
    out["name"] = name
    return out


def group_config(group: str, name: str, overrides: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """``option_defaults`` updated by ``overrides`` (unknown keys are left for the component to reject)."""
    out = option_defaults(group, name)
    out.update(dict(overrides or {}))
    return out


def as_records(X: Sequence, skeleton: str, groups: Optional[Sequence] = None, labels: Optional[Sequence] = None,
               fps: float = 30.0) -> list:
    """Skeleton records from records or arrays.

    Parameters
    ----------
    X : sequence of SkeletonRecord, or of ndarray each shape (T_i, J, 3)
        Arrays are positions in metres of the skeleton layout ``skeleton`` (a registered
        skeleton model, e.g. ``kinect20``, ``mocap31``, ``shared``).
    groups : sequence, optional
        Subject of each sample (default: its own).
    labels : sequence of str, optional
    """
    from haul.data.record import SkeletonRecord

    out = []
    for i, x in enumerate(X):
        if isinstance(x, SkeletonRecord):
            r = x
        else:
            P = np.asarray(x, dtype=np.float32)
            if P.ndim != 3 or P.shape[-1] != 3:
                raise ValueError(f"sample {i}: positions must have shape (T, J, 3), got {P.shape}")
            r = SkeletonRecord(P, float(fps), skeleton, "", f"#{i}", "0", f"array:{i}")
        changes = {}
        if groups is not None:
            changes["subject"] = str(groups[i])
        if labels is not None:
            changes["label"] = str(labels[i])
        out.append(dataclasses.replace(r, **changes) if changes else r)
    return out
