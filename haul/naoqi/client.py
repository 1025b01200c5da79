"""Play exported motions (``robot/<class>_naoqi.json``) on a NAO through qi's ``ALMotion``.

The sequence, for a robot at ``address`` (``tcp://IP:9559``):

1. every file is read and checked (:func:`haul.naoqi.validate.check_file`); if any breaks a limit,
   nothing is played (:class:`~haul.naoqi.validate.MotionRefused`);
2. with ``dry_run`` the checks are all: nothing connects;
3. connect, ``ALMotion.wakeUp()``, and check that every joint's stiffness (``getStiffnesses("Body")``)
   is at least ``min_stiffness``;
4. per file: the robot's current angles (``getAngles(names, True)``) must be reachable in the
   file's first time within the velocity limits, then ``angleInterpolation(names, angleLists,
   timeLists, True)``;
5. ``ALMotion.rest()`` at the end, also after an error (``rest: true``).
"""
from __future__ import annotations

import threading
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Union

from haul.errors import ConfigError, HaulError
from haul.naoqi.validate import JointLimits, MotionRefused, check_call, check_file, nao_limits

__all__ = ["find_motions", "check_motions", "normalize_address", "connect", "perform", "NAOQI_PORT"]

NAOQI_PORT = 9559
PathLike = Union[str, Path]


def find_motions(inp: PathLike, action: Optional[str] = None) -> List[Path]:
    """The ``*_naoqi.json`` files of ``inp``: one file, a folder of them, or a run folder (``robot/``).

    Parameters
    ----------
    inp : str or Path
    action : str, optional
        Only ``<action>_naoqi.json``.

    Raises
    ------
    ConfigError
        (key ``input``) nothing to play there.
    """
    p = Path(inp)
    if not p.exists():
        raise ConfigError("input", f"{p} does not exist (expected a *_naoqi.json file or a run folder)")
    if p.is_file():
        return [p]
    folder = p / "robot" if (p / "robot").is_dir() else p
    files = sorted(folder.glob("*_naoqi.json"))
    if action:
        files = [f for f in files if f.name == f"{action}_naoqi.json"]
    if not files:
        why = ""
        if folder == p and (p / "metrics.json").is_file():  # a run folder without robot files
            why = ("; this run has no robot/ folder: a run writes it with trajectory.enabled=true and a robot "
                   "(the defaults), or task=imitate does")
        raise ConfigError("input", f"no {action + '_' if action else '*_'}naoqi.json in {folder}{why}")
    return files


def check_motions(files: Sequence[Path], limits: JointLimits) -> List[Dict[str, Any]]:
    """Check every file; a list of ``{"path", "data" (or None), "check" (or None), "refused" (or None)}``."""
    out = []
    for f in files:
        try:
            data = check_file(f, limits=limits)
            out.append({"path": f, "data": data, "check": data["check"], "refused": None})
        except (MotionRefused, HaulError) as exc:
            out.append({"path": f, "data": None, "check": None, "refused": str(exc)})
    return out


def normalize_address(address: str) -> str:
    """``IP``, ``IP:PORT`` or ``tcp://IP:PORT`` -> ``tcp://IP:PORT`` (NAOqi's port 9559 by default)."""
    a = str(address).strip()
    if not a:
        raise ConfigError("perform.address", "empty; expected tcp://IP:9559")
    if "://" not in a:
        a = f"tcp://{a}"
    if a.count(":") == 1:
        a = f"{a}:{NAOQI_PORT}"
    return a


def connect(address: str, timeout: float = 10.0):
    """A connected ``qi.Session`` (a clear error when qi is missing or the robot does not answer)."""
    try:
        import qi
    except ImportError as exc:
        raise HaulError(f"task=perform needs the qi package (pip install 'haul[robot]'): {exc}") from None
    session, err = qi.Session(), []

    def _go():
        try:
            session.connect(address)
        except Exception as exc:  # noqa: BLE001 - reported below
            err.append(exc)

    th = threading.Thread(target=_go, daemon=True)
    th.start()
    th.join(timeout)
    if th.is_alive():
        raise HaulError(f"perform.address: no answer from {address} within {timeout:g} s")
    if err:
        raise HaulError(f"perform.address: could not connect to {address}: {str(err[0]).strip().splitlines()[0]}")
    return session


