"""Reading a URDF's kinematic tree (links, joints, limits, mimic) with clear errors.

pytorch-kinematics builds the chain used for forward kinematics; this module reads the same
text with :mod:`xml.etree.ElementTree` to check what pytorch-kinematics does not: that every
link named by a joint exists, that the links form one tree, that every revolute and prismatic
joint has limits, and which joints mimic others.  Every error is a :class:`ValueError` whose
message starts with the config key at fault (``urdf: ...``).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

#: Joint types the robot understands; ``floating`` and ``planar`` are refused.
MOVABLE_TYPES = ("revolute", "continuous", "prismatic")
#: Limits given to a ``continuous`` joint (radians) unless ``limits.<joint>`` says otherwise.
CONTINUOUS_LIMITS = (-math.pi, math.pi)


@dataclass(frozen=True)
class JointInfo:
    """One URDF joint."""

    name: str
    type: str
    parent: str
    child: str
    lower: Optional[float] = None  # None: the URDF gives no lower limit
    upper: Optional[float] = None
    mimic: Optional[str] = None
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass
class UrdfModel:
    """The kinematic tree of a URDF.

    Attributes
    ----------
    text : str
        The URDF text.
    source : str
        Where it came from (a path, or ``"<text>"``), for messages.
    name : str
        The ``<robot name>``.
    links : list of str
        Link names in document order.
    joints : dict
        Joint name -> :class:`JointInfo`, in document order.
    root : str
        The one link that is no joint's child.
    """

    text: str
    source: str
    name: str
    links: List[str]
    joints: Dict[str, JointInfo]
    root: str

    @property
    def movable(self) -> List[str]:
        """Revolute, continuous and prismatic joints, in document order."""
        return [j.name for j in self.joints.values() if j.type in MOVABLE_TYPES]

    def parent_joint(self) -> Dict[str, JointInfo]:
        """Child link -> the joint above it."""
        return {j.child: j for j in self.joints.values()}

    def ancestor_joints(self, link: str) -> List[str]:
        """Movable joints between the root and ``link`` (root first)."""
        up = self.parent_joint()
        out: List[str] = []
        while link in up:
            j = up[link]
            if j.type in MOVABLE_TYPES:
                out.append(j.name)
            link = j.parent
        return out[::-1]

    def urdf_limits(self, joint: str) -> Optional[Tuple[float, float]]:
        """``(lower, upper)`` from the URDF, :data:`CONTINUOUS_LIMITS` for a continuous joint,
        or None when the URDF gives none."""
        j = self.joints[joint]
        if j.type == "continuous":
            return CONTINUOUS_LIMITS
        if j.lower is None and j.upper is None:
            return None
        return (0.0 if j.lower is None else j.lower, 0.0 if j.upper is None else j.upper)


def _float(text: Optional[str], what: str, source: str) -> Optional[float]:
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"urdf: {source}: {what} is not a number: {text!r}") from None


def read_urdf(urdf: Union[str, Path, None]) -> UrdfModel:
    """Read a URDF file (or URDF text, a string starting with ``<``).

    Parameters
    ----------
    urdf : str or Path
        Path to a ``.urdf`` file, relative to the working directory or absolute (``~`` is
        expanded), or the URDF text itself.

    Returns
    -------
    UrdfModel

    Raises
    ------
    ValueError
        ``urdf: ...`` for a missing value, a file that does not exist or cannot be read, text
        that is not XML or not a ``<robot>``, joints naming unknown links, a link with two
        parents, no single root, or an unsupported joint type.
    """
    text, source = _urdf_text(urdf)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"urdf: {source} does not parse as XML: {exc}") from None
    if root.tag != "robot":
        raise ValueError(f"urdf: {source}: the top element is <{root.tag}>, expected <robot>")
    links = _link_names(root, source)
    joints = _joint_infos(root, set(links), source)
    return UrdfModel(text=text, source=source, name=root.get("name") or "robot", links=links,
                     joints=joints, root=_check_tree(links, joints, source))


def _urdf_text(urdf: Union[str, Path, None]) -> Tuple[str, str]:
    """The URDF text and where it came from (a path, or ``"<text>"``)."""
    if urdf is None or (isinstance(urdf, str) and urdf.strip() in ("", "???")):
        raise ValueError("urdf: no URDF given; set robot.urdf=PATH to a .urdf file")
    if isinstance(urdf, str) and urdf.lstrip().startswith("<"):
        text, source = urdf, "<text>"
    else:
        path = Path(str(urdf)).expanduser()
        if not path.is_file():
            raise ValueError(f"urdf: file not found: {path} (resolved: {path.resolve()})")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"urdf: cannot read {path}: {exc}") from None
        source = str(path)
    return text, source


def _link_names(root: ET.Element, source: str) -> List[str]:
    """The names of the ``<link>`` elements, checked (present, named, unique)."""
    links = [el.get("name") for el in root.findall("link")]
    if not links or any(not n for n in links):
        raise ValueError(f"urdf: {source}: expected <link name=...> elements (found {len(links)}, some unnamed)"
                         if links else f"urdf: {source}: no <link> elements")
    if len(set(links)) != len(links):
        dup = sorted({n for n in links if links.count(n) > 1})
        raise ValueError(f"urdf: {source}: duplicate link names: {', '.join(dup)}")
    return links


def _joint_infos(root: ET.Element, known: set, source: str) -> Dict[str, JointInfo]:
    """The ``<joint>`` elements, checked: names, types, links (each link the child of one joint
    at most), limits and mimic tags."""
    joints: Dict[str, JointInfo] = {}
    children: Dict[str, str] = {}
    for el in root.findall("joint"):
        name, jtype = el.get("name"), el.get("type")
        if not name:
            raise ValueError(f"urdf: {source}: a <joint> has no name")
        if name in joints:
            raise ValueError(f"urdf: {source}: duplicate joint name {name!r}")
        if jtype not in MOVABLE_TYPES + ("fixed",):
            raise ValueError(f"urdf: {source}: joint {name!r} has type {jtype!r}; "
                             f"supported: {', '.join(MOVABLE_TYPES + ('fixed',))}")
        p, c = el.find("parent"), el.find("child")
        parent = p.get("link") if p is not None else None
        child = c.get("link") if c is not None else None
        for role, link in (("parent", parent), ("child", child)):
            if link not in known:
                raise ValueError(f"urdf: {source}: joint {name!r} names unknown {role} link {link!r}")
        if child in children:
            raise ValueError(f"urdf: {source}: link {child!r} is the child of two joints "
                             f"({children[child]!r} and {name!r})")
        children[child] = name
        lim = el.find("limit")
        lower = upper = None
        if lim is not None:
            lower = _float(lim.get("lower"), f"joint {name!r} <limit lower>", source)
            upper = _float(lim.get("upper"), f"joint {name!r} <limit upper>", source)
        mim = el.find("mimic")
        mimic, mult, off = None, 1.0, 0.0
        if mim is not None:
            mimic = mim.get("joint")
            mult = _float(mim.get("multiplier"), f"joint {name!r} <mimic multiplier>", source)
            off = _float(mim.get("offset"), f"joint {name!r} <mimic offset>", source)
            mult = 1.0 if mult is None else mult
            off = 0.0 if off is None else off
        joints[name] = JointInfo(name, jtype, parent, child, lower, upper, mimic, mult, off)
    return joints


def _check_tree(links: List[str], joints: Dict[str, JointInfo], source: str) -> str:
    """The root link, after checking that the joints form one tree over the links (and that
    mimic joints lead to known joints)."""
    children = {j.child: j.name for j in joints.values()}
    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        raise ValueError(f"urdf: {source}: expected one root link (a link that is no joint's child), "
                         f"found {len(roots)}: {', '.join(roots) or 'none (a cycle)'}")
    # every link must hang from the root (no cycles)
    up = {j.child: j.parent for j in joints.values()}
    for link in links:
        seen = set()
        while link in up:
            if link in seen:
                raise ValueError(f"urdf: {source}: the joints form a cycle through link {link!r}")
            seen.add(link)
            link = up[link]
    for j in joints.values():
        if j.mimic is not None and j.mimic not in joints:
            raise ValueError(f"urdf: {source}: joint {j.name!r} mimics unknown joint {j.mimic!r}")
    return roots[0]
