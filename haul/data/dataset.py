"""A loaded dataset: records from a configured source, class subset, and subject splits."""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from omegaconf import DictConfig, OmegaConf

from haul.data.record import SkeletonRecord
from haul.errors import ConfigError
from haul.registry import Registries, RegistryError

log = logging.getLogger(__name__)


@dataclass
class Dataset:
    """Records of one dataset.

    Attributes
    ----------
    name : str
    records : list of SkeletonRecord
    """

    name: str
    records: List[SkeletonRecord]
    dropped: Tuple[str, ...] = ()

    @property
    def classes(self) -> List[str]:
        return sorted({r.label for r in self.records})

    @property
    def subjects(self) -> List[str]:
        return sorted({r.subject for r in self.records}, key=_natural)

    def subset(self, subjects: Optional[Iterable[str]] = None, classes: Optional[Iterable[str]] = None) -> "Dataset":
        subj = None if subjects is None else {str(s) for s in subjects}
        cls = None if classes is None else set(classes)
        recs = [r for r in self.records if (subj is None or r.subject in subj) and (cls is None or r.label in cls)]
        return Dataset(self.name, recs, self.dropped)

    def __len__(self) -> int:
        return len(self.records)


def _natural(s: str):
    return (0, int(s), "") if s.isascii() and s.isdigit() else (1, 0, s)


def make_source(dcfg: DictConfig, registries: Registries, *, progress: bool = True):
    """Instantiate the skeleton source named by ``dataset.source``."""
    try:
        cls = registries.sources.get(dcfg.source)
    except RegistryError as exc:
        raise ConfigError("dataset.source", str(exc)) from None
    options = OmegaConf.to_container(dcfg.options, resolve=True) if dcfg.options is not None else {}
    try:
        return cls(
            root=dcfg.root,
            min_frames=dcfg.min_frames,
            max_gap=dcfg.max_gap,
            max_coord=dcfg.get("max_coord", 10.0),
            progress=progress,
            **options,
        )
    except TypeError as exc:
        raise ConfigError("dataset.options", f"source '{dcfg.source}' rejected its options {options}: {exc}") from None


def expand_classes(names: Iterable[str], subsets: Optional[Dict[str, Sequence[str]]]) -> List[str]:
    """``dataset.classes`` with every name of one of the source's subsets (``subsets``, e.g. MSR
    Action3D's ``AS1``) replaced by its labels, in order, each label once."""
    out: List[str] = []
    for n in (str(c) for c in names):
        for label in (subsets or {}).get(n, [n]):
            if label not in out:
                out.append(str(label))
    return out


def load_dataset(dcfg: DictConfig, registries: Registries, *, progress: bool = True) -> Dataset:
    """Read every record of ``dataset`` and keep the classes named in ``dataset.classes`` (a
    subset's name, such as ``AS1`` of MSR Action3D, stands for its labels)."""
    source = make_source(dcfg, registries, progress=progress)
    ds = Dataset(str(dcfg.name), source.load(), tuple(source.dropped))
    if dcfg.classes:
        subsets = getattr(source, "subsets", None)
        wanted = expand_classes(dcfg.classes, subsets)
        unknown = sorted(set(wanted) - set(ds.classes))
        if unknown:
            raise ConfigError(
                "dataset.classes",
                f"unknown class(es) {unknown} in dataset '{ds.name}'; known: {', '.join(ds.classes)}"
                + (f"; or a subset: {', '.join(subsets)}" if subsets else ""),
            )
        ds = ds.subset(classes=wanted)
    return ds


def split(ds: Dataset, dcfg: DictConfig) -> Tuple[Dataset, Dataset]:
    """Train/test split by subject from ``dataset.train_subjects`` / ``dataset.test_subjects``.

    ``train_subjects: null`` means every subject not tested; ``test_subjects: null`` means every
    subject not trained on.  Test subjects that are absent from the data are reported, not fatal
    (the held-out HDM05 subjects are not shipped), but an empty training set is an error.
    """
    subjects = set(ds.subjects)
    train = [str(s) for s in dcfg.train_subjects] if dcfg.train_subjects is not None else None
    test = [str(s) for s in dcfg.test_subjects] if dcfg.test_subjects is not None else None
    if train is None and test is None:
        train, test = sorted(subjects), []
    elif train is None:
        train = sorted(subjects - set(test))
    elif test is None:
        test = sorted(subjects - set(train))
    overlap = set(train) & set(test)
    if overlap:
        raise ConfigError("dataset.test_subjects", f"subjects {sorted(overlap)} are in both train and test")
    missing = sorted((set(train) | set(test)) - subjects)
    if missing:
        log.warning("dataset %s: subjects %s are not in the data (present: %s)", ds.name, missing, ", ".join(ds.subjects))
    tr, te = ds.subset(subjects=train), ds.subset(subjects=test)
    if len(tr) == 0:
        raise ConfigError(
            "dataset.train_subjects",
            f"no training instance: subjects {train} not found; present: {', '.join(ds.subjects)}",
        )
    return tr, te

