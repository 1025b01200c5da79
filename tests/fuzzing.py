"""Corrupting real data files and judging how a source reacts: shared by the fuzz tests and
``experiments/fuzz_sources.py``.

A *case* puts the real input files of one source into a fresh folder (``../shared/data`` files, or
files written from real MSR Action3D data in UTKinect's and the CSV plugin's formats, and a written
NTU RGB+D sample, since no NTU file is in ``../shared``), applies a
list of mutations to one of them, loads the folder with the source, and sorts the outcome into

* ``sane``: records whose positions have the right shape, are finite float32 within the source's
  coordinate bound, with strictly increasing frame times and a positive frame rate;
* ``error``: a :class:`haul.errors.HaulError` whose one-line message names a file of the case, is
  at most :data:`MAX_MESSAGE` characters, and gives a line number unless it is about the whole file;
* ``bad_error``: a HaulError without those properties;
* ``crash``: any other exception;
* ``wrong``: records that load but fail the sanity checks (silently wrong);
* ``hang``: no answer within the per-case timeout.
"""
from __future__ import annotations

import contextlib
import logging
import re
import shutil
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from haul.errors import DataFormatError, HaulError
from haul.skeleton.models import MODELS

#: Longest acceptable error message.
MAX_MESSAGE = 300
OUTCOMES = ("sane", "error", "bad_error", "crash", "wrong", "hang")
SOURCES = ("msr", "msr_action3d", "utkinect", "hdm05", "cmu", "csv", "ntu_rgbd")

#: Errors about a whole file, where no line number applies.
FILE_LEVEL = re.compile(
    r"no usable sequence|file name|no skeleton file|skeleton has no bone|no bone '|has parent|"
    r"cannot be read|no label file",
)


# ------------------------------------------------------------------------------------------------
# mutations: (bytes, rng) -> bytes
# ------------------------------------------------------------------------------------------------
_NUM = re.compile(rb"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?", re.IGNORECASE)
_HUGE = [b"1e30", b"-1e30", b"1e55", b"1e300", b"-1.7e308", b"1e400", b"9223372036854775808", b"99999999999999999999"]
_ODD = [b"nan", b"NaN", b"inf", b"-inf", b"+inf", b"-nan"]
_FOREIGN = ["\u00b2", "\u00e9", "\u0663", "\u06f5", "\u00a0", "\u2007", "\ufeff", "\u00bd"]


def _lines(data: bytes) -> List[bytes]:
    return data.split(b"\n")


def truncate(data: bytes, rng) -> bytes:
    return data[: int(rng.integers(0, max(len(data), 1)))]


def byte_flip(data: bytes, rng) -> bytes:
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 6))):
        if b:
            b[int(rng.integers(len(b)))] = int(rng.choice([rng.integers(256), 0xB2, 0x00, 0x0D, 0x20, 0x2E, 0x2D]))
    return bytes(b)


def delete_lines(data: bytes, rng) -> bytes:
    ls = _lines(data)
    k = int(rng.integers(len(ls)))
    n = int(rng.choice([1, 1, 2, 20, 31]))
    return b"\n".join(ls[:k] + ls[k + n :])


def duplicate_lines(data: bytes, rng) -> bytes:
    ls = _lines(data)
    k = int(rng.integers(len(ls)))
    n = int(rng.choice([1, 1, 3, 20, 31]))
    return b"\n".join(ls[: k + n] + ls[k : k + n] + ls[k + n :])


def swap_lines(data: bytes, rng) -> bytes:
    ls = _lines(data)
    i, j = (int(v) for v in rng.integers(len(ls), size=2))
    ls[i], ls[j] = ls[j], ls[i]
    return b"\n".join(ls)


def _replace_number(data: bytes, rng, choices: Sequence[bytes]) -> bytes:
    spans = [m.span() for m in _NUM.finditer(data[:200_000])]
    if not spans:
        return data
    out = data
    for _ in range(int(rng.integers(1, 4))):
        a, b = spans[int(rng.integers(len(spans)))]
        new = choices[int(rng.integers(len(choices)))]
        out = out[:a] + new + out[a:][b - a :]
        spans = [m.span() for m in _NUM.finditer(out[:200_000])]
        if not spans:
            break
    return out


