"""What every task receives: config, registries, run folder, staged outputs, metrics, timer."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Optional

from omegaconf import DictConfig

from haul.io import RunOutputs
from haul.progress import with_job
from haul.registry import Registries
from haul.timing import StageTimer


@dataclass
class RunContext:
    cfg: DictConfig
    registries: Registries
    run_dir: Path
    outputs: RunOutputs
    progress: bool = True
    log: logging.Logger = field(default_factory=lambda: logging.getLogger("haul"))
    metrics: Dict[str, Any] = field(default_factory=dict)
    timer: StageTimer = field(default_factory=StageTimer)

    def echo(self, text: str) -> None:
        """Print to stdout and the run log."""
        print(with_job(text), flush=True)  # "[job N] " prefix under multirun
        for line in text.splitlines():
            self.log.info(line)
