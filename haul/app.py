"""The Hydra app: ``haul`` and ``python -m haul``."""
from __future__ import annotations

import errno
import logging
import os
import shutil
import signal
import sys
from pathlib import Path
from typing import List

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf, open_dict

from haul import help as haul_help
from haul import progress as console
from haul.errors import HaulError, hydra_error_line, one_line
from haul.io import RunFolder, RunOutputs, abandon_prepared, prepared, prepare_run_folder, stage_sweep_job, write_error
from haul.registry import RegistryError, get_registries
from haul.schema import register_configs

log = logging.getLogger("haul")

WRITE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM}
#: Set by :func:`main` when no dataset was chosen on the command line (``+dataset=synthetic`` added).
DATASET_DEFAULTED_ENV = "HAUL_DATASET_DEFAULTED"


def register_resolvers() -> None:
    """``${haul_stage:SWEEP_DIR,SUBDIR}``: a sweep job's staging folder (see :mod:`haul.io`)."""
    OmegaConf.register_new_resolver("haul_stage", stage_sweep_job, replace=True)


class RunFolderCallback(Callback):
    """Points Hydra's output folder at a staging folder of the locked run folder (single runs).

    Hydra then writes ``.hydra/`` and ``haul.log`` next to the results, and a failed or killed
    run never touches the run folder that holds the earlier run.
    """

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        target = str(OmegaConf.select(config, "hydra.run.dir"))
        staging = prepare_run_folder(target)
        with open_dict(config.hydra.run):
            config.hydra.run.dir = staging


register_resolvers()  # job processes of a sweep import this module to run the task


def _run(cfg: DictConfig) -> None:
    import torch

    from haul import __version__
    from haul.tasks import tasks
    from haul.tasks.context import RunContext
    from haul.validate import validate_config

    hc = HydraConfig.get()
    out_dir = Path(hc.runtime.output_dir)
    multirun = hc.mode == RunMode.MULTIRUN
    folder = prepared(out_dir)  # raises when the run folder is held by another run or unwritable
    if folder is None:  # Hydra wrote into the run folder itself (hydra.sweep.subdir overridden): stage beside it
        folder = RunFolder(out_dir).acquire()
        staging = folder.new_staging()
        if (out_dir / ".hydra").is_dir():
            shutil.copytree(out_dir / ".hydra", staging / ".hydra")
    else:
        staging = out_dir
    outputs = RunOutputs(folder.path, staging=staging, folder=folder)
    published = False
    try:
        registries = get_registries()
        all_tasks = tasks()
        validate_config(cfg, registries, task_names=sorted(all_tasks))
        torch.set_num_threads(int(cfg.threads))
        torch.manual_seed(int(cfg.seed))
        ctx = RunContext(cfg=cfg, registries=registries, run_dir=folder.path, outputs=outputs,
                         progress=bool(cfg.progress) and not multirun and sys.stderr.isatty())
        console.attach(ctx)  # under multirun: one "[job N] stage: S s" line per stage
        with ctx.timer("total"):
            all_tasks[cfg.task.name](ctx)
        if cfg.task.name == "list":  # prints only: no run folder
            return
        ctx.metrics.setdefault("task", cfg.task.name)
        ctx.metrics["haul_version"] = __version__
        ctx.metrics["seed"] = int(cfg.seed)
        ctx.metrics["device"] = str(cfg.device)
        ctx.metrics["timings"] = ctx.timer.as_dict()
        outputs.write_text("config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
        outputs.write_json("metrics.json", ctx.metrics)
        log.info("results in %s", folder.path)
        console.finish(ctx, folder.path)  # the last console line names the run folder
        for h in logging.getLogger().handlers:
            h.flush()
        if staging != out_dir and (out_dir / "haul.log").is_file():
            shutil.copy2(out_dir / "haul.log", staging / "haul.log")
        outputs.commit()
        published = True
    finally:
        if not published:
            outputs.abort()


def _terminate(signum, frame):  # SIGTERM: unwind, so the staged results are removed
    raise SystemExit(128 + signum)


@hydra.main(version_base=None, config_path="config", config_name="config")
def _hydra_main(cfg: DictConfig) -> None:
    try:
        signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread (a threaded launcher)
        pass
    try:
        _run(cfg)
    except (HaulError, RegistryError) as exc:
        print(f"haul: error: {one_line(str(exc))}", file=sys.stderr, flush=True)
        sys.exit(2)
    except OSError as exc:
        if exc.errno not in WRITE_ERRNOS:
            raise
        print(f"haul: error: {write_error(exc, 'results')}", file=sys.stderr, flush=True)
        sys.exit(2)
    except ValueError as exc:  # last resort: a parameter scikit-learn refuses that validation missed
        if type(exc).__name__ != "InvalidParameterError":
            raise
        print(f"haul: error: {one_line(f'scikit-learn rejected a parameter: {exc}')}", file=sys.stderr, flush=True)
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
    """Console entry point: store the config schemas, choose the default dataset, run Hydra.

    Hydra's own errors (composition, overrides) become one line ``haul: error: ...``, exit 2.
    """
    register_configs()
    register_resolvers()
    haul_help.register_resolver(haul_help.wants_help(sys.argv[1:]))  # ${haul_help:...} in the --help template
    rc = haul_help.group_help(sys.argv[1:])  # --help GROUP
    if rc is not None:
        sys.exit(rc)
    argv = sys.argv[1:]
    sys.argv[1:] = with_default_dataset(argv)
    if len(sys.argv) - 1 > len(argv):
        os.environ[DATASET_DEFAULTED_ENV] = "1"
    else:
        os.environ.pop(DATASET_DEFAULTED_ENV, None)
    full = os.environ.get("HYDRA_FULL_ERROR") == "1"
    os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra re-raises, so that its errors are reported here
    try:
        signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread
        pass
    try:
        _hydra_main()
    except BaseException as exc:
        abandon_prepared()  # a failure or signal outside haul's task: drop the unpublished staging folders
        if isinstance(exc, KeyboardInterrupt):  # Ctrl-C: the run is dropped, an earlier one in its folder kept
            print("haul: interrupted (SIGINT): nothing of this run was kept", file=sys.stderr, flush=True)
            sys.exit(128 + signal.SIGINT)
        if not isinstance(exc, Exception):
            raise
        if isinstance(exc, OSError) and exc.errno in WRITE_ERRNOS:
            line = str(write_error(exc, "run folder"))
        else:
            line = None if full else hydra_error_line(exc)
        if line is None:
            raise
        print(f"haul: error: {line}", file=sys.stderr, flush=True)
        sys.exit(2)


if __name__ == "__main__":  # pragma: no cover
    main()