def huge_number(data: bytes, rng) -> bytes:
    return _replace_number(data, rng, _HUGE)


def nan_inf(data: bytes, rng) -> bytes:
    return _replace_number(data, rng, _ODD)


def foreign_chars(data: bytes, rng) -> bytes:
    """Arabic-Indic digits, superscripts, odd spaces, inserted into numbers, as UTF-8 or Latin-1."""
    enc = "utf-8" if rng.random() < 0.5 else "latin-1"
    ch = _FOREIGN[int(rng.integers(len(_FOREIGN)))]
    try:
        raw = ch.encode(enc)
    except UnicodeEncodeError:
        raw = ch.encode("utf-8")
    spans = [m.span() for m in _NUM.finditer(data[:200_000])]
    if not spans:
        return data + raw
    a, b = spans[int(rng.integers(len(spans)))]
    pos = int(rng.integers(a, b + 1))
    return data[:pos] + raw + data[pos:]


def utf16(data: bytes, rng) -> bytes:
    return data.decode("latin-1").encode("utf-16" if rng.random() < 0.5 else "utf-16-le")


def latin1_text(data: bytes, rng) -> bytes:
    """A Latin-1 comment-like word in some line (e.g. a German path)."""
    ls = _lines(data)
    k = int(rng.integers(len(ls)))
    ls[k] = ls[k] + " f\xfcr B\xe4r".encode("latin-1")
    return b"\n".join(ls)


def cr_endings(data: bytes, rng) -> bytes:
    return data.replace(b"\r\n", b"\n").replace(b"\n", b"\r")


def crlf_endings(data: bytes, rng) -> bytes:
    return data.replace(b"\r\n", b"\n").replace(b"\n", b"\r\n")


def crcrlf_endings(data: bytes, rng) -> bytes:
    return data.replace(b"\r\n", b"\n").replace(b"\n", b"\r\r\n")


def empty(data: bytes, rng) -> bytes:
    return b"" if rng.random() < 0.7 else b"\n\n  \n"


def first_line_only(data: bytes, rng) -> bytes:
    return _lines(data)[0] + b"\n"


def scale_numbers(data: bytes, rng) -> bytes:
    """Numbers multiplied by 1000 (millimetres read as metres) in a block of lines."""
    ls = _lines(data)
    k = int(rng.integers(len(ls)))
    for i in range(k, min(len(ls), k + 40)):
        ls[i] = _NUM.sub(lambda m: (m.group(0) + b"000") if b"." not in m.group(0) else m.group(0).replace(b".", b"", 1) + b"0", ls[i])
    return b"\n".join(ls)


_FIRST = [b"1e30", "1\u00b2".encode("latin-1"), "1\u00b2".encode("utf-8"), b"9223372036854775808", "\u0663".encode("utf-8"),
          b"-1", b"0x10", b"1_000", b"NaN", b"12.5", b"+7"]


def first_token(data: bytes, rng) -> bytes:
    """The first token of a line (frame number, frame id, row count, key) replaced by an odd one."""
    ls = _lines(data)
    k = int(rng.integers(len(ls)))
    toks = ls[k].split(b" ", 1)
    ls[k] = b" ".join([_FIRST[int(rng.integers(len(_FIRST)))]] + toks[1:])
    return b"\n".join(ls)


def integer_line(data: bytes, rng) -> bytes:
    """A line holding only an integer (AMC frame number, MSR Daily row count) replaced or repeated."""
    ls = _lines(data)
    cand = [i for i, ln in enumerate(ls[:50_000]) if ln.strip().isdigit()]
    if not cand:
        return data
    k = cand[int(rng.integers(len(cand)))]
    choice = int(rng.integers(4))
    if choice == 0:
        ls[k] = _FIRST[int(rng.integers(len(_FIRST)))]
    elif choice == 1 and len(cand) > 1:  # a frame number repeated or going back
        ls[k] = ls[cand[max(0, cand.index(k) - 1)]]
    else:
        ls[k] = str(int(ls[k].strip()) * int(rng.choice([2, 10, 1000]))).encode()
    return b"\n".join(ls)


def negate_number(data: bytes, rng) -> bytes:
    """A sign flipped on some number (negative bone lengths, negative counts)."""
    spans = [m.span() for m in _NUM.finditer(data[:200_000])]
    if not spans:
        return data
    a, b = spans[int(rng.integers(len(spans)))]
    tok = data[a:b]
    return data[:a] + (tok[1:] if tok.startswith(b"-") else b"-" + tok) + data[b:]


