"""Stage ``trajectories``: motion-trajectory learning and generation (paper Section III-D).

Inputs: ``state.dataset``, ``state.positions`` (and ``state.xi`` when the configured features
are the paper's ξ); ``cfg.trajectory``, ``cfg.aligner.length``, ``cfg.seed``, ``cfg.device``,
``cfg.action``, ``cfg.model`` (``task=imitate`` reuses saved models).
Outputs: ``state.generated`` (``{class: {"joints": (L, 16, 3), "fps", "file_stem"}}``);
``trajectories/<class>.npz|.json|_gmr.png|.gif``, ``trajectories.pt``, ``generalisation.json``,
``generalisation.png``, ``generalisation_average.png``; ``metrics.trajectory``.  Cached by the
records' content and that config (:mod:`haul.pipeline.cache`).
"""
from __future__ import annotations

import hashlib
import io
from collections import defaultdict
from pathlib import Path
from typing import Dict, List

import numpy as np

from haul.progress import busy, progress
from haul.features.limb_diff import LimbDifference
from haul.imitation import TrajectoryLearner
from haul.pipeline.cache import cached, config_part, digest
from haul.pipeline.state import State
from haul.preprocess import features_of
from haul.skeleton.models import SHARED
from haul.trajectory.generalisation import generalisation_curves
from haul.trajectory.incremental import align_demos

REQUIRES = ("dataset", "positions")
PROVIDES = ("generated",)


def _safe(label: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in label)


def _xi_extractor(ctx, state: State):
    """The paper's ξ extractor: the configured one when it is limb differences, else the default."""
    ext = state.extractor
    return ext if isinstance(ext, LimbDifference) else LimbDifference(device=ctx.cfg.device)


def _loads_model(cfg) -> bool:
    return bool(cfg.get("model")) and cfg.task.name == "imitate"


def key(ctx, state: State) -> str:
    """Cache key: records, skeleton, ξ definition, trajectory config, length, seed, device, action, model."""
    cfg = ctx.cfg
    ext = _xi_extractor(ctx, state)
    model = hashlib.sha256(Path(cfg.model).read_bytes()).hexdigest() if _loads_model(cfg) and Path(cfg.model).is_file() else None
    return digest("trajectories", state.records_key, state.dataset.name, config_part(cfg.skeleton),
                  [list(p) for p in ext.pairs], config_part(cfg.features) if ext is state.extractor else None,
                  config_part(cfg.trajectory), int(cfg.aligner.length), int(cfg.seed), str(cfg.device),
                  cfg.get("action"), model)


def run(ctx, state: State) -> None:
    if not ctx.cfg.trajectory.enabled or not state.dataset.records:
        return
    arrays, meta = cached(ctx, "trajectories", key(ctx, state), lambda: _compute(ctx, state))
    state.generated = {m["class"]: {"joints": arrays[f"joints_{i}"], "fps": m["fps"], "file_stem": m["file_stem"]}
                       for i, m in enumerate(meta)}


def _compute(ctx, state: State):
    ext = _xi_extractor(ctx, state)
    xi = state.xi if ext is state.extractor and state.xi is not None else None
    if xi is None:
        with ctx.timer("preprocess"):
            xi = features_of(ext, state.positions)
    generated = learn_and_generate(ctx, state.dataset, xi, state.positions, ext.names, [list(p) for p in ext.pairs])
    arrays = {f"joints_{i}": np.asarray(g["joints"], dtype=np.float32) for i, g in enumerate(generated.values())}
    meta = [{"class": c, "fps": float(g["fps"]), "file_stem": g["file_stem"]} for c, g in generated.items()]
    return arrays, meta


def _learner(ctx, xi_by, pos_by, pairs) -> TrajectoryLearner:
    """Learn per-class models from every instance (or load them: ``task=imitate model=...``)."""
    cfg = ctx.cfg
    if _loads_model(cfg):
        with ctx.timer("trajectory_load"):
            return TrajectoryLearner.load(Path(cfg.model))
    from haul.estimators.trajectory import TrajectoryLearner as TrajectoryEstimator  # scikit-learn's base

    learner = TrajectoryEstimator.from_config(cfg).per_class_learner(pairs)
    with ctx.timer("trajectory_learn"), busy(ctx, "trajectories: learn"):
        learner.learn(xi_by, pos_by)
    learner.save(ctx.outputs.path("trajectories.pt"))
    return learner


def _curves(ctx, learner: TrajectoryLearner, classes, xi_by) -> Dict:
    """Generalisation curves (Figs. 9/10) over the aligned demos of each class."""
    cfg, tcfg = ctx.cfg, ctx.cfg.trajectory
    with ctx.timer("trajectory_curves"), busy(ctx, "trajectories: generalisation curves"):
        # the demos learned in this run are DTW-aligned already; loaded models need an alignment
        aligned = all(c in learner.aligned for c in classes if c in xi_by)
        demos = {c: (list(learner.aligned[c]) if aligned else xi_by[c]) for c in classes if c in xi_by}
        if not xi_by:
            return {}
        gmm = dict(K=learner.K, reg_covar=float(tcfg.reg_covar), tol=float(tcfg.tol), max_iter=int(tcfg.max_iter),
                   init=str(tcfg.init), random_state=int(cfg.seed), device=cfg.device)
        return generalisation_curves(demos, gmm, align=not aligned, max_demos=int(tcfg.curve_demos),
                                     length=learner.length)


