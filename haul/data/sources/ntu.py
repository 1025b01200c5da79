"""NTU RGB+D 60 / 120 skeletons (Shahroudy et al., CVPR 2016; Liu et al., TPAMI 2019): Kinect v2, 25 joints.

One ``.skeleton`` text file per sample, named ``SsssCcccPpppRrrrAaaa.skeleton`` (setup, camera,
performer, replication, action; e.g. ``S001C002P003R002A013.skeleton``).  Whitespace-separated::

    <number of frames>
    per frame:
      <number of bodies>                               (0 = nobody tracked in this frame)
      per body:
        <bodyID clippedEdges handLeftConfidence handLeftState handRightConfidence
         handRightState isRestricted leanX leanY trackingState>            (10 numbers)
        <number of joints>                             (25)
        per joint:
          <x y z depthX depthY colorX colorY orientationW orientationX orientationY
           orientationZ trackingState>                 (12 numbers)

``x y z`` are metres in the Kinect v2 camera space (y up, z depth: the same frame as Kinect v1,
mapped to haul's z-up frame by :func:`haul.data.sources.kinect.kinect_to_canonical`); the joints
follow the Kinect v2 ``JointType`` order of the ``kinect25`` skeleton model; ``trackingState``
is 0 (not tracked), 1 (inferred) or 2 (tracked).

Registered name: ``ntu_rgbd`` (:class:`NtuRgbdSource`); see :func:`register`.
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

from haul.data.gaps import frame_validity
from haul.data.record import SkeletonRecord
from haul.data.sources.base import SkeletonSource, sorted_glob
from haul.data.sources.kinect import _int_field, _numeric_rows, _read_lines, _to_canonical
from haul.data.textio import quote
from haul.errors import ConfigError, DataFormatError
from haul.skeleton.models import KINECT25
from haul.skeleton.shared import shared_sources

log = logging.getLogger(__name__)

#: Joints per body (Kinect v2).
N_JOINTS = KINECT25.n_joints
#: Numbers on a body line and on a joint line.
BODY_COLS, JOINT_COLS = 10, 12
#: Most bodies a Kinect v2 tracks at once.
MAX_BODIES = 6
#: Number of actions of each release, and of the NTU RGB+D 60 setups (S001..S017).
N_ACTIONS = {60: 60, 120: 120}
NTU60_SETUPS = 17
#: Two-person (mutual) actions: A050..A060 in NTU 60, A106..A120 added by NTU 120.
MUTUAL_ACTIONS: Tuple[int, ...] = tuple(range(50, 61)) + tuple(range(106, 121))

_NAME = re.compile(r"^S(\d{3})C(\d{3})P(\d{3})R(\d{3})A(\d{3})$", re.IGNORECASE | re.ASCII)
_BODY_ID = re.compile(r"\+?[0-9]{1,20}\Z")
_WHAT_BODY = "bodyID clippedEdges handLeftConfidence handLeftState handRightConfidence handRightState " \
             "isRestricted leanX leanY trackingState"
_WHAT_JOINT = "x y z depthX depthY colorX colorY orientationW orientationX orientationY orientationZ trackingState"


def action_label(number: int) -> str:
    """The label of action ``number``: ``"A001"`` .. ``"A120"`` (NTU's own class ids)."""
    return f"A{number:03d}"


@dataclass
class NtuBody:
    """One body of one frame.

    Attributes
    ----------
    body_id : str
        The sensor's tracking id (a large integer, kept as written, without a leading ``+``).
    joints : ndarray, shape (25, 12), float64
        The joint rows: ``x y z`` camera frame (metres), screen coordinates, orientation,
        ``trackingState``.
    line : int
        1-based line of the first joint row.
    """

    body_id: str
    joints: np.ndarray
    line: int


def parse_ntu(path: Path) -> List[List[NtuBody]]:
    """Every body of every frame of a ``.skeleton`` file.  Blank lines are ignored.

    Returns
    -------
    list, length nFrames, of list of :class:`NtuBody`
        The bodies of each frame (possibly none).

    Raises
    ------
    DataFormatError
        An empty file; a count line that is not one integer (frames, bodies, joints); more than
        :data:`MAX_BODIES` bodies; a joint count other than 25; a body or joint line with the
        wrong number of values, a non-numeric value, a body id that is not an integer, or a
        tracking state other than 0, 1, 2; a file that ends before the frames its first line
        announces, or that goes on after them.
    """
    path = Path(path)
    lines = _read_lines(path)
    idx = [k for k, line in enumerate(lines) if line.strip()]
    n = len(idx)
    if not n:
        raise DataFormatError(path, 1, "empty file; expected the number of frames on the first line")

    def count(at: int, what: str, expected: str) -> int:
        k = idx[at]
        toks = lines[k].split()
        if len(toks) != 1:
            raise DataFormatError(path, k + 1, f"found {len(toks)} values where {what} belongs; expected {expected}")
        return _int_field(toks[0], path, k + 1, what)

    n_frames = count(0, "the number of frames", "one integer")
    at = 1
    body_rows: List[int] = []  # line indices of the body lines
    joint_rows: List[int] = []  # line indices of the first joint row of each body
    layout: List[int] = []  # bodies per frame
    for f in range(n_frames):
        if at >= n:
            raise DataFormatError(
                path, len(lines), f"file ends after {f} of the {n_frames} frames the first line announces; expected "
                f"the body count of frame {f + 1}"
            )
        n_bodies = count(at, f"the body count of frame {f + 1}", f"one integer 0..{MAX_BODIES}")
        if n_bodies > MAX_BODIES:
            raise DataFormatError(path, idx[at] + 1, f"{n_bodies} bodies in frame {f + 1}; expected 0..{MAX_BODIES}")
        at += 1
        for b in range(n_bodies):
            if at + 2 + N_JOINTS > n:
                raise DataFormatError(
                    path, len(lines), f"file ends inside body {b + 1} of frame {f + 1}; expected a body line, "
                    f"the joint count and {N_JOINTS} joint lines"
                )
            k = idx[at]
            toks = lines[k].split()
            if len(toks) != BODY_COLS:
                raise DataFormatError(
                    path, k + 1, f"found {len(toks)} values on the line of body {b + 1} of frame {f + 1}; expected "
                    f"{BODY_COLS} ({_WHAT_BODY})"
                )
            if not _BODY_ID.match(toks[0]):
                raise DataFormatError(path, k + 1, f"body id {quote(toks[0])}; expected an integer")
            n_joints = count(at + 1, f"the joint count of body {b + 1} of frame {f + 1}", f"one integer, {N_JOINTS}")
            if n_joints != N_JOINTS:
                raise DataFormatError(
                    path, idx[at + 1] + 1, f"{n_joints} joints in body {b + 1} of frame {f + 1}; expected {N_JOINTS} "
                    "(Kinect v2)"
                )
            for j in range(N_JOINTS):
                kj = idx[at + 2 + j]
                nj = len(lines[kj].split())
                if nj != JOINT_COLS:
                    raise DataFormatError(
                        path, kj + 1, f"found {nj} values on joint line {j + 1} of body {b + 1} of frame {f + 1}; "
                        f"expected {JOINT_COLS} ({_WHAT_JOINT}), or the joint count is wrong"
                    )
            body_rows.append(k)
            joint_rows.append(at + 2)
            at += 2 + N_JOINTS
        layout.append(n_bodies)
    if at < n:
        raise DataFormatError(
            path, idx[at] + 1, f"data after the last of the {n_frames} frames the first line announces; expected "
            "end of file"
        )
    _numeric_rows([lines[k] for k in body_rows], [k + 1 for k in body_rows], BODY_COLS, path, _WHAT_BODY)
    rows = [idx[a + j] for a in joint_rows for j in range(N_JOINTS)]
    arr = _numeric_rows([lines[k] for k in rows], [k + 1 for k in rows], JOINT_COLS, path, _WHAT_JOINT)
    state = arr[:, -1]
    bad = np.flatnonzero(~np.isin(state, (0.0, 1.0, 2.0)))
    if len(bad):
        k = rows[int(bad[0])]
        raise DataFormatError(
            path, k + 1, f"joint tracking state {quote(lines[k].split()[-1])}; expected 0, 1 or 2 (the 12th value)"
        )
    arr = arr.reshape(-1, N_JOINTS, JOINT_COLS)
    out: List[List[NtuBody]] = []
    i = 0
    for n_bodies in layout:
        frame = []
        for _ in range(n_bodies):
            k = body_rows[i]
            frame.append(NtuBody(lines[k].split()[0].lstrip("+"), arr[i], idx[joint_rows[i]] + 1))
            i += 1
        out.append(frame)
    return out


def pick_main_body(frames: List[List[NtuBody]]) -> Tuple[Optional[str], Dict[str, int]]:
    """The tracking id of the main actor of a sample.

    Rule: bodies are told apart by their tracking id.  Of the bodies present (finite, not all
    zero) in at least half as many frames as the most present one, the one with the most motion
    is kept: the largest sum over joints and axes of the variance of ``x y z`` over its frames
    (the rule of the ST-GCN / NTU preprocessing).  Short-lived detections (a chair, a reflection)
    are left out by the first test, a second body standing still by the second.  Ties go to the
    body seen first.

    Parameters
    ----------
    frames : list of list of NtuBody
        As :func:`parse_ntu` gives them.

    Returns
    -------
    body_id : str or None
        None when no frame holds a usable body.
    present : dict
        Frames in which each body id is present (usable).
    """
    seen: Dict[str, List[np.ndarray]] = {}
    for frame in frames:
        for body in frame:
            seen.setdefault(body.body_id, []).append(body.joints[:, :3])
    xyz = {b: np.stack(v) for b, v in seen.items()}
    xyz = {b: v[frame_validity(v)] for b, v in xyz.items()}  # (n_b, 25, 3) usable frames of each body
    present = {b: len(v) for b, v in xyz.items()}
    longest = max(present.values(), default=0)
    if longest == 0:
        return None, present
    best, best_motion = None, -1.0
    for b, v in xyz.items():  # in order of first appearance
        if 2 * len(v) < longest:
            continue
        motion = float(np.var(v, axis=0).sum())
        if motion > best_motion:
            best, best_motion = b, motion
    return best, present


class NtuRgbdSource(SkeletonSource):
    """NTU RGB+D 60 / 120 skeletons (Shahroudy et al., CVPR 2016; Liu et al., TPAMI 2019), Kinect v2, 30 fps.

    Files ``SsssCcccPpppRrrrAaaa.skeleton`` in any subfolder (format: see the module docstring).
    One record per file: the main actor, chosen by :func:`pick_main_body` (present in many
    frames, most motion).  Only one body is kept, also for the two-person actions
    (:data:`MUTUAL_ACTIONS`: A050..A060, A106..A120), where the other person is dropped.
    Frames in which the chosen body is absent, or in which a joint the shared skeleton uses
    (:func:`haul.skeleton.shared.shared_sources`) has a tracking state below ``min_state``, are
    missing frames: short gaps are interpolated, and leading, trailing and long gaps cut, by
    :meth:`~haul.data.sources.base.SkeletonSource.clean`.  A body the sensor lost and found
    again under a new tracking id counts as another body.  A file without a body in any frame
    (NTU lists about 300 such samples with missing skeletons) gives no record and a warning.

    Records: ``positions`` (T, 25, 3) canonical frame, skeleton ``kinect25``, label the action
    class id ``"A001"`` .. ``"A120"`` (:func:`action_label`), subject ``str(int(ppp))`` (the
    number ``split_by`` names), take the file name's other numbers but the action
    (``"SsssCcccRrrr"``; ``"SsssPpppRrrr"`` by camera); ``meta`` holds the gap info of :func:`haul.data.gaps.clean_sequence`
    plus ``setup``, ``camera``, ``replication``, ``action`` (numbers), ``body_id`` (the chosen
    one), ``bodies`` (tracking ids seen), ``multi_body_frames``, ``empty_frames``,
    ``untracked_frames`` (chosen body present but a used joint below ``min_state``) and
    ``mutual`` (a two-person action).  :meth:`read_bodies` gives every body of a file instead
    (``task=stream stream.bodies=true``: both people of a two-person action labelled).

    haul splits the data by the records' ``subject`` (``dataset.train_subjects``,
    ``dataset.test_subjects``, ``protocol=loso``); ``split_by`` says what that is, so each of
    NTU's protocols is a dataset config: cross-subject (``+dataset=ntu``, by performer),
    cross-view (``+dataset=ntu_cv``: ``split_by: camera``, cameras 2, 3 against camera 1) and
    NTU 120's cross-setup (``+dataset=ntu120_xset``: ``split_by: setup``, even setups against
    odd) and cross-subject (``+dataset=ntu120_xsub``: its 53 training performers).  The performer is always in ``meta["performer"]``.

    Parameters
    ----------
    version : int (``dataset.options.version``)
        120 (every file) or 60: only NTU RGB+D 60's samples, setups S001..S017 and actions
        A001..A060; the other files are not listed.
    min_state : int (``dataset.options.min_state``)
        Lowest tracking state of a used joint in a usable frame: 1 (default) keeps inferred
        joints and loses frames with an untracked one, 2 keeps tracked joints only, 0 every frame.
    split_by : {"performer", "camera", "setup"} (``dataset.options.split_by``)
        The number of the file name that becomes the record's ``subject``, the key of the
        split (default: the performer).
    """

    name = "ntu_rgbd"
    description = (
        "NTU RGB+D 60/120 skeleton files SsssCcccPpppRrrrAaaa.skeleton (frame count, then per frame the "
        "body count and per body a line of 10 values, the joint count 25 and 25 joint lines of 12 values), "
        "in any subfolder"
    )
    fps = 30.0
    skeleton = "kinect25"
    multi_body = True

    #: ``split_by`` values and the file-name field each one reads
    SPLIT_BY = {"performer": "subject", "camera": "camera", "setup": "setup"}

    def __init__(self, root=None, *, version: int = 120, min_state: int = 1, split_by: str = "performer",
                 **kwargs) -> None:
        super().__init__(root, **kwargs)
        if isinstance(version, bool) or version not in N_ACTIONS:
            raise ConfigError("dataset.options.version", f"{version!r}; expected 60 or 120 (NTU RGB+D 60 or 120)")
        if isinstance(min_state, bool) or min_state not in (0, 1, 2):
            raise ConfigError("dataset.options.min_state", f"{min_state!r}; expected a tracking state 0, 1 or 2")
        if split_by not in self.SPLIT_BY:
            raise ConfigError("dataset.options.split_by", f"{split_by!r}; expected one of {', '.join(self.SPLIT_BY)} "
                                                          "(the number that splits training from test data)")
        self.split_by = split_by
        self.version = int(version)
        self.min_state = int(min_state)
        self._used = shared_sources(KINECT25)

    def list_files(self) -> List[Path]:
        """``SsssCcccPpppRrrrAaaa.skeleton`` files under the root, sorted (with ``version=60``
        only setups 1..17 and actions 1..60)."""
        root = self.check_root()
        out = []
        for p in sorted_glob(root, ["*.skeleton", "*.SKELETON"]):
            m = _NAME.match(p.stem)
            if m and (self.version == 120 or (int(m.group(1)) <= NTU60_SETUPS and int(m.group(5)) <= N_ACTIONS[60])):
                out.append(p)
        return out

    @staticmethod
    def parse_name(path: Path) -> Dict[str, int]:
        """``setup``, ``camera``, ``subject``, ``replication`` and ``action`` numbers of a file name.

        Raises
        ------
        DataFormatError
            A name that is not ``SsssCcccPpppRrrrAaaa.skeleton``, or an action outside 1..120.
        """
        path = Path(path)
        m = _NAME.match(path.stem)
        if not m:
            raise DataFormatError(path, None, "file name does not match; expected SsssCcccPpppRrrrAaaa.skeleton")
        out = dict(zip(("setup", "camera", "subject", "replication", "action"), (int(g) for g in m.groups())))
        if not 1 <= out["action"] <= N_ACTIONS[120]:
            raise DataFormatError(path, None, f"action A{out['action']:03d} in the file name; expected A001..A120")
        return out

    def read_file(self, path: Path) -> List[SkeletonRecord]:
        """One record per file: none without any body, or when too short after gap filling."""
        path = Path(path)
        name = self.parse_name(path)
        frames = parse_ntu(path)
        body_id, present = pick_main_body(frames)
        if body_id is None:
            log.warning("%s: no body in any of its %d frames (a sample with a missing skeleton); skipped",
                        path, len(frames))
            self.dropped.append(str(path))
            return []
        seg, info = self._body(path, frames, body_id, str(path))
        if seg is None:
            return []
        info.update(body_id=body_id, bodies=list(present), **self._name_info(name, frames))
        return [self._record(path, name, seg, info)]

    def read_bodies(self, path: Path) -> List[SkeletonRecord]:
        """Every body of one file, a record each (see :meth:`SkeletonSource.read_bodies`): each
        tracking id with a usable frame, numbered in the order first seen, a body too short after
        gap filling dropped with a warning; ``meta`` that of :meth:`SkeletonSource.clean_span` plus
        :meth:`read_file`'s file info, ``body`` and ``body_id`` its tracking id."""
        path = Path(path)
        name = self.parse_name(path)
        frames = parse_ntu(path)
        _, present = pick_main_body(frames)
        out: List[SkeletonRecord] = []
        for b, body_id in enumerate(present):  # in the order first seen
            if not present[body_id]:
                continue
            seg, info = self._body(path, frames, body_id, f"{path} (body {b + 1})", span=True)
            if seg is not None:
                info.update(bodies=list(present), body=str(b + 1), body_id=body_id, **self._name_info(name, frames))
                out.append(self._record(path, name, seg, info))
        return out

    def _body(self, path: Path, frames: List[List[NtuBody]], body_id: str, where: str, span: bool = False):
        """One body's frames of a file, gaps filled (:meth:`clean`, or with ``span``
        :meth:`clean_span`; warnings naming ``where``): ``(positions or None, info)``; ``info`` with
        ``untracked_frames`` (present, but a used joint below ``min_state``; with ``span``, also
        the frames left without a skeleton)."""
        T = len(frames)
        raw = np.zeros((T, N_JOINTS, 3))
        found = np.zeros(T, dtype=bool)
        tracked = np.zeros(T, dtype=bool)
        first_line = np.zeros(T, dtype=int)
        for t, frame in enumerate(frames):
            for body in frame:
                if body.body_id == body_id:
                    raw[t] = body.joints[:, :3]
                    found[t] = True
                    tracked[t] = bool((body.joints[self._used, -1] >= self.min_state).all())
                    first_line[t] = body.line
                    break
        pos = _to_canonical(raw)
        clean = self.clean_span if span else self.clean
        seg, info = clean(pos, path=where, file=path, valid=found & tracked & frame_validity(pos),
                          line_of=lambda t, j: int(first_line[t]) + j)
        if not span:
            info.update(untracked_frames=int((found & ~tracked).sum()))
        return seg, info

    @staticmethod
    def _name_info(name: Dict[str, int], frames: List[List[NtuBody]]) -> Dict:
        """The ``meta`` of a record from its file's name and frames."""
        return dict(setup=name["setup"], camera=name["camera"], replication=name["replication"], action=name["action"],
                    performer=name["subject"], multi_body_frames=int(sum(len(f) > 1 for f in frames)),
                    empty_frames=int(sum(len(f) == 0 for f in frames)), mutual=name["action"] in MUTUAL_ACTIONS)

    def _record(self, path: Path, name: Dict[str, int], seg: np.ndarray, info: Dict) -> SkeletonRecord:
        # the take: the file name's numbers but the action and the one that is the subject
        take = "".join(f"{k}{name[f]:03d}" for k, f in (("S", "setup"), ("C", "camera"), ("P", "subject"), ("R", "replication"))
                       if f != self.SPLIT_BY[self.split_by])
        return SkeletonRecord(seg, self.fps, self.skeleton, action_label(name["action"]), str(name[self.SPLIT_BY[self.split_by]]),
                              take, str(path), info)


def register(reg) -> None:
    """Add the NTU RGB+D source to ``reg.sources``."""
    reg.sources.add("ntu_rgbd", NtuRgbdSource)
