"""Feasibility of the exported NAO motions, per class: the table of issue 11's "Numbers to reach".

For every class of each run folder given (a haul run with ``trajectories/<class>.npz``, e.g.
from ``python -m haul task=imitate robot=none playback=none hydra.run.dir=DIR``; add
``+dataset=hdm05 dataset.root=...`` or ``+dataset=msr_action3d dataset.root=...``), the generated
joint positions go through the NAO IK and :meth:`NaoRobot.feasible` (balance, self-collision,
toppra retiming, the gate).  Printed and written (``--out``, JSON + Markdown): keyframes outside
position limits (haul's and the reference URDF's, 1e-6 rad), outside velocity and acceleration
limits, jumps above ``velocity limit * dt``, self-colliding frames before/after, the minimum CoM
margin, durations original/retimed, keypoint error before/after the constraints, flags.

Usage::

    python experiments/robot_feasibility.py synthetic=/tmp/runs/syn hdm05=/tmp/runs/hdm05 \\
        msr_action3d=/tmp/runs/msr --out /tmp/robot_feasibility
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from haul.robots.nao import NaoRobot


def classes_of(run: Path):
    for f in sorted((run / "trajectories").glob("*.npz")):
        P = np.load(f, allow_pickle=False)["joints"]
        meta = json.loads(f.with_suffix(".json").read_text()) if f.with_suffix(".json").is_file() else {}
        dur = float(meta.get("duration_s_typical") or len(P) / 30.0)
        yield meta.get("class", f.stem), P, len(P) / max(dur, 1e-3)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="NAME=RUN_FOLDER")
    ap.add_argument("--out", default="robot_feasibility", help="output stem (.json and .md are added)")
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--only", nargs="*", default=None, help="classes to run (default: all)")
    ap.add_argument("--ik", nargs="*", default=[], metavar="KEY=VALUE",
                    help="robot.ik overrides, e.g. the earlier per-frame IK: continuity=0 smooth_solve=jacobi "
                         "max_step=0 max_jump=0 smooth_weight=1e-4")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    ik = {}
    for kv in args.ik:
        k, _, v = kv.partition("=")
        try:
            ik[k] = float(v)
        except ValueError:
            ik[k] = v
    robot = NaoRobot(speed=args.speed, ik=ik)
    rows = []
    for spec in args.runs:
        name, _, folder = spec.partition("=")
        for label, P, fps in classes_of(Path(folder)):
            if args.only and label not in args.only:
                continue
            q, ik = robot.ik(P)
            Q, fps_out, rep = robot.feasible(q, P, fps, label=label)
            a, b = rep["after"], rep["before"]
            rows.append({
                "dataset": name, "class": label, "ok": rep["ok"],
                "position": a["position_violations"], "position_ref_urdf": a.get("position_violations_reference_urdf"),
                "velocity": a["velocity_violations"], "acceleration": a["acceleration_violations"], "jumps": a["jumps"],
                "jumps_before": b["jumps"], "velocity_before": b["velocity_violations"],
                "ik_max_step_rad": float(np.abs(np.diff(q.detach().numpy(), axis=0)).max()),
                "exported_max_step_rad": float(np.abs(np.diff(Q, axis=0)).max()),
                "colliding_before": b["colliding_frames"], "colliding_after": a["colliding_frames"],
                "com_margin_before_m": b["com_margin_min_m"], "com_margin_min_m": a["com_margin_min_m"],
                "duration_original_s": rep["duration_original_s"], "duration_retimed_s": rep["duration_retimed_s"],
                "kp_err_before_mm": 1000 * rep["keypoint_error_before_m"]["mean"],
                "kp_err_after_mm": 1000 * rep["keypoint_error_after_m"]["mean"],
                "adaptation": rep["adaptation"], "flags": [f["reason"] for f in rep["flags"]],
                "seconds": rep["seconds"],
            })
            r = rows[-1]
            print(f"{name:13s} {label:24s} ok={int(r['ok'])} pos={r['position']}/{r['position_ref_urdf']} "
                  f"vel={r['velocity_before']}->{r['velocity']} acc={r['acceleration']} jumps={r['jumps_before']}->{r['jumps']} "
                  f"coll={r['colliding_before']}->{r['colliding_after']} com={100 * r['com_margin_min_m']:.1f}cm "
                  f"dur={r['duration_original_s']:.1f}->{r['duration_retimed_s']:.1f}s "
                  f"kp={r['kp_err_before_mm']:.1f}->{r['kp_err_after_mm']:.1f}mm step={r['ik_max_step_rad']:.2f}->"
                  f"{r['exported_max_step_rad']:.3f}rad {r['adaptation']}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(rows, indent=1) + "\n")
    head = ("| dataset | class | pos (haul/URDF) | vel before→after | acc | jumps before→after | colliding before→after "
            "| max IK→exported step (rad) | CoM margin min (cm) | duration orig→retimed (s) | keypoint err before→after (mm) | adaptation / flags |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(f"| {r['dataset']} | {r['class']} | {r['position']}/{r['position_ref_urdf']} | {r['velocity_before']}→{r['velocity']} "
                     f"| {r['acceleration']} | {r['jumps_before']}→{r['jumps']} | {r['colliding_before']}→{r['colliding_after']} "
                     f"| {r['ik_max_step_rad']:.2f}→{r['exported_max_step_rad']:.3f} | {100 * r['com_margin_min_m']:.1f} | {r['duration_original_s']:.1f}→{r['duration_retimed_s']:.1f} "
                     f"| {r['kp_err_before_mm']:.1f}→{r['kp_err_after_mm']:.1f} | {r['adaptation']}"
                     + ("; " + "; ".join(r["flags"]) if r["flags"] else "") + " |")
    bad = [r for r in rows if not r["ok"]]
    lines.append("")
    lines.append(f"{len(rows) - len(bad)} of {len(rows)} classes pass every check"
                 + (f"; failing: {', '.join(r['dataset'] + '/' + r['class'] for r in bad)}" if bad else ""))
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print(lines[-1])
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
