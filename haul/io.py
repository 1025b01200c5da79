"""All-or-nothing run folders: a run's results appear all at once, or not at all.

The mechanism
-------------
A run folder ``P`` (``hydra.run.dir``, or one job folder of a sweep) is a **symbolic link** to a
complete version folder kept beside it in ``.<name>.haul/`` (``P.parent / f".{P.name}.haul"``)::

    outputs/2026-12-15/19-30-00_synthetic -> .19-30-00_synthetic.haul/run-20261215T193000-4242-ab12cd
    outputs/2026-12-15/.19-30-00_synthetic.haul/lock
    outputs/2026-12-15/.19-30-00_synthetic.haul/run-20261215T193000-4242-ab12cd/{metrics.json, model.pt, .hydra/, haul.log, ...}

1. **Lock.**  A run first takes an exclusive ``fcntl.flock`` on ``.<name>.haul/lock``; a second
   live run into the same folder is refused at once with an error naming the holder's pid.
   The kernel drops the lock when a process dies, SIGKILL included.
2. **Clean up.**  Holding the lock, it removes every version folder that ``P`` does not point
   to: the leftovers of killed or failed runs.
3. **Stage.**  Everything the run writes -- Hydra's ``.hydra/`` and ``haul.log`` included (the
   app points Hydra's output folder at the staging folder, see :mod:`haul.app`) -- goes into a
   new version folder ``.<name>.haul/run-*``.  ``P`` is not touched.
4. **Switch.**  On success every staged file is fsynced, a new link to the staging folder is made
   beside ``P`` and renamed over ``P`` with ``os.replace`` -- one atomic ``rename(2)``: at every
   instant ``P`` names the old complete version or the new complete one, never a mix.  Then the
   old version is deleted (a kill during that deletion leaves a folder that step 2 removes).
5. **Fail.**  A failed run deletes its staging folder; the earlier run's results, config,
   ``.hydra/`` and log are never opened for writing.  Read-only folders and full disks end in
   one error line and leave nothing partial.

One kind of unpublished version is kept by steps 2, 4 and 5: a live session's (``task=stream
input=-``) that holds its input on disk (:data:`JOURNAL`), because it was killed, crashed or failed
before it wrote its files.  ``stream.recover`` labels that input into a run and then removes it.

A folder that is a real directory (written by an older haul) is converted once: it is renamed
into the store and the link put in its place; if a kill falls between those two renames, the
next run renames it back before doing anything else.  When nothing is published (``task=list``,
errors caught before any work) the store and the parent folders the run created are removed.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, List, Optional, Union

import numpy as np

from haul.errors import HaulError

PathLike = Union[str, Path]


def _umask() -> int:
    old = os.umask(0o022)
    os.umask(old)
    return old


#: Modes for result files and folders (mkstemp/mkdtemp make them private otherwise).
_FILE_MODE, _DIR_MODE = 0o666 & ~_umask(), 0o777 & ~_umask()

#: Set to a step name to SIGKILL the process there (tests of the all-or-nothing promise).
KILL_AT_ENV = "HAUL_TEST_KILL_AT"
#: The signal it sends there (``KILL`` unless set, e.g. ``TERM``).
SIGNAL_ENV = "HAUL_TEST_SIGNAL"
#: Seconds to sleep at every publishing step (tests that kill at random delays).
PAUSE_ENV = "HAUL_TEST_PUBLISH_PAUSE"
STORE_SUFFIX = ".haul"
#: A live session's input on disk while it runs (:mod:`haul.tasks.stream`).  A version folder that
#: holds it is a session that never wrote its files (killed, crashed or failed): it is kept, by
#: every clean-up here, until ``stream.recover`` labels it into a run.
JOURNAL = "live_input.journal"


def kept_session(version: PathLike) -> bool:
    """Whether ``version`` (a version folder) is a live session kept for ``stream.recover``."""
    return os.path.isfile(os.path.join(version, JOURNAL)) and not os.path.islink(version)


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
        os.fchmod(fd, _FILE_MODE)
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


def _step(name: str) -> None:
    """A named point of publishing, where tests pause or SIGKILL the process."""
    pause = os.environ.get(PAUSE_ENV)
    if pause:
        time.sleep(float(pause))
    if os.environ.get(KILL_AT_ENV) == name:
        os.kill(os.getpid(), getattr(signal, "SIG" + os.environ.get(SIGNAL_ENV, "KILL")))


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def write_error(exc: OSError, what: str) -> HaulError:
    """One line for an OSError while writing results (read-only folder, full disk, quota)."""
    name = errno.errorcode.get(exc.errno or 0, "")
    hint = {"ENOSPC": "the disk is full", "EFBIG": "a file size limit (ulimit -f) was reached",
            "EDQUOT": "the disk quota is exceeded", "EROFS": "the file system is read-only",
            "EACCES": "no permission to write there", "EPERM": "no permission to write there"}.get(name, "")
    where = exc.filename or ""
    return HaulError(f"{what}: cannot write {where}: {exc.strerror or exc}" + (f" ({hint})" if hint else "")
                     + "; nothing was published")


class RunFolder:
    """The run folder ``path``, its version store, lock and atomic switch (see the module docs).

    Parameters
    ----------
    path : str or Path
        What the user calls the run folder (``hydra.run.dir``).
    """

    def __init__(self, path: PathLike) -> None:
        p = Path(os.path.abspath(os.path.expanduser(str(path))))
        self.path = p
        self.store = p.parent / f".{p.name}{STORE_SUFFIX}"
        self._lock_fd: Optional[int] = None
        #: The version folder this object published, once it has.
        self.published: Optional[Path] = None
        self._created: List[Path] = []  # folders this run created (removed again when nothing is published)

    # -- lock -------------------------------------------------------------------------------
    def acquire(self) -> "RunFolder":
        """Create the store, take the lock, remove killed runs' leftovers."""
        import fcntl

        self._refuse_foreign()
        missing = []
        d = self.store
        while not d.exists():
            missing.append(d)
            d = d.parent
        try:
            self.store.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise write_error(exc, f"run folder {self.path}") from None
        self._created = missing
        lock = self.store / "lock"
        while True:
            try:
                fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                self._remove_created()
                raise write_error(exc, f"run folder {self.path}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "?"
                os.close(fd)
                raise HaulError(f"run folder {self.path} is in use by another haul run (pid {holder}); "
                                "wait for it to finish or choose another hydra.run.dir")
            try:  # the lock file may have been removed by a run that just finished: retry on a fresh one
                same = os.stat(lock).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._lock_fd = fd
        self.recover()
        return self

    def _refuse_foreign(self) -> None:
        """A run folder must not be (or contain) the current folder, nor a folder of other files."""
        here = Path.cwd().resolve()
        p = self.path.resolve() if os.path.lexists(self.path) else self.path
        if p == here or p in here.parents:
            raise HaulError(f"run folder {self.path} is the current folder or holds it; choose another hydra.run.dir")
        if self.path.is_dir() and not self.path.is_symlink():
            names = {e.name for e in self.path.iterdir()}
            if names and not names & {".hydra", "metrics.json", "haul.log", "config.yaml"}:
                raise HaulError(f"run folder {self.path} exists and holds other files, not a haul run; "
                                "choose another hydra.run.dir")

    def release(self, published: bool) -> None:
        """Drop the lock; when nothing was ever published here, remove the store and new parents."""
        if self._lock_fd is None:
            return
        if not published and not os.path.lexists(self.path):
            self._remove_created()
        os.close(self._lock_fd)
        self._lock_fd = None

    def _remove_created(self) -> None:
        if self.store.is_dir() and any(kept_session(v) for v in self.store.glob("run-*")):
            return  # a live session's input stays for stream.recover, and the folders that lead to it
        if self.store in self._created or not any(self.store.glob("run-*")):
            shutil.rmtree(self.store, ignore_errors=True)
        for d in self._created:
            if d != self.store:
                try:
                    d.rmdir()  # only if empty
                except OSError:
                    break

    # -- versions ---------------------------------------------------------------------------
    def current(self) -> Optional[Path]:
        """The version folder ``path`` points to, or None."""
        if self.path.is_symlink():
            return (self.path.parent / os.readlink(self.path)).resolve()
        return None

    def recover(self) -> None:
        """Undo a conversion cut short by a kill; remove every version ``path`` does not name."""
        legacy = sorted(self.store.glob("legacy-*"))
        if legacy and not os.path.lexists(self.path):
            os.rename(legacy[-1], self.path)
        self._remove_others(self.current())

    def _remove_others(self, keep: Optional[Path]) -> None:
        """Remove every entry of the store but the lock, version ``keep`` and kept live sessions."""
        keep = None if keep is None else Path(keep).resolve()
        for entry in self.store.iterdir():
            if entry.name == "lock" or (keep is not None and entry.resolve() == keep) or kept_session(entry):
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)

    def new_staging(self) -> Path:
        """A fresh, empty version folder in the store."""
        stamp = time.strftime("%Y%m%dT%H%M%S")
        d = Path(tempfile.mkdtemp(prefix=f"run-{stamp}-{os.getpid()}-", dir=self.store))
        os.chmod(d, _DIR_MODE)
        return d

    def publish(self, staging: Path) -> Path:
        """Make ``path`` name the complete ``staging`` folder in one atomic rename."""
        staging = Path(staging)
        _step("fsync")
        for root, dirs, files in os.walk(staging):
            for f in files:
                fd = os.open(os.path.join(root, f), os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            _fsync_dir(Path(root))
        _step("link")
        old = self.current()
        link = self.store / f"link-{staging.name}"
        link.unlink(missing_ok=True)
        os.symlink(os.path.relpath(staging, self.path.parent), link)
        _step("switch")
        if os.path.lexists(self.path) and not self.path.is_symlink():
            if not self.path.is_dir():
                raise HaulError(f"run folder {self.path} is a file, not a folder; remove it or choose another hydra.run.dir")
            try:
                self.path.rmdir()  # empty: nothing to keep
            except OSError:
                os.rename(self.path, self.store / f"legacy-{staging.name}")
                _step("converted")
        os.replace(link, self.path)
        self.published = staging
        # published: from here on nothing may fail the run (what is left is removed by the next run)
        _fsync_dir(self.path.parent)
        _step("switched")
        try:
            self._remove_others(staging)
        except OSError:
            pass
        _step("done")
        return self.path


class RunOutputs:
    """Stage a run's result files and publish them into the run folder only on success.

    Files are written into a staging version folder (see the module docs); :meth:`commit`
    switches the run folder to it atomically, :meth:`abort` deletes it.

    Parameters
    ----------
    run_dir : str or Path
        The run folder the user sees.
    staging : Path, optional
        An existing staging folder of ``folder`` (the app passes Hydra's output folder).
    folder : RunFolder, optional
        The locked run folder (acquired here when not given).
    """

    def __init__(self, run_dir: PathLike, *, staging: Optional[Path] = None, folder: Optional[RunFolder] = None) -> None:
        self.folder = folder if folder is not None else RunFolder(run_dir).acquire()
        self.run_dir = self.folder.path
        self.staging = Path(staging) if staging is not None else self.folder.new_staging()
        self._committed = False
        #: Called with True once the results are published, or with False when they are dropped.
        self.at_end: List[Callable[[bool], None]] = []

    def path(self, name: str) -> Path:
        """Staging path for result ``name`` (relative to the run folder); parents are created."""
        p = self.staging / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def write_json(self, name: str, obj: Any) -> Path:
        return atomic_write_json(self.path(name), obj)

    def write_text(self, name: str, text: str) -> Path:
        return atomic_write_text(self.path(name), text)

    def commit(self) -> List[Path]:
        """Switch the run folder to the staged results; returns their final paths."""
        names = sorted(p.relative_to(self.staging) for p in self.staging.rglob("*") if p.is_file())
        try:
            self.folder.publish(self.staging)
        except OSError as exc:
            raise write_error(exc, f"run folder {self.run_dir}") from None
        self._committed = True
        self.folder.release(published=True)
        self._end(True)
        return [self.run_dir / n for n in names]

    def _end(self, published: bool) -> None:
        hooks, self.at_end = self.at_end, []
        for hook in hooks:
            hook(published)

    def abort(self) -> None:
        """Delete the staged results; the run folder keeps what it held."""
        if self.folder.published is not None and self.folder.published == self.staging:
            return  # switched already: this is the run folder's content now
        if not kept_session(self.staging):  # a live session's input stays for stream.recover
            shutil.rmtree(self.staging, ignore_errors=True)
        (self.folder.store / f"link-{self.staging.name}").unlink(missing_ok=True)
        self.folder.release(published=False)
        self._end(False)

    @contextmanager
    def transaction(self) -> Iterator["RunOutputs"]:
        try:
            yield self
        except BaseException:
            self.abort()
            raise
        else:
            self.commit()


# -- the app's side: Hydra writes into the staging folder -------------------------------------
#: staging folder (str) -> RunFolder, or HaulError when the folder could not be prepared.
_PREPARED: Dict[str, Union[RunFolder, HaulError]] = {}


def prepare_run_folder(path: PathLike) -> str:
    """Lock ``path``'s run folder and return a new staging folder for Hydra to write into.

    When the folder is held by another run, or cannot be written, the error is kept for
    :func:`prepared` to raise and a private temporary folder is returned, so that Hydra writes
    nothing next to the earlier run.
    """
    folder = RunFolder(path)
    try:
        folder.acquire()
        staging = str(folder.new_staging())
        _PREPARED[staging] = folder
    except HaulError as exc:
        staging = tempfile.mkdtemp(prefix="haul-refused-")
        _PREPARED[staging] = exc
    return staging


def prepared(staging: PathLike) -> Optional[RunFolder]:
    """The locked :class:`RunFolder` whose staging folder is ``staging`` (raises its error), or None."""
    got = _PREPARED.get(str(staging))
    if isinstance(got, HaulError):
        shutil.rmtree(staging, ignore_errors=True)
        raise got
    return got


def abandon_prepared() -> None:
    """Remove every staging folder :func:`prepare_run_folder` handed out and release the locks."""
    for staging, folder in list(_PREPARED.items()):
        _PREPARED.pop(staging, None)
        if isinstance(folder, RunFolder) and folder.published is not None:
            continue
        if not kept_session(staging):
            shutil.rmtree(staging, ignore_errors=True)
        if isinstance(folder, RunFolder):
            folder.release(published=False)


_SWEEP_CACHE: Dict[str, str] = {}


#: The longest job folder name a sweep gives (file systems allow 255 bytes).
MAX_JOB_NAME = 200


def job_folder_name(subdir: str) -> str:
    """A sweep job's folder name from ``NUM_OVERRIDES`` (``hydra.job.override_dirname``): one
    folder, however the overrides' values look.  A path in a value (``input=/data/a.txt``,
    ``dataset.root=../shared/...``) would make folders inside folders, and the jobs' results
    would not be where the sweep's report looks, so its ``/`` become ``_``; a name longer than
    :data:`MAX_JOB_NAME` bytes is cut there and ends with a hash of the whole (the job's
    ``.hydra/overrides.yaml`` holds them all)."""
    import hashlib

    name = str(subdir).replace(os.sep, "_").replace("\0", "")
    if name in ("", ".", ".."):
        name = f"_{name}"
    raw = name.encode()
    if len(raw) > MAX_JOB_NAME:
        tag = hashlib.sha256(raw).hexdigest()[:12]
        name = raw[:MAX_JOB_NAME - 13].decode("utf-8", "ignore") + "~" + tag
    return name


def stage_sweep_job(sweep_dir: str, subdir: str) -> str:
    """OmegaConf resolver ``haul_stage`` for ``hydra.sweep.subdir``: the job's staging folder
    (in a folder of :func:`job_folder_name`)."""
    target = os.path.join(str(sweep_dir), job_folder_name(subdir))
    if target not in _SWEEP_CACHE:
        _SWEEP_CACHE[target] = prepare_run_folder(target)
    return _SWEEP_CACHE[target]


def published_files(root: PathLike, name: str) -> List[Path]:
    """Every ``name`` under ``root`` through the run folders' links, skipping version stores."""
    out = []
    for dirpath, dirs, files in os.walk(root, followlinks=True):
        dirs[:] = [d for d in dirs if not (d.startswith(".") and d.endswith(STORE_SUFFIX))]
        if name in files:
            out.append(Path(dirpath) / name)
    return sorted(out)
