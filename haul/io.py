"""Atomic output writing: a run's results appear all at once, or not at all."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Union

import numpy as np

PathLike = Union[str, Path]


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    try:
        import torch

        if isinstance(obj, torch.Tensor):
            return obj.detach().cpu().tolist()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def atomic_write_bytes(path: PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: PathLike, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, default=_json_default, sort_keys=False) + "\n")


class RunOutputs:
    """Stage a run's result files and publish them into the run folder only on success.

    Files are written under a hidden staging folder inside ``run_dir``; :meth:`commit` moves
    each into place with ``os.replace`` (atomic per file), :meth:`abort` deletes the staging
    folder, so a failed run leaves an earlier run's results in the same folder untouched.

    Parameters
    ----------
    run_dir : str or Path
        The Hydra run directory.
    """

    def __init__(self, run_dir: PathLike) -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=self.run_dir))
        self._committed = False

    def path(self, name: str) -> Path:
        """Staging path for result ``name`` (relative to the run folder); parents are created."""
        p = self.staging / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def write_json(self, name: str, obj: Any) -> Path:
        return atomic_write_json(self.path(name), obj)

    def write_text(self, name: str, text: str) -> Path:
        return atomic_write_text(self.path(name), text)

    def commit(self) -> list:
        """Move every staged file into the run folder; returns their final paths."""
        out = []
        for src in sorted(p for p in self.staging.rglob("*") if p.is_file()):
            dst = self.run_dir / src.relative_to(self.staging)
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
            out.append(dst)
        shutil.rmtree(self.staging, ignore_errors=True)
        self._committed = True
        return out

    def abort(self) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)

    @contextmanager
    def transaction(self) -> Iterator["RunOutputs"]:
        try:
            yield self
        except BaseException:
            self.abort()
            raise
        else:
            self.commit()
