"""Generalisation of incrementally learnt trajectory models (paper Section IV-D, Figs. 9, 10, 12).

:func:`generalisation_curves` reproduces the paper's protocol: for every activity class with
``n`` demonstrations, model ``m`` (``m = 1..n``, or up to ``max_models``) is the class's
:class:`~haul.trajectory.incremental.IncrementalGMM` after the demonstrations ``1..m`` were
added one at a time; every demonstration ``j`` of the class is scored under every model
``m``.  The score is the *inverse log-likelihood*: the negative mean log-likelihood per point
``(t, ξ)``, averaged over the ``F`` feature models (lower is better; Fig. 9).  The per-dataset
curve (Fig. 10) is, for each model index ``m``, the mean over classes of that model's mean over
all the class's demonstrations.  The wall time of every added demonstration is recorded
(Fig. 12).  :func:`reproduction_rmse` measures how close the GMR trajectory (the conditional
mean at the aligned time stamps, Eq. 9) is to each DTW-aligned demonstration.

Inputs are ``{class name: [demo, ...]}`` with each demo the features ``(T_i, F, 3)`` of one
instance, in the order they are to be learnt.  By default the demonstrations of each class
are DTW-aligned to a common reference first (:func:`~haul.trajectory.incremental.align_demos`);
the alignment is not part of the timed update.

All results are plain JSON-serialisable dicts (lists, floats, ints, strings, ``None``).
"""
from __future__ import annotations

import dataclasses
import statistics
import time
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.mixture.kernels import as_dtype as _as_dtype
from haul.trajectory.incremental import IncrementalGMM, _sync, align_demos

__all__ = ["GMMOptions", "prepare_demos", "generalisation_curves", "reproduction_rmse", "timing_summary"]

TensorLike = Union[torch.Tensor, np.ndarray]
Prepared = Dict[str, Tuple[List[torch.Tensor], List[torch.Tensor]]]


def prepare_demos(
    demos_by_class: Mapping[str, Sequence[TensorLike]],
    *,
    align: bool = True,
    length: int = 200,
    reference: str = "medoid",
    window=None,
    max_demos: Optional[int] = None,
    dtype: Union[torch.dtype, str] = torch.float32,
    device: Union[str, torch.device] = "cpu",
) -> Prepared:
    """Demonstrations and their time stamps per class, DTW-aligned (or as given).

    Parameters
    ----------
    demos_by_class : mapping of str to sequence of Tensor, each shape (T_i, F, 3)
    align : bool
        DTW-align each class's demonstrations to a common reference (``length`` frames).
        Otherwise each keeps its frames with time stamps ``linspace(0, 1, T_i)``.
    length, reference, window
        Options of :func:`~haul.trajectory.incremental.align_demos`.
    max_demos : int, optional
        Use only the first ``max_demos`` demonstrations of each class.
    dtype, device

    Returns
    -------
    dict
        ``class -> (demos, times)``: lists of Tensors ``(T, F, 3)`` and ``(T,)``.
    """
    dt = _as_dtype(dtype)
    out: Prepared = {}
    for name, demos in demos_by_class.items():
        demos = list(demos)[: max_demos if max_demos is not None else None]
        if not demos:
            continue
        if align:
            al, tt = align_demos(demos, length, reference=reference, window=window, dtype=dt, device=device)
            out[str(name)] = ([al[i] for i in range(al.shape[0])], [tt[i] for i in range(tt.shape[0])])
        else:
            ds = [torch.as_tensor(d).to(device, dt) for d in demos]
            ts = [torch.linspace(0.0, 1.0, d.shape[0], dtype=dt, device=device) if d.shape[0] > 1
                  else torch.zeros(1, dtype=dt, device=device) for d in ds]
            out[str(name)] = (ds, ts)
    return out


def timing_summary(ms: Sequence[float]) -> Dict[str, Optional[float]]:
    """``{"n", "median", "mean", "max"}`` of a list of milliseconds (``None`` when empty)."""
    ms = [float(x) for x in ms]
    if not ms:
        return {"n": 0, "median": None, "mean": None, "max": None}
    return {"n": len(ms), "median": float(statistics.median(ms)), "mean": float(statistics.fmean(ms)), "max": max(ms)}


