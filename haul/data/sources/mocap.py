"""Acclaim ASF/AMC motion capture: parsing, forward kinematics, and the ``hdm05`` and ``cmu`` sources.

An Acclaim skeleton (``.asf``) describes bones by a rest-pose ``direction`` and ``length``, a local
coordinate frame (``axis``) and the rotational degrees of freedom (``dof``) that the motion file
(``.amc``) animates.  :func:`parse_asf` and :func:`parse_amc` read the two files;
:func:`forward_kinematics` turns them into joint positions in the ``mocap31`` joint order
(``root`` followed by the 30 bones; a joint named after a bone is that bone's end point), in metres
and in haul's canonical right-handed world frame with z up.

Forward kinematics follows the Acclaim convention.  For every bone, with ``C`` the rotation given
by its ``axis`` and ``M`` the rotation given by its dof values in the current frame::

    L_bone = L_parent . C . M . C^-1
    end_bone = end_parent + L_bone . (direction * length)

Euler angles are applied in the order they are written: ``axis a b c XYZ`` and ``dof rx ry rz``
both give ``Rz . Ry . Rx`` (X first).  The root's rest frame comes from ``:root orientation``
(in the ``axis`` order) and its motion from the ``RX RY RZ`` entries of ``order``; its position is
``TX TY TZ`` plus ``:root position``.  ASF is y up; positions are returned as ``(x, -z, y)``,
a proper rotation that makes z point up.

Lengths are converted to metres with ``0.0254 / units.length`` (ASF lengths are inches divided
by the ``length`` factor): ``0.45`` gives 0.056444 m per unit, as CMU documents.
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from haul.data.record import SkeletonRecord
from haul.data.sources.base import SkeletonSource, sorted_glob
from haul.errors import ConfigError, DataFormatError
from haul.skeleton.models import MOCAP31, MOCAP_PARENTS

log = logging.getLogger(__name__)

PathLike = Union[str, Path]

#: Metres per inch; ASF lengths are inches divided by ``units.length``.
INCH = 0.0254
_ROT_DOFS = {"rx": 0, "ry": 1, "rz": 2}
_TRANS_DOFS = {"tx": 0, "ty": 1, "tz": 2}
_ALL_DOFS = set(_ROT_DOFS) | set(_TRANS_DOFS) | {"l"}
_ROOT_ENTRIES = ("TX", "TY", "TZ", "RX", "RY", "RZ")
#: y-up ASF world to haul's z-up world: p_canon = (x, -z, y), a proper rotation (det +1).
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


# ------------------------------------------------------------------------------------------------
# data classes
# ------------------------------------------------------------------------------------------------
@dataclass
class AsfUnits:
    """The ``:units`` section.

    Attributes
    ----------
    mass : float
    length : float
        ASF lengths are inches divided by this factor.
    angle : {"deg", "rad"}
        Unit of ``axis``, ``orientation`` and ``limits`` in the ASF file.
    """

    mass: float = 1.0
    length: float = 1.0
    angle: str = "deg"


@dataclass
class AsfRoot:
    """The ``:root`` section.

    Attributes
    ----------
    order : tuple of str
        The AMC root line's entries, e.g. ``("TX", "TY", "TZ", "RX", "RY", "RZ")``.
    axis : str
        Rotation order of ``orientation``, e.g. ``"XYZ"``.
    position : ndarray, shape (3,)
        Rest position in ASF length units (added to the AMC translation).
    orientation : ndarray, shape (3,)
        Rest orientation in radians, one angle per letter of ``axis``.
    """

    order: Tuple[str, ...]
    axis: str
    position: np.ndarray
    orientation: np.ndarray


@dataclass
class AsfBone:
    """One ``:bonedata`` block.

    Attributes
    ----------
    name : str
    id : int or None
    direction : ndarray, shape (3,)
        Rest-pose direction in the ASF (y-up) world frame, normalised.
    length : float
        Length in ASF units.
    length_m : float
        Length in metres (``length * scale`` of the skeleton).
    axis : ndarray, shape (3,)
        Local frame angles in radians, one per letter of ``axis_order``.
    axis_order : str
        E.g. ``"XYZ"``: the first letter's rotation is applied first.
    dof : tuple of str
        Degrees of freedom in file order (the order of the AMC values), among
        ``rx ry rz tx ty tz l``.
    limits : tuple of (float, float)
        Per dof, in file units; empty when the block has none.
    line : int
        Line of the block's ``begin``.
    """

    name: str
    id: Optional[int]
    direction: np.ndarray
    length: float
    length_m: float
    axis: np.ndarray
    axis_order: str
    dof: Tuple[str, ...]
    limits: Tuple[Tuple[float, float], ...] = ()
    line: int = 0

    @property
    def C(self) -> np.ndarray:
        """Rotation of the bone's local frame, shape (3, 3)."""
        return euler_matrix(self.axis, self.axis_order)


