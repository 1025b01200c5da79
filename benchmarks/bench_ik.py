"""Benchmark: NAO inverse kinematics, geometric mapping (Eqs. 10-11) vs batched refinement.

For 200-frame windows of

* synthetic human motion (``haul.data.synthetic``, MoCap layout, through ``to_shared`` and
  ``normalise``) -- every activity of one subject, frames concatenated and cut into windows;
* the robot's own smooth motion (forward kinematics of smooth joint trajectories),

prints the keypoint error (head, elbows, wrists, knees, ankles; metres, robot scale) of the
geometric solution and of the refined one, the limit violations, and the wall time of each
stage (median of ``--repeat`` runs, one thread).  The floor: whole-body refinement of 200
frames in at most 300 ms.

``--feasibility`` adds, for the human windows, the feasibility stage of
:meth:`NaoRobot.feasible` (planted legs and CoM, self-collision check and correction with
python-fcl, toppra retiming, the gate on the exported keyframes) and its time split by step;
the floor of issue 11 is IK plus feasibility for 200 frames in at most 300 ms.

Usage::

    python benchmarks/bench_ik.py
    python benchmarks/bench_ik.py --frames 200 --repeat 7 --iterations 10
"""
from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
import torch

from haul.robots.nao import NaoRobot


def human_windows(frames: int, max_windows: int):
    from haul.data.synthetic import SyntheticSource
    from haul.skeleton.models import MOCAP31
    from haul.skeleton.shared import normalise, to_shared

    recs = SyntheticSource(progress=False, n_subjects=1, n_reps=1, layout="mocap31").load()
    seqs = [normalise(to_shared(r.positions, MOCAP31)) for r in recs]
    allp = np.concatenate(seqs)
    n = min(max_windows, len(allp) // frames)
    return [allp[i * frames:(i + 1) * frames] for i in range(n)]


def robot_windows(robot: NaoRobot, frames: int, n: int):
    out = []
    lo, hi = robot.lower, robot.upper
    t = torch.linspace(0, 1, frames)[:, None]
    for seed in range(n):
        g = torch.Generator().manual_seed(seed)
        f = 0.5 + 1.5 * torch.rand(robot.n_joints, generator=g)
        ph = 2 * math.pi * torch.rand(robot.n_joints, generator=g)
        q = robot.clamp((lo + hi) / 2 + 0.4 * (hi - lo) * torch.sin(2 * math.pi * f * t + ph))
        out.append(robot.forward(q))
    return out


def bench(robot: NaoRobot, windows, repeat: int, iterations: int):
    rows = []
    for P in windows:
        tg, tr = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            q0 = robot.geometric_ik(P)
            t1 = time.perf_counter()
            q, rep = robot.refine(q0, P, iterations=iterations)
            t2 = time.perf_counter()
            tg.append(t1 - t0)
            tr.append(t2 - t1)
        rows.append((rep, statistics.median(tg), statistics.median(tr)))
    return rows


def report(title: str, rows) -> float:
    mm = lambda x: 1000.0 * x  # noqa: E731
    print(f"\n{title}: {len(rows)} windows")
    print(f"  {'':24s} {'mean err':>9s} {'max err':>9s} {'viol.':>6s} {'time':>9s}")
    g_mean = np.mean([r.error_before_mean for r, _, _ in rows])
    g_max = np.max([r.error_before_max for r, _, _ in rows])
    r_mean = np.mean([r.error_after_mean for r, _, _ in rows])
    r_max = np.max([r.error_after_max for r, _, _ in rows])
    tg = statistics.median([t for _, t, _ in rows])
    tr = statistics.median([t for _, _, t in rows])
    vb = sum(r.violations_before for r, _, _ in rows)
    va = sum(r.violations_after for r, _, _ in rows)
    print(f"  {'geometric (Eqs. 10-11)':24s} {mm(g_mean):7.2f}mm {mm(g_max):7.1f}mm {vb:6d} {1000 * tg:7.1f}ms")
    print(f"  {'+ refinement':24s} {mm(r_mean):7.2f}mm {mm(r_max):7.1f}mm {va:6d} {1000 * tr:7.1f}ms"
          f"  ({rows[0][0].iterations} Gauss-Newton iterations)")
    print(f"  geometric + refinement: {1000 * (tg + tr):.1f} ms per {rows[0][0].frames} frames")
    return tr


def bench_feasibility(robot: NaoRobot, windows, repeat: int, fps: float = 30.0):
    """Median seconds of IK and of the feasibility stage per window, with the steps' split."""
    import cProfile
    import pstats

    rows = []
    for P in windows:
        ti, tf, ci, cf = [], [], [], []
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            q, _ = robot.ik(P)
            t1, c1 = time.perf_counter(), time.process_time()
            _, _, rep = robot.feasible(q, P, fps)
            t2, c2 = time.perf_counter(), time.process_time()
            ti.append(t1 - t0)
            tf.append(t2 - t1)
            ci.append(c1 - c0)
            cf.append(c2 - c1)
        rows.append((statistics.median(ti), statistics.median(tf), rep, statistics.median(ci), statistics.median(cf)))
    # one profiled run: where the feasibility time goes
    prof = cProfile.Profile()
    q, _ = robot.ik(windows[0])
    prof.enable()
    robot.feasible(q, windows[0], fps)
    prof.disable()
    st = pstats.Stats(prof)
    split = {}
    for (file, _, fn), (_, _, _, cum, _) in st.stats.items():
        for key, (f_end, name) in {"balance (plant)": ("balance.py", "plant"), "support check": ("balance.py", "support_check"),
                                   "self-collision check (fcl)": ("collision.py", "colliding"),
                                   "self-collision correction": ("collision.py", "correct"),
                                   "retiming (toppra)": ("timing.py", "retime")}.items():
            if file.endswith(f_end) and fn == name:
                split[key] = cum
    return rows, split


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--windows", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--iterations", type=int, default=None, help="default: the robot's ik.iterations")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    ap.add_argument("--feasibility", action="store_true", help="also time the feasibility stage (issue 11)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    robot = NaoRobot(dtype=getattr(torch, args.dtype))
    its = robot.ik_options["iterations"] if args.iterations is None else args.iterations
    print(f"NAO IK benchmark: {args.frames} frames per window, {args.threads} thread(s), {args.dtype}, "
          f"torch {torch.__version__}")
    robot.ik(robot_windows(robot, args.frames, 1)[0])  # warm up
    t_h = report("synthetic human motion (mocap31 -> shared -> normalised)",
                 bench(robot, human_windows(args.frames, args.windows), args.repeat, its))
    t_r = report("robot's own smooth motion (FK of smooth joint trajectories)",
                 bench(robot, robot_windows(robot, args.frames, args.windows), args.repeat, its))
    worst = max(t_h, t_r)
    verdict = "OK" if worst <= 0.300 else "OVER"
    print(f"\nfloor: whole-body refinement of {args.frames} frames <= 300 ms: {1000 * worst:.1f} ms [{verdict}]")
    if args.feasibility:
        rows, split = bench_feasibility(robot, human_windows(args.frames, args.windows), max(1, args.repeat // 2))
        ti = statistics.median([r[0] for r in rows])
        tf = statistics.median([r[1] for r in rows])
        ok = sum(bool(r[2]["ok"]) for r in rows)
        print(f"\nfeasibility stage (human windows, 30 fps): {ok} of {len(rows)} windows pass the gate")
        print(f"  IK {1000 * ti:.1f} ms + feasibility {1000 * tf:.1f} ms = {1000 * (ti + tf):.1f} ms per {args.frames} frames "
              f"(CPU time of this process: {1000 * statistics.median([r[3] for r in rows]):.1f} + "
              f"{1000 * statistics.median([r[4] for r in rows]):.1f} ms)")
        for k, v in sorted(split.items(), key=lambda kv: -kv[1]):
            print(f"    {k:28s} {1000 * v:7.1f} ms (one profiled run, cumulative)")
        v2 = "OK" if ti + tf <= 0.300 else "OVER"
        print(f"floor: IK plus feasibility of {args.frames} frames <= 300 ms: {1000 * (ti + tf):.1f} ms [{v2}]")
        # the export path alone: without the diagnostic check of the IK output as it came
        lean = NaoRobot(dtype=robot.dtype, feasibility={"report_before": False})
        rows2, _ = bench_feasibility(lean, human_windows(args.frames, args.windows), max(1, args.repeat // 2))
        ti2 = statistics.median([r[0] for r in rows2])
        tf2 = statistics.median([r[1] for r in rows2])
        c2 = statistics.median([r[3] for r in rows2]) + statistics.median([r[4] for r in rows2])
        v3 = "OK" if ti2 + tf2 <= 0.300 else "OVER"
        print(f"floor, export path only (feasibility.report_before=false): {1000 * (ti2 + tf2):.1f} ms "
              f"(CPU time {1000 * c2:.1f} ms) [{v3}]")


if __name__ == "__main__":
    main()