@dataclasses.dataclass(frozen=True)
class GMMOptions:
    """Options of the :class:`~haul.trajectory.incremental.IncrementalGMM` models of a study.

    The ``gmm_options`` of :func:`generalisation_curves` and :func:`reproduction_rmse`: a
    ``GMMOptions``, or a mapping with any of its keys (the rest keep these defaults).
    """

    K: int = 10
    reg_covar: float = 1e-4
    tol: float = 1e-3
    max_iter: int = 100
    init: str = "kmeans++"
    random_state: Optional[int] = 0
    dtype: Union[torch.dtype, str] = torch.float32
    device: Union[str, torch.device] = "cpu"

    @classmethod
    def of(cls, options: Union["GMMOptions", Mapping[str, Any], None]) -> "GMMOptions":
        """``options`` as a :class:`GMMOptions` (``None``: the defaults); dtype and device parsed."""
        if options is None:
            opts = cls()
        elif isinstance(options, cls):
            opts = options
        else:
            unknown = sorted(set(options) - {f.name for f in dataclasses.fields(cls)})
            if unknown:
                raise ValueError(f"gmm_options: unknown key(s) {', '.join(map(str, unknown))}; "
                                 f"expected {', '.join(f.name for f in dataclasses.fields(cls))}")
            opts = cls(**dict(options))
        return dataclasses.replace(opts, dtype=_as_dtype(opts.dtype), device=torch.device(opts.device))

    def model_kwargs(self) -> Dict[str, Any]:
        """Keyword arguments of :class:`~haul.trajectory.incremental.IncrementalGMM`."""
        return dataclasses.asdict(self)

    def config(self) -> Dict[str, Any]:
        """JSON-ready form (the ``"config"`` entries of the results)."""
        return {"K": int(self.K), "reg_covar": float(self.reg_covar), "tol": float(self.tol),
                "max_iter": int(self.max_iter), "init": self.init, "random_state": self.random_state,
                "dtype": str(self.dtype).replace("torch.", ""), "device": str(self.device)}


def _rmse_of(model: IncrementalGMM, demos: List[torch.Tensor], times: List[torch.Tensor]) -> Dict[str, Any]:
    """RMSE of the GMR mean against each demo, one GMR call for all demos' time stamps."""
    tq = torch.cat([t.reshape(-1) for t in times]).to(model.device, model.dtype)
    mean, _ = model.predict_trajectory(tq)  # (F, sum T, 3)
    per_demo, per_feat_sq, n_tot = [], None, 0
    s = 0
    for d in demos:
        T = d.shape[0]
        pred = mean[:, s:s + T].permute(1, 0, 2).double()  # (T, F, 3)
        err2 = (pred - d.to(pred.device).double()) ** 2
        per_demo.append(float(err2.mean().sqrt()))
        fs = err2.sum((0, 2))
        per_feat_sq = fs if per_feat_sq is None else per_feat_sq + fs
        n_tot += T * 3
        s += T
    per_feature = (per_feat_sq / n_tot).sqrt()
    return {
        "rmse": per_demo,
        "mean": float(np.mean(per_demo)),
        "max": float(np.max(per_demo)),
        "per_feature": [float(v) for v in per_feature],
    }


def reproduction_rmse(
    demos_by_class: Mapping[str, Sequence[TensorLike]],
    models: Optional[Mapping[str, IncrementalGMM]] = None,
    gmm_options: Union[GMMOptions, Mapping[str, Any], None] = None,
    *,
    align: bool = True,
    length: int = 200,
    reference: str = "medoid",
    window=None,
    max_demos: Optional[int] = None,
) -> Dict[str, Any]:
    """RMSE between the GMR trajectory and each (aligned) demonstration, per class.

    The GMR trajectory is the conditional mean ``ξ_s(t)`` of every feature model (Eq. 9) at
    each demonstration's (aligned) time stamps; the RMSE of a demonstration is
    ``sqrt(mean over frames, features and x/y/z of (ξ_s(t) - ξ)²)`` in feature units
    (body heights for the shared skeleton).

    Parameters
    ----------
    demos_by_class : mapping of str to sequence of Tensor, each shape (T_i, F, 3)
    models : mapping of str to IncrementalGMM, optional
        Fitted models per class; by default each class's model is learnt incrementally on
        all its demonstrations (in the given order).
    gmm_options : GMMOptions or mapping, optional
        ``K``, ``reg_covar``, ``tol``, ``max_iter``, ``init``, ``random_state``, ``dtype``,
        ``device`` of the :class:`~haul.trajectory.incremental.IncrementalGMM` models (when
        learning; dtype and device also of the prepared demos).
    align, length, reference, window, max_demos
        See :func:`prepare_demos`.

    Returns
    -------
    dict
        ``{"classes": {name: {"rmse": [per demo], "mean", "max", "per_feature": [F]}},
        "average": mean over classes of their mean RMSE}``.
    """
    opts = GMMOptions.of(gmm_options)
    prep = prepare_demos(demos_by_class, align=align, length=length, reference=reference, window=window,
                         max_demos=max_demos, dtype=opts.dtype, device=opts.device)
    out: Dict[str, Any] = {}
    for name, (demos, times) in prep.items():
        if models is not None:
            if name not in models:
                continue
            m = models[name]
        else:
            m = IncrementalGMM(**opts.model_kwargs())
            for d, t in zip(demos, times):
                m.partial_fit(d, t)
        out[name] = _rmse_of(m, demos, times)
    avg = float(np.mean([v["mean"] for v in out.values()])) if out else None
    return {"classes": out, "average": avg}