@dataclass
class AsfSkeleton:
    """A parsed Acclaim skeleton file.

    Attributes
    ----------
    path : str
    name : str
        ``:name`` (empty when absent).
    version : str
    units : AsfUnits
    scale : float
        Metres per ASF length unit (``0.0254 / units.length`` unless overridden).
    root : AsfRoot
    bones : dict of str to AsfBone
        In file order.
    parents : dict of str to str
        Parent of every bone (``"root"`` for the root's children).
    children : dict of str to list of str
        Children of ``"root"`` and of every bone, in hierarchy order.
    hierarchy_lines : dict of str to int
        Line of the hierarchy entry that names each bone as a child.
    """

    path: str
    name: str
    version: str
    units: AsfUnits
    scale: float
    root: AsfRoot
    bones: Dict[str, AsfBone]
    parents: Dict[str, str]
    children: Dict[str, List[str]]
    hierarchy_lines: Dict[str, int] = field(default_factory=dict)

    def order(self) -> List[str]:
        """Bone names in a parent-before-child (breadth-first) order, root excluded."""
        out: List[str] = []
        queue = list(self.children.get("root", []))
        while queue:
            b = queue.pop(0)
            out.append(b)
            queue.extend(self.children.get(b, []))
        return out

    def animated_bones(self) -> List[str]:
        """Bones with at least one dof (those an AMC frame has a line for), in file order."""
        return [n for n, b in self.bones.items() if b.dof]


@dataclass
class AmcMotion:
    """A parsed AMC motion: per-bone values as written in the file.

    Attributes
    ----------
    path : str
    values : dict of str to ndarray, shape (T, n_dof)
        ``"root"`` (columns in ``asf.root.order``) and every animated bone (columns in the
        bone's ``dof`` order), float64, angles in the file's unit.
    degrees : bool
        Angles are in degrees (``:DEGREES``, or the ASF's unit when the file says nothing).
    frames : ndarray of int, shape (T,)
        The frame numbers written in the file.
    fully_specified : bool
        Whether the file said ``:FULLY-SPECIFIED``.
    """

    path: str
    values: Dict[str, np.ndarray]
    degrees: bool
    frames: np.ndarray
    fully_specified: bool = True

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    def __getitem__(self, bone: str) -> np.ndarray:
        return self.values[bone]

    def __contains__(self, bone: object) -> bool:
        return bone in self.values

    def __iter__(self) -> Iterator[str]:
        return iter(self.values)

    def keys(self):
        return self.values.keys()

    def subsample(self, step: int) -> "AmcMotion":
        """Every ``step``-th frame, starting with the first."""
        step = int(step)
        if step <= 1:
            return self
        return replace(
            self,
            values={k: v[::step] for k, v in self.values.items()},
            frames=self.frames[::step],
        )


# ------------------------------------------------------------------------------------------------
# rotations
# ------------------------------------------------------------------------------------------------
def axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about one coordinate axis.

    Parameters
    ----------
    axis : {0, 1, 2}
        x, y or z.
    angle : ndarray, shape (...)
        Radians.

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
    """
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def euler_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Rotation from Euler angles applied in the order of ``order``'s letters.

    Parameters
    ----------
    angles : ndarray, shape (..., len(order))
        Radians; ``angles[..., k]`` is the rotation about axis ``order[k]``.
    order : str
        E.g. ``"XYZ"``, which gives ``Rz . Ry . Rx`` (X applied first).

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
    """
    angles = np.asarray(angles, dtype=np.float64)
    R = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for k, letter in enumerate(order.upper()):
        R = axis_rotation("XYZ".index(letter), angles[..., k]) @ R
    return R