def asf_units(data: bytes, rng) -> bytes:
    """An ASF ``:units length`` (or, elsewhere, any number) replaced by an extreme factor."""
    val = [b"1e-300", b"1e300", b"0", b"-0.45", b"nan", b"0.00045"][int(rng.integers(6))]
    out, n = re.subn(rb"(length\s+)\S+", lambda m: m.group(1) + val, data, count=1)
    return out if n else _replace_number(data, rng, [val])


MUTATIONS: Dict[str, Callable[[bytes, np.random.Generator], bytes]] = {
    f.__name__: f
    for f in (
        truncate, byte_flip, delete_lines, duplicate_lines, swap_lines, huge_number, nan_inf, foreign_chars,
        utf16, latin1_text, cr_endings, crlf_endings, crcrlf_endings, empty, first_line_only, scale_numbers,
        first_token, integer_line, negate_number, asf_units,
    )
}


# ------------------------------------------------------------------------------------------------
# real inputs per source
# ------------------------------------------------------------------------------------------------
def _real_action3d(shared_data: Path, name: str = "a01_s01_e01_skeleton3D.txt") -> np.ndarray:
    """Real MSR Action3D rows ``x y z c`` of one file, shape (T, 20, 4)."""
    from haul.data.sources.kinect import MsrAction3DSource

    return MsrAction3DSource.parse(shared_data / "msr-action3d" / name)


def write_utkinect(shared_data: Path, root: Path, rng: Optional[np.random.Generator] = None) -> None:
    """UTKinect files written from real MSR Action3D frames: sparse and repeated frame ids, a NaN bound."""
    raw = _real_action3d(shared_data)[:, :, :3]
    rng = rng or np.random.default_rng(0)
    steps = rng.choice([1, 1, 2, 3, 7], size=len(raw))
    ids = 200 + np.cumsum(steps)
    lines = [" ".join([str(int(i))] + [f"{v:.6f}" for v in p.ravel()]) for i, p in zip(ids, raw)]
    lines.insert(5, lines[4])  # a repeated frame id
    (root / "joints_s01_e01.txt").write_text("\n".join(lines) + "\n")
    third = len(ids) // 3
    labels = [
        "s01_e01",
        f"walk: {ids[0]} {ids[third]}",
        f"sitDown: {ids[third] + 1} {ids[2 * third]}",
        f"standUp: {ids[2 * third] + 1} NaN",
        f"pickUp: {ids[2 * third] + 1} {ids[-1]}",
    ]
    (root / "actionLabel.txt").write_text("\r\n".join(labels) + "\r\n")


def write_csv(shared_data: Path, root: Path, rng: Optional[np.random.Generator] = None) -> None:
    """A CSV for the plugin written from a real MSR Action3D file, canonical frame, ``msr_action3d20``
    joints; with ``rng``, one of three layouts: rows alone, after a ``frame`` column (some frame
    numbers skipped), or ``frame,body`` (the take and a copy of it 1.5 m aside, entering later)."""
    from haul.data.sources.kinect import kinect_to_canonical

    pos = kinect_to_canonical(_real_action3d(shared_data, "a02_s03_e01_skeleton3D.txt")[:, :, :3])
    model = MODELS["msr_action3d20"]
    layout = 0 if rng is None else int(rng.integers(3))
    lead = [[], ["frame"], ["frame", "body"]][layout]
    header = ",".join(lead + [f"{j}_{a}" for j in model.joints for a in "xyz"])
    cells = lambda p: ",".join(f"{v:.5f}" for v in p.ravel())  # noqa: E731
    if layout == 0:
        rows = [cells(p) for p in pos]
    elif layout == 1:
        rows = [f"{t},{cells(p)}" for t, p in enumerate(pos) if t % 7 != 3]
    else:
        rows = []
        for t in range(len(pos) + 5):
            rows += [f"{t},12,{cells(pos[t])}"] if t < len(pos) else []
            rows += [f"{t},4,{cells(pos[t - 5] + [1.5, 0.0, 0.0])}"] if t >= 5 else []
    (root / "wave__3__1.csv").write_text(header + "\n" + "\n".join(rows) + "\n")


