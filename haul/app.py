"""The Hydra app: ``haul`` and ``python -m haul``."""
from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import List

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from haul import help as haul_help
from haul import progress as console
from haul.errors import HaulError
from haul.io import RunOutputs
from haul.registry import RegistryError, get_registries
from haul.schema import register_configs

log = logging.getLogger("haul")


def _run(cfg: DictConfig) -> None:
    import torch

    from haul import __version__
    from haul.tasks import tasks
    from haul.tasks.context import RunContext

    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    multirun = hc.mode == RunMode.MULTIRUN
    torch.set_num_threads(max(1, int(cfg.threads)))
    torch.manual_seed(int(cfg.seed))
    if cfg.device not in ("cpu", "cuda") and not str(cfg.device).startswith("cuda:"):
        raise HaulError(f"config key 'device': got {cfg.device!r}; expected cpu or cuda")
    if str(cfg.device).startswith("cuda") and not torch.cuda.is_available():
        raise HaulError("config key 'device': cuda requested but no CUDA device is available; use device=cpu")
    all_tasks = tasks()
    if cfg.task.name not in all_tasks:
        raise HaulError(f"config key 'task': unknown task {cfg.task.name!r}; known: {', '.join(sorted(all_tasks))}")

    outputs = RunOutputs(run_dir)
    ctx = RunContext(cfg=cfg, registries=get_registries(), run_dir=run_dir, outputs=outputs,
                     progress=bool(cfg.progress) and not multirun and sys.stderr.isatty())
    console.attach(ctx)  # under multirun: one "[job N] stage: S s" line per stage
    with outputs.transaction():
        with ctx.timer("total"):
            all_tasks[cfg.task.name](ctx)
        ctx.metrics.setdefault("task", cfg.task.name)
        ctx.metrics["haul_version"] = __version__
        ctx.metrics["seed"] = int(cfg.seed)
        ctx.metrics["device"] = str(cfg.device)
        ctx.metrics["timings"] = ctx.timer.as_dict()
        outputs.write_text("config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
        if cfg.task.name != "list":
            outputs.write_json("metrics.json", ctx.metrics)
    if cfg.task.name != "list":
        log.info("results in %s", run_dir)
        console.finish(ctx, run_dir)  # the last console line names the run folder


@hydra.main(version_base=None, config_path="config", config_name="config")
def _hydra_main(cfg: DictConfig) -> None:
    try:
        _run(cfg)
    except (HaulError, RegistryError) as exc:
        log.error("%s", exc)
        print(f"haul: error: {exc}", file=sys.stderr, flush=True)
        sys.exit(2)


DEFAULT_DATASET = "synthetic"


def with_default_dataset(argv: List[str]) -> List[str]:
    """``argv`` with ``+dataset=synthetic`` added when no dataset is chosen.

    ``+dataset=NAME`` only composes when ``dataset`` is absent from the primary defaults list, so
    the fallback to the embedded dataset lives here; ``dataset=NAME`` is accepted as ``+dataset=NAME``.
    """
    out, chosen, last_override = [], False, -1
    for a in argv:
        key = a.split("=", 1)[0] if "=" in a and not a.startswith("-") else ""
        if key == "dataset":
            a, key = "+" + a, "+dataset"
        chosen |= key in ("+dataset", "++dataset")
        if key:
            last_override = len(out)
        out.append(a)
    if not chosen:  # next to the other overrides: argparse wants positionals in one run
        at = last_override + 1 if last_override >= 0 else len(out)
        out.insert(at, f"+dataset={DEFAULT_DATASET}")
    return out


def main() -> None:
    """Console entry point: store the config schemas, choose the default dataset, run Hydra."""
    register_configs()
    haul_help.register_resolver()  # ${haul_help:...} in the --help template
    rc = haul_help.group_help(sys.argv[1:])  # --help GROUP
    if rc is not None:
        sys.exit(rc)
    sys.argv[1:] = with_default_dataset(sys.argv[1:])
    _hydra_main()


if __name__ == "__main__":  # pragma: no cover
    main()