# ------------------------------------------------------------------------------------------------
# file reading helpers
# ------------------------------------------------------------------------------------------------
def _read_lines(path: Path) -> List[str]:
    """The file's lines, decoded as Latin-1 (never fails), for ``\\n``, ``\\r\\n`` or ``\\r`` endings."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise DataFormatError(path, None, f"cannot read the file ({e.strerror or e}); expected a readable ASF/AMC file") from None
    text = data.decode("latin-1")
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def _strip_comment(line: str) -> str:
    i = line.find("#")
    return line if i < 0 else line[:i]


def _floats(path: Path, line: int, tokens: Sequence[str], what: str, n: Optional[int] = None) -> List[float]:
    if n is not None and len(tokens) != n:
        raise DataFormatError(path, line, f"{what}: {len(tokens)} values; expected {n} numbers")
    out = []
    for t in tokens:
        try:
            out.append(float(t))
        except ValueError:
            raise DataFormatError(path, line, f"{what}: non-numeric value {t!r}; expected a number") from None
    return out


# ------------------------------------------------------------------------------------------------
# ASF
# ------------------------------------------------------------------------------------------------
_ANGLE_UNITS = {"deg": "deg", "degree": "deg", "degrees": "deg", "rad": "rad", "radian": "rad", "radians": "rad"}
_REQUIRED_SECTIONS = (":units", ":root", ":bonedata", ":hierarchy")


def parse_asf(path: PathLike, *, scale: Optional[float] = None) -> AsfSkeleton:
    """Read an Acclaim skeleton file.

    Parameters
    ----------
    path : str or Path
    scale : float, optional
        Metres per ASF length unit, overriding ``0.0254 / units.length``.

    Returns
    -------
    AsfSkeleton

    Raises
    ------
    DataFormatError
        Missing section, non-numeric value, unknown dof or angle unit, a hierarchy naming an
        unknown bone, a bone without a parent; the message names the file and line.
    """
    path = Path(path)
    lines = _read_lines(path)
    n_lines = len(lines)
    # split into sections: name -> list of (lineno, tokens, raw stripped line)
    sections: Dict[str, List[Tuple[int, List[str]]]] = {}
    section_line: Dict[str, int] = {}
    header: Dict[str, str] = {}
    current: Optional[str] = None
    for lineno, raw in enumerate(lines, 1):
        s = _strip_comment(raw).strip()
        if not s:
            continue
        if s.startswith(":"):
            key, _, rest = s.partition(" ")
            key = key.lower()
            if key in sections:
                raise DataFormatError(path, lineno, f"second {key} section; expected each section once")
            current = key
            sections[key] = []
            section_line[key] = lineno
            if rest.strip():
                header[key] = rest.strip()
                sections[key].append((lineno, rest.split()))
            continue
        if current is None:
            raise DataFormatError(path, lineno, f"text {s[:40]!r} before the first section; expected a ':keyword' line")
        sections[current].append((lineno, s.split()))
    missing = [k for k in _REQUIRED_SECTIONS if k not in sections]
    if missing:
        raise DataFormatError(
            path, n_lines, f"no {', '.join(missing)} section (end of file reached); "
            f"expected the sections {', '.join(_REQUIRED_SECTIONS)}"
        )

    # :units
    units = AsfUnits()
    for lineno, tok in sections[":units"]:
        key = tok[0].lower()
        if len(tok) != 2:
            raise DataFormatError(path, lineno, f":units entry {' '.join(tok)!r}; expected 'KEY VALUE'")
        if key in ("mass", "length"):
            v = _floats(path, lineno, tok[1:], f":units {key}", 1)[0]
            if key == "length" and not v > 0:
                raise DataFormatError(path, lineno, f":units length {v}; expected a positive number")
            setattr(units, key, v)
        elif key == "angle":
            a = _ANGLE_UNITS.get(tok[1].lower())
            if a is None:
                raise DataFormatError(path, lineno, f":units angle {tok[1]!r}; expected deg or rad")
            units.angle = a
        else:
            log.debug("%s:%d: ignoring :units entry %s", path, lineno, key)
    ang = np.pi / 180.0 if units.angle == "deg" else 1.0
    m_per_unit = float(scale) if scale is not None else INCH / units.length

    # :root
    order: Optional[Tuple[str, ...]] = None
    axis = "XYZ"
    position = np.zeros(3)
    orientation = np.zeros(3)
    for lineno, tok in sections[":root"]:
        key = tok[0].lower()
        if key == "order":
            order = tuple(t.upper() for t in tok[1:])
            bad = [t for t in order if t not in _ROOT_ENTRIES]
            if bad or len(set(order)) != len(order):
                raise DataFormatError(
                    path, lineno, f":root order {' '.join(tok[1:])!r}; expected distinct entries among {' '.join(_ROOT_ENTRIES)}"
                )
        elif key == "axis":
            if len(tok) != 2 or not _is_axis_order(tok[1]):
                raise DataFormatError(path, lineno, f":root axis {' '.join(tok[1:])!r}; expected a permutation of XYZ")
            axis = tok[1].upper()
        elif key == "position":
            position = np.array(_floats(path, lineno, tok[1:], ":root position", 3))
        elif key == "orientation":
            orientation = np.array(_floats(path, lineno, tok[1:], ":root orientation", 3)) * ang
    if order is None:
        raise DataFormatError(path, section_line[":root"], ":root has no 'order' line; expected e.g. 'order TX TY TZ RX RY RZ'")
    root = AsfRoot(order=order, axis=axis, position=position, orientation=orientation)

    # :bonedata
    bones: Dict[str, AsfBone] = {}
    block: Optional[List[Tuple[int, List[str]]]] = None
    begin_line = 0
    for lineno, tok in sections[":bonedata"]:
        key = tok[0].lower()
        if key == "begin":
            if block is not None:
                raise DataFormatError(path, lineno, f"'begin' inside the bone block of line {begin_line}; expected 'end' first")
            block, begin_line = [], lineno
        elif key == "end":
            if block is None:
                raise DataFormatError(path, lineno, "'end' without 'begin' in :bonedata; expected 'begin' first")
            bone = _parse_bone(path, begin_line, block, ang, m_per_unit)
            if bone.name in bones or bone.name == "root":
                raise DataFormatError(path, begin_line, f"bone name {bone.name!r} used twice; expected unique bone names")
            bones[bone.name] = bone
            block = None
        else:
            if block is None:
                raise DataFormatError(path, lineno, f"{tok[0]!r} outside a bone block; expected 'begin'")
            block.append((lineno, tok))
    if block is not None:
        raise DataFormatError(path, begin_line, "bone block never closed; expected 'end'")
    if not bones:
        raise DataFormatError(path, section_line[":bonedata"], ":bonedata holds no bone; expected begin ... end blocks")

    # :hierarchy
    parents: Dict[str, str] = {}
    children: Dict[str, List[str]] = {"root": []}
    hierarchy_lines: Dict[str, int] = {}
    known = set(bones) | {"root"}
    for lineno, tok in sections[":hierarchy"]:
        if tok[0].lower() in ("begin", "end"):
            continue
        for name in tok:
            if name not in known:
                raise DataFormatError(
                    path, lineno, f"hierarchy names unknown bone {name!r}; expected 'root' or a bone of :bonedata"
                )
        parent, kids = tok[0], tok[1:]
        for kid in kids:
            if kid == "root":
                raise DataFormatError(path, lineno, "hierarchy gives 'root' a parent; expected root to have none")
            if kid in parents:
                raise DataFormatError(
                    path, lineno, f"bone {kid!r} already has parent {parents[kid]!r} (line {hierarchy_lines[kid]}); expected one parent per bone"
                )
            parents[kid] = parent
            hierarchy_lines[kid] = lineno
            children.setdefault(parent, []).append(kid)
    skel = AsfSkeleton(
        path=str(path), name=header.get(":name", ""), version=header.get(":version", ""), units=units,
        scale=m_per_unit, root=root, bones=bones, parents=parents, children=children,
        hierarchy_lines=hierarchy_lines,
    )
    reached = set(skel.order())
    orphans = [b for b in bones if b not in reached]
    if orphans:
        raise DataFormatError(
            path, section_line[":hierarchy"],
            f"bone(s) {', '.join(orphans)} not connected to root in :hierarchy; expected every bone below root",
        )
    return skel


def _is_axis_order(s: str) -> bool:
    return len(s) == 3 and sorted(s.upper()) == ["X", "Y", "Z"]


def _parse_bone(path: Path, begin_line: int, block, ang: float, m_per_unit: float) -> AsfBone:
    entries: Dict[str, Tuple[int, List[str]]] = {}
    limits: List[Tuple[float, float]] = []
    in_limits = False
    for lineno, tok in block:
        key = tok[0].lower()
        if key == "limits" or (in_limits and tok[0].startswith("(")):
            vals = tok[1:] if key == "limits" else tok
            nums = " ".join(vals).replace("(", " ").replace(")", " ").split()
            if len(nums) % 2:
                raise DataFormatError(path, lineno, f"limits {' '.join(vals)!r}; expected '(min max)' pairs")
            for a, b in zip(nums[::2], nums[1::2]):
                lo, hi = _floats(path, lineno, [a, b], f"bone limits {' '.join(vals)!r}")
                limits.append((lo, hi))
            in_limits = True
            continue
        in_limits = False
        entries[key] = (lineno, tok[1:])
    if "name" not in entries or len(entries["name"][1]) != 1:
        raise DataFormatError(path, begin_line, "bone block without a 'name NAME' line; expected one")
    name = entries["name"][1][0]
    for req in ("direction", "length"):
        if req not in entries:
            raise DataFormatError(path, begin_line, f"bone {name!r} has no '{req}' line; expected one")
    ln, tok = entries["direction"]
    direction = np.array(_floats(path, ln, tok, f"bone {name} direction", 3))
    norm = np.linalg.norm(direction)
    if norm > 0:
        direction = direction / norm
    ln, tok = entries["length"]
    length = _floats(path, ln, tok, f"bone {name} length", 1)[0]
    axis = np.zeros(3)
    axis_order = "XYZ"
    if "axis" in entries:
        ln, tok = entries["axis"]
        if len(tok) != 4 or not _is_axis_order(tok[3]):
            raise DataFormatError(path, ln, f"bone {name} axis {' '.join(tok)!r}; expected 'axis a b c XYZ'")
        axis = np.array(_floats(path, ln, tok[:3], f"bone {name} axis", 3)) * ang
        axis_order = tok[3].upper()
    dof: Tuple[str, ...] = ()
    if "dof" in entries:
        ln, tok = entries["dof"]
        dof = tuple(t.lower() for t in tok)
        bad = [t for t in dof if t not in _ALL_DOFS]
        if bad or len(set(dof)) != len(dof):
            raise DataFormatError(path, ln, f"bone {name} dof {' '.join(tok)!r}; expected distinct dofs among rx ry rz tx ty tz l")
    bid = None
    if "id" in entries and entries["id"][1]:
        try:
            bid = int(entries["id"][1][0])
        except ValueError:
            raise DataFormatError(path, entries["id"][0], f"bone id {entries['id'][1][0]!r}; expected an integer") from None
    return AsfBone(
        name=name, id=bid, direction=direction, length=length, length_m=length * m_per_unit, axis=axis,
        axis_order=axis_order, dof=dof, limits=tuple(limits), line=begin_line,
    )


# ------------------------------------------------------------------------------------------------
# AMC
# ------------------------------------------------------------------------------------------------
def parse_amc(path: PathLike, asf: AsfSkeleton) -> AmcMotion:
    """Read an Acclaim motion file.

    The whole file is read at once; values are converted per bone with one vectorised call.

    Parameters
    ----------
    path : str or Path
    asf : AsfSkeleton
        The skeleton the motion animates: it gives the bones and their number of values.

    Returns
    -------
    AmcMotion
        ``values[bone]`` of shape (T, n_dof) per animated bone and ``values["root"]`` of shape
        (T, len(asf.root.order)).

    Raises
    ------
    DataFormatError
        Non-numeric value, wrong number of values for a bone, unknown bone, a frame with missing
        or repeated bones (e.g. a truncated file), no frames; the message names the file and line.
    """
    path = Path(path)
    lines = _read_lines(path)
    degrees = asf.units.angle == "deg"
    fully = False
    start = len(lines)
    for i, raw in enumerate(lines):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        if s.startswith(":"):
            key = s.split()[0].upper()
            if key == ":DEGREES":
                degrees = True
            elif key == ":RADIANS":
                degrees = False
            elif key == ":FULLY-SPECIFIED":
                fully = True
            else:
                log.debug("%s:%d: ignoring AMC keyword %s", path, i + 1, key)
            continue
        start = i
        break
    body = lines[start:]
    if any("#" in ln for ln in body):
        body = [_strip_comment(ln) for ln in body]
    parts = [ln.split(None, 1) for ln in body]
    keep = [k for k, p in enumerate(parts) if p]
    if not keep:
        raise DataFormatError(path, max(len(lines), 1), "no frames; expected a frame number line followed by one line per bone")
    linenos = np.asarray(keep, dtype=np.int64) + start + 1
    heads = [parts[k][0] for k in keep]
    rests = [parts[k][1] if len(parts[k]) > 1 else "" for k in keep]
    is_frame = np.fromiter((len(parts[k]) == 1 and parts[k][0].isdigit() for k in keep), dtype=bool, count=len(keep))
    if not is_frame[0]:
        raise DataFormatError(path, int(linenos[0]), f"bone line {heads[0]!r} before any frame number; expected a frame number")
    frame_rows = np.flatnonzero(is_frame)
    T = len(frame_rows)
    frames = np.array([int(heads[r]) for r in frame_rows], dtype=np.int64)
    frame_of = np.cumsum(is_frame) - 1  # frame index of every kept line

    expected = ["root"] + asf.animated_bones()
    index = {n: k for k, n in enumerate(expected)}
    static = {n for n, b in asf.bones.items() if not b.dof}
    bone_rows = np.flatnonzero(~is_frame)
    bone_idx = np.empty(len(bone_rows), dtype=np.int64)
    for m, r in enumerate(bone_rows):
        k = index.get(heads[r], -1)
        if k < 0:
            name = heads[r]
            if name in static:
                if rests[r].strip():
                    raise DataFormatError(
                        path, int(linenos[r]), f"values for bone {name!r}, which has no dof in the ASF; expected no values"
                    )
                k = -2  # an empty line for a static bone: ignored
            else:
                raise DataFormatError(
                    path, int(linenos[r]),
                    f"unknown bone {name!r}; expected a frame number or one of: {' '.join(expected)}",
                )
        bone_idx[m] = k
    if (bone_idx == -2).any():
        sel = bone_idx >= 0
        bone_rows, bone_idx = bone_rows[sel], bone_idx[sel]

    # structure: every frame has every expected bone exactly once
    nb = len(expected)
    counts = np.bincount(frame_of[bone_rows], minlength=T)
    grid = np.zeros((T, nb), dtype=np.int64)
    np.add.at(grid, (frame_of[bone_rows], bone_idx), 1)
    bad_frames = np.flatnonzero((grid != 1).any(axis=1))
    if len(bad_frames):
        f = int(bad_frames[0])
        fline = int(linenos[frame_rows[f]])
        missing = [expected[k] for k in np.flatnonzero(grid[f] == 0)]
        repeated = [expected[k] for k in np.flatnonzero(grid[f] > 1)]
        what = []
        if missing:
            what.append(f"no line for bone(s) {' '.join(missing)}")
        if repeated:
            what.append(f"bone(s) {' '.join(repeated)} given twice")
        tail = " (the file ends there: truncated?)" if f == T - 1 and missing and not repeated else ""
        raise DataFormatError(
            path, fline,
            f"frame {frames[f]} has {counts[f]} bone lines, {'; '.join(what)}{tail}; "
            f"expected one line for each of the {nb} bones {' '.join(expected)}",
        )

    values: Dict[str, np.ndarray] = {}
    for k, name in enumerate(expected):
        rows = bone_rows[bone_idx == k]  # in file order = frame order (checked above)
        nd = len(asf.root.order) if name == "root" else len(asf.bones[name].dof)
        values[name] = _bone_values(path, name, nd, [rests[r] for r in rows], linenos[rows])
    return AmcMotion(path=str(path), values=values, degrees=degrees, frames=frames, fully_specified=fully)


def _bone_values(path: Path, name: str, nd: int, texts: List[str], linenos: np.ndarray) -> np.ndarray:
    """Parse one bone's value lines into shape (T, nd); exact errors on the slow path."""
    try:
        with np.errstate(all="ignore"):
            arr = np.loadtxt(texts, dtype=np.float64, ndmin=2, comments=None)
        if arr.shape == (len(texts), nd):
            return arr
    except ValueError:
        pass
    for text, ln in zip(texts, linenos):
        tok = text.split()
        if len(tok) != nd:
            raise DataFormatError(path, int(ln), f"bone {name!r} has {len(tok)} values; expected {nd} (one per dof)")
        for t in tok:
            try:
                float(t)
            except ValueError:
                raise DataFormatError(path, int(ln), f"bone {name!r}: non-numeric value {t!r}; expected a number") from None
    raise DataFormatError(path, int(linenos[0]), f"bone {name!r}: values could not be read; expected {nd} numbers per line")


