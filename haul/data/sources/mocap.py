"""The ``hdm05`` and ``cmu`` motion capture sources (Acclaim ASF/AMC pairs to ``mocap31`` records).

The file formats are read by :mod:`haul.data.formats.acclaim` (parsing and forward kinematics);
its public names are re-exported here for older imports.
"""
from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from haul.data.formats.acclaim import (  # noqa: F401  (re-exported)
    INCH, Y_UP_TO_Z_UP, AmcMotion, AsfBone, AsfRoot, AsfSkeleton, AsfUnits, axis_rotation, euler_matrix,
    forward_kinematics, parse_amc, parse_asf,
)
from haul.data.record import SkeletonRecord
from haul.data.sources.base import SkeletonSource, sorted_glob
from haul.errors import ConfigError, DataFormatError
from haul.skeleton.models import MOCAP31, MOCAP_PARENTS

log = logging.getLogger(__name__)

PathLike = Union[str, Path]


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
        with np.errstate(all="ignore"):  # NaN/inf values give NaN positions: missing frames
            positions = forward_kinematics(asf, motion)
        lines = motion.lines
        seg, info = self.clean(positions, path=amc, line_of=None if lines is None else (lambda t, j: int(lines[t])))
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
