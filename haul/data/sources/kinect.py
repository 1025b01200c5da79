"""Kinect-family skeleton sources: MSR Daily Activity 3D, MSR Action3D and UTKinect-Action3D.

All three record 20-joint Kinect (v1) skeletons in the sensor's camera frame: metres, x to the
sensor's left, y up, z along the optical axis (depth); a right-handed frame.  The loaders map it
onto haul's canonical z-up right-handed world frame with the proper rotation (+90 degrees about x)

    p_canon = (x, -z, y)            (see :func:`kinect_to_canonical`)

so the camera sits at the origin looking along -y, and a subject facing the camera faces +y.
The left/right labelling of all three datasets is the subject's own (no mirroring): on the real
MSR files the body frame of :func:`haul.skeleton.shared.body_axes` points forward towards the
camera (+y) and the feet lie in front of the ankles, so no mirror fix is applied.

Registered names: ``msr`` (:class:`MsrDailySource`), ``msr_action3d``
(:class:`MsrAction3DSource`) and ``utkinect`` (:class:`UTKinectSource`); see :func:`register`.
"""
from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from haul.data.bodies import track_bodies
from haul.data.gaps import frame_validity
from haul.data.sanity import check_bound
from haul.data.record import SkeletonRecord
from haul.data.resample import resample_even
from haul.data.sources.base import SkeletonSource, sorted_glob
from haul.data.textio import numeric_rows, parse_uint, quote, read_lines
from haul.errors import ConfigError, DataFormatError, DatasetRootError

log = logging.getLogger(__name__)

#: Number of joints of a Kinect v1 skeleton.
N_JOINTS = 20

#: Rotation matrix with ``p_canon = KINECT_TO_CANONICAL @ p_camera`` (det = +1).
KINECT_TO_CANONICAL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], dtype=np.float32)

#: MSR Daily Activity 3D activities, index ``aXX - 1``.
MSR_DAILY_ACTIONS: Tuple[str, ...] = (
    "drink", "eat", "read_book", "call_cellphone", "write_on_paper", "use_laptop",
    "use_vacuum_cleaner", "cheer_up", "sit_still", "toss_paper", "play_game", "lie_down_on_sofa",
    "walk", "play_guitar", "stand_up", "sit_down",
)

#: MSR Action3D actions, index ``aXX - 1``.
MSR_ACTION3D_ACTIONS: Tuple[str, ...] = (
    "high_arm_wave", "horizontal_arm_wave", "hammer", "hand_catch", "forward_punch", "high_throw",
    "draw_x", "draw_tick", "draw_circle", "hand_clap", "two_hand_wave", "side_boxing", "bend",
    "forward_kick", "side_kick", "jogging", "tennis_swing", "tennis_serve", "golf_swing",
    "pickup_throw",
)


def _subset(numbers: Sequence[int]) -> List[str]:
    return [MSR_ACTION3D_ACTIONS[n - 1] for n in numbers]


#: The three 8-action subsets of MSR Action3D of Li, Zhang & Liu (CVPR-W 2010): name -> labels.
MSR_ACTION3D_SUBSETS: Dict[str, List[str]] = {
    "AS1": _subset([2, 3, 5, 6, 10, 13, 18, 20]),
    "AS2": _subset([1, 4, 7, 8, 9, 11, 12, 14]),
    "AS3": _subset([6, 14, 15, 16, 17, 18, 19, 20]),
}

#: UTKinect-Action3D actions, as spelled in ``actionLabel.txt``.
UTKINECT_ACTIONS: Tuple[str, ...] = (
    "walk", "sitDown", "standUp", "pickUp", "carry", "throw", "push", "pull", "waveHands", "clapHands",
)


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------
def kinect_to_canonical(positions: np.ndarray) -> np.ndarray:
    """Kinect camera coordinates to haul's canonical z-up frame: ``(x, y, z) -> (x, -z, y)``.

    Parameters
    ----------
    positions : ndarray, shape (..., 3)
        Kinect camera frame, metres (x to the sensor's left, y up, z depth).

    Returns
    -------
    ndarray, shape (..., 3), float32
        Canonical frame: camera at the origin looking along -y, z up.  A proper rotation, so
        left and right stay what they were.
    """
    return _to_canonical(positions).astype(np.float32)