# A standing subject facing the sensor, 3 m away: Kinect v2 camera frame (metres, x to the sensor's
# left, y up, z depth), so the subject's left is -x.  The 25 joints of ``kinect25``.
_NTU_BODY = {
    "spine_base": (0.0, -0.05, 0.0), "spine_mid": (0.0, 0.25, -0.02), "neck": (0.0, 0.52, -0.02),
    "head": (0.0, 0.66, -0.03), "shoulder_left": (-0.18, 0.43, -0.01), "elbow_left": (-0.24, 0.17, 0.0),
    "wrist_left": (-0.26, -0.06, -0.02), "hand_left": (-0.27, -0.13, -0.03), "shoulder_right": (0.18, 0.43, -0.01),
    "elbow_right": (0.24, 0.17, 0.0), "wrist_right": (0.26, -0.06, -0.02), "hand_right": (0.27, -0.13, -0.03),
    "hip_left": (-0.08, -0.1, 0.0), "knee_left": (-0.09, -0.52, 0.01), "ankle_left": (-0.09, -0.9, 0.03),
    "foot_left": (-0.1, -0.95, -0.07), "hip_right": (0.08, -0.1, 0.0), "knee_right": (0.09, -0.52, 0.01),
    "ankle_right": (0.09, -0.9, 0.03), "foot_right": (0.1, -0.95, -0.07), "spine_shoulder": (0.0, 0.45, -0.02),
    "hand_tip_left": (-0.28, -0.21, -0.04), "thumb_left": (-0.24, -0.15, -0.06),
    "hand_tip_right": (0.28, -0.21, -0.04), "thumb_right": (0.24, -0.15, -0.06),
}
#: Joints whose orientation NTU writes as ``0 0 0 0`` (the ends of the chains).
_NTU_LEAVES = ("head", "foot_left", "foot_right", "hand_tip_left", "thumb_left", "hand_tip_right", "thumb_right")
NTU_MAIN_ID, NTU_OTHER_ID = "72057594037931101", "72057594037931117"


def ntu_pose(t: int, offset=(0.1, 0.0, 3.0), wave: float = 1.0) -> np.ndarray:
    """The standing subject at frame ``t`` (30 fps), shape (25, 3): with ``wave`` the right forearm
    is raised (turned about the elbow in the frontal plane) and waves twice a second."""
    names = MODELS["kinect25"].joints
    p = np.array([_NTU_BODY[j] for j in names])
    if wave:
        th = wave * (2.6 + 0.45 * np.sin(2 * np.pi * t / 15.0))
        c, s = np.cos(th), np.sin(th)
        e = names.index("elbow_right")
        for j in ("wrist_right", "hand_right", "hand_tip_right", "thumb_right"):
            k = names.index(j)
            dx, dy = p[k, 0] - p[e, 0], p[k, 1] - p[e, 1]
            p[k, 0], p[k, 1] = p[e, 0] + c * dx - s * dy, p[e, 1] + s * dx + c * dy
    return p + np.asarray(offset) + 0.002 * np.sin(0.7 * t + np.arange(25))[:, None]  # sensor jitter


def ntu_text(frames, ending: str = "\r\n") -> str:
    """``.skeleton`` text; ``frames`` is a list of lists of ``(body_id, xyz (25, 3), states (25,))``."""
    names = MODELS["kinect25"].joints
    out = [str(len(frames))]
    for bodies in frames:
        out.append(str(len(bodies)))
        for body_id, xyz, states in bodies:
            out += [f"{body_id} 0 1 1 1 1 0 0.1269217 -0.0532843 2", "25"]
            for j, ((x, y, z), st) in enumerate(zip(xyz, states)):
                quat = "0 0 0 0" if names[j] in _NTU_LEAVES else "-0.2700585 0.04900676 0.9586614 -0.07349324"
                dx, dy = 256 - 365 * x / z, 212 - 365 * y / z
                cx, cy = 960 - 1060 * x / z, 540 - 1060 * y / z
                out.append(f"{x:.7g} {y:.7g} {z:.7g} {dx:.6g} {dy:.6g} {cx:.7g} {cy:.7g} {quat} {int(st)}")
    return ending.join(out) + ending


