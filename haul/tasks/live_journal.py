"""A live session's input on disk as it comes, and the session found again after a kill.

``task=stream input=-`` with ``stream.journal`` (the default) writes every line it reads to
:data:`haul.io.JOURNAL` in its staging version folder (:class:`Journal`): the lines up to a frame
go to the kernel, in one ``write(2)``, once that frame is labelled and before its live window is
printed, so every label a session printed is on disk: a kill or crash of haul loses nothing.  A
thread of the journal's own ``fsync``s it every ``stream.journal_sync`` seconds (and at its end),
so a power cut loses at most that long and no frame waits for the disk.  At
the end of the session (its input's end, Ctrl-C, SIGTERM) the file becomes the run's
``live_input.txt``, which ``input=-`` with the session's ``stream`` options replays label for label.

A session killed, crashed or failed before it wrote its files leaves its version folder with the
journal; :mod:`haul.io`'s clean-ups keep it.  ``stream.recover=RUN`` finds it (:func:`find_kept`),
reads the session's own config (:func:`session_config`) and labels its lines (:func:`kept_lines`)
into a run of their own, then removes it.
"""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Callable, Iterable, Iterator, List, Optional, Tuple

from omegaconf import DictConfig, OmegaConf

from haul.errors import ConfigError
from haul.io import _FILE_MODE, JOURNAL, STORE_SUFFIX, RunFolder, kept_session
from haul.schema import StreamConfig

#: What a run folder holds of its session's input once the session ended and wrote its files.
KEPT_INPUT = "live_input.txt"


