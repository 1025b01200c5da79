"""Action-label learning (paper Sections III-B/C): samples per mode, GMM representations, SVM.

A *sample* is what one representation vector describes: one instance (``mode=individual``), or a
group of instances of the same subject and class, DTW-aligned and encoded together
(``mode=batch``, the paper's batch mode).  Representations of all samples are fitted in one
batched encoder call; the classifier is trained on the training samples only.
"""
from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from haul.sequences import pad_sequences
from haul.errors import ConfigError
from haul.registry import Registries
from haul.schema import ModeConfig

log = logging.getLogger(__name__)

MODES = ("individual", "batch")


@dataclass
class Sample:
    """Points of one representation.

    Attributes
    ----------
    xi : Tensor, shape (T, F, 3)
        Features of the sample's frames (concatenated aligned instances in batch mode).
    times : Tensor, shape (T,)
        Normalised time of every frame, in [0, 1].
    label, subject : str
    members : list of int
        Indices of the instances (records) it is built from.
    """

    xi: torch.Tensor
    times: torch.Tensor
    label: str
    subject: str
    members: List[int] = field(default_factory=list)


def _times(n: int, dtype=torch.float32) -> torch.Tensor:
    return torch.linspace(0.0, 1.0, n, dtype=dtype) if n > 1 else torch.zeros(1, dtype=dtype)


def individual_samples(xi: Sequence[torch.Tensor], labels: Sequence[str], subjects: Sequence[str],
                       index: Optional[Sequence[int]] = None) -> List[Sample]:
    """One sample per instance, time normalised over its own length."""
    index = range(len(xi)) if index is None else index
    return [Sample(xi[i], _times(xi[i].shape[0], xi[i].dtype), labels[i], subjects[i], [i]) for i in index]


def batch_samples(xi: Sequence[torch.Tensor], labels: Sequence[str], subjects: Sequence[str], aligner,
                  groups_per_subject: int, index: Optional[Sequence[int]] = None) -> List[Sample]:
    """The paper's batch mode: instances grouped by (subject, class), DTW-aligned, concatenated.

    Each (subject, class) cell is split, in take order, into ``groups_per_subject`` groups (fewer
    when it has fewer instances); the members of a group are aligned to their medoid and resampled
    to ``aligner.length`` frames, and their frames pooled with the common time axis.
    """
    if groups_per_subject < 1:
        raise ConfigError("mode.groups_per_subject", f"must be >= 1, got {groups_per_subject}")
    index = list(range(len(xi))) if index is None else list(index)
    cells: Dict[Tuple[str, str], List[int]] = defaultdict(list)
    for i in index:
        cells[(subjects[i], labels[i])].append(i)
    out: List[Sample] = []
    for (subject, label), members in sorted(cells.items()):
        for group in np.array_split(np.asarray(members), min(groups_per_subject, len(members))):
            seqs = [xi[i] for i in group]
            F = seqs[0].shape[1]
            aligned, times = aligner.align([s.reshape(s.shape[0], F * 3) for s in seqs])
            n, L = aligned.shape[:2]
            out.append(Sample(aligned.reshape(n * L, F, 3).to(seqs[0].dtype), times.reshape(n * L).to(seqs[0].dtype),
                              label, subject, [int(i) for i in group]))
    return out


def make_samples(mode: str, xi, labels, subjects, *, aligner=None, groups_per_subject: int = 2, index=None):
    """:func:`individual_samples` or :func:`batch_samples` by ``mode.name``."""
    if mode == "individual":
        return individual_samples(xi, labels, subjects, index)
    if mode == "batch":
        return batch_samples(xi, labels, subjects, aligner, groups_per_subject, index)
    raise ConfigError("mode", f"got {mode!r}; expected one of {', '.join(MODES)}")


def encode(encoder, samples: Sequence[Sample], parts: Optional[Sequence[str]] = None) -> np.ndarray:
    """Fit the encoder on every sample at once and return the representation vectors.

    Returns
    -------
    ndarray, shape (n_samples, R), float64
    """
    X, lengths = pad_sequences([s.xi for s in samples])
    times, _ = pad_sequences([s.times for s in samples])
    T = X.shape[1]
    # padding frames get time 1 and are masked by lengths anyway
    encoder.fit_many(X, lengths, times if T else None)
    rep = encoder.representation(parts) if parts is not None else encoder.representation()
    return rep.detach().cpu().double().numpy()


def confusion(y_true: Sequence[str], y_pred: Sequence[str], classes: Sequence[str]) -> np.ndarray:
    """Confusion counts, rows = truth, columns = prediction, in ``classes`` order."""
    idx = {c: i for i, c in enumerate(classes)}
    M = np.zeros((len(classes), len(classes)), dtype=np.int64)
    for t, p in zip(y_true, y_pred):
        M[idx[t], idx[p]] += 1
    return M


