"""Check the whole config before any data is loaded, and the few things only the data can tell.

:func:`validate_config` raises :class:`haul.errors.ConfigError` naming the first bad key.  It
checks the top-level keys, every component group against the registered component's signature
(unknown keys and types, so a plugin's plain YAML is checked like a structured schema), the
dataset's options against its source's accepted options, and the values each stage needs.
After loading, :func:`check_training_classes`, :func:`check_k_fits` and :func:`check_memory`
catch what depends on the data before anything large is allocated.
"""
from __future__ import annotations

import inspect
import logging
import os
import typing
from typing import Any, Dict, Iterable, List, Optional, Sequence

from omegaconf import DictConfig, OmegaConf

from haul.errors import ConfigError

log = logging.getLogger(__name__)

#: Group -> registry kind whose component the group's ``name`` picks.
COMPONENT_GROUPS = {"encoder": "encoders", "classifier": "classifiers", "features": "features",
                    "aligner": "aligners", "skeleton": "skeletons"}
#: Keyword arguments the app itself passes to components (not config keys).
_PASSED = {"self", "random_state", "dtype", "device", "progress", "root", "min_frames", "max_gap"}
#: Base classes whose ``**options`` only collect (sources) or reject (encoders) what subclasses pass on.
_SINKS = {"haul.data.sources.base.SkeletonSource", "haul.encoders.base.Encoder"}
#: Largest seed scikit-learn and numpy accept.
MAX_SEED = 2 ** 32 - 1
#: Tasks that read the dataset from ``dataset.root``.
LOADING_TASKS = ("run", "summary", "imitate")
TRAJECTORY_COVARIANCES = ("paper", "total")
PROTOCOLS = ("split", "loso")
MODES = ("individual", "batch")
#: Encoders whose K components (states) are fitted to each sample's frames (a DMP resamples them).
MIXTURE_ENCODERS = ("gmm", "hmm")


def dataset_chosen() -> bool:
    """Whether the command line chose a dataset (``+dataset=NAME``), rather than the default."""
    from haul.app import DATASET_DEFAULTED_ENV

    return os.environ.get(DATASET_DEFAULTED_ENV) != "1"