def _write_class(ctx, ds, learner: TrajectoryLearner, c: str, g: Dict, xi_by, feature_names, fps: float) -> Dict:
    """``trajectories/<class>.npz`` and ``.json``; returns the json metadata."""
    name = _safe(c)
    buf = io.BytesIO()
    np.savez_compressed(buf, **g)
    ctx.outputs.path(f"trajectories/{name}.npz").write_bytes(buf.getvalue())
    meta = {"class": c, "n_demos": learner.n_demos.get(c), "K": learner.K, "length": learner.length,
            "arrays": {k: list(v.shape) for k, v in g.items()}, "features": feature_names,
            "joints": list(SHARED.joints), "units": "normalised: body height 1, root at origin, "
            "body frame x forward / y left / z up", "time": "normalised [0, 1]",
            "duration_s_typical": float(np.median([x.shape[0] for x in xi_by.get(c, [])] or [learner.length]) / fps)}
    ctx.outputs.write_json(f"trajectories/{name}.json", meta)
    return meta


def _class_metrics(learner: TrajectoryLearner, c: str, curves: Dict) -> Dict:
    cls_curve = curves.get("classes", {}).get(c, {})
    ill = cls_curve.get("inverse_log_likelihood")
    ms = learner.update_ms.get(c, [])
    rmse = (cls_curve.get("reproduction") or {}).get("rmse")  # one value per aligned demo
    return {"final_inverse_log_likelihood": float(np.mean(ill[-1])) if ill else None,
            "reproduction_rmse": float(np.mean(rmse)) if rmse is not None else None,
            "update_ms_median": float(np.median(ms)) if ms else None, "n_demos": learner.n_demos.get(c)}


def _class_pictures(ctx, ds, learner: TrajectoryLearner, c: str, g: Dict, xi_by, feature_names, fps: float) -> None:
    """``trajectories/<class>_gmr.png`` (GMR band over the aligned demos) and ``<class>.gif``."""
    from haul.trajectory.plots import gmr_band_png, skeleton_gif

    cfg, tcfg, name = ctx.cfg, ctx.cfg.trajectory, _safe(c)
    if c in xi_by:
        aligned = learner.aligned.get(c)
        if aligned is None:
            aligned, _ = align_demos(xi_by[c], learner.length, device=cfg.device)
        std = np.sqrt(np.clip(np.diagonal(g["xi_cov"], axis1=-2, axis2=-1), 0, None))
        gmr_band_png(ctx.outputs.path(f"trajectories/{name}_gmr.png"), g["times"], g["xi_mean"], std,
                     aligned.cpu().numpy(), feature_names, max_features=int(tcfg.plot_features),
                     title=f"{ds.name} {c}: GMR mean ± 2σ over {aligned.shape[0]} aligned demos")
    skeleton_gif(ctx.outputs.path(f"trajectories/{name}.gif"), g["joints"], fps=fps, title=f"{ds.name}: {c}")


def learn_and_generate(ctx, ds, xi: List, positions: List[np.ndarray], feature_names: List[str], pairs) -> Dict[str, Dict]:
    """Learn per-class trajectory models from every instance, generate and save the results.

    Returns
    -------
    dict of str to dict
        ``{class: {"joints": ndarray (L, 16, 3), "file_stem": str, "fps": float}}`` for the robot stage.
    """
    from haul.trajectory.plots import generalisation_average_png, generalisation_png

    tcfg = ctx.cfg.trajectory
    xi_by, pos_by = defaultdict(list), defaultdict(list)
    for r, x, p in zip(ds.records, xi, positions):
        xi_by[r.label].append(x)
        pos_by[r.label].append(p)
    learner = _learner(ctx, xi_by, pos_by, pairs)
    classes = learner.check_action(ctx.cfg.get("action"))
    curves = _curves(ctx, learner, classes, xi_by)
    fps = float(np.median([r.fps for r in ds.records])) if ds.records else 30.0
    out: Dict[str, Dict] = {}
    generated: Dict[str, Dict] = {}
    with ctx.timer("trajectory_generate"):
        for i, c in enumerate(progress(classes, "trajectories: generate", ctx, unit="class")):
            g = learner.generate(c)
            meta = _write_class(ctx, ds, learner, c, g, xi_by, feature_names, fps)
            generated[c] = {"joints": g["joints"], "file_stem": _safe(c),
                            "fps": learner.length / max(meta["duration_s_typical"], 1e-3)}
            out[c] = _class_metrics(learner, c, curves)
            if tcfg.plot_classes < 0 or i < tcfg.plot_classes:
                _class_pictures(ctx, ds, learner, c, g, xi_by, feature_names, generated[c]["fps"])
    if curves:
        ctx.outputs.write_json("generalisation.json", curves)
        generalisation_png(ctx.outputs.path("generalisation.png"), curves, title=f"{ds.name}: inverse log-likelihood")
        generalisation_average_png(ctx.outputs.path("generalisation_average.png"),
                                   {ds.name: {"mean": curves["average"], "std": curves.get("average_std")}})
    all_ms = [m for c in classes for m in learner.update_ms.get(c, [])]
    rmses = [v["reproduction_rmse"] for v in out.values() if v["reproduction_rmse"] is not None]
    t = ctx.metrics["trajectory"] = {
        "classes": out, "K": learner.K, "length": learner.length, "covariance": learner.covariance,
        "update_ms_per_demo_median": float(np.median(all_ms)) if all_ms else None,
        "reproduction_rmse_mean": float(np.mean(rmses)) if rmses else None,
        "generalisation_average": curves.get("average"),
    }
    ctx.echo(f"{ds.name}: trajectories of {len(classes)} classes learned incrementally "
             f"({t['update_ms_per_demo_median'] or 0:.1f} ms per added demo, median); "
             f"reproduction RMSE {t['reproduction_rmse_mean'] or float('nan'):.4f} body heights")
    return generated