# ------------------------------------------------------------------------------------------------
# forward kinematics
# ------------------------------------------------------------------------------------------------
def _motion_rotation(vals: np.ndarray, dofs: Sequence[str], angle: float) -> Optional[np.ndarray]:
    """Rotation (T, 3, 3) of the rotational dofs applied in listed order, or None for none."""
    R = None
    for c, d in enumerate(dofs):
        d = d.lower()
        if d in _ROT_DOFS:
            r = axis_rotation(_ROT_DOFS[d], vals[:, c] * angle)
            R = r if R is None else r @ R
    return R


def forward_kinematics(
    asf: AsfSkeleton,
    motion: AmcMotion,
    joints: Optional[Sequence[str]] = None,
    *,
    z_up: bool = True,
) -> np.ndarray:
    """Joint positions of every frame, vectorised over frames.

    Parameters
    ----------
    asf : AsfSkeleton
    motion : AmcMotion
        Values for ``root`` and every animated bone, shape (T, n_dof) each.
    joints : sequence of str, optional
        Output joint order: ``"root"`` and bone names (a bone's joint is its end point).
        Defaults to the ``mocap31`` order.
    z_up : bool
        Convert ASF's y-up frame to haul's z-up frame, ``(x, y, z) -> (x, -z, y)``.

    Returns
    -------
    positions : ndarray, shape (T, J, 3), float64
        Metres; J = 31 for the default ``joints``.  NaN values in the motion give NaN positions
        for the affected bones and their descendants.

    Raises
    ------
    DataFormatError
        When the skeleton lacks a requested joint or the motion lacks an animated bone.
    """
    joints = tuple(MOCAP31.joints if joints is None else joints)
    missing = [j for j in joints if j != "root" and j not in asf.bones]
    if missing:
        raise DataFormatError(asf.path, None, f"skeleton has no bone(s) {', '.join(missing)}; expected bones {', '.join(joints[1:])}")
    T = motion.n_frames
    deg = np.pi / 180.0 if motion.degrees else 1.0
    s = asf.scale

    # root
    rv = motion["root"]
    order = asf.root.order
    trans = np.tile(asf.root.position * s, (T, 1))
    for c, e in enumerate(order):
        if e.startswith("T"):
            trans[:, "XYZ".index(e[1])] += rv[:, c] * s
    M = _motion_rotation(rv, [e.lower() for e in order], deg)
    C = euler_matrix(asf.root.orientation, asf.root.axis)
    L_root = np.broadcast_to(C @ C.T, (T, 3, 3)) if M is None else C @ M @ C.T
    glob: Dict[str, np.ndarray] = {"root": L_root}
    pos: Dict[str, np.ndarray] = {"root": trans}

    for name in asf.order():
        bone = asf.bones[name]
        parent = asf.parents[name]
        Lp = glob[parent]
        length = None
        local_t = None
        if bone.dof:
            if name not in motion:
                raise DataFormatError(motion.path, None, f"no values for bone {name!r}; expected a line per frame")
            vals = motion[name]
            M = _motion_rotation(vals, bone.dof, deg)
            for c, d in enumerate(bone.dof):
                if d == "l":
                    length = bone.length + vals[:, c]
                elif d in _TRANS_DOFS:
                    if local_t is None:
                        local_t = np.zeros((T, 3))
                    local_t[:, _TRANS_DOFS[d]] = vals[:, c]
        else:
            M = None
        Cb = bone.C
        L = Lp if M is None else Lp @ (Cb @ M @ Cb.T)
        glob[name] = L
        if length is None:
            off = L @ (bone.direction * (bone.length * s))  # (T, 3)
        else:  # a length dof: per-frame offset
            off = np.einsum("tij,tj->ti", L, bone.direction[None, :] * (length * s)[:, None])
        p = pos[parent] + off
        if local_t is not None:  # translation dofs, in the bone's axis frame, not turned by its own motion
            p = p + np.einsum("tij,tj->ti", Lp @ Cb, local_t * s)
        pos[name] = p

    out = np.stack([pos[j] for j in joints], axis=1)
    if z_up:
        out = out @ Y_UP_TO_Z_UP.T
    return out


