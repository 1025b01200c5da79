"""Stage ``preprocess``: shared skeleton and normalisation, then the configured features.

Inputs: ``state.dataset``; ``cfg.skeleton``, ``cfg.features``, ``cfg.device``.
Outputs: ``state.positions`` (list of (T_i, 16, 3)), ``state.extractor`` and, when a later
stage wants them, ``state.xi`` (list of (T_i, F, 3)); ``metrics.features``.  Both are cached by
the records' content and the config they depend on (:mod:`haul.pipeline.cache`).
"""
from __future__ import annotations

import numpy as np
import torch

from haul.progress import busy
from haul.pipeline.cache import cached, config_part, digest, pack_sequences, unpack_sequences
from haul.pipeline.state import State
from haul.preprocess import features_of, shared_positions

REQUIRES = ("dataset",)
PROVIDES = ("positions", "extractor", "xi")


def positions_key(ctx, state: State) -> str:
    """Cache key of the shared-skeleton positions."""
    return digest("positions", state.records_key, config_part(ctx.cfg.skeleton))


def run(ctx, state: State) -> None:
    cfg = ctx.cfg
    records = state.dataset.records
    state.extractor = ctx.registries.features.create(cfg.features, "features", device=cfg.device)
    pkey = positions_key(ctx, state)
    with ctx.timer("preprocess"), busy(ctx, "preprocess"):
        arrays, _ = cached(ctx, "positions", pkey, lambda: (
            pack_sequences("positions", shared_positions(records, ctx.registries, cfg.skeleton)), None))
        state.positions = [p.astype(np.float32, copy=False) for p in unpack_sequences("positions", arrays)]
        if "xi" in state.wanted:
            fkey = digest("features", pkey, config_part(cfg.features), str(cfg.device))
            arrays, _ = cached(ctx, "features", fkey, lambda: (
                pack_sequences("xi", features_of(state.extractor, state.positions)), None))
            state.xi = [torch.from_numpy(x).to(cfg.device) for x in unpack_sequences("xi", arrays)]
    if state.xi is not None:
        ctx.metrics["features"] = {"name": cfg.features.name,
                                   "n_features": int(state.xi[0].shape[1]) if state.xi else 0,
                                   "names": list(getattr(state.extractor, "names", []))}
