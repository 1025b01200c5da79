"""Online recognition (``task=stream``) on long recordings built from held-out test subjects.

For MSR Action3D (train 1,3,5,7,9; test 2,4,6,8,10) and the synthetic dataset (train 1-4;
test 5, 6): train ``encoder=fisher features=combined_arms classifier=linear_svm`` (the
packaged options; ``--classifier fv_nbnn``: the one ``+dataset=msr_action3d`` brings) on the
training subjects, then
concatenate every recording of each test subject, in a seeded random order, into one long
unsegmented sequence, label it window by window (:func:`haul.stream.label_stream`) and score the
per-frame labels against the true label of each frame.  Window and hop are the app's defaults
(:class:`haul.schema.StreamConfig`) unless given; nothing is tuned on the test subjects.

``--train-windows 20,30``: the model is trained with ``mode.train_windows=[20,30]`` (windows of
the training recordings as training samples too: a model for streams; chosen by
``stream_cv.py --both --train-windows 20,30``).  Measured 2026-12-24, once, ``--classifier
fv_nbnn``: frame labels 77.9 % on MSR Action3D and 94.2 % on the synthetic data (77.7 % and
94.0 % without), as seen live 55.7 % and 79.8 % (51.9 % and 74.6 %); 1.70 / 1.37 ms per window,
1.47 / 1.17 ms per live window.
With ``--live-lag 0.5`` too (``stream.live_lag``: each frame scored by its label half a second
after it; once, 2026-12-24): 63.9 % on MSR Action3D and 89.6 % on the synthetic data, the frame
labels (77.9 %, 94.2 %) and the live labels (55.7 %, 79.8 %) as before.

What a live sensor changes (the defaults change nothing):

* ``--fps F``: the test streams are played at ``F`` frames per second (linear interpolation from
  the recordings' rate), and the recognizer is told the rate (``stream.fps``): the window and hop
  (frames at the model's rate) span the same time in the stream's frames, and each window is
  resampled to the model's rate.  ``--naive`` does not tell it: the window and hop are scaled
  here to the same time, and the windows are labelled at the stream's rate, as before
  ``stream.fps`` existed.  Frame accuracy is scored on the stream's frames.
* ``--drop P``: the sensor drops about a fraction ``P`` of the frames (seeded, at random); the
  others carry their times and are put on the model's clock (``OnlineRecognizer.push(frame, t)``,
  ``stream.timestamps``), or with ``--naive`` are pushed as if evenly spaced.  Each delivered
  frame is scored (with the label of the nearest frame on the model's clock).
* ``--lost P``: about a fraction ``P`` of the frames lose the skeleton (all joints zero), in gaps
  of 1 to ``--gap`` frames at seeded random places, as a Kinect does when the person is occluded
  or turns away.  Untracked frames are labelled ``untracked``; the accuracy is given over all
  frames (an untracked frame counts as wrong) and over the tracked frames.

Measured 2026-12-24, ``--classifier fv_nbnn``, one run each, with ``stream.switch`` 0.75 s, the
default chosen by ``stream_cv.py`` on the training subjects (frame-wise accuracy over all frames
/ over the tracked ones; median wall ms per window, one thread):

    options                        MSR Action3D                 synthetic
    (none)                         77.7 %, 1.26 ms               94.0 %, 1.19 ms
    --fps 30                       77.9 %, 1.39 ms (window 59)   94.0 % (already at 30 fps)
    --fps 30 --naive               46.1 %, 1.62 ms               94.0 %
    --lost 0.1 --gap 15            67.8 / 75.5 %, 1.41 ms        82.5 / 91.7 %, 1.37 ms
    --drop 0.2                     77.5 %, 1.23 ms               93.9 %, 1.19 ms
    --drop 0.2 --naive             76.0 %, 1.21 ms               91.2 %, 1.19 ms
    --drop 0.5                     73.6 %, 1.25 ms               93.7 %, 1.20 ms
    --drop 0.5 --naive             55.3 %, 1.23 ms               76.4 %, 1.21 ms

(the --lost and --drop 0.5 rows after the review commit, which decodes the frame labels over
the untracked frames; before it, with each run of tracked frames decoded apart: 66.4 / 74.0 and
79.9 / 88.8 %, and 93.6 % for the synthetic --drop 0.5).  Seen live (each frame scored by the
last window label printed when it came, :func:`haul.stream.live_labels`; not with --drop), the
first row gave 45.6 % (MSR Action3D) and 65.6 % (synthetic), one run (2026-12-24), when the printed
windows were those of the frame labels: a window's label speaks of its whole span, 2 s (1 s)
behind the last frame.  With ``stream.live_window`` 20 and ``stream.live_hop`` 1, chosen by
``stream_cv.py --live`` on the training subjects, the printed windows are 20 frames every frame:
**51.9 %** and **74.6 %**, 1.44 and 1.22 ms per live window, the frame labels unchanged (77.7 and
94.0 %), one run (2026-12-24; ``--live-window 0``: the printed windows as before).  And before, each frame its best class (``--switch 0``; the first row rerun with it the same day:
76.2 %, 1.20 ms and 85.6 %, 1.20 ms):

    options                        MSR Action3D                 synthetic
    (none)                         76.2 %, 1.35 ms               85.6 %, 1.42 ms
    --fps 30                       76.1 %, 1.48 ms (window 59)   85.6 % (already at 30 fps)
    --fps 30 --naive               46.8 %, 1.97 ms               85.6 %
    --fps 30, window 30, hop 5 of  62.4 %, 1.28 ms               85.6 %
    the stream's frames (1 s)
    --lost 0.1 --gap 15            65.9 / 73.4 %, 1.37 ms        75.9 / 84.4 %, 1.35 ms
    --lost 0.1 --gap 15, the zero  59.1 / 65.9 %                 73.3 / 81.5 %
    frames scored as before
    --drop 0.2                     75.8 %, 1.63 ms               85.7 %, 1.92 ms
    --drop 0.2 --naive             76.3 %, 1.55 ms               86.3 %, 1.36 ms
    --drop 0.5                     71.5 %, 2.16 ms               86.0 %, 2.11 ms
    --drop 0.5 --naive             59.9 %, 2.33 ms               82.9 %, 1.83 ms

(the last row: a one-off run with ``OnlineRecognizer`` labelling each raw window, zero frames
included, as it did before it knew untracked frames; not kept.  The --lost row's times are
those after the gap frames were filled in one product (``haul.data.resample.interp_frames``): 1.49
and 1.45 ms before, with the same labels.)  A 30 fps Kinect against a
model of 15 fps recordings loses 29 points unless the stream's rate is given, and 14 when the
window counts the stream's frames, as it did before it counted the model's (the row before the
last: a one-off copy of this script, on cd2ba8e, with the rate given and the window not scaled).

Usage::

    /work/bin/hpy experiments/stream_eval.py [--window 30 --hop 5] [--switch 0.75] [--classifier fv_nbnn] [--out /tmp/stream_eval]
    /work/bin/hpy experiments/stream_eval.py --classifier fv_nbnn --fps 30 [--naive]
    /work/bin/hpy experiments/stream_eval.py --classifier fv_nbnn --lost 0.1 --gap 15
    /work/bin/hpy experiments/stream_eval.py --classifier fv_nbnn --drop 0.5 [--naive]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from haul.estimators._config import group_config  # noqa: E402
from haul.fast import FastRecognizer  # noqa: E402
from haul.recognition import Recognizer  # noqa: E402
from haul.registry import build_registries  # noqa: E402
from haul.schema import StreamConfig  # noqa: E402
from haul.data.record import median_fps  # noqa: E402
from haul.data.resample import resample_even  # noqa: E402
from haul.stream import UNTRACKED, WEIGHTS, frame_accuracy, input_frames, label_stream, live_labels, timeline_png  # noqa: E402

# the packaged options (haul.schema defaults), features=combined_arms as for Kinect recognition
CFG = {"skeleton": {"name": "shared", "center": "frame", "scale": "height", "body_frame": "heading", "reference_frames": 10},
       "features": group_config("features", "combined_arms"), "aligner": {"name": "dtw", "length": 200},
       "encoder": group_config("encoder", "fisher"), "classifier": group_config("classifier", "linear_svm"),
       "mode": {"name": "individual"}, "seed": 0, "device": "cpu"}


def fit_fast(cfg, reg, train) -> FastRecognizer:
    """The fast path of a :class:`haul.recognition.Recognizer` of ``cfg`` (a dict) fitted on the
    records ``train``, at their median rate, as the app's label stage fits it."""
    rec = Recognizer(OmegaConf.create(cfg), reg)
    rec.fps_ = median_fps(train)
    xi = rec.preprocess(train)
    samples = rec.samples(xi, [r.label for r in train], [r.subject for r in train])
    rec.fit(rec.represent(samples, keep=True, fit_on=range(len(samples))), [s.label for s in samples], samples=samples)
    return FastRecognizer.from_recognizer(rec)