def _to_canonical(positions: np.ndarray) -> np.ndarray:
    """:func:`kinect_to_canonical` in float64, so huge values are bounded-checked before any cast."""
    p = np.asarray(positions, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def _read_lines(path: Path) -> List[str]:
    """The file's lines for any line ending (see :func:`haul.data.textio.read_lines`)."""
    return read_lines(path, what="a readable text file")


def _numeric_rows(lines: Sequence[str], line_numbers: Sequence[int], ncols: int, path: Path, what: str) -> np.ndarray:
    """:func:`haul.data.textio.numeric_rows`: shape (N, ncols), float64, or an error naming the line."""
    return numeric_rows(lines, line_numbers, ncols, path, what)


def _int_field(tok: str, path: Path, line: int, what: str) -> int:
    return parse_uint(tok, path, line, what)


# ------------------------------------------------------------------------------------------------
# MSR Daily Activity 3D
# ------------------------------------------------------------------------------------------------
_MSR_DAILY_NAME = re.compile(r"^a(\d+)_s(\d+)_e(\d+)_skeleton$", re.IGNORECASE)


def _activity_from_name(stem: str) -> Optional[str]:
    """The longest known MSR Daily activity that appears as whole ``_``-separated words in ``stem``."""
    norm = "_" + re.sub(r"[^a-z0-9]+", "_", stem.lower()).strip("_") + "_"
    for name in sorted(MSR_DAILY_ACTIONS, key=len, reverse=True):
        if f"_{name}_" in norm:
            return name
    return None


def _candidates(skeletons: np.ndarray) -> np.ndarray:
    """The skeletons of one frame that can be a person: joints finite and not all zero.

    Parameters
    ----------
    skeletons : ndarray, shape (K, J, 4)

    Returns
    -------
    ndarray of int, their indices
    """
    xyz = skeletons[..., :3]
    ok = np.isfinite(xyz).all(axis=(1, 2)) & (np.abs(np.nan_to_num(xyz)).sum(axis=(1, 2)) > 1e-9)
    return np.flatnonzero(ok)


def _pick_skeletons(world: List[np.ndarray]) -> Tuple[np.ndarray, np.ndarray, int]:
    """Follow one subject through frames that hold 0, 1 or several skeletons.

    Rule: a skeleton is a candidate when its joints are finite and not all zero.  A frame with
    one candidate takes it; a frame with several takes the candidate nearest (mean joint
    distance) to a reference skeleton: the previously chosen one, or, before any choice, the
    next frame that holds exactly one candidate; when neither exists, the candidate with most
    tracked joints (confidence > 0), the first on a tie.  A frame with no candidate is missing.

    Parameters
    ----------
    world : list of ndarray, each shape (K_t, J, 4)
        Per frame, the ``x y z c`` rows of its K_t skeletons (K_t may be 0).

    Returns
    -------
    positions : ndarray, shape (T, J, 3), float64
        Chosen skeleton per frame (zeros where missing), camera frame.
    valid : ndarray of bool, shape (T,)
    n_multi : int
        Frames where a choice between several skeletons was made.
    """
    T = len(world)
    positions = np.zeros((T, N_JOINTS, 3))
    valid = np.zeros(T, dtype=bool)
    cands = [_candidates(w) for w in world]
    single = [t for t in range(T) if len(cands[t]) == 1]
    n_multi = 0
    ref: Optional[np.ndarray] = None
    nxt = 0  # pointer into ``single``
    for t in range(T):
        c = cands[t]
        if len(c) == 0:
            continue
        if len(c) == 1:
            k = int(c[0])
        else:
            n_multi += 1
            r = ref
            if r is None:
                while nxt < len(single) and single[nxt] < t:
                    nxt += 1
                if nxt < len(single):
                    s = single[nxt]
                    r = world[s][cands[s][0], :, :3]
            if r is not None:
                d = [np.linalg.norm(world[t][k, :, :3] - r, axis=-1).mean() for k in c]
                k = int(c[int(np.argmin(d))])
            else:
                tracked = [(world[t][k, :, 3] > 0).sum() for k in c]
                k = int(c[int(np.argmax(tracked))])
        positions[t] = world[t][k, :, :3]
        valid[t] = True
        ref = positions[t]
    return positions, valid, n_multi


class MsrDailySource(SkeletonSource):
    """MSR Daily Activity 3D skeletons (Wang et al., CVPR 2012), 20 Kinect SDK joints at 30 fps.

    Files ``aXX_sYY_eZZ_skeleton.txt`` (activity 1..16, subject, repetition).  Line 1 holds
    ``<nFrames> <nJoints>``; each frame is a line ``<nRows>`` (40 = one skeleton, 80 = two,
    0 = none) followed by ``nRows`` lines of 4 numbers, per joint first ``x y z c`` (metres)
    then ``u v depth c`` (screen).  Only the real-world rows are kept.  Where a frame holds
    several skeletons one subject is followed through the sequence (nearest to the previous
    choice; see :func:`_pick_skeletons`); frames with none are gaps, interpolated by
    :meth:`~haul.data.sources.base.SkeletonSource.clean`.

    Other ``*.txt`` files whose name holds a known activity (``play_guitar_subject_unknown.txt``)
    are read too, with subject ``"unknown"`` and the file stem as take.

    Records: ``positions`` (T, 20, 3) canonical frame, skeleton ``kinect20``, label e.g.
    ``"drink"``, subject ``str(int(YY))``, take ``str(int(ZZ))``; ``meta`` holds the gap info of
    :func:`haul.data.gaps.clean_sequence` plus ``multi_skeleton_frames`` and ``empty_frames``.

    :meth:`read_bodies` gives every person of a file instead, told apart by where they are
    (:func:`haul.data.bodies.track_bodies`).
    """

    name = "msr"
    description = (
        "MSR Daily Activity 3D skeleton files aXX_sYY_eZZ_skeleton.txt (a01..a16; first line "
        "'<nFrames> <nJoints>', then per frame '<nRows>' and nRows lines 'x y z c' / 'u v depth c'), "
        "in any subfolder"
    )
    fps = 30.0
    skeleton = "kinect20"
    multi_body = True

    def list_files(self) -> List[Path]:
        """``*_skeleton.txt`` files, plus other ``*.txt`` files named after a known activity, sorted."""
        root = self.check_root()
        files = sorted_glob(root, ["*.txt"])
        return [
            p for p in files
            if _MSR_DAILY_NAME.match(p.stem) or p.stem.lower().endswith("_skeleton") or _activity_from_name(p.stem)
        ]

    @staticmethod
    def parse_name(path: Path) -> Tuple[str, str, str]:
        """``(label, subject, take)`` from a file name.

        Raises
        ------
        DataFormatError
            For ``aXX`` outside 1..16, or a non-pattern name without a known activity in it
            (then the stem is the label).
        """
        path = Path(path)
        m = _MSR_DAILY_NAME.match(path.stem)
        if m:
            a, s, e = (int(g) for g in m.groups())
            if not 1 <= a <= len(MSR_DAILY_ACTIONS):
                raise DataFormatError(path, None, f"activity a{a:02d} in the file name; expected a01..a{len(MSR_DAILY_ACTIONS)}")
            return MSR_DAILY_ACTIONS[a - 1], str(s), str(e)
        return _activity_from_name(path.stem) or path.stem, "unknown", path.stem

    def read_file(self, path: Path) -> List[SkeletonRecord]:
        """One record per file (none if too short after gap filling).

        Raises
        ------
        DataFormatError
            Bad header, frame row-count line, column count, non-numeric value, truncated frame
            block, or a frame count that disagrees with the header.
        """
        path = Path(path)
        label, subject, take = self.parse_name(path)
        world, first_lines = self.parse(path, with_lines=True)
        pos, valid, n_multi = _pick_skeletons(world)
        pos = _to_canonical(pos)
        seg, info = self.clean(
            pos, path=path, valid=valid & frame_validity(pos), line_of=lambda t, j: first_lines[t] + 2 * j
        )
        if seg is None:
            return []
        info.update(multi_skeleton_frames=n_multi, empty_frames=int(sum(len(w) == 0 for w in world)))
        return [SkeletonRecord(seg, self.fps, self.skeleton, label, subject, take, str(path), info)]

    def read_bodies(self, path: Path) -> List[SkeletonRecord]:
        """Every person of one file, a record each (see :meth:`SkeletonSource.read_bodies`),
        followed through the frames by :func:`haul.data.bodies.track_bodies`; ``meta`` that of
        :meth:`SkeletonSource.clean_span` plus ``multi_skeleton_frames`` and ``empty_frames`` (of
        the file), ``body`` and ``bodies`` (the people seen in the file)."""
        path = Path(path)
        label, subject, take = self.parse_name(path)
        world, first_lines = self.parse(path, with_lines=True)
        cands = [_candidates(w) for w in world]
        ids = track_bodies([w[c, :, :3] for w, c in zip(world, cands)], self.fps)
        n_bodies = int(ids.max()) + 1 if ids.size else 0
        out: List[SkeletonRecord] = []
        for b in range(n_bodies):
            pos = np.zeros((len(world), N_JOINTS, 3))
            row = np.zeros(len(world), dtype=int)  # the skeleton of the frame that is the person's
            valid = np.zeros(len(world), dtype=bool)
            for t, k in zip(*np.nonzero(ids == b)):
                pos[t], row[t], valid[t] = world[t][cands[t][k], :, :3], cands[t][k], True
            pos = _to_canonical(pos)
            seg, info = self.clean_span(pos, path=f"{path} (body {b + 1})", file=path, valid=valid,
                                        line_of=lambda t, j: first_lines[t] + 2 * (N_JOINTS * row[t] + j))
            if seg is None:
                continue
            info.update(multi_skeleton_frames=int(sum(len(c) > 1 for c in cands)),
                        empty_frames=int(sum(len(c) == 0 for c in cands)), body=str(b + 1), bodies=n_bodies)
            out.append(SkeletonRecord(seg, self.fps, self.skeleton, label, subject, take, str(path), info))
        return out

    @staticmethod
    def parse(path: Path, *, with_lines: bool = False):
        """The real-world rows of every skeleton in every frame.

        Parameters
        ----------
        path : Path
        with_lines : bool
            Also return the 1-based line of every frame's first data row.

        Returns
        -------
        list of ndarray, length nFrames, each shape (K_t, 20, 4), float64
            ``x y z c`` per joint of the K_t skeletons of frame t, camera frame.
        first_lines : list of int, length nFrames
            Only with ``with_lines``.
        """
        path = Path(path)
        lines = _read_lines(path)
        n = len(lines)
        i = 0
        while i < n and not lines[i].strip():
            i += 1
        if i >= n:
            raise DataFormatError(path, 1, "empty file; expected a header '<nFrames> <nJoints>'")
        hdr = lines[i].split()
        if len(hdr) != 2:
            raise DataFormatError(path, i + 1, f"header {quote(lines[i].strip())}; expected '<nFrames> <nJoints>'")
        n_frames = _int_field(hdr[0], path, i + 1, "header '<nFrames> <nJoints>'")
        n_joints = _int_field(hdr[1], path, i + 1, "header '<nFrames> <nJoints>'")
        if n_joints != N_JOINTS:
            raise DataFormatError(path, i + 1, f"header says {n_joints} joints; expected {N_JOINTS}")
        if n_frames < 0:
            raise DataFormatError(path, i + 1, f"header says {n_frames} frames; expected a count >= 0")
        i += 1
        per_skel = 2 * N_JOINTS
        blocks: List[Tuple[int, int]] = []  # (first data line index, number of rows)
        for f in range(n_frames):
            while i < n and not lines[i].strip():
                i += 1
            if i >= n:
                raise DataFormatError(
                    path, n, f"file ends after {f} frames; header count mismatch, expected {n_frames} frames"
                )
            toks = lines[i].split()
            if len(toks) != 1:
                raise DataFormatError(
                    path, i + 1, f"found {len(toks)} values at the start of frame {f + 1}; expected one row count "
                    f"(0, 40 or 80), or the header count ({n_frames} frames) is wrong"
                )
            rows = _int_field(toks[0], path, i + 1, f"row count of frame {f + 1}")
            if rows < 0 or rows % per_skel:
                raise DataFormatError(path, i + 1, f"row count {rows}; expected a multiple of {per_skel} (0, 40, 80)")
            if i + 1 + rows > n:
                raise DataFormatError(
                    path, i + 1, f"truncated frame block: frame {f + 1} announces {rows} rows but only "
                    f"{n - i - 1} lines follow; expected {rows}"
                )
            blocks.append((i + 1, rows))
            i += 1 + rows
        rest = [k for k in range(i, n) if lines[k].strip()]
        if rest:
            raise DataFormatError(
                path, rest[0] + 1, f"data after the last of the {n_frames} frames the header announces; "
                "header count mismatch, expected end of file"
            )
        data_idx = [k for lo, rows in blocks for k in range(lo, lo + rows)]
        arr = _numeric_rows([lines[k] for k in data_idx], [k + 1 for k in data_idx], 4, path, "x y z c / u v depth c")
        out: List[np.ndarray] = []
        at = 0
        for _, rows in blocks:
            blk = arr[at : at + rows].reshape(rows // per_skel, N_JOINTS, 2, 4)
            out.append(blk[:, :, 0, :])
            at += rows
        if with_lines:
            return out, [lo + 1 for lo, _ in blocks]
        return out


# ------------------------------------------------------------------------------------------------
# MSR Action3D
# ------------------------------------------------------------------------------------------------
_MSR_ACTION3D_NAME = re.compile(r"^a(\d+)_s(\d+)_e(\d+)_skeleton3D$", re.IGNORECASE)


class MsrAction3DSource(SkeletonSource):
    """MSR Action3D skeletons (Li, Zhang & Liu, CVPR-W 2010), 20 joints in the dataset's order, 15 fps.

    Files ``aXX_sYY_eZZ_skeleton3D.txt`` (action 1..20, subject 1..10, repetition 1..3) without
    header: 20 rows ``x y z c`` (metres, Kinect camera frame) per frame, in MSR Action3D's own
    joint order (skeleton ``msr_action3d20``).  All-zero frames are missing and interpolated
    (or cut) by :meth:`~haul.data.sources.base.SkeletonSource.clean`; the all-zero file
    ``a13_s09_e02`` is dropped with a warning.  Sequences are short (13..196 frames at 15 fps):
    with the default ``min_frames=15`` six files are dropped (a07_s04_e01, a13_s02_e02,
    a13_s06_e02, a13_s09_e02, a18_s03_e02, a20_s06_e01); ``min_frames=8`` keeps all but the
    all-zero one.

    Records: ``positions`` (T, 20, 3) canonical frame, label e.g. ``"high_arm_wave"``,
    subject ``str(int(YY))``, take ``str(int(ZZ))``, ``meta`` the gap info plus ``action``
    (the number XX).  :data:`MSR_ACTION3D_SUBSETS` lists the AS1/AS2/AS3 labels.
    """

    name = "msr_action3d"
    description = (
        "MSR Action3D skeleton files aXX_sYY_eZZ_skeleton3D.txt (a01..a20; no header, 20 lines "
        "'x y z c' per frame), in any subfolder"
    )
    fps = 15.0
    skeleton = "msr_action3d20"
    subsets = MSR_ACTION3D_SUBSETS

    def list_files(self) -> List[Path]:
        """``*_skeleton3D.txt`` files under the root, sorted (the screen-space ``*_skeleton.txt`` are not read)."""
        root = self.check_root()
        return [p for p in sorted_glob(root, ["*_skeleton3D.txt", "*_skeleton3d.txt"]) if _MSR_ACTION3D_NAME.match(p.stem)]

    @staticmethod
    def parse_name(path: Path) -> Tuple[str, str, str]:
        """``(label, subject, take)`` from ``aXX_sYY_eZZ_skeleton3D.txt``."""
        path = Path(path)
        m = _MSR_ACTION3D_NAME.match(path.stem)
        if not m:
            raise DataFormatError(path, None, "file name does not match; expected aXX_sYY_eZZ_skeleton3D.txt")
        a, s, e = (int(g) for g in m.groups())
        if not 1 <= a <= len(MSR_ACTION3D_ACTIONS):
            raise DataFormatError(path, None, f"action a{a:02d} in the file name; expected a01..a{len(MSR_ACTION3D_ACTIONS)}")
        return MSR_ACTION3D_ACTIONS[a - 1], str(s), str(e)

    @staticmethod
    def parse(path: Path) -> np.ndarray:
        """The raw file as frames.

        Returns
        -------
        ndarray, shape (T, 20, 4), float64
            ``x y z c`` per joint, camera frame, MSR Action3D joint order.

        Raises
        ------
        DataFormatError
            Wrong column count, non-numeric value, or a row count that is not a multiple of 20.
        """
        path = Path(path)
        lines = _read_lines(path)
        idx = [k for k, line in enumerate(lines) if line.strip()]
        if not idx:
            raise DataFormatError(path, 1, f"empty file; expected {N_JOINTS} rows 'x y z c' per frame")
        if len(idx) % N_JOINTS:
            start = idx[(len(idx) // N_JOINTS) * N_JOINTS]
            raise DataFormatError(
                path, start + 1, f"{len(idx)} joint rows, not a multiple of {N_JOINTS}: the last frame, starting "
                f"here, is truncated; expected {N_JOINTS} rows 'x y z c' per frame"
            )
        arr = _numeric_rows([lines[k] for k in idx], [k + 1 for k in idx], 4, path, "x y z c")
        return arr.reshape(-1, N_JOINTS, 4)

    @staticmethod
    def row_lines(path: Path) -> List[int]:
        """1-based line numbers of the joint rows of ``path`` (non-blank lines), for error messages."""
        return [k + 1 for k, line in enumerate(_read_lines(Path(path))) if line.strip()]

    def read_file(self, path: Path) -> List[SkeletonRecord]:
        """One record per file (none if too short after gap filling)."""
        path = Path(path)
        label, subject, take = self.parse_name(path)
        raw = self.parse(path)
        pos = _to_canonical(raw[..., :3])
        seg, info = self.clean(pos, path=path, line_of=lambda t, j: self.row_lines(path)[t * N_JOINTS + j])
        if seg is None:
            return []
        info["action"] = MSR_ACTION3D_ACTIONS.index(label) + 1
        return [SkeletonRecord(seg, self.fps, self.skeleton, label, subject, take, str(path), info)]


# ------------------------------------------------------------------------------------------------
# UTKinect-Action3D
# ------------------------------------------------------------------------------------------------
_UT_JOINTS_NAME = re.compile(r"^joints_s(\d+)_e(\d+)$", re.IGNORECASE)
_UT_SEQ_LINE = re.compile(r"^s(\d+)_e(\d+)$", re.IGNORECASE | re.ASCII)
_UT_ACTION_LINE = re.compile(r"^([A-Za-z_]\w*)\s*:\s*(\S+)\s+(\S+)$")
#: Largest frame id accepted (about 92 hours of video at 30 fps).
UT_MAX_FRAME_ID = 10_000_000
#: Longest segment after resampling, frames (an hour at 30 Hz).
UT_MAX_SEGMENT = 108_000

#: One labelled segment: (action, start frame id or None for NaN, end frame id or None, line number).
Segment = Tuple[str, Optional[int], Optional[int], int]


def _ut_bound(tok: str, action: str, path: Path, num: int) -> Optional[int]:
    """A segment bound: a frame id 0..UT_MAX_FRAME_ID, or None for ``NaN``."""
    if tok.lower() == "nan":
        return None
    if not re.fullmatch(r"\+?[0-9]{1,8}", tok) or int(tok) > UT_MAX_FRAME_ID:
        raise DataFormatError(
            path, num, f"bound {quote(tok)} of {quote(action)}; expected an integer frame id 0..{UT_MAX_FRAME_ID} or NaN"
        )
    return int(tok)


def _ut_action_line(line: str, path: Path, num: int) -> Tuple[str, Optional[int], Optional[int]]:
    """``(action, start, end)`` of a line ``action: start end``."""
    m = _UT_ACTION_LINE.match(line)
    if not m:
        raise DataFormatError(
            path, num, f"bad label line {quote(line)}; expected 'sXX_eYY' or 'action: startFrameId endFrameId'"
        )
    action, lo_s, hi_s = m.groups()
    lo, hi = _ut_bound(lo_s, action, path, num), _ut_bound(hi_s, action, path, num)
    if lo is not None and hi is not None and lo > hi:
        raise DataFormatError(
            path, num, f"segment {quote(action)} starts at frame {lo} after its end {hi}; expected start <= end"
        )
    return action, lo, hi


def parse_utkinect_labels(path: Path) -> Dict[Tuple[int, int], List[Segment]]:
    """Read UTKinect's ``actionLabel.txt``.

    Blocks of a line ``sXX_eYY`` followed by lines ``action: startFrameId endFrameId``
    (inclusive frame ids; a bound may be ``NaN``).  Blank lines and trailing spaces are ignored.

    Returns
    -------
    dict
        ``(subject, episode)`` -> list of ``(action, start, end, line)``; ``start``/``end`` are
        None where the file says NaN.

    Raises
    ------
    DataFormatError
        An empty file, a line that is neither form, a bound that is not an integer frame id,
        ``start > end``, an action line before the first ``sXX_eYY`` line, or a repeated
        sequence or action.
    """
    path = Path(path)
    lines = _read_lines(path)
    out: Dict[Tuple[int, int], List[Segment]] = {}
    cur: Optional[Tuple[int, int]] = None
    for num, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line:
            continue
        m = _UT_SEQ_LINE.match(line)
        if m and len(line) <= 16:
            cur = (int(m.group(1)), int(m.group(2)))
            if cur in out:
                raise DataFormatError(path, num, f"sequence {quote(line)} appears twice; expected one block per sequence")
            out[cur] = []
            continue
        action, lo, hi = _ut_action_line(line, path, num)
        if cur is None:
            raise DataFormatError(path, num, f"label line {quote(line)} before any sequence line; expected 'sXX_eYY' first")
        if any(seg[0] == action for seg in out[cur]):
            raise DataFormatError(
                path, num, f"action {quote(action)} appears twice in s{cur[0]:02d}_e{cur[1]:02d}; expected once"
            )
        out[cur].append((action, lo, hi, num))
    if not any(out.values()):
        raise DataFormatError(
            path, max(len(lines), 1), "no labelled segment in the file; expected blocks of 'sXX_eYY' then 'action: start end' lines"
        )
    return out


class UTKinectSource(SkeletonSource):
    """UTKinect-Action3D skeletons (Xia, Chen & Aggarwal, CVPR-W 2012), 20 Kinect SDK joints.

    Files ``joints_sXX_eYY.txt``: one line per tracked frame ``frameId x1 y1 z1 ... x20 y20 z20``
    (61 columns, metres, Kinect camera frame); frame ids count video frames (30 per second) and
    skip the frames in which the skeleton was not tracked; a repeated frame id keeps its first
    line.  ``actionLabel.txt`` in the root labels inclusive frame-id ranges per sequence (see
    :func:`parse_utkinect_labels`); each labelled segment is one record, a segment with a NaN
    bound is skipped with a warning.

    The frame ids are the time axis.  A segment is kept when it holds at least ``min_frames``
    usable skeleton frames (default 3, ``dataset.min_frames``); by default it is then resampled
    by linear interpolation onto an even grid at ``resample_fps`` (30 Hz: one frame per video
    frame id), so uneven tracking is accounted for and every record is evenly spaced.  With
    ``resample_fps: null`` the tracked frames are kept as they are and the record carries their
    times (``times``, seconds from the first, from the ids).  Gaps between tracked frames are
    interpolated whatever their length (``max_gap`` is not used).

    Records: ``positions`` (T, 20, 3) canonical frame, skeleton ``kinect20``, label as in the
    label file (``"sitDown"``), subject ``str(int(XX))``, take ``str(int(YY))``; ``meta`` holds
    ``segment`` = (start, end) frame ids, ``sequence`` (``"s01_e01"``), ``frame_ids`` (the
    tracked ids used), ``skeleton_frames``, ``missing_frames`` (unusable tracked frames) and
    ``duplicate_frame_ids`` (lines dropped from the whole file).

    Parameters
    ----------
    labels : str or Path, optional (``dataset.options.labels``)
        Label file; by default ``actionLabel.txt`` in the root (or beside the joint files).
    id_fps : float (``dataset.options.id_fps``)
        Frame ids per second (30).
    resample_fps : float or None (``dataset.options.resample_fps``)
        Rate of the even grid records are resampled to; None keeps the tracked frames.
    """

    name = "utkinect"
    description = (
        "UTKinect-Action3D joint files joints_sXX_eYY.txt (lines 'frameId x1 y1 z1 ... x20 y20 z20') "
        "in any subfolder, and actionLabel.txt in the root"
    )
    fps = 30.0
    skeleton = "kinect20"
    label_file = "actionLabel.txt"

    def __init__(self, root=None, *, min_frames: int = 3, id_fps: float = 30.0, resample_fps: Optional[float] = 30.0,
                 labels=None, **kwargs) -> None:
        super().__init__(root, min_frames=min_frames, labels=labels, **kwargs)
        for key, val in (("id_fps", id_fps), ("resample_fps", resample_fps)):
            if val is None and key == "resample_fps":
                continue
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not (np.isfinite(val) and val > 0):
                raise ConfigError(f"dataset.options.{key}", f"{val!r}; expected a positive number of frames per second")
        self.id_fps = float(id_fps)
        self.resample_fps = None if resample_fps is None else float(resample_fps)
        self._labels: Dict[Path, Dict[Tuple[int, int], List[Segment]]] = {}

    def list_files(self) -> List[Path]:
        """``joints_sXX_eYY.txt`` files under the root, sorted."""
        root = self.check_root()
        return [p for p in sorted_glob(root, ["joints_*.txt"]) if _UT_JOINTS_NAME.match(p.stem)]

    def labels_path(self, path: Path) -> Path:
        """The label file that applies to joint file ``path``."""
        opt = self.options.get("labels")
        if opt:
            p = Path(opt).expanduser()
            if not p.is_absolute() and self.root is not None:
                p = self.root / p
            cands = [p]
        else:
            cands = [self.root / self.label_file] if self.root is not None else []
            cands += [d / self.label_file for d in (path.parent, path.parent.parent)]
        for c in cands:
            if c.is_file():
                return c
        raise DatasetRootError(
            f"dataset '{self.name}': no label file for {path} (looked for {', '.join(map(str, cands))}); "
            f"expected {self.description}"
        )

    def labels(self, path: Path) -> Dict[Tuple[int, int], List[Segment]]:
        """Parsed label file for joint file ``path`` (cached)."""
        lp = self.labels_path(path)
        if lp not in self._labels:
            self._labels[lp] = parse_utkinect_labels(lp)
        return self._labels[lp]

    @staticmethod
    def parse(path: Path, *, with_lines: bool = False):
        """Frame ids and positions of a joint file, first occurrence of each frame id, by id.

        Returns
        -------
        frame_ids : ndarray of int64, shape (T,)
            Increasing, unique, within 0..UT_MAX_FRAME_ID.
        positions : ndarray, shape (T, 20, 3), float64
            Camera frame, Kinect SDK joint order.
        n_duplicates : int
            Lines dropped because their frame id had appeared before.
        line_numbers : ndarray of int, shape (T,)
            1-based line of every kept frame; only with ``with_lines``.

        Raises
        ------
        DataFormatError
            An empty file, a wrong column count, a non-numeric value, or a frame id that is not
            an integer in 0..UT_MAX_FRAME_ID.
        """
        path = Path(path)
        lines = _read_lines(path)
        idx = [k for k, line in enumerate(lines) if line.strip()]
        if not idx:
            raise DataFormatError(path, 1, "empty file; expected lines 'frameId x1 y1 z1 ... x20 y20 z20'")
        arr = _numeric_rows(
            [lines[k] for k in idx], [k + 1 for k in idx], 1 + 3 * N_JOINTS, path, "frameId x1 y1 z1 ... x20 y20 z20"
        )
        ids = arr[:, 0]
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero(~((ids >= 0) & (ids <= UT_MAX_FRAME_ID) & (ids == np.round(ids))))
        if len(bad):
            k = idx[int(bad[0])]
            raise DataFormatError(
                path, k + 1, f"frame id {quote(lines[k].split()[0])}; expected an integer 0..{UT_MAX_FRAME_ID}"
            )
        ids = ids.astype(np.int64)
        _, first = np.unique(ids, return_index=True)  # sorted by id, first occurrence of each
        out = (ids[first], arr[first, 1:].reshape(-1, N_JOINTS, 3), int(len(ids) - len(first)))
        if with_lines:
            return out + (np.asarray(idx)[first] + 1,)
        return out

    def read_file(self, path: Path) -> List[SkeletonRecord]:
        """One record per labelled segment of the sequence (NaN-bounded or too-short segments skipped)."""
        path = Path(path)
        m = _UT_JOINTS_NAME.match(path.stem)
        if not m:
            raise DataFormatError(path, None, "file name does not match; expected joints_sXX_eYY.txt")
        key = (int(m.group(1)), int(m.group(2)))
        seq = f"s{key[0]:02d}_e{key[1]:02d}"
        labels = self.labels(path)
        if key not in labels:
            log.warning("%s: no block '%s' in %s; sequence skipped", path, seq, self.labels_path(path))
            return []
        ids, pos, n_dup, line_nos = self.parse(path, with_lines=True)
        pos = _to_canonical(pos)
        check_bound(pos, path=path, max_coord=self.max_coord, line_of=lambda t, j: int(line_nos[t]))
        out: List[SkeletonRecord] = []
        for action, lo, hi, line in labels[key]:
            if lo is None or hi is None:
                log.warning(
                    "%s:%d: segment '%s' of %s has a NaN bound; skipped", self.labels_path(path), line, action, seq
                )
                continue
            rec = self._segment(path, ids, pos, (action, lo, hi, line), key)
            if rec is not None:
                rec.meta["duplicate_frame_ids"] = n_dup
                out.append(rec)
        return out

    def _segment(self, path: Path, ids: np.ndarray, pos: np.ndarray, seg: Tuple[str, int, int, int],
                 key: Tuple[int, int]) -> Optional[SkeletonRecord]:
        """The record of one labelled segment, or None (with a warning) when too few frames are usable."""
        action, lo, hi, line = seg
        name = f"{path} [{action} {lo}-{hi}]"
        mask = (ids >= lo) & (ids <= hi)
        seg_ids, seg_pos = ids[mask], pos[mask]
        valid = frame_validity(seg_pos)
        n_ok = int(valid.sum())
        if n_ok < max(self.min_frames, 1):
            log.warning(
                "%s: dropped, %d usable skeleton frames of %d tracked in the segment; at least %d needed",
                name, n_ok, len(seg_ids), self.min_frames,
            )
            self.dropped.append(name)
            return None
        seg_ids, seg_pos = seg_ids[valid], seg_pos[valid]
        meta = {
            "segment": (lo, hi), "sequence": f"s{key[0]:02d}_e{key[1]:02d}", "frame_ids": seg_ids.tolist(),
            "skeleton_frames": n_ok, "missing_frames": int(len(valid) - n_ok),
        }
        common = dict(skeleton=self.skeleton, label=action, subject=str(key[0]), take=str(key[1]), path=str(path))
        if self.resample_fps is None:
            times = (seg_ids - seg_ids[0]) / self.id_fps
            return SkeletonRecord(seg_pos.astype(np.float32), self.id_fps, meta=meta, times=times, **common)
        step = self.id_fps / self.resample_fps
        if (seg_ids[-1] - seg_ids[0]) / step > UT_MAX_SEGMENT:
            raise DataFormatError(
                self.labels_path(path), line, f"segment {quote(action)} of {meta['sequence']} spans frame ids "
                f"{seg_ids[0]}..{seg_ids[-1]} of {path.name}; expected at most {UT_MAX_SEGMENT} resampled frames"
            )
        res = resample_even(seg_ids.astype(np.float64), seg_pos, step)
        meta["filled_frames"] = int(len(res) - n_ok) if len(res) > n_ok else 0
        return SkeletonRecord(res.astype(np.float32), self.resample_fps, meta=meta, **common)


def register(reg) -> None:
    """Add the Kinect-family sources to ``reg.sources``."""
    reg.sources.add("msr", MsrDailySource)
    reg.sources.add("msr_action3d", MsrAction3DSource)
    reg.sources.add("utkinect", UTKinectSource)
