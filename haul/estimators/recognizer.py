"""Action recognition as a scikit-learn classifier: skeleton sequences in, action labels out."""
from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Sequence

import numpy as np
from omegaconf import DictConfig, OmegaConf
from sklearn.base import BaseEstimator, ClassifierMixin

from haul.data.record import median_fps
from haul.estimators._config import APP_GROUPS, as_records, group_config
from haul.schema import ModeConfig, StreamConfig

GROUPS = ("skeleton", "features", "aligner", "encoder", "classifier")


class ActionRecognizer(ClassifierMixin, BaseEstimator):
    """Skeleton sequences → shared skeleton → features → one GMM per feature → SVM → label.

    The same pipeline as the app's ``labels`` stage, with the app's defaults (every keyword
    default comes from :mod:`haul.schema`), usable in scikit-learn (``clone``,
    ``cross_val_score``, ``GridSearchCV``).

    Parameters
    ----------
    features, encoder, classifier : str
        Registry names (``combined``/``limb_diff``; ``gmm`` or a plugin's; ``svm``).
    mode : {"individual", "batch"}
        ``batch`` groups the training instances of one subject (``groups``) and class.
    K : int, optional
        Size of each per-feature model (GMM components); ``None``: the encoder's default
        (:mod:`haul.schema`, e.g. 16 for ``fisher``, 10 for ``gmm``).
    groups_per_subject : int
        Groups per (subject, class) cell in batch mode.
    skeleton : str
        Layout of array inputs (a registered skeleton model: ``kinect20``, ``mocap31``, ``shared``);
        records carry their own.
    options : dict of str to dict, optional
        Further settings per config group, e.g. ``{"encoder": {"reg_covar": 1e-3},
        "classifier": {"C": 100.0}, "skeleton": {"body_frame": "none"}}``; ``{"mode":
        {"train_windows": [20, 30]}}`` trains on windows of the sequences too, for
        :meth:`online` (:meth:`haul.recognition.Recognizer.window_samples`).
    random_state : int
    dtype : {"float32", "float64"}
        Working dtype of the encoder.
    device : str
        ``cpu`` or ``cuda``.

    Attributes
    ----------
    classes_ : ndarray of str
    recognizer_ : haul.recognition.Recognizer
        The fitted pipeline (``predict_records``, ``payload``).
    """

    def __init__(self, *, features: str = APP_GROUPS["features"], encoder: str = APP_GROUPS["encoder"],
                 classifier: str = APP_GROUPS["classifier"], mode: str = APP_GROUPS["mode"], K: Optional[int] = None,
                 groups_per_subject: int = ModeConfig.groups_per_subject, skeleton: str = "kinect20",
                 options: Optional[Mapping[str, Mapping[str, Any]]] = None, random_state: int = 0,
                 dtype: str = "float32", device: str = "cpu") -> None:
        self.features = features
        self.encoder = encoder
        self.classifier = classifier
        self.mode = mode
        self.K = K
        self.groups_per_subject = groups_per_subject
        self.skeleton = skeleton
        self.options = options
        self.random_state = random_state
        self.dtype = dtype
        self.device = device

    @classmethod
    def from_config(cls, cfg: DictConfig, **params: Any) -> "ActionRecognizer":
        """The estimator the app's config describes (``cfg`` holds the groups of :meth:`config`)."""
        node = {g: OmegaConf.to_container(cfg[g], resolve=True) for g in (*GROUPS, "mode")}
        options = {g: {k: v for k, v in node[g].items() if k != "name"} for g in GROUPS if g != "encoder"}
        options["encoder"] = {k: v for k, v in node["encoder"].items() if k not in ("name", "K")}
        options["mode"] = {k: v for k, v in node["mode"].items() if k not in ("name", "groups_per_subject")}
        kw = dict(features=node["features"]["name"], encoder=node["encoder"]["name"],
                  classifier=node["classifier"]["name"], mode=node["mode"]["name"], K=int(node["encoder"]["K"]),
                  groups_per_subject=int(node["mode"].get("groups_per_subject", ModeConfig.groups_per_subject)),
                  options=options, random_state=int(cfg.seed), device=str(cfg.device))
        kw.update(params)
        return cls(**kw)

    def config(self) -> DictConfig:
        """The config groups this estimator runs with (the app's ``cfg`` subset)."""
        opts: Dict[str, Mapping] = dict(self.options or {})
        unknown = sorted(set(opts) - set(GROUPS) - {"mode"})
        if unknown:
            raise ValueError(f"options: unknown config groups {unknown}; expected some of {', '.join(GROUPS)}, mode")
        names = {"skeleton": APP_GROUPS["skeleton"], "features": self.features, "aligner": APP_GROUPS["aligner"],
                 "encoder": self.encoder, "classifier": self.classifier}
        cfg = {g: group_config(g, names[g], opts.get(g)) for g in GROUPS}
        if self.K is not None:
            cfg["encoder"]["K"] = int(self.K)
        cfg["mode"] = {**OmegaConf.to_container(OmegaConf.structured(ModeConfig)), "name": self.mode,
                       "groups_per_subject": int(self.groups_per_subject), **dict(opts.get("mode", {}))}
        cfg.update(seed=int(self.random_state), device=str(self.device))
        return OmegaConf.create(cfg)

    def make_recognizer(self):
        """An unfitted :class:`haul.recognition.Recognizer` (the app's label stage runs one) with these settings."""
        from haul.recognition import Recognizer
        from haul.registry import get_registries

        cfg = self.config()
        cfg.encoder.dtype = str(self.dtype)
        return Recognizer(cfg, get_registries())

    def fit(self, X: Sequence, y: Sequence[str], groups: Optional[Sequence] = None) -> "ActionRecognizer":
        """Fit on skeleton sequences.

        Parameters
        ----------
        X : sequence of SkeletonRecord, or of ndarray each shape (T_i, J, 3)
        y : sequence of str, length n
        groups : sequence, length n, optional
            Subject of each sequence: batch mode groups by it, and the classifier's grid search
            (``options={"classifier": {"grid_search": True}}``) splits by it.

        Returns
        -------
        self
        """
        y = [str(v) for v in y]
        records = as_records(X, self.skeleton, groups, y)
        if len(records) != len(y):
            raise ValueError(f"X has {len(records)} sequences and y {len(y)} labels")
        rec = self.make_recognizer()
        rec.fps_ = median_fps(records)
        xi = rec.preprocess(records)
        samples = rec.samples(xi, y, [r.subject for r in records])
        reps = rec.represent(samples, keep=True)
        rec.fit(reps, [s.label for s in samples], [s.subject for s in samples], samples)
        self.recognizer_ = rec
        self.classes_ = np.array(rec.classes_)
        return self

    def predict(self, X: Sequence) -> np.ndarray:
        """Label of each sequence (each on its own, also in batch mode).

        Parameters
        ----------
        X : sequence of SkeletonRecord, or of ndarray each shape (T_i, J, 3)

        Returns
        -------
        ndarray of str, shape (n,)
        """
        if not hasattr(self, "recognizer_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("ActionRecognizer is not fitted yet: call fit() first")
        return np.array(self.recognizer_.predict_records(as_records(X, self.skeleton)))

    def online(self, *, window: int = StreamConfig.window, hop: int = StreamConfig.hop,
               smooth: int = StreamConfig.smooth, skeleton: Optional[str] = None, fps: Optional[float] = StreamConfig.fps,
               max_gap: int = StreamConfig.max_gap, min_tracked: float = StreamConfig.min_tracked,
               switch: float = StreamConfig.switch, bodies: bool = StreamConfig.bodies,
               live_window: Optional[int] = StreamConfig.live_window, live_hop: int = StreamConfig.live_hop,
               live_switch: float = StreamConfig.live_switch, live_memory: Optional[int] = StreamConfig.live_memory,
               max_pause: Optional[float] = StreamConfig.max_pause, weight: str = StreamConfig.weight,
               live_lag: float = StreamConfig.live_lag, clock_restart: Optional[float] = StreamConfig.clock_restart):
        """A :class:`haul.stream.OnlineRecognizer` for a live stream of frames (the fast path of
        ``encoder=fisher classifier=linear_svm``, the defaults): ``push(frame)`` with a frame
        of shape (J, 3) returns the window it completes, if any.  With ``bodies``, a
        :class:`haul.stream.MultiBodyRecognizer` (``stream.bodies``): ``push(body_id, frame)``
        labels every person a sensor tracks apart.

        Parameters
        ----------
        window, hop, smooth : int
            As ``task=stream`` (``stream.window``, ``stream.hop``, ``stream.smooth``); the window
            and hop count frames at the training records' rate.
        skeleton : str, optional
            Skeleton model of the frames; default: this estimator's ``skeleton``.
        fps : float, optional
            Frame rate of the stream (``stream.fps``); each window is resampled to the rate of
            the training records.  None: the stream is at that rate, or its frames come with
            their times (``push(frame, t)``, put on that rate by them).
        max_gap, min_tracked
            As ``stream.max_gap``, ``stream.min_tracked``: untracked frames (NaN or all zero)
            are interpolated over gaps of at most ``max_gap`` frames, and a window with a usable
            run shorter than ``min_tracked`` of its frames is labelled ``"untracked"``.
        switch : float
            As ``stream.switch``: the seconds of a typical lead a change of class costs in
            ``frame_labels()`` (0: each frame its best class).
        weight : str
            As ``stream.weight``: how a window's scores count for its frames in
            ``frame_labels()``: ``flat``, ``tail`` (for a model fitted with ``options={"mode":
            {"train_transitions": [20]}}``, which names the action a window ends in) or ``triangle``.
        live_window, live_hop : int
            As ``stream.live_window``, ``stream.live_hop``: the shorter windows whose labels a
            live display shows (``live_label``, ``live_windows``); None: the windows above.
        live_switch : float
            As ``stream.live_switch``: the seconds of a typical lead a change of the live label
            costs (:class:`haul.stream.LiveSwitch`; 0: each live window's own best class).
        live_lag : float
            As ``stream.live_lag``: the seconds back of the frame ``lagged_label()`` names (0: the
            live window's own label).
        live_memory : int, optional
            As ``stream.live_memory``: the class scores of only this many last live windows are
            kept (``live_window_scores``; None: all).
        max_pause, clock_restart : float, optional
            As ``stream.max_pause``, ``stream.clock_restart``: a timestamped frame more than
            ``max_pause`` seconds after the last, or more than ``clock_restart`` before it, is the
            sensor's clock jumping or restarting, and the times follow on from the last
            (``clock_jumps``), not a pause filled with untracked frames or a refused frame.
        bodies : bool
            As ``stream.bodies``: a :class:`haul.stream.MultiBodyRecognizer`, one recognizer per
            body id (``push(body_id, frame)``), for a sensor that tracks several people; a body
            not seen for ``stream.body_timeout`` seconds of timestamped frames has left.
        """
        from haul.fast import FastRecognizer
        from haul.stream import MultiBodyRecognizer, OnlineRecognizer

        if not hasattr(self, "recognizer_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("ActionRecognizer is not fitted yet: call fit() first")
        fast = FastRecognizer.from_recognizer(self.recognizer_)
        return (MultiBodyRecognizer if bodies else OnlineRecognizer)(
            fast, skeleton or self.skeleton, window=window, hop=hop, smooth=smooth, fps=fps, max_gap=max_gap,
            min_tracked=min_tracked, switch=switch, live_window=live_window, live_hop=live_hop, live_switch=live_switch,
            live_memory=live_memory, max_pause=max_pause, weight=weight, live_lag=live_lag, clock_restart=clock_restart)