# ------------------------------------------------------------------------------------------------
# sources
# ------------------------------------------------------------------------------------------------
def check_mocap31(asf: AsfSkeleton) -> None:
    """Raise :class:`DataFormatError` unless ``asf`` has the 30 ``mocap31`` bones with their parents."""
    for name, parent in MOCAP_PARENTS.items():
        if name == "root":
            continue
        if name not in asf.bones:
            raise DataFormatError(
                asf.path, None, f"no bone {name!r}; expected the 30 bones of the mocap31 skeleton ({', '.join(MOCAP31.joints[1:])})"
            )
        if asf.parents.get(name) != parent:
            raise DataFormatError(
                asf.path, asf.hierarchy_lines.get(name),
                f"bone {name!r} has parent {asf.parents.get(name)!r}; expected {parent!r} as in the mocap31 skeleton",
            )


class _AcclaimSource(SkeletonSource):
    """Shared reading of ASF/AMC pairs into ``mocap31`` records.

    Parameters
    ----------
    root : str or Path, optional
    downsample : int
        Keep every n-th frame; the frame rate is divided by n.  Applied before gap filling, so
        ``max_gap`` and ``min_frames`` count downsampled frames.
    scale : float, optional
        Metres per ASF length unit, overriding ``0.0254 / units.length`` of the ASF file.
    **kwargs
        :class:`SkeletonSource` settings (``min_frames``, ``max_gap``, ``progress``) and options.
    """

    skeleton = MOCAP31.name

    def __init__(self, root: Optional[PathLike] = None, *, downsample: int = 1, scale: Optional[float] = None, **kwargs) -> None:
        super().__init__(root, **kwargs)
        try:
            ds = int(downsample)
            if isinstance(downsample, bool) or float(downsample) != ds:
                ds = 0
        except (TypeError, ValueError):
            ds = 0
        if ds < 1:
            raise ConfigError("dataset.options.downsample", f"{downsample!r}; expected an integer >= 1")
        if scale is not None and not float(scale) > 0:
            raise ConfigError("dataset.options.scale", f"{scale!r}; expected a positive number of metres per ASF unit")
        self.downsample = ds
        self.scale = None if scale is None else float(scale)
        self.options.update(downsample=ds, scale=self.scale)
        self._asf_cache: Dict[Path, AsfSkeleton] = {}

    def skeleton_file(self, path: PathLike) -> AsfSkeleton:
        """The parsed (and cached) ASF at ``path``, checked against ``mocap31``."""
        path = Path(path)
        key = path.resolve()
        if key not in self._asf_cache:
            asf = parse_asf(path, scale=self.scale)
            check_mocap31(asf)
            self._asf_cache[key] = asf
        return self._asf_cache[key]

    def _read(self, amc: Path, asf_path: Path, *, label: str, subject: str, take: str, fps: float) -> List[SkeletonRecord]:
        asf = self.skeleton_file(asf_path)
        motion = parse_amc(amc, asf).subsample(self.downsample)
        positions = forward_kinematics(asf, motion)
        seg, info = self.clean(positions, path=amc)
        if seg is None:
            return []
        meta = dict(info)
        meta.update(asf=str(asf_path), downsample=self.downsample, first_frame=int(motion.frames[0]))
        return [
            SkeletonRecord(
                positions=seg, fps=fps / self.downsample, skeleton=self.skeleton, label=label,
                subject=subject, take=take, path=str(amc), meta=meta,
            )
        ]