def ntu_sample(n_frames: int = 40):
    """A realistic sample: the actor waving; a second body standing still in frames 5..30 (one
    frame with two bodies, listed first); nobody in frame 12; the right elbow (a joint the shared
    skeleton uses) not tracked in frame 20 and a hand tip (unused) in frame 25; the feet inferred."""
    frames = []
    for t in range(n_frames):
        states = np.full(25, 2)
        states[[MODELS["kinect25"].index("foot_left"), MODELS["kinect25"].index("foot_right")]] = 1
        if t == 20:
            states[MODELS["kinect25"].index("elbow_right")] = 0
        if t == 25:
            states[MODELS["kinect25"].index("hand_tip_left")] = 0
        bodies = [] if t == 12 else [(NTU_MAIN_ID, ntu_pose(t), states)]
        if 5 <= t <= 30 and t != 12:
            other = (NTU_OTHER_ID, ntu_pose(t, offset=(-0.9, 0.02, 3.6), wave=0.0), np.full(25, 2))
            bodies = [other] + bodies if t == 7 else bodies + [other]
        frames.append(bodies)
    return frames


def write_ntu(root: Path, rng: Optional[np.random.Generator] = None) -> List[Path]:
    """A written NTU RGB+D sample (:func:`ntu_sample`) and a file with no skeleton at all."""
    rng = rng or np.random.default_rng(0)
    main = root / "S001C002P003R002A013.skeleton"
    main.write_text(ntu_text(ntu_sample(int(rng.integers(30, 50))), ending=["\r\n", "\n"][int(rng.integers(2))]))
    empty = root / "S017C003P040R001A060.skeleton"
    empty.write_text(ntu_text([[] for _ in range(10)]))
    return [main, empty]


def build(source: str, shared_data: Path, root: Path, rng: np.random.Generator) -> List[Path]:
    """Put the real inputs of ``source`` into ``root``; return the files that may be corrupted."""
    root.mkdir(parents=True, exist_ok=True)
    if source == "msr_action3d":
        names = ["a01_s01_e01_skeleton3D.txt", "a12_s05_e03_skeleton3D.txt", "a16_s07_e02_skeleton3D.txt"]
        name = names[int(rng.integers(len(names)))]
        shutil.copy(shared_data / "msr-action3d" / name, root / name)
        return [root / name]
    if source == "msr":
        name = ["a01_s01_e01_skeleton.txt", "play_guitar_subject_unknown.txt"][int(rng.integers(2))]
        shutil.copy(shared_data / "msr-daily" / name, root / name)
        return [root / name]
    if source == "utkinect":
        write_utkinect(shared_data, root, rng)
        return [root / "joints_s01_e01.txt", root / "joints_s01_e01.txt", root / "actionLabel.txt"]
    if source == "hdm05":
        amc = ["HDM_bk_hopBothLegs1hops_020_120.amc", "HDM_dg_hopBothLegs1hops_026_120.amc"][int(rng.integers(2))]
        asf = f"HDM_{amc.split('_')[1]}.asf"
        for n in (amc, asf):
            shutil.copy(shared_data / "hdm05" / n, root / n)
        return [root / amc, root / amc, root / amc, root / asf]
    if source == "cmu":
        for n in ("backflip.amc", "backflip.asf"):
            shutil.copy(shared_data / "cmu-mocap" / n, root / n)
        return [root / "backflip.amc", root / "backflip.amc", root / "backflip.amc", root / "backflip.asf"]
    if source == "csv":
        write_csv(shared_data, root, rng)
        return [root / "wave__3__1.csv"]
    if source == "ntu_rgbd":
        main, empty = write_ntu(root, rng)
        return [main, main, main, empty]
    raise KeyError(source)


def make_source(source: str, root: Path):
    from haul.data.sources.kinect import MsrAction3DSource, MsrDailySource, UTKinectSource
    from haul.data.sources.mocap import CmuSource, Hdm05Source
    from haul.data.sources.ntu import NtuRgbdSource

    if source == "csv":
        from haul_csv.source import CsvSource
    cls = {
        "msr": MsrDailySource, "msr_action3d": MsrAction3DSource, "utkinect": UTKinectSource,
        "hdm05": Hdm05Source, "cmu": CmuSource, "ntu_rgbd": NtuRgbdSource,
    }.get(source) or CsvSource
    kw = {"downsample": 4} if source in ("hdm05", "cmu") else {}
    return cls(root, progress=False, min_frames=3, **kw)