def datasets(shared: Path):
    from haul.data.synthetic import SyntheticSource

    out = []
    root = shared / "data" / "msr-action3d"
    if root.is_dir():
        from haul.data.sources.kinect import MsrAction3DSource

        out.append(("msr_action3d", MsrAction3DSource(str(root), min_frames=8, progress=False).load(),
                    {"1", "3", "5", "7", "9"}, ["2", "4", "6", "8", "10"]))
    out.append(("synthetic", SyntheticSource(progress=False).load(), {"1", "2", "3", "4"}, ["5", "6"]))
    return out


def main(argv=None) -> int:
    d = StreamConfig()
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--window", type=int, default=d.window)
    ap.add_argument("--hop", type=int, default=d.hop)
    ap.add_argument("--smooth", type=int, default=d.smooth)
    ap.add_argument("--switch", type=float, default=d.switch, help="stream.switch (0: each frame its best class)")
    ap.add_argument("--weight", default=d.weight, choices=list(WEIGHTS), help="stream.weight (of the frame labels)")
    ap.add_argument("--live-window", type=int, default=d.live_window,
                    help="stream.live_window (0: the windows above, as before stream.live_window)")
    ap.add_argument("--live-hop", type=int, default=d.live_hop, help="stream.live_hop")
    ap.add_argument("--live-lag", type=float, default=d.live_lag, help="stream.live_lag: also score each frame by its "
                    "label that many seconds after it (not with --drop)")
    ap.add_argument("--classifier", default="linear_svm", choices=["linear_svm", "fv_nbnn"])
    ap.add_argument("--out", default="/tmp/haul_stream_eval")
    ap.add_argument("--fps", type=float, default=None, help="play the test streams at this rate")
    ap.add_argument("--naive", action="store_true", help="with --fps: do not tell the recognizer the rate")
    ap.add_argument("--lost", type=float, default=0.0, help="fraction of frames without a skeleton")
    ap.add_argument("--gap", type=int, default=15, help="longest gap of --lost, frames")
    ap.add_argument("--drop", type=float, default=0.0,
                    help="fraction of frames the sensor drops; the others carry their times (stream.timestamps)")
    ap.add_argument("--train-windows", default="", help="mode.train_windows (comma-separated frame counts): the "
                    "model is trained on windows of the training recordings too")
    ap.add_argument("--window-stride", type=int, default=5, help="mode.window_stride")
    ap.add_argument("--train-transitions", default="", help="mode.train_transitions (comma-separated frame counts): "
                    "windows across changes of action as training samples of the action they end in")
    args = ap.parse_args(argv)
    cfg = {**CFG, "classifier": group_config("classifier", args.classifier),
           "mode": {"name": "individual", "train_windows": [int(c) for c in args.train_windows.split(",") if c],
                    "window_stride": args.window_stride,
                    "train_transitions": [int(c) for c in args.train_transitions.split(",") if c]}}
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(1)  # NumPy's BLAS on one thread too
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    reg = build_registries()
    shared = Path(os.environ.get("HAUL_SHARED", Path(__file__).resolve().parents[2] / "shared"))
    report = {"window": args.window, "hop": args.hop, "smooth": args.smooth, "switch": args.switch, "weight": args.weight, "classifier": args.classifier,
              "fps": args.fps, "naive": args.naive, "lost": args.lost, "gap": args.gap,
              "train_windows": cfg["mode"]["train_windows"], "window_stride": args.window_stride,
              "train_transitions": cfg["mode"]["train_transitions"], "datasets": {}}
    for name, recs, train_subj, test_subj in datasets(shared):
        train = [r for r in recs if r.subject in train_subj]
        fast = fit_fast(cfg, reg, train)
        rng = np.random.default_rng(0)
        rows, all_pred, all_truth, all_tracked, ms, live_pairs, live_ms, lag_pairs = [], [], [], [], [], [], [], []
        fps0 = float(fast.fps)
        fps = args.fps or fps0
        # the window and hop count frames at the model's rate; told the rate, the recognizer spans
        # the same time in the stream's frames, and --naive does it here, without the resampling
        w_in, h_in = input_frames(args.window, args.hop, fps0, fps)  # in the stream's frames
        window, hop = (w_in, h_in) if args.naive else (args.window, args.hop)
        lw = args.live_window or None
        if lw is None:
            live_opts = {"live_window": None}
        else:
            lw_in, lh_in = input_frames(lw, args.live_hop, fps0, fps)
            live_opts = {"live_window": lw_in, "live_hop": lh_in} if args.naive else {"live_window": lw, "live_hop": args.live_hop}
        for s in test_subj:
            mine = [r for r in recs if r.subject == s]
            order = [mine[i] for i in rng.permutation(len(mine))]
            pos = np.concatenate([r.positions for r in order])
            truth = np.array([r.label for r in order for _ in range(r.n_frames)])
            if fps != fps0:  # the same motion at another rate; each frame's truth that of the nearest
                pos = resample_even(np.arange(len(pos)) / fps0, pos, 1.0 / fps).astype(np.float32)
                truth = truth[np.minimum(np.rint(np.arange(len(pos)) * fps0 / fps).astype(int), len(truth) - 1)]
            tracked = np.ones(len(pos), bool)
            if args.lost > 0:
                while (~tracked).mean() < args.lost:
                    a = int(rng.integers(len(pos)))
                    tracked[a:a + int(rng.integers(1, args.gap + 1))] = False
                pos = np.where(tracked[:, None, None], pos, 0.0).astype(np.float32)
            c0 = time.thread_time()
            if args.drop > 0:  # dropped frames: the others timestamped, or (--naive) pushed as if none were missing
                keep = rng.random(len(pos)) >= args.drop
                keep[0] = True
                pos, tracked, truth = pos[keep], tracked[keep], truth[keep]
                times = np.flatnonzero(keep) / fps
                if args.naive:
                    res = label_stream(fast, pos, order[0].skeleton, window=window, hop=hop, smooth=args.smooth,
                                       switch=args.switch, weight=args.weight, **live_opts)
                else:
                    res = label_stream(fast, pos, order[0].skeleton, window=window, hop=hop, smooth=args.smooth,
                                       switch=args.switch, weight=args.weight, times=times, **live_opts)
                    # the frames labelled are on the model's clock: each kept frame gets the nearest one's label
                    near = np.clip(np.rint((times - res["times"][0]) * fps0).astype(int), 0, len(res["times"]) - 1)
                    res["frame_labels"] = [res["frame_labels"][k] for k in near]
            else:
                res = label_stream(fast, pos, order[0].skeleton, window=window, hop=hop, smooth=args.smooth,
                                   fps=None if args.naive else fps, switch=args.switch, weight=args.weight,
                                   live_lag=args.live_lag, **live_opts)
            truth = truth.tolist()
            # CPU per window scored: the frame labels' windows and the live ones (when they are others)
            cpu_ms = 1000 * (time.thread_time() - c0) / (len(res["windows"]) + (len(res["live_windows"]) if lw else 0))
            acc = frame_accuracy(res["frame_labels"], truth)
            # as seen live: each frame scored by the label on screen when it came (not with --drop,
            # whose windows count the model's frames)
            shown = live_labels(res["live_windows"], len(truth)) if args.drop <= 0 else []
            live_ms += res["ms_per_live_window"]
            seen = [(p, t) for p, t in zip(shown, truth) if p is not None]
            live_pairs += seen
            lag_pairs += [(p, t) for p, t in zip(res.get("lagged_labels", []), truth) if p is not None]
            acc_tr = frame_accuracy([p for p, k in zip(res["frame_labels"], tracked) if k],
                                    [t for t, k in zip(truth, tracked) if k])
            rows.append({"subject": s, "frames": len(pos), "recordings": len(order), "windows": len(res["windows"]),
                         "frame_accuracy": acc, "frame_accuracy_tracked": acc_tr, "lost": float((~tracked).mean()),
                         "untracked_labels": int(sum(l == UNTRACKED for l in res["frame_labels"])),
                         "ms_per_window_median": float(np.median(res["ms_per_window"])),
                         "cpu_ms_per_window_mean": cpu_ms})
            all_pred += res["frame_labels"]
            all_truth += truth
            all_tracked += tracked.tolist()
            ms += res["ms_per_window"]
            if s == test_subj[0]:
                timeline_png(out_dir / f"{name}_subject{s}_timeline.png", res["frame_labels"][:600], fast.classes,
                             truth=truth[:600], fps=fps,
                             title=f"{name}, test subject {s} (first 600 frames): frame accuracy {100 * acc:.1f}%")
            print(f"{name} subject {s}: {len(order)} recordings, {len(pos)} frames, {len(res['windows'])} windows: "
                  f"frame accuracy {100 * acc:.1f}%, {np.median(res['ms_per_window']):.2f} ms/window (median wall), "
                  f"{cpu_ms:.2f} ms per window scored, live ones too (mean CPU)", flush=True)
        total = frame_accuracy(all_pred, all_truth)
        total_tr = frame_accuracy([p for p, k in zip(all_pred, all_tracked) if k],
                                  [t for t, k in zip(all_truth, all_tracked) if k])
        live = float(np.mean([p == t for p, t in live_pairs])) if live_pairs else None
        lagged = float(np.mean([p == t for p, t in lag_pairs])) if lag_pairs else None
        report["datasets"][name] = {"subjects": rows, "frame_accuracy": total, "frame_accuracy_tracked": total_tr,
                                    "live_frame_accuracy": live, "lagged_frame_accuracy": lagged,
                                    "live_lag": args.live_lag, "live_window": lw, "live_hop": args.live_hop,
                                    "ms_per_live_window_median": float(np.median(live_ms)) if live_ms else None,
                                    "fps": fps, "model_fps": fps0, "window": w_in, "hop": h_in,
                                    "ms_per_window_median": float(np.median(ms))}
        print(f"{name}: frame-wise accuracy {100 * total:.1f}% over {len(all_truth)} frames "
              f"({100 * total_tr:.1f}% over the {sum(all_tracked)} tracked); stream at {fps:g} fps, model at {fps0:g}, "
              f"window {w_in}, hop {h_in}{' (rate not given)' if args.naive else ''}; "
              f"{np.median(ms):.2f} ms per window (median wall)"
              + (f"; as seen live (the last label printed at each frame, live window {lw or args.window}): {100 * live:.1f}%, "
                 f"{np.median(live_ms):.2f} ms per live window" if live is not None else "")
              + (f"; {args.live_lag:g} s late (stream.live_lag): {100 * lagged:.1f}%" if lagged is not None else ""),
              flush=True)
    (out_dir / "stream_eval.json").write_text(json.dumps(report, indent=1))
    print(f"wrote {out_dir / 'stream_eval.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