def _stiffness(motion, min_stiffness: float) -> List[float]:
    s = [float(v) for v in motion.getStiffnesses("Body")]
    if not s or min(s) < min_stiffness:
        raise HaulError(f"the robot's stiffness is {min(s) if s else 'unknown'} after wakeUp, below "
                        f"perform.min_stiffness={min_stiffness:g}: not moving it")
    return s


def _play(motion, item: Dict[str, Any], limits: JointLimits) -> Dict[str, Any]:
    d = item["data"]
    names = list(d["names"])
    current = dict(zip(names, (float(v) for v in motion.getAngles(names, True))))
    check_call(names, d["angleLists"], d["timeLists"], limits=limits, start=current,
               where=f"{item['path']} (from the robot's current posture)")
    try:
        motion.angleInterpolation(names, d["angleLists"], d["timeLists"], True)
    except RuntimeError as exc:
        raise HaulError(f"{item['path']}: the robot refused angleInterpolation: "
                        f"{str(exc).strip().splitlines()[0]}") from None
    return {"path": str(item["path"]), "played": True, "duration_s": item["check"]["duration_s"]}


def perform(files: Sequence[Path], *, address: Optional[str], dry_run: bool = False, min_stiffness: float = 0.9,
            max_acceleration: Optional[float] = None, rest: bool = True, timeout: float = 10.0,
            echo: Callable[[str], None] = print) -> Dict[str, Any]:
    """Check ``files`` and (unless ``dry_run``) play them on the NAO at ``address``.

    Returns
    -------
    dict
        ``address``, ``dry_run``, ``files`` (per file: ``path``, ``check`` or ``refused``,
        ``played``), ``stiffness_min``, ``acceleration_checked``.

    Raises
    ------
    MotionRefused
        A file breaks a limit (nothing was played), or the robot's posture is too far from a
        file's first keyframe.
    HaulError
        No connection, too little stiffness, or the robot refused a call.
    """
    limits = nao_limits(max_acceleration)
    items = check_motions(files, limits)
    for it in items:
        c = it["check"]
        echo(f"REFUSED {it['refused']}" if it["refused"] else
             f"{it['path']}: ok, {c['joints']} joints, {c['keyframes']} keyframes, {c['duration_s']:.2f} s, "
                                 f"speed up to {100 * c['worst_velocity_ratio']:.0f}% of the limit ({c['worst_velocity_joint']})")
    report: Dict[str, Any] = {"address": address, "dry_run": bool(dry_run), "acceleration_checked": bool(limits.acceleration),
                              "files": [{"path": str(i["path"]), "check": i["check"], "refused": i["refused"],
                                         "played": False} for i in items]}
    refused = [i for i in items if i["refused"]]
    if refused:
        raise MotionRefused(f"{len(refused)} of {len(items)} file(s) break a NAO limit, nothing was played; "
                            f"first: {refused[0]['refused']}")
    if dry_run:
        echo(f"dry run: {len(items)} file(s) pass every check; nothing was sent")
        return report
    if not address:
        raise ConfigError("perform.address", "task=perform needs the robot's address (tcp://IP:9559), "
                                             "or perform.dry_run=true")
    address = report["address"] = normalize_address(address)
    session = connect(address, timeout)
    try:
        motion = session.service("ALMotion")
        motion.wakeUp()
        report["stiffness_min"] = min(_stiffness(motion, min_stiffness))
        try:
            for it, rec in zip(items, report["files"]):
                rec.update(_play(motion, it, limits))
                echo(f"played {it['path'].name} on {address}")
        finally:
            if rest:
                motion.rest()
    finally:
        session.close()
    return report
