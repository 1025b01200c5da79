"""A live session as a sensor meets it: from the moment a frame's line is written into
``python -m haul task=stream input=-`` to the moment the line of the live window it completes
comes out, and how many frames a second the session can take.

The session runs as the README shows it, a child process on a pipe (one thread:
``threads=1``).  The frames are those :mod:`haul.emit` plays (the synthetic test subjects 5 and
6 by default, or ``--source``/files) at ``--fps``.  Two runs of the same frames:

* **paced**: each frame written at its time, as a sensor sends it (``--fps``); for every live
  window, the time from the write of its last frame to the arrival of its line (median, 95th
  percentile and largest, in milliseconds): the delay a person watching the labels sees on top
  of the window itself;
* **flood**: every frame written at once; the frames per second the session labels, from the
  first line written to the last window's line (so the largest sensor rate it keeps up with).

Measured 2026-12-24 on this machine (2 shared cores, nothing else running), one run each,
``--frames 3000`` at 30 fps:

* the model of the README's first command (synthetic, ``classifier=linear_svm``, 15 classes,
  30 fps: a live window every frame): paced, median 1.52 ms, 95th percentile 2.17 ms, largest
  3.57 ms (2981 live windows); flood, 2008 frames per second (66.9 x a 30 fps sensor);
* an MSR Action3D model (``+dataset=msr_action3d dataset.protocol=loso dataset.test_subjects=[]``:
  ``classifier=fv_nbnn``, 20 classes, 15 fps, fitted on the training subjects 1, 3, 5, 7, 9; a
  live window every 2 frames of 30 fps), playing the 20 recordings ``a*_s01_e01`` of training
  subject 1 resampled to 30 fps: paced, median 1.89 ms, 95th percentile 2.98 ms, largest
  4.29 ms (1481 live windows); flood, 2546 frames per second (84.9 x).

Those runs were before ``stream.journal`` (on by default since), which every run now measures
with it and without, side by side (``--journal both``).  Measured 2026-12-24 later (the same
machine, busier: the figures above were not reached that day), the first command's model,
``--frames 3000 --repeats 6``: paced, median 2.55 ms with the journal and 2.48 ms without (95th
percentile 3.88 / 3.85 ms; ratio 1.029); flood, 1079 and 1095 frames per second (ratio 0.985).

Usage::

    python benchmarks/bench_live_latency.py --model RUN/model.pt [--frames 3000] [--fps 30]
        [--source msr_action3d FILE ...]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import List, Tuple

import numpy as np


def session(model: str, lines: List[str], fps: float, paced: bool, folder: Path,
            journal: bool = True) -> Tuple[np.ndarray, List, float]:
    """Feed ``lines`` to a live session of ``model`` (``stream.journal=journal``); the write time
    of every line, the lines that came out with their arrival times (``[(t, line)]``), and the
    time the last came."""
    cmd = [sys.executable, "-m", "haul", "task=stream", f"model={model}", "input=-", f"stream.fps={fps:g}", "threads=1",
           f"stream.journal={str(journal).lower()}", f"hydra.run.dir={folder}"]
    p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         bufsize=1, env=dict(os.environ, OMP_NUM_THREADS="1"))
    got: List = []

    def read() -> None:
        for line in p.stdout:
            got.append((time.perf_counter(), line))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    time.sleep(3.0)  # the model loaded before the first frame, as a session waits for its sensor
    sent = np.empty(len(lines))
    t0 = time.perf_counter()
    for i, line in enumerate(lines):
        if paced:
            time.sleep(max(0.0, t0 + i / fps - time.perf_counter()))
        sent[i] = time.perf_counter()
        p.stdin.write(line)
        if paced:
            p.stdin.flush()
    p.stdin.close()
    rc = p.wait(timeout=3600)
    reader.join(timeout=60)
    if rc != 0:
        raise SystemExit(f"the live session failed (exit {rc}): {p.stderr.read().strip()[-500:]}")
    return sent, got, got[-1][0] if got else time.perf_counter()


def main(argv=None) -> int:
    from haul.emit import add_recording_arguments, frame_lines, recordings

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="a run's model.pt (encoder=fisher)")
    add_recording_arguments(ap)
    ap.add_argument("--frames", type=int, default=3000, help="frames sent (the recordings repeated as needed)")
    ap.add_argument("--fps", type=float, default=30.0, help="the sensor's rate")
    ap.add_argument("--repeats", type=int, default=5, help="flood runs of each mode (their median)")
    ap.add_argument("--journal", choices=("both", "on", "off"), default="both",
                    help="stream.journal of the sessions (both: each run with it and without, side by side)")
    args = ap.parse_args(argv)
    recs = recordings(args.source, args.files, fps=args.fps)
    pos = np.concatenate([r.positions for r in recs])
    lines = [line + "\n" for line in frame_lines(pos[np.arange(args.frames) % len(pos)])]
    modes = {"both": (True, False), "on": (True,), "off": (False,)}[args.journal]
    med, rates = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for journal in modes:  # paced, then flood: each with the journal on and off, one after the other
            on = "on" if journal else "off"
            sent, got, _ = session(args.model, lines, args.fps, True, Path(tmp) / f"paced-{on}", journal)
            lat = np.array([1000.0 * (t - sent[int(line.split()[1]) - 1]) for t, line in got if line[:1].isdigit()])
            med[journal] = np.median(lat)
            print(f"paced at {args.fps:g} fps, journal {on}, {args.frames} frames, {len(lat)} live windows: from the "
                  f"write of a window's last frame to its line, median {np.median(lat):.2f} ms, 95th percentile "
                  f"{np.percentile(lat, 95):.2f} ms, largest {lat.max():.2f} ms")
        took = {journal: [] for journal in modes}
        for r in range(args.repeats):  # short runs: repeated, the modes taking turns, each first every other time
            for journal in (modes if r % 2 == 0 else modes[::-1]):
                on = "on" if journal else "off"
                sent, got, last = session(args.model, lines, args.fps, False, Path(tmp) / f"flood-{on}-{r}", journal)
                windows = [t for t, line in got if line[:1].isdigit()]
                took[journal].append(windows[-1] - sent[0])
        for journal in modes:
            t = float(np.median(took[journal]))
            rate = rates[journal] = args.frames / t
            print(f"flood, journal {'on' if journal else 'off'}: {args.frames} frames labelled in {t:.2f} s (median of "
                  f"{args.repeats}), {rate:.0f} frames per second ({rate / args.fps:.1f} x a {args.fps:g} fps sensor)")
    if len(modes) == 2:
        print(f"journal on / off: paced median latency {med[True] / med[False]:.3f}, flood rate "
              f"{rates[True] / rates[False]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
