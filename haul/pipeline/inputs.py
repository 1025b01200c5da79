"""Stage ``inputs``: the recordings named by ``input=FILE_OR_DIR`` (``task=classify``).

Inputs: ``cfg.input``, ``cfg.dataset`` (its source reads them).  Outputs: ``state.dataset``
(a :class:`haul.data.dataset.Dataset` of the recordings, labelled as their files say).
"""
from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

from haul.data.dataset import Dataset, make_source
from haul.errors import ConfigError
from haul.pipeline.state import State

REQUIRES = ()
PROVIDES = ("dataset",)


def run(ctx, state: State) -> None:
    cfg = ctx.cfg
    if not cfg.input:
        raise ConfigError("input", "task=classify needs input=FILE_OR_DIR (recordings in the format of dataset.source)")
    inp = Path(cfg.input)
    if not inp.exists():
        raise ConfigError("input", f"{inp} does not exist")
    dcfg = OmegaConf.merge(cfg.dataset, {"root": str(inp if inp.is_dir() else inp.parent)})
    source = make_source(dcfg, ctx.registries, progress=ctx.progress)
    with ctx.timer("load"):
        records = source.load() if inp.is_dir() else source.read_file(inp)
    if not records:
        raise ConfigError("input", f"no usable recording in {inp} for source '{cfg.dataset.source}'")
    state.dataset = Dataset(str(cfg.dataset.name), list(records))
