"""Stage ``model``: the fitted recognizer of a run folder's ``model.pt`` (``task=classify``).

Inputs: ``cfg.model``.  Outputs: ``state.recognizer``, ``state.model`` (the payload).
"""
from __future__ import annotations

from pathlib import Path

from haul.errors import ConfigError
from haul.model_io import load_model
from haul.pipeline.state import State
from haul.recognition import Recognizer

REQUIRES = ()
PROVIDES = ("recognizer", "model")


def run(ctx, state: State) -> None:
    if not ctx.cfg.model:
        raise ConfigError("model", "task=classify needs model=PATH (a model.pt from a run folder)")
    with ctx.timer("load_model"):
        state.model = load_model(Path(ctx.cfg.model))
        state.recognizer = Recognizer.from_payload(state.model, ctx.registries)
