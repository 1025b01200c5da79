"""Acclaim skeleton files (``.asf``): data classes and :func:`parse_asf`."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from haul.data.formats.acclaim.rotations import euler_matrix
from haul.data.textio import parse_number, parse_uint, quote, read_lines
from haul.errors import DataFormatError

log = logging.getLogger(__name__)

PathLike = Union[str, Path]

#: Metres per inch; ASF lengths are inches divided by ``units.length``.
INCH = 0.0254
_ROT_DOFS = {"rx": 0, "ry": 1, "rz": 2}
_TRANS_DOFS = {"tx": 0, "ty": 1, "tz": 2}
_ALL_DOFS = set(_ROT_DOFS) | set(_TRANS_DOFS) | {"l"}
_ROOT_ENTRIES = ("TX", "TY", "TZ", "RX", "RY", "RZ")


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


# ------------------------------------------------------------------------------------------------
# file reading helpers
# ------------------------------------------------------------------------------------------------
#: Longest plausible bone, metres (after unit conversion).
MAX_BONE_M = 3.0


def _read_lines(path: Path) -> List[str]:
    """The file's lines, decoded as Latin-1 (never fails), for any line ending."""
    return read_lines(path, encoding="latin-1", what="a readable ASF/AMC file")


def _strip_comment(line: str) -> str:
    i = line.find("#")
    return line if i < 0 else line[:i]


def _floats(
    path: Path, line: int, tokens: Sequence[str], what: str, n: Optional[int] = None, *, allow_inf: bool = False
) -> List[float]:
    """ASCII numbers, finite unless ``allow_inf`` (then +-inf, never NaN), or an error naming the line."""
    if n is not None and len(tokens) != n:
        raise DataFormatError(path, line, f"{what}: {len(tokens)} values; expected {n} numbers")
    out = [parse_number(t, path, line, what) for t in tokens]
    for v, t in zip(out, tokens):
        if np.isnan(v) or (np.isinf(v) and not allow_inf):
            raise DataFormatError(path, line, f"{what}: value {quote(t)}; expected a finite number")
    return out


# ------------------------------------------------------------------------------------------------
# ASF
# ------------------------------------------------------------------------------------------------
_ANGLE_UNITS = {"deg": "deg", "degree": "deg", "degrees": "deg", "rad": "rad", "radian": "rad", "radians": "rad"}
_REQUIRED_SECTIONS = (":units", ":root", ":bonedata", ":hierarchy")

