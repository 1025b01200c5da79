"""Joint trajectories as files a real NAO can run.

* :func:`naoqi_json` -- JSON for NAOqi's ``ALMotion.angleInterpolation(names, angleLists,
  timeLists, isAbsolute)``: one angle list and one time list per joint, absolute angles
  (radians; ``LHand``/``RHand`` are openings 0..1), times in seconds, strictly increasing, the
  first one ``start_time`` (> 0: the time the robot has to move from wherever it stands into the
  first pose).  On the robot (Python 2 NAOqi SDK)::

      import json
      from naoqi import ALProxy
      d = json.load(open("trajectory_naoqi.json"))
      motion = ALProxy("ALMotion", "nao.local", 9559)
      motion.wakeUp()
      motion.angleInterpolation(d["names"], d["angleLists"], d["timeLists"], d["isAbsolute"])

* :func:`csv` -- the same trajectory as a table: header ``time,<joint>,...``, one row per frame.
* :func:`load_naoqi_json`, :func:`load_csv` -- read them back (checked).

Safety checks, before anything is written:

* every value must be finite (``ValueError`` naming the frame and joint);
* every angle must lie within its joint's limits (default: haul's published NAO H25 V5 limits,
  :data:`haul.robots.nao.LIMITS`).  ``on_limit="clip"`` (default) clips the angles that are
  outside by more than ``tolerance`` and warns (:class:`LimitWarning`, with the count and the
  worst joint); ``on_limit="raise"`` raises ``ValueError`` instead.  Values outside by less than
  ``tolerance`` are clipped silently.  The metadata records what was clipped;
* ``RHipYawPitch`` must equal ``LHipYawPitch`` (one motor on the real robot; NAOqi gives
  ``LHipYawPitch`` priority).  ``on_coupling="leader"`` (default) sets the follower to its
  leader's values and warns when they differed by more than ``tolerance``;
  ``on_coupling="raise"`` raises ``ValueError``.

Files are written atomically (:func:`haul.io.atomic_write_text`); floats are written with
Python's shortest round-trip representation, so reading a file back gives the same numbers.
"""
from __future__ import annotations

import csv as _csv
import io
import json
import math
import warnings
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from haul.errors import DataFormatError
from haul.io import atomic_write_text

__all__ = ["naoqi_json", "csv", "load_naoqi_json", "load_csv", "check_trajectory", "LimitWarning",
           "DEFAULT_COUPLING"]

PathLike = Union[str, Path]

#: Follower -> leader: joints that must carry equal angles (NAO's single HipYawPitch motor).
DEFAULT_COUPLING: Dict[str, str] = {"RHipYawPitch": "LHipYawPitch"}
FORMAT = "haul-naoqi-angleInterpolation"
FORMAT_VERSION = 1


class LimitWarning(UserWarning):
    """Angles were clipped into their joint limits, or a coupled joint was overwritten."""


def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):  # torch tensor, without importing torch here
        x = x.detach().cpu().numpy()
    return np.array(x, dtype=np.float64)  # a copy: the checks modify it


def _default_limits() -> Dict[str, Tuple[float, float]]:
    from haul.robots.nao import LIMITS  # lazily: haul.robots.nao imports torch

    return dict(LIMITS)


def check_trajectory(
    joint_names: Sequence[str],
    q,
    fps: float,
    *,
    limits: Optional[Mapping[str, Sequence[float]]] = None,
    coupling: Optional[Mapping[str, str]] = None,
    on_limit: str = "clip",
    on_coupling: str = "leader",
    tolerance: float = 1e-6,
) -> Tuple[List[str], np.ndarray, Dict[str, Any]]:
    """Validate a joint trajectory for a real robot; return it fixed and a report.

    Parameters
    ----------
    joint_names : sequence of str, length n
        NAOqi joint names, the columns of ``q``.
    q : array-like or Tensor, shape (T, n)
        Radians (hands: opening 0..1).
    fps : float
        Frames per second (> 0).
    limits : mapping, optional
        ``joint -> (lower, upper)`` (default: NAO H25 V5, :data:`haul.robots.nao.LIMITS`);
        every joint of ``joint_names`` must have limits.
    coupling : mapping, optional
        ``follower -> leader`` (default :data:`DEFAULT_COUPLING`); pairs with a joint absent
        from ``joint_names`` are ignored.
    on_limit : {"clip", "raise"}
    on_coupling : {"leader", "raise"}
    tolerance : float
        Radians beyond a limit (or between coupled joints) that are corrected silently.

    Returns
    -------
    names : list of str
    q : ndarray, shape (T, n)
        Within the limits, coupled joints equal.
    report : dict
        ``clipped`` (count), ``clipped_worst_rad``, ``clipped_worst_joint``, ``clipped_per_joint``,
        ``coupling_fixed`` (follower -> largest difference corrected, radians).

    Raises
    ------
    ValueError
        Shapes, duplicate or unknown joints, non-finite values (naming the frame and joint),
        ``fps``, and, with ``raise``, limit or coupling violations.
    """
    names, Q, fps = _checked_trajectory(joint_names, q, fps, on_limit, on_coupling)
    tolerance = float(tolerance)
    lim = _default_limits() if limits is None else {k: tuple(v) for k, v in dict(limits).items()}
    unknown = [n for n in names if n not in lim]
    if unknown:
        raise ValueError(f"joints without limits: {', '.join(unknown)} (known: {', '.join(lim)}); pass limits=")
    report: Dict[str, Any] = {"clipped": 0, "clipped_worst_rad": 0.0, "clipped_worst_joint": None,
                              "clipped_per_joint": {}, "coupling_fixed": {}}
    # coupling first: the follower takes the leader's (then clipped) values
    _fix_coupling(Q, names, DEFAULT_COUPLING if coupling is None else coupling, tolerance, on_coupling, report)
    Q = _clip_limits(Q, names, lim, tolerance, on_limit, report)
    return names, Q, report


