"""Tasks the app runs, chosen by ``task=NAME``."""
from __future__ import annotations

from typing import Callable, Dict


def tasks() -> Dict[str, Callable]:
    """Task name -> function(ctx) (imported lazily so ``task=list`` stays fast)."""
    from haul.tasks import classify, imitate, listing, naoqi_perform, run, stream, summary

    return {"run": run.run, "list": listing.run, "summary": summary.run, "classify": classify.run,
            "imitate": imitate.run, "perform": naoqi_perform.run, "stream": stream.run}
