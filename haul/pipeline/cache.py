"""Stage caching: a stage's result files, metrics, console lines and arrays, keyed by content.

A cached stage's key is a SHA-256 of everything it depends on (the records' content, the config
groups it reads, haul's version); a hit restores what the stage wrote instead of running it, so
a sweep (``-m encoder.K=5,10 mode=individual,batch``) computes preprocessing and the trajectory
and robot stages once.  Concurrent jobs of a sweep wait on a file lock for the one computing.

The cache lives under ``cache_dir`` (default ``outputs/.cache`` below the launch folder, created
private: mode 0700); ``cache=false`` turns it off.  An entry is a folder of plain files: the
result files as written, ``arrays.npz`` (read with ``allow_pickle=False``) and ``manifest.json``;
nothing in it is unpickled or executed, and a damaged entry is recomputed.

Layout: ``<cache_dir>/<stage>/<key>/{manifest.json, arrays.npz, files/...}``.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, Optional, Sequence, Tuple

import numpy as np
from omegaconf import OmegaConf

from haul import __version__

log = logging.getLogger(__name__)

#: Bumped when what a cached stage stores changes.
CACHE_VERSION = 1
#: ``cache_dir`` when the config leaves it null (relative to the folder haul is started in).
DEFAULT_CACHE_DIR = "outputs/.cache"

Arrays = Dict[str, np.ndarray]


def _plain(obj: Any) -> Any:
    """JSON fallback for numpy / torch values and paths."""
    if isinstance(obj, (np.integer, np.floating, np.bool_)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if hasattr(obj, "detach"):
        return obj.detach().cpu().tolist()
    return str(obj)


def config_part(node: Any) -> Any:
    """A config node as plain, resolved values (for a key)."""
    return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node


def digest(*parts: Any) -> str:
    """SHA-256 (hex) of ``parts``: bytes as they are, anything else as sorted JSON."""
    h = hashlib.sha256(f"haul {__version__} cache {CACHE_VERSION}".encode())
    for p in parts:
        data = p if isinstance(p, bytes) else json.dumps(config_part(p), sort_keys=True, default=_plain).encode()
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def records_digest(records: Sequence) -> str:
    """Content hash of records: positions, fps, label, subject, take, skeleton, path and times of each."""
    h = hashlib.sha256()
    for r in records:
        P = np.ascontiguousarray(r.positions)
        h.update(json.dumps([str(r.path), r.label, r.subject, str(r.take), r.skeleton, float(r.fps),
                             list(P.shape), str(P.dtype)]).encode())
        h.update(P.tobytes())
        if getattr(r, "times", None) is not None:  # tracked frames at their times (UTKinect, resample_fps=null)
            h.update(b"times" + np.ascontiguousarray(r.times, np.float64).tobytes())
    return h.hexdigest()


def cache_root(cfg) -> Optional[Path]:
    """The cache folder of ``cfg`` (``cache_dir``), or None when ``cache=false``."""
    if not bool(cfg.get("cache", True)):
        return None
    return Path(str(cfg.get("cache_dir") or DEFAULT_CACHE_DIR)).expanduser()


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock on ``path`` (a lock file), held for the block; none where fcntl is missing."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def save_arrays(path: Path, arrays: Arrays) -> None:
    """Write numeric arrays to ``path`` (npz); object arrays are refused."""
    for k, v in arrays.items():
        if np.asarray(v).dtype.hasobject:
            raise TypeError(f"cache: array {k!r} holds Python objects; only numeric arrays are cached")
    np.savez(path, **{k: np.asarray(v) for k, v in arrays.items()})


def load_arrays(path: Path) -> Arrays:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def pack_sequences(prefix: str, seqs: Sequence) -> Arrays:
    """Variable-length sequences as one concatenated array plus their lengths."""
    seqs = [s.detach().cpu().numpy() if hasattr(s, "detach") else np.asarray(s) for s in seqs]
    if not seqs:
        return {f"{prefix}_lengths": np.zeros(0, dtype=np.int64)}
    return {prefix: np.concatenate(seqs, axis=0), f"{prefix}_lengths": np.array([len(s) for s in seqs], dtype=np.int64)}


def unpack_sequences(prefix: str, arrays: Arrays) -> list:
    lengths = arrays[f"{prefix}_lengths"]
    if not len(lengths):
        return []
    return np.split(arrays[prefix], np.cumsum(lengths)[:-1], axis=0)


def _staging_root(ctx) -> Path:
    return ctx.outputs.path("_").parent


def _files(root: Path) -> Dict[str, Tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*") if p.is_file()}


def _metrics_snapshot(metrics: Dict) -> Dict[str, str]:
    return {k: json.dumps(v, sort_keys=True, default=_plain) for k, v in metrics.items()}


def cached(ctx, stage: str, key: str, compute: Callable[[], Tuple[Arrays, Any]]) -> Tuple[Arrays, Any]:
    """Run ``compute`` (which writes result files, sets metrics, echoes lines and returns
    ``(arrays, meta)``), or restore all of that from the cache entry ``stage/key``.

    ``meta`` must be JSON-serialisable.  ``ctx.metrics["cache"][stage]`` says ``hit``, ``miss``
    or ``off``.
    """
    status = ctx.metrics.setdefault("cache", {})
    root = cache_root(ctx.cfg)
    if root is None:
        status[stage] = "off"
        return compute()
    folder = root / stage / key
    folder.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(OSError):
        os.chmod(root, 0o700)
    with _locked(folder.parent / f"{key}.lock"):
        if (folder / "manifest.json").is_file():
            try:
                with ctx.timer(f"{stage}_cached"):
                    out = _restore(ctx, folder)
                status[stage] = "hit"
                log.info("cache: %s restored from %s", stage, folder)
                return out
            except (OSError, ValueError, KeyError, TypeError) as exc:
                log.warning("cache: entry %s is unreadable (%s); recomputing", folder, exc)
                shutil.rmtree(folder, ignore_errors=True)
        status[stage] = "miss"
        out = _compute_and_store(ctx, folder, compute)
    return out


def _compute_and_store(ctx, folder: Path, compute) -> Tuple[Arrays, Any]:
    staging = _staging_root(ctx)
    files_before, metrics_before = _files(staging), _metrics_snapshot(ctx.metrics)
    echoed = []
    echo = ctx.echo

    def capture(text: str) -> None:
        echoed.append(text)
        echo(text)

    own = ctx.__dict__.get("echo")
    ctx.echo = capture
    try:
        arrays, meta = compute()
    finally:
        if own is None:
            del ctx.echo  # back to the method
        else:
            ctx.echo = own
    written = sorted(f for f, st in _files(staging).items() if files_before.get(f) != st)
    metrics_after = _metrics_snapshot(ctx.metrics)
    changed = {k: json.loads(v) for k, v in metrics_after.items() if k != "cache" and metrics_before.get(k) != v}
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        for f in written:
            dst = tmp / "files" / f
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(staging / f, dst)
        save_arrays(tmp / "arrays.npz", arrays)
        manifest = {"version": CACHE_VERSION, "metrics": changed, "echo": echoed, "meta": meta, "files": written}
        (tmp / "manifest.json").write_text(json.dumps(manifest, default=_plain))
        os.replace(tmp, folder)
    except (OSError, TypeError) as exc:  # a full disk or an odd value must not fail the run
        log.warning("cache: could not store %s (%s)", folder, exc)
        shutil.rmtree(tmp, ignore_errors=True)
    return arrays, meta


def _restore(ctx, folder: Path) -> Tuple[Arrays, Any]:
    manifest = json.loads((folder / "manifest.json").read_text())
    if manifest.get("version") != CACHE_VERSION:
        raise ValueError(f"cache version {manifest.get('version')}")
    arrays = load_arrays(folder / "arrays.npz")
    for f in manifest["files"]:
        src = folder / "files" / f
        if not src.is_file():
            raise OSError(f"missing {f}")
    for f in manifest["files"]:
        shutil.copyfile(folder / "files" / f, ctx.outputs.path(f))
    ctx.metrics.update(manifest["metrics"])
    for line in manifest["echo"]:
        ctx.echo(line)
    return arrays, manifest["meta"]