def scores(y_true: Sequence[str], y_pred: Sequence[str], classes: Sequence[str]) -> Dict:
    """``accuracy``, ``per_class_accuracy``, ``confusion`` (rows = truth) and ``class_names``."""
    M = confusion(y_true, y_pred, classes)
    support = M.sum(1)
    per = {c: (float(M[i, i] / support[i]) if support[i] else None) for i, c in enumerate(classes)}
    acc = float(np.trace(M) / max(M.sum(), 1))
    return {"accuracy": acc, "per_class_accuracy": per, "confusion": M.tolist(), "class_names": list(classes)}


class Recognizer:
    """Raw skeleton records to action labels, as configured (skeleton, features, aligner,
    encoder, classifier, mode).  Used by the main job, by ``task=classify`` and for timing.

    Parameters
    ----------
    cfg : DictConfig
        Holds at least ``skeleton``, ``features``, ``aligner``, ``encoder``, ``classifier``,
        ``mode``, ``seed`` and ``device``.
    registries : Registries
    """

    CONFIG_KEYS = ("skeleton", "features", "aligner", "encoder", "classifier", "mode", "seed", "device")

    def __init__(self, cfg: DictConfig, registries: Registries) -> None:
        self.cfg = OmegaConf.create({k: OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k])
                                     else cfg[k] for k in self.CONFIG_KEYS})
        self.registries = registries
        self.mode = str(self.cfg.mode.name)
        if self.mode not in MODES:
            raise ConfigError("mode", f"got {self.mode!r}; expected one of {', '.join(MODES)}")
        self.extractor = registries.features.create(self.cfg.features, "features", device=self.cfg.device)
        self.aligner = registries.aligners.create(self.cfg.aligner, "aligner", device=self.cfg.device)
        self.classifier = None
        self.classes_: List[str] = []
        self.encoder_ = None
        self.encoded_samples_: List[Dict] = []
        #: frame rate of the training records (Hz), set by whoever fits on records; None when unknown
        self.fps_: Optional[float] = None
        #: training windows :meth:`fit` added (``mode.train_windows``)
        self.n_window_samples_ = 0
        #: training windows across changes of action :meth:`fit` added (``mode.train_transitions``)
        self.n_transition_samples_ = 0

    def new_encoder(self):
        return self.registries.encoders.create(self.cfg.encoder, "encoder", random_state=int(self.cfg.seed),
                                               device=self.cfg.device)

    def preprocess(self, records) -> List[torch.Tensor]:
        """Shared skeleton, normalisation and features of every record: list of (T_i, F, 3)."""
        from haul.preprocess import features_of, shared_positions

        return features_of(self.extractor, shared_positions(records, self.registries, self.cfg.skeleton))

    def samples(self, xi, labels, subjects, index=None) -> List[Sample]:
        per = int(self.cfg.mode.get("groups_per_subject", ModeConfig.groups_per_subject))
        return make_samples(self.mode, xi, labels, subjects, aligner=self.aligner, groups_per_subject=per, index=index)

    @property
    def universal(self) -> bool:
        """Whether the encoder fits one universal model on training samples (``fit_universal``)."""
        name = str(self.cfg.encoder.name)
        return name in self.registries.encoders and hasattr(self.registries.encoders.get(name), "fit_universal")

    def represent(self, samples: Sequence[Sample], *, keep: bool = False, fit_on=None) -> np.ndarray:
        """Representation vectors, shape (n_samples, R); ``keep`` stores the fitted encoder
        (one model per sample and feature) and the samples' labels for :meth:`payload`.
        A universal encoder is fitted on ``samples[fit_on]`` (the training samples), or reused
        from :meth:`fit`'s stored one when ``fit_on`` is None."""
        from haul.universal import universal_encoder

        enc = universal_encoder(self, samples, fit_on) if self.universal else self.new_encoder()
        reps = encode(enc, samples)
        if keep:
            self.encoder_ = enc
            self.encoded_samples_ = [{"label": s.label, "subject": s.subject, "members": s.members} for s in samples]
        return reps

    def frames_of(self, samples: Sequence[Sample]) -> Tuple[List[np.ndarray], List[np.ndarray]]:
        """The fitted universal encoder's points of every frame of each sample, and their times,
        for a classifier with ``needs_frames`` (``classifier=fv_nbnn``).

        Returns
        -------
        points : list of ndarray, each shape (T_i, F D), float32
        times : list of ndarray, each shape (T_i,), float32
        """
        enc = self.encoder_
        if enc is None or not hasattr(enc, "universal_points"):
            raise ConfigError("classifier", f"classifier={self.cfg.classifier.name} needs the frame points of a "
                                            f"universal encoder (encoder=fisher); got encoder={self.cfg.encoder.name}")
        if not len(samples):
            return [], []
        X, lengths = pad_sequences([s.xi for s in samples])
        times, _ = pad_sequences([s.times for s in samples])
        with torch.inference_mode():
            pts = enc.universal_points(X, lengths, times)
        pts = pts.reshape(pts.shape[0], -1).cpu().numpy().astype(np.float32, copy=False)
        ends = np.cumsum(lengths.cpu().numpy())
        return (np.split(pts, ends[:-1]), [s.times.cpu().numpy().astype(np.float32) for s in samples])

    def _frames_kw(self, samples: Optional[Sequence[Sample]]) -> Dict:
        """``frames`` and ``times`` of ``samples`` when the classifier needs them, else nothing."""
        if not getattr(self.classifier, "needs_frames", False):
            return {}
        if samples is None:
            raise ConfigError("classifier", f"classifier={self.cfg.classifier.name} labels samples from their frames "
                                            "too: pass samples= with the representations")
        frames, times = self.frames_of(samples)
        return {"frames": frames, "times": times}

    def _window_lengths(self, key: str, what: str) -> List[int]:
        """The window lengths of ``mode.<key>`` ([] for none); made in individual mode only."""
        lengths = [int(L) for L in (self.cfg.mode.get(key) or [])]
        if lengths and self.mode != "individual":
            raise ConfigError(f"mode.{key}", f"{what} are made in individual mode only; got mode={self.mode}")
        return lengths

    def window_samples(self, samples: Sequence[Sample]) -> List[Sample]:
        """Windows of the training ``samples`` that :meth:`fit` adds (``mode.train_windows``).

        A window of ``L`` frames starts every ``mode.window_stride`` frames of each sample longer
        than ``L`` (its features, cut out), with its own normalised time and the sample's label,
        subject and members.  A stream's windows (``task=stream``) are parts of actions: a model
        trained on such parts too labels them better.

        Returns
        -------
        list of Sample, each ``xi`` of shape (L, F, 3); empty when ``mode.train_windows`` is.
        """
        lengths = self._window_lengths("train_windows", "windows of the training samples")
        if not lengths:
            return []
        stride = int(self.cfg.mode.get("window_stride", ModeConfig.window_stride))
        if min(lengths) < 2 or stride < 1:
            raise ConfigError("mode.train_windows" if min(lengths) < 2 else "mode.window_stride",
                              f"expected window lengths >= 2 frames and a stride >= 1; got {lengths}, stride {stride}")
        return [Sample(s.xi[s0:s0 + L], _times(L, s.xi.dtype), s.label, s.subject, list(s.members))
                for s in samples for L in lengths for s0 in range(0, s.xi.shape[0] - L, stride)]

    def transition_samples(self, samples: Sequence[Sample]) -> List[Sample]:
        """Windows across changes of action that :meth:`fit` adds (``mode.train_transitions``).

        Each subject's training ``samples`` are put in a random order (seeded by ``seed``), as
        the recordings of a stream follow one another, and for every two consecutive samples of
        different classes a window of ``L`` frames is cut from their features concatenated, every
        ``mode.transition_stride`` frames, that holds at least ``mode.transition_min`` of its
        frames (and fewer than all) in the second; it is a sample of the second's class, with its
        own normalised time.  A live window just after a person changes action holds the end of
        the action before: a model trained on such windows names the action they end in sooner.

        Returns
        -------
        list of Sample, each ``xi`` of shape (L, F, 3); empty when ``mode.train_transitions`` is.
        """
        mode = self.cfg.mode
        lengths = self._window_lengths("train_transitions", "windows across the training samples")
        if not lengths:
            return []
        stride = int(mode.get("transition_stride", ModeConfig.transition_stride))
        lo = float(mode.get("transition_min", ModeConfig.transition_min))
        if min(lengths) < 2 or stride < 1 or not 0.0 < lo < 1.0:
            key = "mode.train_transitions" if min(lengths) < 2 else "mode.transition_stride" if stride < 1 else "mode.transition_min"
            raise ConfigError(key, f"expected window lengths >= 2 frames, a stride >= 1 and a fraction in (0, 1); got "
                                   f"{lengths}, stride {stride}, fraction {lo}")
        rng = np.random.default_rng(int(self.cfg.seed))
        by_subject: Dict[str, List[Sample]] = {}
        for s in samples:
            by_subject.setdefault(s.subject, []).append(s)
        out = []
        for subject in sorted(by_subject):
            mine = by_subject[subject]
            order = [mine[i] for i in rng.permutation(len(mine))]
            for a, b in zip(order[:-1], order[1:]):
                if a.label == b.label:
                    continue
                xi = torch.cat([a.xi, b.xi])
                na, nb = a.xi.shape[0], b.xi.shape[0]
                for L in lengths:
                    for n_new in range(max(1, int(np.ceil(lo * L))), min(L, nb + 1), stride):
                        s0 = na + n_new - L
                        if s0 >= 0:
                            out.append(Sample(xi[s0:s0 + L], _times(L, xi.dtype), b.label, subject,
                                              list(a.members) + list(b.members)))
        return out

    def fit(self, reps: np.ndarray, labels: Sequence[str], groups: Optional[Sequence[str]] = None,
            samples: Optional[Sequence[Sample]] = None) -> "Recognizer":
        """Fit the classifier on the representations ``reps`` (n, R) of ``samples`` (needed by a
        classifier with ``needs_frames``, which labels from the samples' frames too, and by
        ``mode.train_windows`` and ``mode.train_transitions``: their :meth:`window_samples` and
        :meth:`transition_samples` are encoded, by the universal encoder :meth:`represent` fitted,
        and added to the training samples; ``n_window_samples_``, ``n_transition_samples_``)."""
        for key in ("train_windows", "train_transitions"):
            if samples is None and self.cfg.mode.get(key):
                raise ConfigError(f"mode.{key}", "the windows are cut from the training samples: pass samples= to fit")
        windows = [] if samples is None else self.window_samples(samples)
        transitions = [] if samples is None else self.transition_samples(samples)
        self.n_window_samples_, self.n_transition_samples_ = len(windows), len(transitions)
        windows = windows + transitions
        if windows:
            reps = np.concatenate([np.asarray(reps), self.represent(windows)])
            labels = list(labels) + [w.label for w in windows]
            groups = None if groups is None else list(groups) + [w.subject for w in windows]
            samples = list(samples) + windows
        self.classifier = self.registries.classifiers.create(self.cfg.classifier, "classifier",
                                                             random_state=int(self.cfg.seed))
        self.classifier.fit(reps, list(labels), groups=groups, **self._frames_kw(samples))
        self.classes_ = sorted(set(labels))
        return self

    def predict_reps(self, reps: np.ndarray, samples: Optional[Sequence[Sample]] = None) -> List[str]:
        """Labels of the representations ``reps`` (n, R) of ``samples`` (see :meth:`fit`)."""
        return [str(p) for p in self.classifier.predict(reps, **self._frames_kw(samples))]

    def predict_records(self, records) -> List[str]:
        """Label each raw record on its own (in batch mode: a group of one), at the training
        records' frame rate (:attr:`fps_`; a record at another rate is resampled to it)."""
        records = [r.at_fps(self.fps_) for r in records]
        xi = self.preprocess(records)
        n = len(records)
        samples = self.samples(xi, ["?"] * n, [f"#{i}" for i in range(n)])
        return self.predict_reps(self.represent(samples), samples)

    def payload(self) -> Dict:
        """What :func:`haul.model_io.save_model` stores (``fast``: :class:`haul.fast.FastRecognizer` data)."""
        from haul.fast import FastRecognizer

        return {"config": OmegaConf.to_container(self.cfg, resolve=True), "classifier": self.classifier,
                "classes": list(self.classes_), "encoder": str(self.cfg.encoder.name),
                # only a universal encoder (fisher) is needed again to label new data; per-sample
                # encoders (gmm) refit every new sample, so their training fits are not stored
                "encoder_state": self.encoder_.state_dict() if self.encoder_ is not None and self.universal else None,
                "encoded_samples": self.encoded_samples_, "fast": FastRecognizer.plain_or_none(self),
                "fps": self.fps_}

    @classmethod
    def from_payload(cls, payload: Dict, registries: Registries) -> "Recognizer":
        name = payload.get("encoder")
        if name not in registries.encoders:
            known = ", ".join(registries.encoders.names())
            raise ConfigError("model", f"the model was fitted with encoder {name!r}, which is not installed; known: {known}")
        rec = cls(OmegaConf.create(payload["config"]), registries)
        rec.classifier = payload["classifier"]
        rec.classes_ = list(payload["classes"])
        rec.fps_ = float(payload["fps"]) if payload.get("fps") else None
        if rec.universal and payload.get("encoder_state"):
            rec.encoder_ = registries.encoders.get(name).from_state_dict(payload["encoder_state"])
        return rec