def _checked_trajectory(joint_names: Sequence[str], q, fps: float, on_limit: str, on_coupling: str):
    """The names (no duplicates), ``q`` as a finite (T, n) array, ``fps`` and the modes checked.

    Returns
    -------
    names : list of str
    Q : ndarray, shape (T, n)
    fps : float
    """
    names = [str(n) for n in joint_names]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"joint_names: listed twice: {', '.join(dup)}")
    Q = _np(q)
    if Q.ndim != 2 or Q.shape[1] != len(names) or Q.shape[0] < 1:
        raise ValueError(f"q must have shape (T >= 1, {len(names)}) (one column per joint name), got {tuple(Q.shape)}")
    bad = ~np.isfinite(Q)
    if bad.any():
        t, j = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(f"q: non-finite value {Q[t, j]} at frame {t}, joint {names[j]!r}; "
                         f"{int(bad.sum())} non-finite value(s) in all")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise ValueError(f"fps: expected frames per second, got {fps!r}") from None
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps: must be positive, got {fps!r}")
    if on_limit not in ("clip", "raise"):
        raise ValueError(f"on_limit: expected 'clip' or 'raise', got {on_limit!r}")
    if on_coupling not in ("leader", "raise"):
        raise ValueError(f"on_coupling: expected 'leader' or 'raise', got {on_coupling!r}")
    return names, Q, fps


def _fix_coupling(Q: np.ndarray, names: List[str], coupling: Mapping[str, str], tolerance: float,
                  on_coupling: str, report: Dict[str, Any]) -> None:
    """Set each follower column of ``Q`` (T, n) to its leader's, in place (warn or raise on a difference)."""
    col = {n: k for k, n in enumerate(names)}
    for f, lead in dict(coupling).items():
        if f not in col or lead not in col:
            continue
        diff = np.abs(Q[:, col[f]] - Q[:, col[lead]])
        worst = float(diff.max())
        if worst > tolerance:
            t = int(np.argmax(diff))
            msg = (f"{f} must equal {lead} (one motor on the real robot): they differ by up to {worst:.6g} rad "
                   f"(frame {t})")
            if on_coupling == "raise":
                raise ValueError(msg)
            # stacklevel 4: the caller of check_trajectory's caller, as before the split
            warnings.warn(f"{msg}; {f} set to {lead}'s values", LimitWarning, stacklevel=4)
            report["coupling_fixed"][f] = worst
        Q[:, col[f]] = Q[:, col[lead]]


def _clip_limits(Q: np.ndarray, names: List[str], lim: Mapping[str, Sequence[float]], tolerance: float,
                 on_limit: str, report: Dict[str, Any]) -> np.ndarray:
    """``Q`` (T, n) clipped into the limits (warn or raise beyond ``tolerance``); fills ``report``."""
    lo = np.array([float(lim[n][0]) for n in names])
    hi = np.array([float(lim[n][1]) for n in names])
    excess = np.maximum(lo[None] - Q, Q - hi[None])
    out = excess > tolerance
    if out.any():
        t, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
        worst = float(excess[t, j])
        msg = (f"{int(out.sum())} angle(s) outside their joint limits, worst {names[j]} at frame {int(t)}: "
               f"{Q[t, j]:.6g} rad, limits [{lo[j]:.6g}, {hi[j]:.6g}] ({worst:.6g} rad outside)")
        if on_limit == "raise":
            raise ValueError(msg)
        # stacklevel 4: the caller of check_trajectory's caller, as before the split
        warnings.warn(f"{msg}; clipped into the limits", LimitWarning, stacklevel=4)
        report.update(clipped=int(out.sum()), clipped_worst_rad=worst, clipped_worst_joint=names[j],
                      clipped_per_joint={names[k]: int(out[:, k].sum()) for k in range(len(names)) if out[:, k].any()})
    return np.minimum(np.maximum(Q, lo[None]), hi[None])


