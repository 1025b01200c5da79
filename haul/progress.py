"""Console feedback for long stages: tqdm bars on a terminal, one line per stage under multirun.

Every stage that can take more than a second wraps its loop in :func:`progress`::

    for c in progress(classes, "trajectories", ctx):
        ...

- A single run on a terminal shows a transient tqdm bar per loop (``progress=false`` or a
  non-terminal ``stderr`` turns them off: ``RunContext.progress`` is decided once, in the app).
- Under ``-m`` (multirun) there are no bars; each job prints one line per stage,
  ``[job 3] encode: 2.1 s``, from the stage timer that :func:`attach` installs, and every line a
  task echoes carries the same ``[job N]`` prefix.
- :func:`finish` prints the run folder as the last console line of every run.
"""
from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterable, Iterator, Optional, TypeVar

from tqdm.auto import tqdm

from haul.timing import StageTimer

T = TypeVar("T")


def job_number() -> Optional[int]:
    """Hydra's job number under multirun, else None (also when Hydra is not running)."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode
    except ImportError:  # pragma: no cover
        return None
    if not HydraConfig.initialized():
        return None
    hc = HydraConfig.get()
    if hc.mode != RunMode.MULTIRUN:
        return None
    try:
        return int(hc.job.num)
    except (TypeError, ValueError):  # pragma: no cover - job.num is always set in a sweep job
        return None


def with_job(text: str, job: Optional[int] = None) -> str:
    """``text`` with every line prefixed ``[job N] `` under multirun (unchanged otherwise)."""
    job = job_number() if job is None else job
    if job is None:
        return text
    return "\n".join(f"[job {job}] {line}" for line in text.split("\n"))


def progress(items: Iterable[T], stage: str, ctx=None, *, total: Optional[int] = None,
             unit: str = "it", enabled: Optional[bool] = None) -> Iterable[T]:
    """Iterate ``items``, showing a tqdm bar named ``stage`` when bars are on.

    Parameters
    ----------
    items : iterable
        What the stage loops over.
    stage : str
        Bar label (the stage's name).
    ctx : RunContext, optional
        Its ``progress`` flag decides (terminal, not multirun, ``progress=true``).
    total : int, optional
        Length when ``items`` has no ``len``.
    unit : str
        tqdm unit label.
    enabled : bool, optional
        Overrides ``ctx.progress``.
    """
    show = bool(getattr(ctx, "progress", False)) if enabled is None else bool(enabled)
    if not show:
        return items
    return tqdm(items, desc=stage, total=total, unit=unit, leave=False, dynamic_ncols=True, file=sys.stderr)


@contextmanager
def busy(ctx, stage: str, *, enabled: Optional[bool] = None) -> Iterator[None]:
    """A ticking ``stage: 12s`` bar for one long call that has no loop to count (EM, curves).

    Shown under the same conditions as :func:`progress`; the bar is redrawn by a small thread
    twice a second and removed when the call returns.
    """
    show = bool(getattr(ctx, "progress", False)) if enabled is None else bool(enabled)
    if not show:
        yield
        return
    import threading

    bar = tqdm(total=None, desc=stage, bar_format="{desc}: {elapsed}", leave=False, file=sys.stderr)
    done = threading.Event()

    def tick() -> None:
        while not done.wait(0.5):
            bar.refresh()

    t = threading.Thread(target=tick, name=f"haul-busy-{stage}", daemon=True)
    t.start()
    try:
        yield
    finally:
        done.set()
        t.join()
        bar.close()


def stage_group(name: str) -> str:
    """The console stage a timer name belongs to: ``robot_ik`` -> ``robot``."""
    return name.split("_", 1)[0]


class ConsoleTimer(StageTimer):
    """A :class:`~haul.timing.StageTimer` that also reports finished stages through ``emit``.

    Timed sections are grouped by :func:`stage_group` (``trajectory_learn`` and
    ``trajectory_curves`` make one ``trajectory`` line); a group's line is emitted when a
    section of another group ends, and ``total`` flushes the last one.

    Parameters
    ----------
    emit : callable(str)
        Receives ``"encode: 2.1 s"``-style lines.
    """

    def __init__(self, emit: Callable[[str], None]) -> None:
        super().__init__()
        self.emit = emit
        self._group: Optional[str] = None
        self._seconds = 0.0
        self._depth = 0

    def flush(self) -> None:
        if self._group is not None:
            self.emit(f"{self._group}: {self._seconds:.1f} s")
        self._group, self._seconds = None, 0.0

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        t0 = time.perf_counter()
        self._depth += 1
        try:
            with super().__call__(stage):
                yield
        finally:
            self._depth -= 1
            dt = time.perf_counter() - t0
            if self._depth == 0:  # the outermost section ("total"): report what is pending, then it
                self.flush()
                self.emit(f"{stage}: {dt:.1f} s")
            else:
                group = stage_group(stage)
                if group != self._group:
                    self.flush()
                    self._group = group
                self._seconds += dt


def _print(line: str) -> None:
    print(with_job(line), flush=True)


def attach(ctx) -> None:
    """Under multirun, give ``ctx`` a timer that prints one ``[job N] stage: S s`` line per stage."""
    if job_number() is not None:
        ctx.timer = ConsoleTimer(_print)


def finish(ctx, run_dir: Path) -> None:
    """The last console line of a run: where its results are."""
    _print(f"results in {run_dir}")
