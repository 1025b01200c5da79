"""Stage ``inputs``: the recordings named by ``input=FILE_OR_DIR`` (``task=classify``).

Inputs: ``cfg.input``, ``state.model`` (the source it was trained on reads them, unless
``+dataset`` names another).  Outputs: ``state.dataset``
(a :class:`haul.data.dataset.Dataset` of the recordings, labelled as their files say).
"""
from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

from haul.data.dataset import Dataset, make_source
from haul.errors import ConfigError, HaulError, one_line
from haul.pipeline.state import State
from haul.schema import DatasetConfig
from haul.validate import dataset_chosen

REQUIRES = ("model",)
PROVIDES = ("dataset",)


def by_model(payload) -> bool:
    """Whether ``input`` is read by the model's own dataset config (no ``+dataset`` given)."""
    return bool((payload or {}).get("dataset")) and not dataset_chosen()


def input_dataset(cfg, payload, inp: Path):
    """The dataset config that reads ``input``: the one given with ``+dataset``, else the model's own."""
    recorded = (payload or {}).get("dataset")
    if by_model(payload):
        base = OmegaConf.merge(OmegaConf.structured(DatasetConfig), recorded)
    else:
        base = cfg.dataset
    return OmegaConf.merge(base, {"root": str(inp if inp.is_dir() else inp.parent)})


def read_input(source, inp: Path, name: str, bodies: bool = False, model_source: bool = False):
    """Records of a file or folder (with ``bodies``, of a file: every person of it, the source's
    ``read_bodies``); a file the source cannot parse is one clean error, which with
    ``model_source`` (the model's own dataset reads it: :func:`by_model`) says how to read it
    with another source."""
    try:
        try:
            if bodies:
                return source.read_bodies(inp)
            return source.load() if inp.is_dir() else source.read_file(inp)
        except HaulError:
            raise
        except (ValueError, IndexError, KeyError, UnicodeDecodeError, OSError) as exc:
            raise HaulError(f"{inp}: source '{name}' cannot read it ({type(exc).__name__}: {exc})"[:400]) from None
    except HaulError as exc:
        if not model_source:
            raise
        raise HaulError(one_line(f"{exc} (read as the model's training data, by source '{name}'; "
                                 "+dataset=NAME reads it with another)")) from None


def run(ctx, state: State) -> None:
    cfg = ctx.cfg
    if not cfg.input:
        raise ConfigError("input", "task=classify needs input=FILE_OR_DIR (recordings in the format of dataset.source)")
    inp = Path(cfg.input)
    if not inp.exists():
        raise ConfigError("input", f"{inp} does not exist")
    dcfg = input_dataset(cfg, state.model, inp)
    source = make_source(dcfg, ctx.registries, progress=ctx.progress)
    with ctx.timer("load"):
        records = read_input(source, inp, dcfg.source, model_source=by_model(state.model))
    if not records:
        raise ConfigError("input", f"no usable recording in {inp} for source '{dcfg.source}'")
    state.dataset = Dataset(str(dcfg.name), list(records))
