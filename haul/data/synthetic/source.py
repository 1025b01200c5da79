"""The synthetic generator: the source."""
from __future__ import annotations

from typing import List, Optional, Sequence

from tqdm.auto import tqdm

from haul.data.record import SkeletonRecord
from haul.data.sources.base import SkeletonSource
from haul.errors import ConfigError
from haul.data.synthetic.constants import LAYOUTS
from haul.data.synthetic.activities import ACTIVITIES, ACTIVITY_SPECS
from haul.data.synthetic.instance import _check, _record, parse_virtual_path, virtual_path


class SyntheticSource(SkeletonSource):
    """The embedded synthetic dataset: every activity by every subject, ``n_reps`` times.

    Parameters
    ----------
    root : ignored
        The data is generated; no folder is read.
    layout : {"kinect20", "mocap31"}
        Skeleton model of the records.
    n_subjects : int
        Subjects ``"1"`` .. ``"n_subjects"``.
    n_reps : int
        Takes ``"1"`` .. ``"n_reps"`` per subject and activity.
    fps : float
        Frame rate in Hz.
    noise : float, optional
        Sensor noise in metres per coordinate (layout default when None).
    drop_rate : float, optional
        Fraction of dropped frames (layout default when None: 0.02 Kinect, 0 MoCap).
    seed : int
        Dataset seed: the same options always give identical data.
    variability : float
        How differently subjects and takes perform an activity (see :func:`generate`).
    classes : sequence of str, optional
        Subset of :data:`ACTIVITIES` (all when None).
    **kwargs
        ``min_frames``, ``max_gap``, ``progress`` of :class:`SkeletonSource`.
    """

    name = "synthetic"
    description = "nothing: the synthetic dataset is generated (options layout, n_subjects, n_reps, seed)"
    needs_root = False

    def __init__(
        self,
        root=None,
        *,
        layout: str = "kinect20",
        n_subjects: int = 6,
        n_reps: int = 5,
        fps: float = 30.0,
        noise: Optional[float] = None,
        drop_rate: Optional[float] = None,
        seed: int = 0,
        variability: float = 1.0,
        classes: Optional[Sequence[str]] = None,
        **kwargs,
    ) -> None:
        super().__init__(root, **kwargs)
        key = "dataset.options"
        if layout not in LAYOUTS:
            raise ConfigError(f"{key}.layout", f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
        if int(n_subjects) < 1 or int(n_reps) < 1:
            raise ConfigError(f"{key}.n_subjects", f"n_subjects and n_reps must be >= 1, got {n_subjects}, {n_reps}")
        if float(fps) <= 0:
            raise ConfigError(f"{key}.fps", f"must be positive, got {fps}")
        if noise is not None and float(noise) < 0:
            raise ConfigError(f"{key}.noise", f"must be >= 0, got {noise}")
        if drop_rate is not None and not 0.0 <= float(drop_rate) < 1.0:
            raise ConfigError(f"{key}.drop_rate", f"must be in [0, 1), got {drop_rate}")
        if float(variability) < 0:
            raise ConfigError(f"{key}.variability", f"must be >= 0, got {variability}")
        if isinstance(classes, str):
            classes = [classes]
        if classes is not None:
            unknown = [c for c in classes if c not in ACTIVITY_SPECS]
            if unknown:
                raise ConfigError(f"{key}.classes", f"unknown activities {unknown}; known: {', '.join(ACTIVITIES)}")
        self.layout = layout
        self.n_subjects = int(n_subjects)
        self.n_reps = int(n_reps)
        self.fps = float(fps)
        self.noise = None if noise is None else float(noise)
        self.drop_rate = None if drop_rate is None else float(drop_rate)
        self.seed = int(seed)
        self.variability = float(variability)
        self.classes = tuple(ACTIVITIES if classes is None else [c for c in ACTIVITIES if c in set(classes)])

    def list_files(self) -> List[str]:  # type: ignore[override]
        """Virtual paths of every instance, by activity, subject and take."""
        return [
            virtual_path(label, s, e, self.layout)
            for label in self.classes
            for s in range(1, self.n_subjects + 1)
            for e in range(1, self.n_reps + 1)
        ]

    def read_file(self, path) -> List[SkeletonRecord]:
        """The one instance a virtual path names (empty if gap filling dropped it)."""
        layout, label, subject, take = parse_virtual_path(path)
        try:
            _check(label, layout)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        rec = _record(label, subject, take, layout=layout, fps=self.fps, seed=self.seed, noise=self.noise,
                      drop_rate=self.drop_rate, variability=self.variability, clean=self.clean)
        return [] if rec is None else [rec]

    def load(self, files: Optional[Sequence] = None) -> List[SkeletonRecord]:
        """Generate every instance (or those of the given virtual paths), in path order."""
        files = self.list_files() if files is None else list(files)
        records: List[SkeletonRecord] = []
        for path in tqdm(files, desc=f"generating {self.name}", unit="take", disable=not self.progress, leave=False):
            records.extend(self.read_file(path))
        return records


def register(reg) -> None:
    """Add :class:`SyntheticSource` to ``reg.sources`` as ``synthetic``."""
    reg.sources.add("synthetic", SyntheticSource)