def _times(T: int, fps: float, start_time: float) -> List[float]:
    return [float(start_time + k / fps) for k in range(T)]


def naoqi_json(
    path: PathLike,
    joint_names: Sequence[str],
    q,
    fps: float,
    *,
    start_time: float = 1.0,
    limits: Optional[Mapping[str, Sequence[float]]] = None,
    coupling: Optional[Mapping[str, str]] = None,
    on_limit: str = "clip",
    on_coupling: str = "leader",
    tolerance: float = 1e-6,
    metadata: Optional[Mapping[str, Any]] = None,
) -> Path:
    """Write a joint trajectory as JSON for ``ALMotion.angleInterpolation``.

    Parameters
    ----------
    path : str or Path
    joint_names : sequence of str, length n
        NAOqi joint names (e.g. ``NaoRobot.joint_names``).
    q : array-like or Tensor, shape (T, n)
        Joint angles, radians (hands 0..1), one row per frame.
    fps : float
        Frame rate: frame ``k`` is reached at ``start_time + k / fps`` seconds.
    start_time : float
        Seconds to reach the first frame (> 0); NAOqi interpolates from the current pose.
    limits, coupling, on_limit, on_coupling, tolerance
        See :func:`check_trajectory` (default: clip into NAO's limits with a
        :class:`LimitWarning`; RHipYawPitch set to LHipYawPitch).
    metadata : mapping, optional
        Extra JSON-serialisable keys stored under ``"metadata"`` (e.g. class, source file).

    Returns
    -------
    Path

    Notes
    -----
    The file holds ``names`` (n), ``angleLists`` (n lists of T angles), ``timeLists`` (n lists
    of T seconds, strictly increasing, first > 0), ``isAbsolute`` (true), ``fps``, ``frames``,
    ``duration_s``, ``format``/``format_version`` and ``metadata`` (units, limits used, what
    was clipped, the NAOqi call).
    """
    names, Q, report = check_trajectory(joint_names, q, fps, limits=limits, coupling=coupling, on_limit=on_limit,
                                        on_coupling=on_coupling, tolerance=tolerance)
    fps = float(fps)
    start_time = float(start_time)
    if not (start_time > 0 and math.isfinite(start_time)):
        raise ValueError(f"start_time: must be > 0 seconds (NAOqi needs a first time above 0), got {start_time!r}")
    T = Q.shape[0]
    times = _times(T, fps, start_time)
    lim = _default_limits() if limits is None else {k: tuple(v) for k, v in dict(limits).items()}
    meta: Dict[str, Any] = {
        "generator": "haul",
        "robot": "NAO H25 V5",
        "call": "ALMotion.angleInterpolation(names, angleLists, timeLists, isAbsolute)",
        "units": {"angles": "rad (LHand/RHand: opening 0..1)", "times": "s"},
        "limits": {n: [float(lim[n][0]), float(lim[n][1])] for n in names},
        "coupling": {f: l for f, l in dict(DEFAULT_COUPLING if coupling is None else coupling).items()
                     if f in names and l in names},
        "checks": report,
    }
    if metadata:
        meta.update(json.loads(json.dumps(dict(metadata))))
    data = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "names": names,
        "angleLists": [[float(v) for v in Q[:, k]] for k in range(len(names))],
        "timeLists": [list(times) for _ in names],
        "isAbsolute": True,
        "fps": fps,
        "frames": int(T),
        "start_time_s": start_time,
        "duration_s": float(times[-1]),
        "metadata": meta,
    }
    return atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def load_naoqi_json(path: PathLike) -> Dict[str, Any]:
    """Read and check a file written by :func:`naoqi_json` (or any angleInterpolation JSON).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        As written; ``names``, ``angleLists``, ``timeLists`` and ``isAbsolute`` are checked, and
        ``q`` (ndarray, shape (T, n); only when every joint has the same times) and ``times``
        (ndarray, shape (T,)) are added.

    Raises
    ------
    haul.errors.DataFormatError
        Not JSON, missing keys, lists of mismatched lengths, non-finite values, times not
        strictly increasing or not starting above 0.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataFormatError(path, exc.lineno, f"not JSON: {exc.msg}") from None
    if not isinstance(data, dict):
        raise DataFormatError(path, None, "expected a JSON object with names, angleLists, timeLists, isAbsolute")
    missing = [k for k in ("names", "angleLists", "timeLists", "isAbsolute") if k not in data]
    if missing:
        raise DataFormatError(path, None, f"missing key(s): {', '.join(missing)}")
    names, A, Tl = data["names"], data["angleLists"], data["timeLists"]
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise DataFormatError(path, None, "'names' must be a list of joint names")
    if not (isinstance(A, list) and isinstance(Tl, list) and len(A) == len(names) == len(Tl)):
        raise DataFormatError(path, None, f"'angleLists' and 'timeLists' need one list per name ({len(names)})")
    for n, a, t in zip(names, A, Tl):
        if not (isinstance(a, list) and isinstance(t, list)) or len(a) != len(t) or not a:
            raise DataFormatError(path, None, f"joint {n!r}: angle and time lists must be non-empty and of equal length")
        ta, aa = np.asarray(t, dtype=np.float64), np.asarray(a, dtype=np.float64)
        if not (np.all(np.isfinite(ta)) and np.all(np.isfinite(aa))):
            raise DataFormatError(path, None, f"joint {n!r}: non-finite angle or time")
        if ta[0] <= 0 or np.any(np.diff(ta) <= 0):
            raise DataFormatError(path, None, f"joint {n!r}: times must be strictly increasing and start above 0")
    if not isinstance(data["isAbsolute"], bool):
        raise DataFormatError(path, None, "'isAbsolute' must be true or false")
    if all(t == Tl[0] for t in Tl):
        data["times"] = np.asarray(Tl[0], dtype=np.float64)
        data["q"] = np.asarray(A, dtype=np.float64).T.copy()
    return data


def csv(
    path: PathLike,
    joint_names: Sequence[str],
    q,
    fps: float,
    *,
    start_time: float = 0.0,
    limits: Optional[Mapping[str, Sequence[float]]] = None,
    coupling: Optional[Mapping[str, str]] = None,
    on_limit: str = "clip",
    on_coupling: str = "leader",
    tolerance: float = 1e-6,
) -> Path:
    """Write a joint trajectory as CSV: ``time,<joint>,...``, one row per frame.

    Parameters
    ----------
    path : str or Path
    joint_names : sequence of str, length n
    q : array-like or Tensor, shape (T, n)
        Radians (hands 0..1).
    fps : float
        Row ``k`` has ``time = start_time + k / fps`` seconds.
    start_time : float
        Time of the first row (>= 0).
    limits, coupling, on_limit, on_coupling, tolerance
        The checks of :func:`check_trajectory` (same defaults as :func:`naoqi_json`).

    Returns
    -------
    Path
    """
    names, Q, _ = check_trajectory(joint_names, q, fps, limits=limits, coupling=coupling, on_limit=on_limit,
                                   on_coupling=on_coupling, tolerance=tolerance)
    start_time = float(start_time)
    if not (start_time >= 0 and math.isfinite(start_time)):
        raise ValueError(f"start_time: must be >= 0 seconds, got {start_time!r}")
    times = _times(Q.shape[0], float(fps), start_time)
    buf = io.StringIO()
    w = _csv.writer(buf, lineterminator="\n")
    w.writerow(["time", *names])
    for t, row in zip(times, Q):
        w.writerow([repr(float(t)), *(repr(float(v)) for v in row)])
    return atomic_write_text(path, buf.getvalue())


def load_csv(path: PathLike) -> Tuple[List[str], np.ndarray, np.ndarray]:
    """Read a file written by :func:`csv`.

    Returns
    -------
    names : list of str
    times : ndarray, shape (T,)
    q : ndarray, shape (T, n)

    Raises
    ------
    haul.errors.DataFormatError
        A header without ``time`` first, a row of the wrong length or a value that is not a number.
    """
    path = Path(path)
    rows = list(_csv.reader(path.read_text(encoding="utf-8").splitlines()))
    if not rows or not rows[0] or rows[0][0] != "time":
        raise DataFormatError(path, 1, "expected a header 'time,<joint>,...'")
    names = rows[0][1:]
    vals = []
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(names) + 1:
            raise DataFormatError(path, i, f"expected {len(names) + 1} values, got {len(r)}")
        try:
            vals.append([float(v) for v in r])
        except ValueError as exc:
            raise DataFormatError(path, i, str(exc)) from None
    A = np.asarray(vals, dtype=np.float64).reshape(-1, len(names) + 1)
    return names, A[:, 0].copy(), A[:, 1:].copy()
