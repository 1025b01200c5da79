"""Reading text data files robustly: any line ending, any byte, strict ASCII numbers, short messages.

Every file source reads its lines through :func:`read_lines`, so ``\\n``, ``\\r\\n``, ``\\r``
(old Mac) and ``\\r\\r\\n`` endings all give the same lines, undecodable bytes never raise, and
line numbers match what an editor shows.  Numbers are parsed with :func:`parse_number`, which
accepts plain ASCII decimal notation only (``float()`` also takes Arabic-Indic digits, ``_``
separators and surrounding Unicode spaces).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np

from haul.errors import DataFormatError

#: One line ending: CR* LF, or a lone CR (old Mac files).
_EOL = re.compile(r"\r*\n|\r")
#: An ASCII decimal number, or nan / inf.
_NUMBER = re.compile(r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|inf|infinity)\Z", re.IGNORECASE | re.ASCII)
#: An ASCII non-negative integer.
_UINT = re.compile(r"\+?\d+\Z", re.ASCII)
#: Longest token or line quoted in an error message.
QUOTE_CHARS = 40


def quote(text: str, limit: int = QUOTE_CHARS) -> str:
    """``repr`` of ``text``, shortened to about ``limit`` characters for an error message."""
    text = str(text)
    if len(text) <= limit:
        return repr(text)
    return repr(text[:limit]) + f"... ({len(text)} chars)"


def read_lines(path: Path, *, encoding: str = "utf-8", what: str = "a text file") -> List[str]:
    """The lines of a text file, for any line ending; undecodable bytes become U+FFFD.

    Parameters
    ----------
    path : Path
    encoding : str
        ``"utf-8"`` (a leading BOM is dropped) or ``"latin-1"`` (never fails).
    what : str
        What the file should be, for the error when it cannot be read.

    Returns
    -------
    list of str
        Without line endings; a final empty line (after the last ending) is dropped.

    Raises
    ------
    DataFormatError
        When the file cannot be read.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataFormatError(path, None, f"cannot be read ({exc.strerror or exc}); expected {what}") from None
    text = decode(data, encoding)
    if "\r" in text:
        text = text.replace("\r\n", "\n")  # the common case, fast; CR-only and CR CR LF remain
    lines = _EOL.split(text) if "\r" in text else text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def utf16_kind(data: bytes) -> Optional[str]:
    """``"utf-16"`` (with a byte order mark), ``"utf-16-le"`` / ``"utf-16-be"`` (NUL every other
    byte, as Windows tools write text), or None for an 8-bit text."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return "utf-16"
    head = data[:4096]
    half = len(head) // 2
    if half >= 2:
        if head[1::2].count(0) > 0.8 * half and head[0::2].count(0) < 0.1 * half:
            return "utf-16-le"
        if head[0::2].count(0) > 0.8 * half and head[1::2].count(0) < 0.1 * half:
            return "utf-16-be"
    return None


def decode(data: bytes, encoding: str = "utf-8") -> str:
    """Text of a file's bytes: UTF-16 when it is UTF-16, else ``encoding`` with U+FFFD for bad bytes.

    A leading UTF-8 byte order mark is dropped.
    """
    kind = utf16_kind(data)
    if kind is not None:
        return data.decode(kind, errors="replace").lstrip("\ufeff")
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    return data.decode(encoding, errors="replace")


def is_number(tok: str) -> bool:
    """Whether ``tok`` is an ASCII decimal number (or nan/inf)."""
    return bool(_NUMBER.match(tok))


def parse_number(tok: str, path: Path, line: Optional[int], what: str) -> float:
    """``float(tok)`` for ASCII decimal notation only, else a :class:`DataFormatError`."""
    if not _NUMBER.match(tok):
        raise DataFormatError(path, line, f"non-numeric value {quote(tok)}; expected a number ({what})")
    return float(tok)


def parse_uint(tok: str, path: Path, line: Optional[int], what: str, *, limit: int = 2**31 - 1) -> int:
    """A non-negative ASCII integer no larger than ``limit``, else a :class:`DataFormatError`."""
    if not _UINT.match(tok) or len(tok) > 12 or int(tok) > limit:
        raise DataFormatError(path, line, f"found {quote(tok)}, expected an integer 0..{limit} ({what})")
    return int(tok)


def numeric_rows(
    lines: Sequence[str], line_numbers: Sequence[int], ncols: int, path: Path, what: str, *, sep: Optional[str] = None
) -> np.ndarray:
    """Parse lines of separated ASCII numbers into an array, or say which line is wrong.

    Parameters
    ----------
    lines : sequence of str, length N
        The (non-blank) lines to parse.
    line_numbers : sequence of int, length N
        Their 1-based line numbers in ``path``, for error messages.
    ncols : int
        Values expected per line.
    what : str
        What a line holds, e.g. ``"x y z c"``, for error messages.
    sep : str, optional
        Column separator; whitespace when None.

    Returns
    -------
    ndarray, shape (N, ncols), float64
    """
    if not lines:
        return np.zeros((0, ncols))
    if sep is None and all(map(str.isascii, lines)):
        try:  # fast path
            with np.errstate(all="ignore"):
                arr = np.loadtxt(lines, dtype=np.float64, comments=None, ndmin=2)
            if arr.shape == (len(lines), ncols):
                return arr
        except ValueError:
            pass
    out = np.empty((len(lines), ncols))
    for r, (line, num) in enumerate(zip(lines, line_numbers)):
        toks = line.split(sep)
        if len(toks) != ncols:
            raise DataFormatError(path, num, f"found {len(toks)} values; expected {ncols} ({what})")
        out[r] = [parse_number(t.strip(), path, num, what) for t in toks]
    return out
