"""What a long live session holds: the memory a :class:`haul.stream.OnlineRecognizer` keeps per
frame pushed, and so per hour of a sensor's stream.

A live session (``task=stream input=-``) writes its files at the end, from what it kept: every
window's and live window's start, end, label, tracked frames and milliseconds, their class scores,
and whether each frame was tracked (the buffer of the last window's frames is fixed).  This
trains the app's default model (``encoder=fisher classifier=linear_svm``) on the synthetic
subjects 1-4 through :class:`haul.ActionRecognizer`, pushes ``--frames`` frames of the synthetic
test subjects with the packaged ``stream.*`` defaults, and measures with :mod:`tracemalloc` the
memory held after the first quarter of the frames and at the end: the growth per frame, times
``--fps`` x 3600, is the growth per hour.

Measured 2026-12-24 (40 000 frames at 30 fps, 15 classes, windows every 5 frames, a live window
every frame; this script on the code before the windows were packed, in a ``git worktree`` of
9d76e7e, then on the code after, one after the other): 206 bytes per frame (22.2 MB an hour)
before, 126 bytes (13.6 MB an hour) after; 51 s and 53 s for the pushes, with tracemalloc on.
Then with the live windows' scores kept for the last ``stream.live_memory`` (1024) only, the
same way against the code before that (95bde99): 126 bytes (13.6 MB an hour) before, 64 bytes
(6.9 MB an hour) after; 85 s and 91 s (the machine busier than in the first pair).

Usage::

    python benchmarks/bench_stream_memory.py [--frames 40000] [--fps 30]
"""
from __future__ import annotations

import argparse
import sys
import time
import tracemalloc

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=40000, help="frames pushed (at least 8)")
    ap.add_argument("--fps", type=float, default=30.0, help="the stream's rate (the synthetic data's is 30 fps)")
    args = ap.parse_args(argv)
    if args.frames < 8:
        ap.error("--frames must be at least 8")
    import torch
    from threadpoolctl import threadpool_limits

    from haul import ActionRecognizer
    from haul.data.synthetic import SyntheticSource

    torch.set_num_threads(1)
    threadpool_limits(1)
    recs = SyntheticSource(progress=False).load()
    train = [r for r in recs if r.subject in ("1", "2", "3", "4")]
    est = ActionRecognizer().fit(train, [r.label for r in train], [r.subject for r in train])
    stream = np.concatenate([r.positions for r in recs if r.subject in ("5", "6")]).astype(np.float64)
    online = est.online(fps=args.fps)
    tracemalloc.start()
    t0, quarter, held = time.perf_counter(), args.frames // 4, {}
    for i in range(args.frames):
        online.push(stream[i % len(stream)])
        if i + 1 in (quarter, args.frames):
            held[i + 1] = tracemalloc.get_traced_memory()[0]
    seconds = time.perf_counter() - t0
    tracemalloc.stop()
    per = (held[args.frames] - held[quarter]) / (args.frames - quarter)
    print(f"{args.frames} frames at {args.fps:g} fps ({len(est.classes_)} classes): {len(online.windows)} windows, "
          f"{online.n_live} live windows, {seconds:.0f} s")
    print(f"memory held: {per:.0f} bytes per frame pushed, {per * args.fps * 3600 / 1e6:.1f} MB per hour of stream")
    return 0


if __name__ == "__main__":
    sys.exit(main())
