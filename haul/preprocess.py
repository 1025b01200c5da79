"""From records to what the learners see: shared-skeleton positions, then features."""
from __future__ import annotations

from typing import List, Sequence

import numpy as np
import torch
from omegaconf import DictConfig

from haul.data.record import SkeletonRecord
from haul.errors import ConfigError
from haul.registry import Registries, RegistryError
from haul.skeleton.shared import BODY_FRAMES, CENTER_MODES, SCALE_MODES, normalise, to_shared


def shared_positions(records: Sequence[SkeletonRecord], registries: Registries, scfg: DictConfig) -> List[np.ndarray]:
    """Map every record onto the shared skeleton and normalise position, size and view.

    Returns
    -------
    list of ndarray, each shape (T_i, 16, 3), float32
    """
    for key, allowed in (("center", CENTER_MODES), ("scale", SCALE_MODES), ("body_frame", BODY_FRAMES)):
        if scfg[key] not in allowed:
            raise ConfigError(f"skeleton.{key}", f"got {scfg[key]!r}; expected one of {', '.join(allowed)}")
    out = []
    for r in records:
        try:
            model = registries.skeletons.get(r.skeleton)
        except RegistryError as exc:
            raise ConfigError("dataset.source", f"{r.path}: {exc}") from None
        out.append(
            normalise(
                to_shared(r.uniform_positions(), model),  # evenly spaced, also for records with times
                center=scfg.center,
                scale=scfg.scale,
                body_frame=scfg.body_frame,
                reference_frames=scfg.reference_frames,
            )
        )
    return out


def features_of(extractor, positions: Sequence[np.ndarray]) -> List[torch.Tensor]:
    """Features of each sequence, one batched call.

    Parameters
    ----------
    positions : list of ndarray, each shape (T_i, 16, 3)

    Returns
    -------
    list of Tensor, each shape (T_i, N, 3)
    """
    if not positions:
        return []
    lengths = [p.shape[0] for p in positions]
    T = max(lengths)
    padded = np.zeros((len(positions), T) + positions[0].shape[1:], dtype=np.float32)
    for i, p in enumerate(positions):
        padded[i, : p.shape[0]] = p
        padded[i, p.shape[0] :] = p[-1]  # repeat the last frame: no spurious singularities
    xi = extractor(torch.from_numpy(padded))
    return [xi[i, :n] for i, n in enumerate(lengths)]