_HDM05_NAME = re.compile(r"^HDM_([^_]+)_(.+)_(\d+)_(\d+)$")


class Hdm05Source(_AcclaimSource):
    """HDM05 motion capture (Acclaim ASF/AMC), 31 joints, labels from the file names.

    Files ``HDM_<subject>_<motionClass>_<take>_<fps>.amc`` with the subject's skeleton
    ``HDM_<subject>.asf`` in the same folder.  ``label`` is the motion class, ``fps`` comes from
    the name (divided by ``downsample``).

    Parameters
    ----------
    root : str or Path
        Folder holding the AMC and ASF files (searched recursively).
    downsample : int
        Keep every n-th frame.
    scale : float, optional
        Metres per ASF unit (default from the ASF's ``:units length``).
    """

    name = "hdm05"
    description = (
        "a folder with HDM05 motions HDM_<subject>_<motionClass>_<take>_<fps>.amc and, beside them, "
        "each subject's skeleton HDM_<subject>.asf (Acclaim ASF/AMC)"
    )

    def list_files(self) -> List[Path]:
        root = self.check_root()
        return sorted_glob(root, ["HDM_*.amc", "HDM_*.AMC"])

    @staticmethod
    def parse_name(path: PathLike) -> Tuple[str, str, str, int]:
        """``(subject, motion_class, take, fps)`` from an HDM05 file name."""
        path = Path(path)
        m = _HDM05_NAME.match(path.stem)
        if not m:
            raise DataFormatError(path, None, f"file name {path.name!r}; expected HDM_<subject>_<motionClass>_<take>_<fps>.amc")
        subject, cls, take, fps = m.groups()
        if int(fps) <= 0:
            raise DataFormatError(path, None, f"frame rate {fps} in the file name; expected a positive number")
        return subject, cls, take, int(fps)

    def read_file(self, path: Path) -> List[SkeletonRecord]:
        path = Path(path)
        subject, cls, take, fps = self.parse_name(path)
        asf = path.with_name(f"HDM_{subject}.asf")
        if not asf.is_file():
            alt = path.with_name(f"HDM_{subject}.ASF")
            if not alt.is_file():
                raise DataFormatError(path, None, f"no skeleton file {asf.name} beside it; expected HDM_<subject>.asf in {path.parent}")
            asf = alt
        return self._read(path, asf, label=cls, subject=subject, take=take, fps=float(fps))


