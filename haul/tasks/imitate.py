"""``task=imitate`` (also a stage of the main job): learn each class's motion, generate it, draw it.

Writes into the run folder: ``trajectories/<class>.npz`` (``times``, ``xi_mean``, ``xi_cov``,
``joints``) with ``trajectories/<class>.json`` metadata, ``trajectories.pt`` (the learned
models), ``generalisation.json`` with ``generalisation.png`` (Fig. 9) and
``generalisation_average.png`` (Fig. 10), ``trajectories/<class>_gmr.png`` (GMR mean ± 2σ over
the aligned demos) and ``trajectories/<class>.gif`` (the generated skeleton motion).
"""
from __future__ import annotations

import io
from collections import defaultdict
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
import torch

from haul.progress import busy, progress
from haul.features.limb_diff import LimbDifference
from haul.imitation import TrajectoryLearner
from haul.report.run_page import write_run_page
from haul.skeleton.models import SHARED
from haul.tasks.context import RunContext
from haul.tasks.perform import perform
from haul.trajectory.generalisation import generalisation_curves
from haul.trajectory.incremental import align_demos


def _safe(label: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in label)


def learn_and_generate(ctx: RunContext, ds, xi: List[torch.Tensor], positions: List[np.ndarray],
                       feature_names: List[str], pairs) -> TrajectoryLearner:
    """Learn per-class trajectory models from every instance, generate and save the results."""
    from haul.trajectory.plots import generalisation_average_png, generalisation_png, gmr_band_png, skeleton_gif

    cfg, tcfg = ctx.cfg, ctx.cfg.trajectory
    xi_by, pos_by = defaultdict(list), defaultdict(list)
    for r, x, p in zip(ds.records, xi, positions):
        xi_by[r.label].append(x)
        pos_by[r.label].append(p)
    if cfg.get("model") and cfg.task.name == "imitate":
        with ctx.timer("trajectory_load"):
            learner = TrajectoryLearner.load(Path(cfg.model))
    else:
        learner = TrajectoryLearner(int(tcfg.K), length=int(cfg.aligner.length), pairs=pairs,
                                    covariance=tcfg.covariance, reg_covar=float(tcfg.reg_covar), tol=float(tcfg.tol),
                                    max_iter=int(tcfg.max_iter), init=str(tcfg.init), random_state=int(cfg.seed),
                                    device=cfg.device)
        with ctx.timer("trajectory_learn"), busy(ctx, "trajectories: learn"):
            learner.learn(xi_by, pos_by)
        learner.save(ctx.outputs.path("trajectories.pt"))
    classes = learner.check_action(cfg.get("action"))
    with ctx.timer("trajectory_curves"), busy(ctx, "trajectories: generalisation curves"):
        # the demos learned in this run are DTW-aligned already; loaded models need an alignment
        aligned = all(c in learner.aligned for c in classes if c in xi_by)
        demos = {c: (list(learner.aligned[c]) if aligned else xi_by[c]) for c in classes if c in xi_by}
        curves = generalisation_curves(demos, K=learner.K, align=not aligned,
                                       max_demos=int(tcfg.curve_demos), length=learner.length,
                                       reg_covar=float(tcfg.reg_covar), tol=float(tcfg.tol), max_iter=int(tcfg.max_iter),
                                       init=str(tcfg.init), random_state=int(cfg.seed), device=cfg.device) if xi_by else {}
    fps = float(np.median([r.fps for r in ds.records])) if ds.records else 30.0
    out: Dict[str, Dict] = {}
    generated: Dict[str, Dict] = {}
    with ctx.timer("trajectory_generate"):
        for i, c in enumerate(progress(classes, "trajectories: generate", ctx, unit="class")):
            g = learner.generate(c)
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
            generated[c] = {"joints": g["joints"], "file_stem": name,
                            "fps": learner.length / max(meta["duration_s_typical"], 1e-3)}
            cls_curve = curves.get("classes", {}).get(c, {})
            ill = cls_curve.get("inverse_log_likelihood")
            ms = learner.update_ms.get(c, [])
            rmse = (cls_curve.get("reproduction") or {}).get("rmse")  # one value per aligned demo
            out[c] = {"final_inverse_log_likelihood": float(np.mean(ill[-1])) if ill else None,
                      "reproduction_rmse": float(np.mean(rmse)) if rmse is not None else None,
                      "update_ms_median": float(np.median(ms)) if ms else None, "n_demos": learner.n_demos.get(c)}
            if not (tcfg.plot_classes < 0 or i < tcfg.plot_classes):
                continue
            if c in xi_by:
                aligned = learner.aligned.get(c)
                if aligned is None:
                    aligned, _ = align_demos(xi_by[c], learner.length, device=cfg.device)
                std = np.sqrt(np.clip(np.diagonal(g["xi_cov"], axis1=-2, axis2=-1), 0, None))
                gmr_band_png(ctx.outputs.path(f"trajectories/{name}_gmr.png"), g["times"], g["xi_mean"], std,
                             aligned.cpu().numpy(), feature_names, max_features=int(tcfg.plot_features),
                             title=f"{ds.name} {c}: GMR mean ± 2σ over {aligned.shape[0]} aligned demos")
            skeleton_gif(ctx.outputs.path(f"trajectories/{name}.gif"), g["joints"],
                         fps=generated[c]["fps"], title=f"{ds.name}: {c}")
    if curves:
        ctx.outputs.write_json("generalisation.json", curves)
        generalisation_png(ctx.outputs.path("generalisation.png"), curves, title=f"{ds.name}: inverse log-likelihood")
        generalisation_average_png(ctx.outputs.path("generalisation_average.png"),
                                   {ds.name: {"mean": curves["average"], "std": curves.get("average_std")}})
    all_ms = [m for c in classes for m in learner.update_ms.get(c, [])]
    rmses = [v["reproduction_rmse"] for v in out.values() if v["reproduction_rmse"] is not None]
    ctx.metrics["trajectory"] = {
        "classes": out, "K": learner.K, "length": learner.length, "covariance": learner.covariance,
        "update_ms_per_demo_median": float(np.median(all_ms)) if all_ms else None,
        "reproduction_rmse_mean": float(np.mean(rmses)) if rmses else None,
        "generalisation_average": curves.get("average"),
    }
    perform(ctx, generated)
    ctx.echo(f"{ds.name}: trajectories of {len(classes)} classes learned incrementally "
             f"({ctx.metrics['trajectory']['update_ms_per_demo_median'] or 0:.1f} ms per added demo, median); "
             f"reproduction RMSE {ctx.metrics['trajectory']['reproduction_rmse_mean'] or float('nan'):.4f} body heights")
    return learner


def run(ctx: RunContext) -> None:
    from haul.preprocess import features_of, shared_positions
    from haul.tasks.summary import load_and_summarise

    ds = load_and_summarise(ctx)
    ext = ctx.registries.features.create(ctx.cfg.features, "features", device=ctx.cfg.device)
    if not isinstance(ext, LimbDifference):  # trajectories are generated in the paper's ξ space
        ext = LimbDifference(device=ctx.cfg.device)
    with ctx.timer("preprocess"):
        pos = shared_positions(ds.records, ctx.registries, ctx.cfg.skeleton)
        xi = features_of(ext, pos)
    ctx.metrics.update({"dataset": ds.name, "classes": ds.classes})
    learn_and_generate(ctx, ds, xi, pos, ext.names, [list(p) for p in ext.pairs])
    write_run_page(ctx)  # report.html: trajectories, animations, robot checks