def generalisation_curves(
    demos_by_class: Mapping[str, Sequence[TensorLike]],
    gmm_options: Union[GMMOptions, Mapping[str, Any], None] = None,
    *,
    max_models: Optional[int] = None,
    max_demos: Optional[int] = None,
    align: bool = True,
    length: int = 200,
    reference: str = "medoid",
    window=None,
    batch_classes: bool = False,
    reproduction: bool = True,
) -> Dict[str, Any]:
    """Inverse log-likelihood of every demo under every incremental model (Figs. 9, 10, 12).

    Parameters
    ----------
    demos_by_class : mapping of str to sequence of Tensor, each shape (T_i, F, 3)
        Demonstrations per class, in learning order.
    gmm_options : GMMOptions or mapping, optional
        ``K`` (components per feature model), ``reg_covar``, ``tol``, ``max_iter``, ``init``,
        ``random_state``, ``dtype``, ``device``: the
        :class:`~haul.trajectory.incremental.IncrementalGMM` options (:class:`GMMOptions`
        defaults for the keys left out).
    max_models : int, optional
        Models ``1..max_models`` at most per class (default: one per demonstration).
    max_demos : int, optional
        Use only the first ``max_demos`` demonstrations of each class (scored and learnt).
    align, length, reference, window
        See :func:`prepare_demos`.
    batch_classes : bool
        Update the models of all classes together, one tensor program per step
        (:meth:`IncrementalGMM.partial_fit_many`); the timings are then per step for all
        classes (``"batched_step_ms"``), not per class.
    reproduction : bool
        Also report :func:`reproduction_rmse` of each class's last model.

    Returns
    -------
    dict
        ``"config"``: the options; ``"classes"``: per class ``{"n_demos", "n_models",
        "inverse_log_likelihood": (n_models x n_demos) nested list (row ``m - 1`` = model
        ``m``, column ``j - 1`` = demo ``j``), "seen": per model the mean over demos
        ``1..m``, "unseen": the mean over demos ``m+1..n`` (``None`` for ``m = n``),
        "mean": the mean over all demos, "n_iter": mean EM iterations of each step,
        "time_ms": {"per_demo": [ms of each step; step 1 is the initial fit], "first",
        "n", "median", "mean", "max" (of the added demos ``2..m``)},
        "reproduction": :func:`reproduction_rmse` entry}``; ``"models"``: ``[1..M]``;
        ``"average"``: per model ``m`` the mean over classes of ``"mean"[m - 1]`` (Fig. 10),
        ``"average_std"``: its standard deviation over classes, ``"average_n_classes"``: the
        classes with a model ``m``; ``"time_ms"``: summary over all added demos of all
        classes; with ``batch_classes`` also ``"batched_step_ms"``; with ``reproduction``
        also ``"reproduction_average"``.

        The layout is what :func:`haul.trajectory.plots.generalisation_png` draws
        (``curves``), and ``{"mean": r["average"], "std": r["average_std"]}`` is a dataset
        entry of :func:`haul.trajectory.plots.generalisation_average_png`.

    Notes
    -----
    ξ is in body heights and ``t`` in [0, 1], so the densities of the points are large and
    their per-point log-likelihood is positive (about 7-8 nats on the synthetic data): the
    inverse log-likelihood is then negative; lower is still better.
    """
    opts = GMMOptions.of(gmm_options)
    prep = prepare_demos(demos_by_class, align=align, length=length, reference=reference, window=window,
                         max_demos=max_demos, dtype=opts.dtype, device=opts.device)
    n_models = {c: (len(d) if max_models is None else min(len(d), int(max_models))) for c, (d, _) in prep.items()}
    study = _Study(prep, n_models, opts)
    study.run(batch_classes)
    classes = {c: study.class_entry(c, timed=not batch_classes, reproduction=reproduction) for c in prep}
    gmm_config = opts.config()
    out: Dict[str, Any] = {
        "config": {"K": gmm_config.pop("K"), "max_models": max_models, "max_demos": max_demos, "align": bool(align),
                   "length": int(length), "reference": reference, "batch_classes": bool(batch_classes), **gmm_config},
        "classes": classes,
        "models": list(range(1, study.M + 1)),
        **_average_curve(classes, n_models, study.M),
    }
    if batch_classes:
        out["batched_step_ms"] = {"per_step": study.batched_steps, **timing_summary(study.batched_steps[1:])}
        out["time_ms"] = timing_summary(study.batched_steps[1:])
    else:
        out["time_ms"] = timing_summary([x for c in prep for x in study.times_ms[c][1:]])
    if reproduction:
        vals = [classes[c]["reproduction"]["mean"] for c in prep]
        out["reproduction_average"] = float(np.mean(vals)) if vals else None
    return out


