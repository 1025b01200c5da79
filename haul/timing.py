"""Per-stage wall-clock timings for metrics.json."""
from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Dict, Iterator


class StageTimer:
    """Collects seconds per named stage: ``with timer("load"): ...``."""

    def __init__(self) -> None:
        self.seconds: Dict[str, float] = {}

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - t0

    def as_dict(self) -> Dict[str, float]:
        return {k: round(v, 6) for k, v in self.seconds.items()}