def _plain(node: Any) -> Any:
    return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _expect(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(key, msg)


def _int_at_least(cfg: Any, key: str, lo: int, what: str = "") -> None:
    v = OmegaConf.select(cfg, key)
    _expect(_is_int(v) and v >= lo, key, f"got {v!r}; expected an integer >= {lo}{what}")


def _one_of(cfg: Any, key: str, options: Sequence[str]) -> None:
    v = OmegaConf.select(cfg, key)
    _expect(v in options, key, f"got {v!r}; expected one of {', '.join(options)}")


# -- component signatures ---------------------------------------------------------------------
_TYPES = {"int": (_is_int, "an integer"), "float": (_is_num, "a number"), "bool": (lambda v: isinstance(v, bool), "true or false"),
          "str": (lambda v: isinstance(v, str), "a string")}


def _annotation_check(ann: Any):
    """(test, description) for simple annotations (int, float, bool, str, Optional[...]), else None."""
    text = ann if isinstance(ann, str) else getattr(ann, "__name__", None) or str(ann)
    text = text.replace("typing.", "").strip()
    optional = False
    for pre, post in (("Optional[", "]"),):
        if text.startswith(pre) and text.endswith(post):
            text, optional = text[len(pre):-len(post)], True
    parts = [p.strip() for p in text.split("|")]
    if "None" in parts:
        optional = True
        parts = [p for p in parts if p != "None"]
    if len(parts) != 1 or parts[0] not in _TYPES:
        return None
    test, desc = _TYPES[parts[0]]
    if optional:
        return (lambda v, t=test: v is None or t(v)), f"{desc} or null"
    return test, desc


def accepted_parameters(cls: Any) -> tuple:
    """(name -> Parameter of keywords a component accepts, accepts anything else too).

    Follows ``**kwargs`` that a subclass passes to its base, so options are the union along the MRO.
    """
    params: Dict[str, inspect.Parameter] = {}
    open_ended = True
    for klass in (cls.__mro__ if inspect.isclass(cls) else [cls]):
        init = klass.__init__ if inspect.isclass(klass) else klass
        if inspect.isclass(klass) and "__init__" not in vars(klass):
            continue
        if klass is object:
            break
        try:
            sig = inspect.signature(init)
        except (TypeError, ValueError):
            return params, True
        var_kw = False
        for p in sig.parameters.values():
            if p.kind is p.VAR_KEYWORD:
                var_kw = True
            elif p.kind is not p.VAR_POSITIONAL and p.name not in params:
                params[p.name] = p
        if not var_kw or f"{klass.__module__}.{klass.__qualname__}" in _SINKS:
            open_ended = False
            break
        if getattr(klass, "accepts_any_options", False):
            return params, True
    return params, open_ended


def check_component(group: str, node: Dict[str, Any], cls: Any, *, skip: Iterable[str] = ("name",)) -> None:
    """Keys of one config group against ``cls``'s signature: unknown keys and simple types."""
    params, open_ended = accepted_parameters(cls)
    hints: Dict[str, Any] = {}
    try:
        hints = typing.get_type_hints(cls.__init__ if inspect.isclass(cls) else cls)
    except Exception:  # unresolvable string annotations: fall back to the raw text
        pass
    known = sorted(k for k in params if k not in _PASSED)
    for key, value in node.items():
        if key in skip:
            continue
        if key not in params or key in _PASSED:
            if not open_ended:
                raise ConfigError(f"{group}.{key}", f"not an option of {group} '{node.get('name')}'; "
                                                    f"options: {', '.join(known) or 'none'}")
            continue
        chk = _annotation_check(hints.get(key, params[key].annotation))
        if chk is not None and not chk[0](value):
            raise ConfigError(f"{group}.{key}", f"got {value!r}; expected {chk[1]}")


# -- the whole config -------------------------------------------------------------------------
def validate_config(cfg: DictConfig, registries, *, task_names: Optional[Sequence[str]] = None) -> None:
    """Raise :class:`ConfigError` for the first key whose value cannot work; nothing is loaded.

    Parameters
    ----------
    cfg : DictConfig
        The composed app config.
    registries : haul.registry.Registries
    task_names : sequence of str, optional
        The known tasks (checked when given).
    """
    task = str(OmegaConf.select(cfg, "task.name"))
    if task_names is not None:
        _expect(task in task_names, "task", f"unknown task {task!r}; known: {', '.join(sorted(task_names))}")
    seed = cfg.seed
    _expect(_is_int(seed) and 0 <= seed <= MAX_SEED, "seed", f"got {seed!r}; expected an integer in [0, {MAX_SEED}]")
    _int_at_least(cfg, "threads", 1)
    dev = str(cfg.device)
    _expect(dev in ("cpu", "cuda") or dev.startswith("cuda:"), "device", f"got {dev!r}; expected cpu or cuda")
    if dev.startswith("cuda"):
        import torch

        _expect(torch.cuda.is_available(), "device", "cuda requested but no CUDA device is available; use device=cpu")
    if task == "list":
        return
    for group, kind in COMPONENT_GROUPS.items():
        node = _plain(cfg.get(group))
        if not isinstance(node, dict):
            continue
        name = node.get("name")
        if name is None:
            continue
        reg = registries[kind]
        _expect(name in reg, f"{group}.name", f"no {kind[:-1]} named {name!r}; known: {', '.join(reg.names()) or 'none'}")
        if group != "skeleton":
            check_component(group, node, reg.get(name))
    _check_stages(cfg, task)
    _check_dataset(cfg, registries, task)
    _check_model_file(cfg, task)


def _check_model_file(cfg: DictConfig, task: str) -> None:
    """``model=`` of task=classify / task=imitate: read safely now, so a bad file fails before any work."""
    from pathlib import Path

    model = cfg.get("model")
    if task == "classify":
        _expect(bool(model), "model", "task=classify needs model=PATH (a model.pt from a run folder)")
        _expect(bool(cfg.get("input")), "input", "task=classify needs input=FILE_OR_DIR (recordings to label)")
        _expect(Path(str(cfg.input)).exists(), "input", f"{cfg.input} does not exist")
        from haul.model_io import load_model

        load_model(Path(str(model)))
    elif task == "imitate" and model:
        from haul.imitation import TrajectoryLearner

        TrajectoryLearner.load(Path(str(model))).check_action(cfg.get("action"))


def _check_stages(cfg: DictConfig, task: str) -> None:
    _one_of(cfg, "mode.name", MODES)
    _int_at_least(cfg, "mode.groups_per_subject", 1)
    _int_at_least(cfg, "mode.window_stride", 1, " (frames between the training windows' starts)")
    for key, what in (("train_windows", "windows of the training samples"),
                      ("train_transitions", "windows across the training samples")):
        tw = OmegaConf.select(cfg, f"mode.{key}")
        _expect(tw is None or (OmegaConf.is_list(tw) and all(_is_int(L) and L >= 2 for L in tw)), f"mode.{key}",
                f"got {tw!r}; expected a list of window lengths, integers >= 2 (frames at the model's rate), or []")
        _expect(not tw or cfg.mode.name == "individual", f"mode.{key}",
                f"{what} are made in individual mode only; got mode={cfg.mode.name}")
    _int_at_least(cfg, "mode.transition_stride", 1, " (frames between the windows across changes of action)")
    lo = OmegaConf.select(cfg, "mode.transition_min")
    _expect(lo is None or (_is_num(lo) and 0 < lo < 1), "mode.transition_min",
            f"got {lo!r}; expected a fraction strictly between 0 and 1")
    _int_at_least(cfg, "encoder.K", 1)
    _int_at_least(cfg, "aligner.length", 2, " (frames of an aligned sequence)")
    w = OmegaConf.select(cfg, "aligner.window")
    _expect(w is None or (_is_int(w) and w >= 1), "aligner.window", f"got {w!r}; expected null or an integer >= 1")
    c = cfg.classifier
    if c.get("name") in ("linear_svm", "fv_nbnn"):
        _expect(_is_num(c.C) and c.C > 0, "classifier.C", f"got {c.C!r}; expected a number > 0")
    if c.get("name") == "fv_nbnn":
        _expect(_is_num(c.beta) and c.beta >= 0, "classifier.beta", f"got {c.beta!r}; expected a number >= 0")
        _expect(_is_num(c.time_scale) and c.time_scale >= 0, "classifier.time_scale",
                f"got {c.time_scale!r}; expected a number >= 0")
        for key in ("pca", "centers"):
            v = c.get(key)
            _expect(v is None or (_is_int(v) and v >= 1), f"classifier.{key}", f"got {v!r}; expected null or an integer >= 1")
        bad = [o for o in (c.context or []) if not _is_int(o)]
        _expect(not bad, "classifier.context", f"got {list(c.context)}; expected a list of integer frame offsets")
    if c.get("name") == "svm":
        _expect(_is_num(c.C) and c.C > 0, "classifier.C", f"got {c.C!r}; expected a number > 0")
        g = c.gamma
        ok = g in ("scale", "auto") or (_float_or_none(g) or 0) > 0
        _expect(ok, "classifier.gamma", f"got {g!r}; expected scale, auto or a number > 0")
        _expect(_is_num(c.gamma_factor) and c.gamma_factor > 0, "classifier.gamma_factor",
                f"got {c.gamma_factor!r}; expected a number > 0")
        bad = [v for v in (c.C_grid or []) if not (_is_num(v) and v > 0)]
        _expect(not bad, "classifier.C_grid", f"got {bad}; every C must be a number > 0")
    ks = OmegaConf.select(cfg, "task.bic_ks")
    if ks is not None:
        bad = [k for k in ks if not (_is_int(k) and k >= 1)]
        _expect(not bad and len(ks) > 0, "task.bic_ks", f"got {list(ks)}; expected a list of integers >= 1")
    t = cfg.trajectory
    if t.enabled or task == "imitate":
        _int_at_least(cfg, "trajectory.K", 1)
        _one_of(cfg, "trajectory.covariance", TRAJECTORY_COVARIANCES)
        _one_of(cfg, "trajectory.init", ("kmeans++", "time_bins"))
        _int_at_least(cfg, "trajectory.max_iter", 1)
        _expect(_is_num(t.reg_covar) and t.reg_covar >= 0, "trajectory.reg_covar", f"got {t.reg_covar!r}; expected a number >= 0")
        _expect(_is_num(t.tol) and t.tol > 0, "trajectory.tol", f"got {t.tol!r}; expected a number > 0")
        _int_at_least(cfg, "trajectory.curve_demos", 1)


def _float_or_none(v: Any) -> Optional[float]:
    try:
        return None if isinstance(v, bool) else float(v)
    except (TypeError, ValueError):
        return None


def _check_dataset(cfg: DictConfig, registries, task: str) -> None:
    d = cfg.dataset
    _int_at_least(cfg, "dataset.min_frames", 1)
    _int_at_least(cfg, "dataset.max_gap", 0)
    _one_of(cfg, "dataset.protocol", PROTOCOLS)
    if task == "classify" and not dataset_chosen():
        return  # the model names its own source
    reg = registries.sources
    _expect(d.source in reg, "dataset.source", f"no source named {d.source!r}; known: {', '.join(reg.names())}")
    cls = reg.get(d.source)
    options = _plain(d.options) or {}
    _expect(isinstance(options, dict), "dataset.options", f"got {options!r}; expected a mapping")
    params, open_ended = accepted_parameters(cls)
    accepted = sorted(k for k in params if k not in _PASSED)
    for key, value in options.items():
        if key not in accepted and not open_ended:
            raise ConfigError(f"dataset.options.{key}", f"not an option of source '{d.source}'; "
                                                        f"accepted: {', '.join(accepted) or 'none'}")
    if not getattr(cls, "needs_root", True) and d.root is not None:
        raise ConfigError("dataset.root", f"source '{d.source}' generates its data and reads no folder, but "
                                          f"dataset.root={d.root} was given; choose a dataset that reads files "
                                          "(+dataset=msr, hdm05, ...) or remove dataset.root")
    if task in LOADING_TASKS and getattr(cls, "needs_root", True):
        from pathlib import Path

        root = None if d.root is None else Path(str(d.root)).expanduser()
        if root is None or not root.is_dir():
            where = "not set" if root is None else f"'{root}' does not exist or is not a folder"
            desc = getattr(cls, "description", "") or "the dataset's files"
            raise ConfigError("dataset.root", f"dataset '{d.name}': {where}; expected {desc}; set it with dataset.root=PATH")
    action = cfg.get("action")
    if action is not None and task in ("run", "imitate") and not cfg.get("model"):
        known = _known_classes(cfg, cls)
        if known is not None:
            _expect(str(action) in known, "action", f"no class {action!r} in dataset '{d.name}'; known: {', '.join(sorted(known))}")


def _known_classes(cfg: DictConfig, cls: Any) -> Optional[List[str]]:
    """The classes a dataset can hold, when known without reading it (``dataset.classes``, synthetic)."""
    if cfg.dataset.classes:
        from haul.data.dataset import expand_classes

        return expand_classes(cfg.dataset.classes, getattr(cls, "subsets", None))
    names = getattr(cls, "known_classes", None)
    if callable(names):
        try:
            return list(names(_plain(cfg.dataset.options) or {}))
        except Exception:  # a source that cannot tell: check after loading
            return None
    if cfg.dataset.source == "synthetic":
        from haul.data.synthetic import ACTIVITIES

        opts = _plain(cfg.dataset.options) or {}
        return [str(c) for c in (opts.get("classes") or ACTIVITIES)]
    return None


# -- after loading ----------------------------------------------------------------------------
def check_training_classes(labels: Sequence[str], fold: str, subjects: Sequence[str]) -> None:
    """A classifier needs two classes in every training set."""
    classes = sorted(set(labels))
    if len(classes) < 2:
        raise ConfigError("dataset.train_subjects",
                          f"the training set of fold '{fold}' (subjects {', '.join(map(str, subjects)) or 'none'}) holds "
                          f"{len(labels)} sample(s) of {len(classes)} class(es) ({', '.join(classes) or 'none'}); "
                          "a classifier needs at least 2 classes: add subjects or data")


def check_k_fits(K: int, lengths: Sequence[int], key: str = "encoder.K") -> None:
    """Refuse more mixture components than the shortest sample has frames."""
    if lengths and K > min(lengths):
        raise ConfigError(key, f"K={K} is more than the {min(lengths)} frames of the shortest sample; "
                               f"use {key}<={min(lengths)} (or a dataset.min_frames of at least {K})")


def available_memory() -> Optional[int]:
    """Bytes of memory available now (``MemAvailable``), or None when unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(nbytes: float, what: str, key: str, *, fraction: float = 0.8) -> None:
    """Refuse a stage whose tensors (``nbytes``, an estimate) would not fit in memory."""
    avail = available_memory()
    if avail is not None and nbytes > fraction * avail:
        raise ConfigError(key, f"{what} would need about {nbytes / 2**30:.1f} GiB, more than the "
                               f"{avail / 2**30:.1f} GiB of memory available; lower {key}")


def encoder_bytes(K: int, n_samples: int, n_features: int, max_len: int, batch_size: Optional[int] = None,
                  itemsize: int = 4) -> float:
    """Working memory of the batched mixture fit: about ``models * T * (K + 16)`` values.

    ``models`` is ``n_samples * n_features``, or ``batch_size`` of them at a time.
    """
    models = n_samples * n_features
    if batch_size:
        models = min(models, int(batch_size))
    return float(models) * max_len * (K + 16) * itemsize * 3  # responsibilities, log-densities, scratch


def check_encoder_fits(cfg: DictConfig, samples) -> None:
    """:func:`check_k_fits` and :func:`check_memory` for the classification encoder's samples."""
    lengths = [int(s.xi.shape[0]) for s in samples]
    if not lengths:
        return
    K = int(cfg.encoder.K)
    F = int(samples[0].xi.shape[1])
    bs = cfg.encoder.get("batch_size") or (1024 if str(cfg.device) == "cpu" else 32768)
    check_memory(encoder_bytes(K, len(samples), F, max(lengths), bs), f"encoder.K={K} over {len(samples)} samples "
                 f"x {F} features x {max(lengths)} frames", "encoder.K")
    L = int(cfg.aligner.length)  # aligned copies (batch mode, trajectories): samples x L x F x 3, a few times
    check_memory(4.0 * len(samples) * L * F * 3 * 4, f"aligner.length={L} over {len(samples)} samples x {F} features",
                 "aligner.length")
    if cfg.encoder.name in MIXTURE_ENCODERS:  # K components or states fitted to each sample's own frames
        check_k_fits(K, lengths)
