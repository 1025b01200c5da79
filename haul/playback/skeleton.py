"""A robot's URDF as a DART skeleton, and joint trajectories mapped onto its dofs by name.

* :func:`load_skeleton` -- URDF text -> ``dartpy.dynamics.Skeleton`` (torso welded or floating).
* :func:`prepare` -- a robot, a joint trajectory ``q`` (T, n_joints) and a skeleton ->
  :class:`Targets`: the trajectory in DART's dof order, the limits (the robot's, onto DART's
  dofs), the velocity limits, which dofs are driven, the URDF's mimic followers.

dartpy is imported inside the functions: importing this module has no side effect.
"""
from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Set, Tuple

import numpy as np

from haul.errors import HaulError

__all__ = ["URDFError", "load_skeleton", "dof_names", "prepare", "Targets", "as_float64"]


class URDFError(HaulError, ValueError):
    """The robot's URDF is not well-formed XML or DART cannot build a skeleton from it."""


def as_float64(x) -> np.ndarray:
    """Array-like or torch tensor -> float64 ndarray (torch is not imported here)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def dart():
    """The dartpy module (a clear error when it is missing)."""
    try:
        import dartpy
    except ImportError as exc:  # pragma: no cover - dartpy is a dependency
        raise HaulError(f"playback 'dart' needs dartpy (DART 6.x Python bindings): {exc}") from exc
    return dartpy


def _check_urdf_xml(urdf: str) -> None:
    if not isinstance(urdf, str) or not urdf.strip():
        raise URDFError("robot URDF: empty (the robot has no 'urdf' text)")
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise URDFError(f"robot URDF is not well-formed XML: {exc}") from None
    if root.tag != "robot":
        raise URDFError(f"robot URDF: the root element is <{root.tag}>, expected <robot>")


def load_skeleton(urdf: str, *, fixed_torso: bool = True):
    """Build a DART skeleton from URDF text.

    Parameters
    ----------
    urdf : str
        URDF text (written to a temporary file that DART's loader reads).
    fixed_torso : bool
        Weld the base link (the torso) to the world (``DartLoader.RootJointType.FIXED``);
        otherwise the base gets a floating (6-dof free) joint, whose dofs come first.

    Returns
    -------
    dartpy.dynamics.Skeleton
        Joint positions at DART's initial values (the middle of a joint's range when 0 is
        outside it).

    Raises
    ------
    URDFError
        When the text is not well-formed XML, has no ``<robot>`` root, or DART's loader returns
        no skeleton (its own diagnostics go to the process's stderr).
    """
    _check_urdf_xml(urdf)
    dp = dart()
    loader = dp.utils.DartLoader()
    opts = loader.getOptions()
    rjt = dp.utils.DartLoader.RootJointType
    opts.mDefaultRootJointType = rjt.FIXED if fixed_torso else rjt.FLOATING
    loader.setOptions(opts)
    with tempfile.TemporaryDirectory(prefix="haul-dart-") as d:
        path = Path(d) / "robot.urdf"
        path.write_text(urdf, encoding="utf-8")
        skel = loader.parseSkeleton(str(path))
    if skel is None:
        raise URDFError("DART could not build a skeleton from the robot's URDF (see DART's messages on stderr)")
    if skel.getNumDofs() == 0:
        raise URDFError("the robot's URDF has no movable joint")
    return skel


def dof_names(skel) -> List[str]:
    """DART's dof names, in the skeleton's order."""
    return [skel.getDof(i).getName() for i in range(skel.getNumDofs())]


def robot_limits(robot, names: Sequence[str]) -> Tuple[np.ndarray, np.ndarray]:
    """Lower/upper limits of ``names`` (coupling-intersected ``robot.lower/upper`` when present)."""
    lo = hi = None
    if hasattr(robot, "lower") and hasattr(robot, "upper") and list(names) == list(robot.joint_names):
        lo, hi = as_float64(robot.lower).reshape(-1), as_float64(robot.upper).reshape(-1)
        if lo.shape != (len(names),) or hi.shape != (len(names),):
            lo = hi = None
    if lo is None:
        lims = getattr(robot, "limits", {}) or {}
        lo = np.array([float(lims[n][0]) if n in lims else -np.inf for n in names])
        hi = np.array([float(lims[n][1]) if n in lims else np.inf for n in names])
    return lo, hi


def full_targets(robot, q: np.ndarray) -> Tuple[List[str], np.ndarray]:
    """Joint vectors (T, n_joints) -> (names, values) of every joint the robot knows (coupling applied)."""
    joints = list(robot.joint_names)
    if hasattr(robot, "to_params") and hasattr(robot, "param_names"):
        names = list(robot.param_names)
        P = as_float64(robot.to_params(q)).copy()
        col = {nm: k for k, nm in enumerate(names)}
        P[:, [col[j] for j in joints]] = q  # keep the caller's float64 values
    else:
        names, P = joints, q.copy()
        col = {nm: k for k, nm in enumerate(names)}
    for f, lead in dict(getattr(robot, "coupling", {}) or {}).items():
        if f in col and lead in col:
            P[:, col[f]] = P[:, col[lead]]
    return names, P


def first_nonfinite(q: np.ndarray, names: Sequence[str]) -> Optional[str]:
    """A message naming the first NaN/inf of ``q`` (frame, joint), or None."""
    bad = ~np.isfinite(q)
    if not bad.any():
        return None
    t, j = (int(v) for v in np.argwhere(bad)[0])
    return (f"q: non-finite value {q[t, j]} at frame {t} (of {q.shape[0]}), joint {names[j]!r} (column {j}); "
            f"{int(bad.sum())} non-finite value(s) in all")


@dataclass
class Targets:
    """A trajectory on a DART skeleton.

    Attributes
    ----------
    names : list of str
        The robot's joint names (columns of :attr:`commanded`).
    dofs : list of str
        DART's dof names; ``didx`` maps them to indices.
    commanded : ndarray, shape (T, n_joints)
        The trajectory with the robot's coupling applied, robot joint order.
    D : ndarray, shape (T, n_dofs)
        The same in DART's dof order; dofs the robot does not know keep DART's initial value.
    full_names : list of str
        Every joint the robot knows; ``P`` (T, n_full) their values.
    lo, hi : ndarray, shape (n_dofs,)
        Position limits on DART's dofs (the robot's where it has them).
    lo_r, hi_r : ndarray, shape (n_joints,)
        The robot's limits of ``names``.
    vmax : ndarray, shape (n_dofs,)
        Velocity limits from the URDF (inf where none).
    driven : ndarray of bool, shape (n_dofs,)
        Dofs that are commanded.
    mimic : set of str
        Dofs that DART gives a ``MIMIC`` actuator (URDF ``<mimic>``).
    """

    names: List[str]
    dofs: List[str]
    didx: Dict[str, int]
    commanded: np.ndarray
    D: np.ndarray
    full_names: List[str]
    P: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    lo_r: np.ndarray
    hi_r: np.ndarray
    vmax: np.ndarray
    driven: np.ndarray
    mimic: Set[str]

    @property
    def cols(self) -> List[int]:
        """DART dof index of each robot joint."""
        return [self.didx[j] for j in self.names]


def _set_limits(skel, robot, names, didx) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    lo_d = np.asarray(skel.getPositionLowerLimits(), dtype=np.float64)
    hi_d = np.asarray(skel.getPositionUpperLimits(), dtype=np.float64)
    lo_r, hi_r = robot_limits(robot, names)
    lims = getattr(robot, "limits", {}) or {}
    for nm, (a, b) in ((k, v) for k, v in lims.items() if k in didx):
        lo_d[didx[nm]], hi_d[didx[nm]] = float(a), float(b)
    for k, nm in enumerate(names):
        lo_d[didx[nm]], hi_d[didx[nm]] = lo_r[k], hi_r[k]
    skel.setPositionLowerLimits(lo_d)
    skel.setPositionUpperLimits(hi_d)
    return lo_d, hi_d, lo_r, hi_r


def _mimic_dofs(skel, dofs: Sequence[str]) -> Set[str]:
    AT = dart().dynamics.ActuatorType
    out: Set[str] = set()
    for i in range(skel.getNumJoints()):
        j = skel.getJoint(i)
        if j.getNumDofs() and j.getActuatorType() == AT.MIMIC:
            out.update(dofs[j.getIndexInSkeleton(k)] for k in range(j.getNumDofs()))
    return out


def prepare(robot, qa: np.ndarray, skel, *, use_mimic: bool = False) -> Targets:
    """Map ``qa`` (T, n_joints, robot order) onto ``skel``'s dofs by name; set the robot's limits.

    Raises
    ------
    ValueError
        A robot joint that the skeleton lacks.
    """
    names = list(robot.joint_names)
    dofs = dof_names(skel)
    didx = {d: i for i, d in enumerate(dofs)}
    missing = [j for j in names if j not in didx]
    if missing:
        raise ValueError(f"robot joints not in the URDF's dofs: {', '.join(missing)}; URDF dofs: {', '.join(dofs)}")
    full_names, P = full_targets(robot, qa)
    col = {nm: k for k, nm in enumerate(full_names)}
    commanded = P[:, [col[j] for j in names]]
    init = np.asarray(skel.getPositions(), dtype=np.float64)
    D = np.repeat(init[None], qa.shape[0], axis=0)
    for nm, k in col.items():
        if nm in didx:
            D[:, didx[nm]] = P[:, k]
    lo_d, hi_d, lo_r, hi_r = _set_limits(skel, robot, names, didx)
    vmax = np.abs(np.asarray(skel.getVelocityUpperLimits(), dtype=np.float64))
    vmax[~np.isfinite(vmax) | (vmax <= 0)] = np.inf
    mimic = _mimic_dofs(skel, dofs)
    driven = np.zeros(len(dofs), dtype=bool)
    for nm in col:
        if nm in didx and not (use_mimic and nm in mimic):
            driven[didx[nm]] = True
    return Targets(names=names, dofs=dofs, didx=didx, commanded=commanded, D=D, full_names=full_names, P=P,
                   lo=lo_d, hi=hi_d, lo_r=lo_r, hi_r=hi_r, vmax=vmax, driven=driven, mimic=mimic)