#: Section name -> list of (line number, tokens).
Sections = Dict[str, List[Tuple[int, List[str]]]]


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
        Missing section, non-numeric or non-finite value, unknown dof or angle unit, a negative
        or implausibly long bone (over :data:`MAX_BONE_M` metres), a hierarchy naming an unknown
        bone, a bone without a parent; the message names the file and line.
    """
    path = Path(path)
    sections, section_line, header = _split_sections(path, _read_lines(path))
    units = _parse_units(path, sections[":units"])
    ang = np.pi / 180.0 if units.angle == "deg" else 1.0
    m_per_unit = float(scale) if scale is not None else INCH / units.length
    root = _parse_root(path, sections[":root"], section_line[":root"], ang)
    bones = _parse_bonedata(path, sections[":bonedata"], section_line[":bonedata"], ang, m_per_unit)
    parents, children, hierarchy_lines = _parse_hierarchy(path, sections[":hierarchy"], set(bones))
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


def _split_sections(path: Path, lines: List[str]) -> Tuple[Sections, Dict[str, int], Dict[str, str]]:
    """``(sections, first line of each, text after the keyword)``; every required section present."""
    sections: Sections = {}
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
                raise DataFormatError(path, lineno, f"second {quote(key)} section; expected each section once")
            current = key
            sections[key] = []
            section_line[key] = lineno
            if rest.strip():
                header[key] = rest.strip()[:200]
                sections[key].append((lineno, rest.split()))
            continue
        if current is None:
            raise DataFormatError(path, lineno, f"text {quote(s)} before the first section; expected a ':keyword' line")
        sections[current].append((lineno, s.split()))
    missing = [k for k in _REQUIRED_SECTIONS if k not in sections]
    if missing:
        raise DataFormatError(
            path, max(len(lines), 1), f"no {', '.join(missing)} section (end of file reached); "
            f"expected the sections {', '.join(_REQUIRED_SECTIONS)}"
        )
    return sections, section_line, header


def _parse_units(path: Path, entries) -> AsfUnits:
    units = AsfUnits()
    for lineno, tok in entries:
        key = tok[0].lower()
        if len(tok) != 2:
            raise DataFormatError(path, lineno, f":units entry {quote(' '.join(tok))}; expected 'KEY VALUE'")
        if key in ("mass", "length"):
            v = _floats(path, lineno, tok[1:], f":units {key}", 1)[0]
            if key == "length" and not 1e-6 <= v <= 1e6:
                raise DataFormatError(path, lineno, f":units length {v:g}; expected a positive factor (0.45 for inches)")
            setattr(units, key, v)
        elif key == "angle":
            a = _ANGLE_UNITS.get(tok[1].lower())
            if a is None:
                raise DataFormatError(path, lineno, f":units angle {quote(tok[1])}; expected deg or rad")
            units.angle = a
        else:
            log.debug("%s:%d: ignoring :units entry %s", path, lineno, key)
    return units


def _parse_root(path: Path, entries, first_line: int, ang: float) -> AsfRoot:
    order: Optional[Tuple[str, ...]] = None
    axis = "XYZ"
    position = np.zeros(3)
    orientation = np.zeros(3)
    for lineno, tok in entries:
        key = tok[0].lower()
        if key == "order":
            order = tuple(t.upper() for t in tok[1:])
            bad = [t for t in order if t not in _ROOT_ENTRIES]
            if bad or len(set(order)) != len(order):
                raise DataFormatError(
                    path, lineno, f":root order {quote(' '.join(tok[1:]))}; expected distinct entries among {' '.join(_ROOT_ENTRIES)}"
                )
        elif key == "axis":
            if len(tok) != 2 or not _is_axis_order(tok[1]):
                raise DataFormatError(path, lineno, f":root axis {quote(' '.join(tok[1:]))}; expected a permutation of XYZ")
            axis = tok[1].upper()
        elif key == "position":
            position = np.array(_floats(path, lineno, tok[1:], ":root position", 3))
        elif key == "orientation":
            orientation = np.array(_floats(path, lineno, tok[1:], ":root orientation", 3)) * ang
    if order is None:
        raise DataFormatError(path, first_line, ":root has no 'order' line; expected e.g. 'order TX TY TZ RX RY RZ'")
    return AsfRoot(order=order, axis=axis, position=position, orientation=orientation)


def _parse_bonedata(path: Path, entries, first_line: int, ang: float, m_per_unit: float) -> Dict[str, AsfBone]:
    bones: Dict[str, AsfBone] = {}
    block: Optional[List[Tuple[int, List[str]]]] = None
    begin_line = 0
    for lineno, tok in entries:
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
                raise DataFormatError(path, begin_line, f"bone name {quote(bone.name)} used twice; expected unique bone names")
            bones[bone.name] = bone
            block = None
        else:
            if block is None:
                raise DataFormatError(path, lineno, f"{quote(tok[0])} outside a bone block; expected 'begin'")
            block.append((lineno, tok))
    if block is not None:
        raise DataFormatError(path, begin_line, "bone block never closed; expected 'end'")
    if not bones:
        raise DataFormatError(path, first_line, ":bonedata holds no bone; expected begin ... end blocks")
    return bones


def _parse_hierarchy(path: Path, entries, bones: set):
    """``(parents, children, hierarchy_lines)`` from the ``:hierarchy`` lines."""
    parents: Dict[str, str] = {}
    children: Dict[str, List[str]] = {"root": []}
    hierarchy_lines: Dict[str, int] = {}
    known = bones | {"root"}
    for lineno, tok in entries:
        if tok[0].lower() in ("begin", "end"):
            continue
        for name in tok:
            if name not in known:
                raise DataFormatError(
                    path, lineno, f"hierarchy names unknown bone {quote(name)}; expected 'root' or a bone of :bonedata"
                )
        parent, kids = tok[0], tok[1:]
        for kid in kids:
            if kid == "root":
                raise DataFormatError(path, lineno, "hierarchy gives 'root' a parent; expected root to have none")
            if kid in parents:
                raise DataFormatError(
                    path, lineno, f"bone {quote(kid)} already has parent {quote(parents[kid])} (line {hierarchy_lines[kid]}); "
                    "expected one parent per bone"
                )
            parents[kid] = parent
            hierarchy_lines[kid] = lineno
            children.setdefault(parent, []).append(kid)
    return parents, children, hierarchy_lines


def _is_axis_order(s: str) -> bool:
    return len(s) == 3 and sorted(s.upper()) == ["X", "Y", "Z"]


def _bone_entries(path: Path, block) -> Tuple[Dict[str, Tuple[int, List[str]]], List[Tuple[float, float]]]:
    """The ``key -> (line, values)`` entries of a bone block, and its ``limits`` pairs."""
    entries: Dict[str, Tuple[int, List[str]]] = {}
    limits: List[Tuple[float, float]] = []
    in_limits = False
    for lineno, tok in block:
        key = tok[0].lower()
        if key == "limits" or (in_limits and tok[0].startswith("(")):
            vals = tok[1:] if key == "limits" else tok
            nums = " ".join(vals).replace("(", " ").replace(")", " ").split()
            if len(nums) % 2:
                raise DataFormatError(path, lineno, f"limits {quote(' '.join(vals))}; expected '(min max)' pairs")
            for a, b in zip(nums[::2], nums[1::2]):
                lo, hi = _floats(path, lineno, [a, b], "bone limits", allow_inf=True)
                limits.append((lo, hi))
            in_limits = True
            continue
        in_limits = False
        entries[key] = (lineno, tok[1:])
    return entries, limits


def _parse_bone(path: Path, begin_line: int, block, ang: float, m_per_unit: float) -> AsfBone:
    entries, limits = _bone_entries(path, block)
    if "name" not in entries or len(entries["name"][1]) != 1:
        raise DataFormatError(path, begin_line, "bone block without a 'name NAME' line; expected one")
    name = entries["name"][1][0]
    for req in ("direction", "length"):
        if req not in entries:
            raise DataFormatError(path, begin_line, f"bone {quote(name)} has no '{req}' line; expected one")
    ln, tok = entries["direction"]
    direction = np.array(_floats(path, ln, tok, f"bone {name} direction", 3))
    peak = np.abs(direction).max()
    if peak > 0:  # scaled first, so that huge components cannot overflow the norm
        direction = direction / peak
        direction = direction / np.linalg.norm(direction)
    ln, tok = entries["length"]
    length = _floats(path, ln, tok, f"bone {name} length", 1)[0]
    if not 0 <= length * m_per_unit <= MAX_BONE_M:
        raise DataFormatError(
            path, ln, f"bone {quote(name)} length {length:g} ({length * m_per_unit:.3g} m); expected 0..{MAX_BONE_M:g} m"
        )
    axis = np.zeros(3)
    axis_order = "XYZ"
    if "axis" in entries:
        ln, tok = entries["axis"]
        if len(tok) != 4 or not _is_axis_order(tok[3]):
            raise DataFormatError(path, ln, f"bone {quote(name)} axis {quote(' '.join(tok))}; expected 'axis a b c XYZ'")
        axis = np.array(_floats(path, ln, tok[:3], f"bone {name} axis", 3)) * ang
        axis_order = tok[3].upper()
    dof: Tuple[str, ...] = ()
    if "dof" in entries:
        ln, tok = entries["dof"]
        dof = tuple(t.lower() for t in tok)
        bad = [t for t in dof if t not in _ALL_DOFS]
        if bad or len(set(dof)) != len(dof):
            raise DataFormatError(path, ln, f"bone {quote(name)} dof {quote(' '.join(tok))}; expected distinct dofs among rx ry rz tx ty tz l")
    bid = None
    if "id" in entries and entries["id"][1]:
        tok = entries["id"][1][0]
        bid = parse_uint(tok, path, entries["id"][0], "bone id")
    return AsfBone(
        name=name, id=bid, direction=direction, length=length, length_m=length * m_per_unit, axis=axis,
        axis_order=axis_order, dof=dof, limits=tuple(limits), line=begin_line,
    )