# ------------------------------------------------------------------------------------------------
# judging
# ------------------------------------------------------------------------------------------------
@dataclass
class Outcome:
    kind: str
    detail: str = ""


class _Hang(BaseException):
    pass


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise :class:`_Hang` after ``seconds`` (SIGALRM; main thread only, else no limit)."""
    try:
        old = signal.signal(signal.SIGALRM, lambda *a: (_ for _ in ()).throw(_Hang()))
    except ValueError:  # not the main thread
        yield
        return
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def sane_problem(records, max_coord: float) -> Optional[str]:
    """Why loaded records are not sane, or None."""
    if not records:
        return "no record and no error"
    for r in records:
        p = r.positions
        model = MODELS.get(r.skeleton)
        if model is None or p.ndim != 3 or p.shape[1:] != (model.n_joints, 3) or p.shape[0] < 1:
            return f"shape {p.shape} for skeleton {r.skeleton}"
        if p.dtype != np.float32 or not np.isfinite(p).all():
            return "non-finite positions"
        if np.abs(p).max() > max_coord:
            return f"|coordinate| {np.abs(p).max():.3g} > {max_coord}"
        t = r.frame_times if hasattr(r, "frame_times") else np.arange(p.shape[0]) / r.fps
        if t.shape != (p.shape[0],) or not np.isfinite(t).all() or (len(t) > 1 and not (np.diff(t) > 0).all()):
            return "frame times not strictly increasing"
        if not (np.isfinite(r.fps) and r.fps > 0):
            return f"fps {r.fps}"
    return None


def error_problem(exc: HaulError, files: Sequence[Path]) -> Optional[str]:
    """Why an error message breaks the one-line rule, or None."""
    msg = str(exc)
    if "\n" in msg or len(msg) > MAX_MESSAGE:
        return f"message of {len(msg)} chars / {msg.count(chr(10)) + 1} lines"
    if not any(f.name in msg for f in files):
        return "message names no file of the case"
    if isinstance(exc, DataFormatError) and exc.line is None and not FILE_LEVEL.search(msg):
        return "no line number"
    return None


def judge(source: str, root: Path, files: Sequence[Path], timeout: float = 10.0) -> Outcome:
    """Load ``root`` with ``source`` and classify the outcome (see the module docstring); a
    source whose files can hold several people (``multi_body``) reads each file's people too
    (``read_bodies``, as ``task=stream stream.bodies=true`` does), judged alike."""
    src = make_source(source, root)
    logging.disable(logging.WARNING)
    try:
        with time_limit(timeout):
            recs = src.load()
            if getattr(src, "multi_body", False):
                recs = recs + [r for f in src.list_files() for r in src.read_bodies(f)]
    except _Hang:
        return Outcome("hang", f"no answer in {timeout} s")
    except HaulError as exc:
        why = error_problem(exc, files)
        return Outcome("bad_error" if why else "error", f"{why}: {exc}"[:400] if why else str(exc))
    except Exception as exc:  # noqa: BLE001 - this is what the fuzzing looks for
        return Outcome("crash", f"{type(exc).__name__}: {exc}"[:400])
    finally:
        logging.disable(logging.NOTSET)
    why = sane_problem(recs, getattr(src, "max_coord", 10.0))
    return Outcome("wrong", why) if why else Outcome("sane", f"{len(recs)} record(s)")


def run_case(source: str, shared_data: Path, root: Path, mutations: Sequence[Tuple[str, int]], seed: int,
             timeout: float = 10.0) -> Tuple[Outcome, str]:
    """Build the case in the empty folder ``root``, corrupt one file, judge; returns (outcome, description)."""
    rng = np.random.default_rng(seed)
    files = build(source, shared_data, root, rng)
    target = files[int(rng.integers(len(files)))]
    data = target.read_bytes()
    for name, s in mutations:
        data = MUTATIONS[name](data, np.random.default_rng(s))
    target.write_bytes(data)
    desc = f"{target.name} <- {'+'.join(m for m, _ in mutations)} (seed {seed})"
    return judge(source, root, [p for p in root.iterdir()], timeout), desc
