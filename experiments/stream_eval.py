"""Online recognition (``task=stream``) on long recordings built from held-out test subjects.

For MSR Action3D (train 1,3,5,7,9; test 2,4,6,8,10) and the synthetic dataset (train 1-4;
test 5, 6): train ``encoder=fisher features=combined_arms classifier=linear_svm`` (the
packaged options; ``--classifier fv_nbnn``: the one ``+dataset=msr_action3d`` brings) on the
training subjects, then
concatenate every recording of each test subject, in a seeded random order, into one long
unsegmented sequence, label it window by window (:func:`haul.stream.label_stream`) and score the
per-frame labels against the true label of each frame.  Window and hop are the app's defaults
(:class:`haul.schema.StreamConfig`) unless given; nothing is tuned on the test subjects.

Usage::

    /work/bin/hpy experiments/stream_eval.py [--window 30 --hop 5] [--classifier fv_nbnn] [--out /tmp/stream_eval]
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
from haul.stream import frame_accuracy, label_stream, timeline_png  # noqa: E402

# the packaged options (haul.schema defaults), features=combined_arms as for Kinect recognition
CFG = {"skeleton": {"name": "shared", "center": "frame", "scale": "height", "body_frame": "heading", "reference_frames": 10},
       "features": group_config("features", "combined_arms"), "aligner": {"name": "dtw", "length": 200},
       "encoder": group_config("encoder", "fisher"), "classifier": group_config("classifier", "linear_svm"),
       "mode": {"name": "individual"}, "seed": 0, "device": "cpu"}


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
    ap.add_argument("--classifier", default="linear_svm", choices=["linear_svm", "fv_nbnn"])
    ap.add_argument("--out", default="/tmp/haul_stream_eval")
    args = ap.parse_args(argv)
    cfg = {**CFG, "classifier": group_config("classifier", args.classifier)}
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(1)  # NumPy's BLAS on one thread too
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    reg = build_registries()
    shared = Path(os.environ.get("HAUL_SHARED", Path(__file__).resolve().parents[2] / "shared"))
    report = {"window": args.window, "hop": args.hop, "smooth": args.smooth, "classifier": args.classifier,
              "datasets": {}}
    for name, recs, train_subj, test_subj in datasets(shared):
        train = [r for r in recs if r.subject in train_subj]
        rec = Recognizer(OmegaConf.create(cfg), reg)
        xi = rec.preprocess(train)
        samples = rec.samples(xi, [r.label for r in train], [r.subject for r in train])
        rec.fit(rec.represent(samples, keep=True, fit_on=range(len(samples))), [s.label for s in samples],
                samples=samples)
        fast = FastRecognizer.from_recognizer(rec)
        rng = np.random.default_rng(0)
        rows, all_pred, all_truth, ms = [], [], [], []
        for s in test_subj:
            mine = [r for r in recs if r.subject == s]
            order = [mine[i] for i in rng.permutation(len(mine))]
            pos = np.concatenate([r.positions for r in order])
            truth = [r.label for r in order for _ in range(r.n_frames)]
            c0 = time.thread_time()
            res = label_stream(fast, pos, order[0].skeleton, window=args.window, hop=args.hop, smooth=args.smooth)
            cpu_ms = 1000 * (time.thread_time() - c0) / len(res["windows"])
            acc = frame_accuracy(res["frame_labels"], truth)
            rows.append({"subject": s, "frames": len(pos), "recordings": len(order), "windows": len(res["windows"]),
                         "frame_accuracy": acc, "ms_per_window_median": float(np.median(res["ms_per_window"])),
                         "cpu_ms_per_window_mean": cpu_ms})
            all_pred += res["frame_labels"]
            all_truth += truth
            ms += res["ms_per_window"]
            if s == test_subj[0]:
                timeline_png(out_dir / f"{name}_subject{s}_timeline.png", res["frame_labels"][:600], fast.classes,
                             truth=truth[:600], fps=float(order[0].fps),
                             title=f"{name}, test subject {s} (first 600 frames): frame accuracy {100 * acc:.1f}%")
            print(f"{name} subject {s}: {len(order)} recordings, {len(pos)} frames, {len(res['windows'])} windows: "
                  f"frame accuracy {100 * acc:.1f}%, {np.median(res['ms_per_window']):.2f} ms/window (median wall), "
                  f"{cpu_ms:.2f} ms/window (mean CPU)", flush=True)
        total = frame_accuracy(all_pred, all_truth)
        report["datasets"][name] = {"subjects": rows, "frame_accuracy": total, "ms_per_window_median": float(np.median(ms))}
        print(f"{name}: frame-wise accuracy {100 * total:.1f}% over {len(all_truth)} frames; "
              f"{np.median(ms):.2f} ms per window (median wall)", flush=True)
    (out_dir / "stream_eval.json").write_text(json.dumps(report, indent=1))
    print(f"wrote {out_dir / 'stream_eval.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