class CmuSource(_AcclaimSource):
    """CMU Graphics Lab motion capture (Acclaim ASF/AMC), 31 joints.

    Each ``.amc`` uses the ``.asf`` of the same stem, or else the ``.asf`` in its folder whose stem
    is the longest prefix of the AMC stem (``charleston1.amc`` uses ``charleston.asf``, ``01_02.amc``
    uses ``01.asf``).  ``label`` is the AMC stem without trailing digits (and separators),
    ``subject`` the ASF stem, ``take`` the AMC stem.

    Parameters
    ----------
    root : str or Path
        Folder holding the AMC and ASF files (searched recursively).
    fps : float
        Capture rate (CMU: 120 Hz), divided by ``downsample``.
    downsample : int
        Keep every n-th frame.
    scale : float, optional
        Metres per ASF unit (default from the ASF's ``:units length``).
    """

    name = "cmu"
    description = (
        "a folder with CMU motions NAME.amc and their skeletons: NAME.asf, or an .asf whose name is a "
        "prefix of the motion's (charleston.asf for charleston1.amc) (Acclaim ASF/AMC)"
    )

    def __init__(self, root: Optional[PathLike] = None, *, fps: float = 120.0, **kwargs) -> None:
        super().__init__(root, **kwargs)
        try:
            self.fps = float(fps)
        except (TypeError, ValueError):
            self.fps = -1.0
        if not self.fps > 0:
            raise ConfigError("dataset.options.fps", f"{fps!r}; expected a positive frame rate in Hz")
        self.options.update(fps=self.fps)

    def list_files(self) -> List[Path]:
        root = self.check_root()
        return sorted_glob(root, ["*.amc", "*.AMC"])

    @staticmethod
    def find_asf(amc: PathLike) -> Optional[Path]:
        """The skeleton file of a CMU motion, or None."""
        amc = Path(amc)
        for ext in (".asf", ".ASF"):
            same = amc.with_suffix(ext)
            if same.is_file():
                return same
        best: Optional[Path] = None
        for cand in sorted(amc.parent.iterdir()):
            if cand.suffix.lower() != ".asf" or not cand.is_file():
                continue
            if amc.stem.startswith(cand.stem) and (best is None or len(cand.stem) > len(best.stem)):
                best = cand
        return best

    @staticmethod
    def label_of(stem: str) -> str:
        label = re.sub(r"[\d_\-. ]+$", "", stem)
        return label or stem

    def read_file(self, path: Path) -> List[SkeletonRecord]:
        path = Path(path)
        asf = self.find_asf(path)
        if asf is None:
            raise DataFormatError(
                path, None, f"no skeleton file for it; expected {path.stem}.asf or an .asf whose name is a prefix of "
                f"{path.stem!r} in {path.parent}"
            )
        return self._read(path, asf, label=self.label_of(path.stem), subject=asf.stem, take=path.stem, fps=self.fps)


def register(reg) -> None:
    """Add the ``hdm05`` and ``cmu`` sources to ``reg.sources``."""
    reg.sources.add("hdm05", Hdm05Source)
    reg.sources.add("cmu", CmuSource)
