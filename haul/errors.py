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