class _Study:
    """The models of :func:`generalisation_curves`: learnt step by step, scored after each step."""

    def __init__(self, prep: Prepared, n_models: Dict[str, int], opts: GMMOptions) -> None:
        self.prep, self.n_models, self.device = prep, n_models, opts.device
        self.models = {c: IncrementalGMM(**opts.model_kwargs()) for c in prep}
        self.inv: Dict[str, List[List[float]]] = {c: [] for c in prep}
        self.times_ms: Dict[str, List[float]] = {c: [] for c in prep}
        self.iters: Dict[str, List[float]] = {c: [] for c in prep}
        self.batched_steps: List[float] = []
        self.M = max(n_models.values()) if prep else 0

    def _timed(self, fn) -> float:
        _sync(self.device)
        t0 = time.perf_counter()
        fn()
        _sync(self.device)
        return 1e3 * (time.perf_counter() - t0)

    def run(self, batch_classes: bool) -> None:
        """Add demonstration ``m`` to every class with a model ``m``, then score, for ``m = 1..M``."""
        prep, models = self.prep, self.models
        for m in range(1, self.M + 1):
            active = [c for c in prep if self.n_models[c] >= m]
            if batch_classes:
                self.batched_steps.append(self._timed(lambda: IncrementalGMM.partial_fit_many(
                    [models[c] for c in active], [prep[c][0][m - 1] for c in active],
                    [prep[c][1][m - 1] for c in active])))
            else:
                for c in active:
                    self.times_ms[c].append(self._timed(lambda: models[c].partial_fit(prep[c][0][m - 1],
                                                                                      prep[c][1][m - 1])))
            for c in active:
                self._score(c)

    def _score(self, c: str) -> None:
        demos, ts = self.prep[c]
        ll = self.models[c].log_likelihood_many(demos, ts)  # (n, F)
        self.inv[c].append([float(v) for v in (-ll.mean(1))])
        self.iters[c].append(float(self.models[c].n_iter_.double().mean()))

    def class_entry(self, c: str, *, timed: bool, reproduction: bool) -> Dict[str, Any]:
        """The ``"classes"`` entry of class ``c``."""
        mat = self.inv[c]
        n = len(self.prep[c][0])
        entry: Dict[str, Any] = {
            "n_demos": n,
            "n_models": self.n_models[c],
            "inverse_log_likelihood": mat,
            "seen": [float(np.mean(row[: i + 1])) for i, row in enumerate(mat)],
            "unseen": [float(np.mean(row[i + 1:])) if i + 1 < n else None for i, row in enumerate(mat)],
            "mean": [float(np.mean(row)) for row in mat],
            "n_iter": self.iters[c],
        }
        if timed:
            tm = self.times_ms[c]
            entry["time_ms"] = {"per_demo": tm, "first": tm[0] if tm else None, **timing_summary(tm[1:])}
        if reproduction:
            entry["reproduction"] = _rmse_of(self.models[c], *self.prep[c])
        return entry


def _average_curve(classes: Dict[str, Any], n_models: Dict[str, int], M: int) -> Dict[str, List]:
    """Per model ``m``: mean, std and count over the classes with a model ``m`` (Fig. 10)."""
    avg, std, cnt = [], [], []
    for m in range(1, M + 1):
        vals = [classes[c]["mean"][m - 1] for c in classes if n_models[c] >= m]
        avg.append(float(np.mean(vals)))
        std.append(float(np.std(vals)))
        cnt.append(len(vals))
    return {"average": avg, "average_std": std, "average_n_classes": cnt}
