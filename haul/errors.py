"""Exceptions with one-line messages that name the file, line or config key at fault."""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Union


class HaulError(Exception):
    """Base class: the message is shown to the user as one line, and the run exits non-zero."""


class ConfigError(HaulError):
    """A config key holds a value that cannot be used."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"config key '{key}': {message}")


class DataFormatError(HaulError):
    """A data file is malformed.

    Parameters
    ----------
    path : str or Path
        The file.
    line : int, optional
        1-based line number at fault, if known.
    message : str
        What was found and what was expected; cut to :attr:`MAX_MESSAGE` characters.
    """

    #: Longest message kept (the file name and line come on top).
    MAX_MESSAGE = 240

    def __init__(self, path: Union[str, Path], line: Optional[int], message: str) -> None:
        self.path = str(path)
        self.line = line
        message = " ".join(str(message).split())
        if len(message) > self.MAX_MESSAGE:
            message = message[: self.MAX_MESSAGE - 3] + "..."
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class DatasetRootError(HaulError):
    """A dataset root that does not exist or holds no usable file."""


#: Longest error line shown (a corrupted file can make a message huge).
MAX_ERROR_CHARS = 600


def one_line(text: str, limit: int = MAX_ERROR_CHARS) -> str:
    """``text`` on one line (newlines and tabs folded), at most ``limit`` characters."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def hydra_error_line(exc: BaseException) -> Optional[str]:
    """One line for an error Hydra or OmegaConf raised while composing the config, else None.

    Lists a group's valid options without the ``*_schema`` entries the ConfigStore adds.
    """
    from hydra.errors import HydraException, MissingConfigException, OverrideParseException
    from omegaconf.errors import OmegaConfBaseException

    if isinstance(exc, HaulError):
        return one_line(str(exc))
    if isinstance(exc, MissingConfigException):
        missing = str(getattr(exc, "missing_cfg_file", "") or "")
        opts = [o for o in (getattr(exc, "options", None) or []) if not str(o).endswith("_schema")]
        if "/" in missing and opts is not None:
            group, name = missing.rsplit("/", 1)
            return one_line(f"config group '{group}': no option {name!r}; available: {', '.join(opts) or 'none'}")
        return one_line((str(exc).splitlines() or [""])[0])
    if isinstance(exc, OverrideParseException):
        msg = (str(getattr(exc, "message", "") or exc).splitlines() or [""])[0]
        return one_line(f"cannot parse override {getattr(exc, 'override', '')!r}: {msg}")
    cause = exc.__cause__ if isinstance(exc, HydraException) else exc
    if isinstance(cause, OmegaConfBaseException):
        key = getattr(cause, "full_key", None)
        msg = ((getattr(cause, "msg", None) or str(cause)).splitlines() or [""])[0]
        msg = msg.replace(" of type 'str'", "")
        if "not in" in msg and isinstance(exc, HydraException):
            msg += f" ({(str(exc).splitlines() or [''])[-1].strip()})"
        return one_line(f"config key '{key}': {msg}" if key else msg)
    if isinstance(exc, HydraException):
        return one_line(" ".join(l.strip() for l in str(exc).splitlines() if l.strip() and not l.startswith("\t")))
    return None
