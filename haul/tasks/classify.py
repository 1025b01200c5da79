"""``task=classify model=PATH input=FILE_OR_DIR``: label new recordings with a saved model."""
from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

from haul.progress import busy
from haul.data.dataset import make_source
from haul.errors import ConfigError, HaulError
from haul.model_io import load_model
from haul.schema import DatasetConfig
from haul.validate import dataset_chosen
from haul.recognition import Recognizer
from haul.tasks.context import RunContext


def input_dataset(cfg, payload, inp: Path):
    """The dataset config that reads ``input``: the one given with ``+dataset``, else the model's own."""
    recorded = payload.get("dataset")
    if recorded and not dataset_chosen():
        base = OmegaConf.merge(OmegaConf.structured(DatasetConfig), recorded)
    else:
        base = cfg.dataset
    return OmegaConf.merge(base, {"root": str(inp if inp.is_dir() else inp.parent)})


def read_input(source, inp: Path, name: str):
    """Records of a file or folder; a file the source cannot parse is one clean error."""
    try:
        return source.load() if inp.is_dir() else source.read_file(inp)
    except HaulError:
        raise
    except (ValueError, IndexError, KeyError, UnicodeDecodeError, OSError) as exc:
        raise HaulError(f"{inp}: source '{name}' cannot read it ({type(exc).__name__}: {exc})"[:400]) from None


def run(ctx: RunContext) -> None:
    cfg = ctx.cfg
    if not cfg.model:
        raise ConfigError("model", "task=classify needs model=PATH (a model.pt from a run folder)")
    if not cfg.input:
        raise ConfigError("input", "task=classify needs input=FILE_OR_DIR (recordings in the format of dataset.source)")
    inp = Path(cfg.input)
    if not inp.exists():
        raise ConfigError("input", f"{inp} does not exist")
    with ctx.timer("load_model"):
        payload = load_model(Path(cfg.model))
        rec = Recognizer.from_payload(payload, ctx.registries)
    dcfg = input_dataset(cfg, payload, inp)
    source = make_source(dcfg, ctx.registries, progress=ctx.progress)
    with ctx.timer("load"):
        records = read_input(source, inp, dcfg.source)
    if not records:
        raise ConfigError("input", f"no usable recording in {inp} for source '{dcfg.source}'")
    with ctx.timer("classify"), busy(ctx, "classify"):
        labels = rec.predict_records(records)
    rows = [{"path": r.path, "subject": r.subject, "take": r.take, "file_label": r.label, "predicted": p}
            for r, p in zip(records, labels)]
    ctx.metrics.update({"task": "classify", "model": str(cfg.model), "input": str(inp), "predictions": rows,
                        "classes": rec.classes_})
    known = [r for r in rows if r["file_label"] in rec.classes_]
    if known:
        ctx.metrics["accuracy"] = sum(r["file_label"] == r["predicted"] for r in known) / len(known)
    for r in rows:
        ctx.echo(f"{r['path']}: {r['predicted']}")
