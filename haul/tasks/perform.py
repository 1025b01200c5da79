"""The robot stage: generated joint positions → robot IK → DART playback → files a robot can run.

For every generated class it writes ``robot/<class>_naoqi.json`` (for NAOqi's
``ALMotion.angleInterpolation(names, angleLists, timeLists, True)``), ``robot/<class>.csv``
(one column per joint) and ``robot/<class>_q.npy``; for the first ``trajectory.plot_classes``
classes ``robot/<class>.gif`` (robot next to the human skeleton).  ``metrics.json`` gains
``robot``: per class the IK report (keypoint error before/after refinement, limit violations),
the feasibility report (:mod:`haul.robots.feasibility`: balance, self-collision, retiming, the
gate; ``fps``/``frames`` are then those exported, ``fps_generated``/``frames_generated`` the
generated ones) and the playback report (tracking error, limit violations, timing).
"""
from __future__ import annotations

import io
import warnings
from typing import Dict

import numpy as np

from haul.progress import progress
from haul.errors import HaulError
from haul.tasks.context import RunContext


def perform(ctx: RunContext, generated: Dict[str, Dict]) -> None:
    """Run the robot stage on ``{class: {"joints": (L,16,3), "fps": float, ...}}``."""
    from haul.robots import export
    from haul.robots.plots import robot_gif

    cfg = ctx.cfg
    if not cfg.robot.get("name") or not generated:
        return
    with ctx.timer("robot_build"):
        robot = ctx.registries.robots.create(cfg.robot, "robot", device=cfg.device)
        player = ctx.registries.playback.create(cfg.playback, "playback") if cfg.playback.get("name") else None
    out: Dict[str, Dict] = {}
    for i, (label, g) in enumerate(progress(list(generated.items()), "robot: IK, playback, GIFs", ctx, unit="class")):
        P, fps = np.asarray(g["joints"], dtype=np.float32), float(g["fps"])
        if not np.isfinite(P).all():
            raise HaulError(f"robot stage: the generated trajectory of {label!r} holds NaN/inf; nothing to perform")
        name = g["file_stem"]
        with ctx.timer("robot_ik"):
            q, report = robot.ik(P)
        q = q.detach().cpu().numpy()
        entry = {"ik": report.to_dict(), "fps": fps, "frames": int(q.shape[0])}
        meta = {"class": label, "robot": cfg.robot.name}
        if hasattr(robot, "feasible"):  # balance, self-collision, speed limits; the gate (haul.robots.feasibility)
            with ctx.timer("robot_feasibility"):
                q, fps, entry["feasibility"] = robot.feasible(q, P, fps, label=label)
            meta["feasibility"] = {k: entry["feasibility"][k] for k in ("ok", "adaptation", "flags", "after",
                                                                         "duration_original_s", "duration_retimed_s", "speed")}
            entry.update(fps_generated=entry["fps"], frames_generated=entry["frames"], fps=fps, frames=int(q.shape[0]))
        buf = io.BytesIO()
        np.save(buf, q)
        ctx.outputs.path(f"robot/{name}_q.npy").write_bytes(buf.getvalue())
        with ctx.timer("robot_export"), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            limits = getattr(robot, "limits", None)
            coupling = getattr(robot, "coupling", None)
            export.naoqi_json(ctx.outputs.path(f"robot/{name}_naoqi.json"), robot.joint_names, q, fps,
                              limits=limits, coupling=coupling, metadata=meta)
            export.csv(ctx.outputs.path(f"robot/{name}.csv"), robot.joint_names, q, fps, limits=limits, coupling=coupling)
        entry["export_warnings"] = [str(w.message) for w in caught]
        if player is not None:
            with ctx.timer("robot_playback"):
                gif = ctx.outputs.path(f"robot/{name}_dart.gif") if getattr(player, "render", False) else None
                res = player.play(robot, q, fps, gif_path=gif, title=f"{cfg.robot.name}: {label} (DART)")
            entry["playback"] = res.to_dict()
        if cfg.trajectory.plot_classes < 0 or i < cfg.trajectory.plot_classes:
            with ctx.timer("robot_gif"):
                H = robot.scale_human(P).cpu().numpy() if hasattr(robot, "scale_human") else None
                if H is not None and len(H) != len(q):  # retimed: the human's frames spread over the robot's
                    H = H[np.round(np.linspace(0, len(H) - 1, len(q))).astype(int)]
                robot_gif(ctx.outputs.path(f"robot/{name}.gif"), robot, q, H, fps=fps, title=f"{cfg.robot.name}: {label}")
        out[label] = entry
    ik_after = [v["ik"]["error_after_mean"] for v in out.values()]
    ik_before = [v["ik"]["error_before_mean"] for v in out.values()]
    violations = sum(int(v["ik"]["violations_after"]) for v in out.values())
    flagged = {c: [f["reason"] for f in v["feasibility"]["flags"]] for c, v in out.items()
               if v.get("feasibility") and v["feasibility"]["flags"]}
    ctx.metrics["robot"] = {
        "name": cfg.robot.name, "playback": cfg.playback.get("name"), "classes": out,
        "ik_error_before_mean_m": float(np.mean(ik_before)), "ik_error_after_mean_m": float(np.mean(ik_after)),
        "ik_violations_after": violations,
        "feasible_classes": sum(bool(v.get("feasibility", {}).get("ok")) for v in out.values()),
        "flagged_classes": flagged,
    }
    falls = [c for c, v in out.items() if v.get("playback", {}).get("fell")]
    if player is not None and any("fell" in v.get("playback", {}) for v in out.values()):
        ctx.metrics["robot"]["falls"] = falls
    ctx.echo(f"robot {cfg.robot.name}: {len(out)} joint trajectories, IK keypoint error "
             f"{1000 * np.mean(ik_before):.1f} -> {1000 * np.mean(ik_after):.1f} mm after refinement, "
             f"{violations} limit violations" + (f"; played back in {cfg.playback.name}" if player is not None else "")
             + (f"; {len(flagged)} class(es) adapted with a flag (metrics.json robot.flagged_classes)" if flagged else "")
             + (f" ({len(falls)} fell standing: {', '.join(falls)})" if falls else "") + "; files in robot/")
