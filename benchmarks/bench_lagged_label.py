"""What ``stream.live_lag`` costs a live session: :meth:`haul.stream.OnlineRecognizer.lagged_label`
against the push of the frame it follows, side by side in one run, in this process, one thread.

The frames are those :mod:`haul.emit` plays (the synthetic test subjects 5 and 6 by default, or
``--source``/files) at the model's rate; each is pushed into an :class:`OnlineRecognizer` with
the app's stream options (``StreamConfig``: windows of 30 frames every 5, live windows of 20
every frame), and after each push the label of the frame ``--lag`` seconds back is asked for.
Prints the median time of each and their ratio.

Measured 2026-12-24 on this machine (2 shared cores, a CI run beside it), one run, a model of
the README's first command without its robot stage (``+dataset=synthetic robot.name=null``:
``classifier=linear_svm``, 15 classes, 30 fps), ``--frames 1500 --lag 0.5``: push median
0.801 ms, ``lagged_label(0.5)`` median 0.045 ms (ratio 0.056; 1481 live windows).

Usage::

    python benchmarks/bench_lagged_label.py --model RUN/model.pt [--frames 1500] [--lag 0.5]
        [--source msr_action3d FILE ...]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    import torch
    from threadpoolctl import threadpool_limits

    from haul.emit import add_recording_arguments, recordings
    from haul.registry import get_registries
    from haul.schema import StreamConfig
    from haul.stream import OnlineRecognizer
    from haul.tasks.stream import load_fast

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="a run's model.pt (encoder=fisher)")
    add_recording_arguments(ap)
    ap.add_argument("--frames", type=int, default=1500, help="frames pushed (the recordings repeated as needed)")
    ap.add_argument("--lag", type=float, default=0.5, help="stream.live_lag, seconds")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    fast, skeleton = load_fast(Path(args.model), get_registries())
    recs = recordings(args.source, args.files, fps=fast.fps)
    pos = np.concatenate([r.positions for r in recs]).astype(np.float64)
    d = StreamConfig()
    online = OnlineRecognizer(fast, skeleton or recs[0].skeleton, window=d.window, hop=d.hop, smooth=d.smooth,
                              switch=d.switch, live_window=d.live_window, live_hop=d.live_hop,
                              live_memory=d.live_memory, weight=d.weight, live_lag=args.lag)
    push, lagged = [], []
    with threadpool_limits(1):
        for f in pos[np.arange(args.frames) % len(pos)]:
            t0 = time.perf_counter()
            online.push(f)
            t1 = time.perf_counter()
            online.lagged_label()
            t2 = time.perf_counter()
            push.append(t1 - t0)
            lagged.append(t2 - t1)
    p, q = 1000.0 * float(np.median(push)), 1000.0 * float(np.median(lagged))
    print(f"{args.frames} frames at {fast.fps:g} fps, {len(fast.classes)} classes, {online.n_live} live windows: push "
          f"median {p:.3f} ms, lagged_label({args.lag:g}) median {q:.3f} ms; lagged_label / push {q / p:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