class Journal:
    """The lines of ``lines``, passed on as they are read, written to ``path`` at :meth:`commit`.

    Parameters
    ----------
    lines : iterable of str
        The session's input (standard input), one frame or comment per line.
    path : Path
        The journal file, created at the first :meth:`commit` (:data:`haul.io.JOURNAL`).
    header : str
        A ``#`` comment line written first (the frames' parser skips it).
    warn : callable
        Called once with a line when the journal cannot be written (full disk): the session goes
        on without it.
    sync : float, optional
        Seconds between two ``fsync`` of the journal, by a thread of its own so that a frame's
        label never waits for the disk (``stream.journal_sync``): a power cut then loses at most
        that long of the session.  None: no ``fsync`` (a kill or crash of haul still loses
        nothing; a power cut, what the kernel had not written out).
    """

    def __init__(self, lines: Iterable[str], path: Path, header: str, warn: Callable[[str], None],
                 sync: Optional[float] = None) -> None:
        self._lines, self.path, self._header, self._warn = lines, Path(path), header, warn
        self._pending: List[str] = []
        self._fd: Optional[int] = None
        #: The error that stopped the journal (None while it is written).
        self.error: Optional[OSError] = None
        #: Whether any line is on disk.
        self.started = False
        self.sync = None if sync is None else float(sync)
        #: ``fsync`` calls made so far (by the syncing thread and at :meth:`close`).
        self.syncs = 0
        self._written = 0  # bytes handed to the kernel, and of them made durable
        self._synced = 0
        self._lock = threading.Lock()  # the fd is not closed while it is synced
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None

    def __iter__(self) -> Iterator[str]:
        for line in self._lines:
            self._pending.append(line)
            yield line

    def commit(self) -> None:
        """Every line read so far to the kernel (after the frame they end was labelled)."""
        if not self._pending or self.error is not None:
            self._pending.clear()
            return
        data = ("" if self.started else self._header) + "".join(self._pending)
        self._pending.clear()
        try:
            if self._fd is None:
                self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, _FILE_MODE)
                if self.sync is not None:
                    self._thread = threading.Thread(target=self._syncing, name="haul-journal-sync", daemon=True)
                    self._thread.start()
            view = memoryview(data.encode("utf-8"))
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
                self._written += n
            self.started = True
        except OSError as exc:
            self.error = exc
            self.close()
            self._warn(f"haul: warning: cannot write the session's input to {self.path}: {exc.strerror or exc}; "
                       "the session goes on, but a crash now loses it")

    def _syncing(self) -> None:
        """The syncing thread: what was written since the last ``fsync``, every :attr:`sync` s."""
        first = True
        while not self._stop.wait(self.sync):
            self._sync_now(first)
            first = False

    def _sync_now(self, first: bool = False) -> None:
        with self._lock:
            if self._fd is None or self._written == self._synced:
                return
            upto = self._written
            try:
                os.fsync(self._fd)
                if first:  # the file's own entry in its folder, once
                    fd = os.open(self.path.parent, os.O_RDONLY)
                    try:
                        os.fsync(fd)
                    finally:
                        os.close(fd)
            except OSError as exc:  # the disk refuses: the journal is still written, no longer synced
                self._stop.set()
                self._warn(f"haul: warning: cannot fsync the session's input {self.path}: {exc.strerror or exc}; "
                           "a power cut may lose more of it")
                return
            self._synced = upto
            self.syncs += 1

    def close(self) -> None:
        """Stop syncing (one last ``fsync`` when syncing) and close the file."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
            if self.error is None:
                self._sync_now(first=self.syncs == 0)
        with self._lock:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None

    def finish(self) -> Optional[Path]:
        """The session ended: the journal becomes :data:`KEPT_INPUT` beside it (returned), or is
        removed when it could not be written whole (None)."""
        self.close()
        if not self.path.is_file():
            return None
        if self.error is not None:
            self.path.unlink(missing_ok=True)
            return None
        final = self.path.with_name(KEPT_INPUT)
        os.replace(self.path, final)
        return final


def journal_header() -> str:
    return (f"# haul live session input (task=stream input=-), started {time.strftime('%Y-%m-%dT%H:%M:%S%z')}: the "
            "lines as read; labelled again by stream.recover, or by input=- with the session's stream options\n")


def find_kept(path: Path) -> List[Path]:
    """The kept sessions (version folders) of run folder ``path``, oldest first; ``path`` may be
    such a version folder itself."""
    p = Path(os.path.abspath(os.path.expanduser(str(path))))
    if kept_session(p):
        return [p]
    store = RunFolder(p).store
    if not store.is_dir():
        return []
    return sorted((v for v in store.glob("run-*") if kept_session(v)), key=lambda v: (v / JOURNAL).stat().st_mtime)


def kept_below(root: Path, limit: int = 5) -> List[Path]:
    """The run folders under ``root`` with a kept session (at most ``limit``, sorted)."""
    found = set()
    for dirpath, dirs, files in os.walk(root):
        here = Path(dirpath)
        if here.name.startswith(".") and here.name.endswith(STORE_SUFFIX):
            if any(kept_session(here / d) for d in dirs if d.startswith("run-")):
                found.add(here.parent / here.name[1:-len(STORE_SUFFIX)])
            dirs[:] = []
        if len(found) > limit:
            break
    return sorted(found)[:limit]


def owner_folder(version: Path) -> Path:
    """The run folder a version folder belongs to (``.NAME.haul/run-*`` → ``NAME``)."""
    store = version.parent
    return store.parent / store.name[1:-len(STORE_SUFFIX)]


def session_config(version: Path) -> Tuple[DictConfig, Path]:
    """The composed config of the kept session in ``version`` (its ``stream`` with every key of
    :class:`haul.schema.StreamConfig`) and the folder it was started in."""
    cfg_file, hydra_file = version / ".hydra" / "config.yaml", version / ".hydra" / "hydra.yaml"
    if not cfg_file.is_file():
        raise ConfigError("stream.recover", f"{version} has no .hydra/config.yaml; expected the folder of a live session")
    try:
        cfg = OmegaConf.load(cfg_file)
        cwd = OmegaConf.select(OmegaConf.load(hydra_file), "hydra.runtime.cwd") if hydra_file.is_file() else None
    except Exception as exc:  # a damaged YAML file: the session cannot be read back
        raise ConfigError("stream.recover", f"{cfg_file}: cannot be read ({type(exc).__name__}: {exc})") from None
    if OmegaConf.select(cfg, "task.name") != "stream" or str(OmegaConf.select(cfg, "input")) != "-":
        raise ConfigError("stream.recover", f"{version} is not a live session's (task=stream input=-)")
    try:  # every stream key, those a session of an older haul did not have at their defaults
        cfg.stream = OmegaConf.merge(OmegaConf.structured(StreamConfig), cfg.stream)
    except Exception as exc:  # a key haul no longer has
        raise ConfigError("stream.recover", f"{cfg_file}: its stream options cannot be read ({exc})") from None
    return cfg, Path(cwd) if cwd else version


def kept_lines(version: Path) -> List[str]:
    """The kept session's lines, but a last one cut short (no newline: a write the kill tore)."""
    with open(version / JOURNAL, encoding="utf-8", errors="replace", newline="") as fh:
        lines = fh.read().splitlines(keepends=True)
    if lines and not lines[-1].endswith(("\n", "\r")):
        lines.pop()
    return lines
