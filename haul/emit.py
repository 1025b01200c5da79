"""``python -m haul.emit``: skeleton recordings played as a live sensor's stream, for
``task=stream input=-`` without a sensor.

It writes one frame per line to standard output, in the format ``task=stream input=-`` reads
(:func:`haul.tasks.stream.stdin_frames`): the ``x y z`` of every joint, in a Kinect's camera space
(y up, metres) by default, so the consumer needs no option.  The recordings follow one another
with no pause, as one unsegmented stream; ``--realtime`` sends each frame at its time, as a
sensor would, and ``--truth FILE`` writes the true label of every frame sent (``frame,label``,
the rows of ``task=stream``'s ``frame_labels.csv``) to compare with what was recognised::

    python -m haul.emit --realtime | python -m haul task=stream model=RUN/model.pt input=-
    python -m haul.emit --source msr_action3d a01_s02_e01_skeleton3D.txt a05_s02_e01_skeleton3D.txt \\
        --fps 30 --timestamps | python -m haul task=stream model=RUN/model.pt input=- stream.timestamps=true

Without files it plays the embedded synthetic dataset's recordings of ``--subjects`` (default 5
and 6: the default run's test subjects, which its model was not trained on) in a random order of
``--seed``.  With ``--bodies N`` they are dealt, one after another, to N people seen at
once (body ids 1 to N, for ``stream.bodies=true``): each sensor frame holds a line of every
person who still has frames, as a Kinect tracking several people sends them.  With files, ``--source`` (a registered skeleton source, as ``dataset.source``)
reads them, and they are played in the order given.  ``--people`` plays instead every person of
one file that holds several (a source with ``read_bodies``: MSR Daily Activity 3D, NTU RGB+D, a
CSV with a ``body`` column) as the body of the same id, each from the file's frame it is first
seen in: the session sees the file as the sensor did, and labels each person as ``task=stream
input=FILE stream.bodies=true`` does.  A bad option or file is one line on standard error and
exit status 2, before any frame is written; a consumer that stops reading ends it quietly, as a
closed pipe ends any Unix tool.
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path
from typing import Iterator, List, Optional, Sequence

import numpy as np
from omegaconf import OmegaConf

from haul.data.record import SkeletonRecord
from haul.errors import HaulError
from haul.schema import DatasetConfig, StreamConfig
from haul.tasks.stream import _UNITS, _UP  # the conventions stdin_frames reads, inverted here

__all__ = ["frame_lines", "main", "recordings"]



def recordings(source: str = "synthetic", files: Sequence[str] = (), subjects: Sequence[str] = ("5", "6"),
               seed: int = 0, fps: Optional[float] = None, people: bool = False) -> List[SkeletonRecord]:
    """The recordings to play: ``files`` read by skeleton source ``source`` in their order, or
    without files the synthetic dataset's recordings of ``subjects`` in a random order of
    ``seed``; each at ``fps`` (resampled; None: its own rate).  With ``people``, every person of
    the one file (the source's ``read_bodies``: ``meta["body"]`` and ``meta["first_frame"]``)."""
    from haul.data.dataset import make_source
    from haul.registry import get_registries

    if fps is not None and not float(fps) > 0:
        raise HaulError(f"--fps: must be a positive frame rate in Hz, got {fps}")
    reg = get_registries()
    if people and len(files) != 1:
        raise HaulError(f"--people: plays the people of one file, got {len(files)} files")
    if files:
        out = []
        for f in files:
            path = Path(f)
            if not path.is_file():
                raise HaulError(f"{path}: no such file")
            dcfg = OmegaConf.structured(DatasetConfig(name=source, source=source, root=str(path.parent)))
            src = make_source(dcfg, reg, progress=False)
            if people and not src.multi_body:
                raise HaulError(f"--people: the '{source}' source holds one person per file")
            recs = src.read_bodies(path) if people else src.read_file(path)
            if not recs:
                raise HaulError(f"{path}: no usable recording for source '{source}'")
            out += recs
    else:
        if source != "synthetic":
            raise HaulError(f"--source {source} needs the files to play")
        dcfg = OmegaConf.structured(DatasetConfig())  # the default run's synthetic dataset
        recs = [r for r in make_source(dcfg, reg, progress=False).load() if r.subject in set(map(str, subjects))]
        if not recs:
            raise HaulError(f"--subjects: the synthetic dataset has no subject among {list(subjects)}")
        out = [recs[i] for i in np.random.default_rng(int(seed)).permutation(len(recs))]
    if people and fps is not None and any(float(fps) != r.fps for r in out):
        raise HaulError("--fps: --people plays a file's people at the file's own rate (each from its frame)")
    return [r.at_fps(fps if fps is not None else r.fps) for r in out]


def frame_lines(positions: np.ndarray, up: str = StreamConfig.up, units: str = StreamConfig.units) -> Iterator[str]:
    """The lines of frames ``positions`` (T, J, 3), haul's z-up frame in metres, as a sensor with
    ``stream.up=up`` and ``stream.units=units`` sends them (the inverse of
    :func:`haul.tasks.stream.stdin_frames`); a frame with a NaN stays ``nan``."""
    p = np.asarray(positions, np.float64)
    turn = _UP[up]
    if turn is not None:  # haul (x, y, z) is a y-up camera's (x, -z, y): back to (x, z, -y), then the sensor's signs
        p = np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1) * turn
    p = p / _UNITS[units]
    digits = 5 if units == "m" else 2
    for f in p:
        yield " ".join(f"{v:.{digits}f}" for v in f.reshape(-1))


def add_recording_arguments(ap: argparse.ArgumentParser) -> None:
    """The arguments of :func:`recordings` that every player of recordings takes (this module's
    command and the live benchmarks): ``files`` and ``--source``."""
    ap.add_argument("files", nargs="*", help="recordings to play (read by --source); none: the synthetic test subjects")
    ap.add_argument("--source", default="synthetic", help="skeleton source of the files (as dataset.source)")


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m haul.emit", description=__doc__.split("\n\n")[0].replace("``", ""))
    add_recording_arguments(ap)
    ap.add_argument("--subjects", default="5,6", help="without files: the synthetic subjects played (comma-separated)")
    ap.add_argument("--seed", type=int, default=0, help="without files: the seed of their random order")
    ap.add_argument("--fps", type=float, default=None, help="resample every recording to this rate (default: its own)")
    ap.add_argument("--realtime", action="store_true", help="send each frame at its time, as a sensor does")
    ap.add_argument("--timestamps", action="store_true", help="start each line with the frame's time in seconds "
                                                               "(for stream.timestamps=true)")
    ap.add_argument("--up", choices=sorted(_UP), default=StreamConfig.up, help="the frames' vertical axis (stream.up)")
    ap.add_argument("--units", choices=sorted(_UNITS), default=StreamConfig.units, help="stream.units")
    ap.add_argument("--bodies", type=int, default=0, help="deal the recordings to this many people seen at once "
                                                          "(a body id on every line, for stream.bodies=true); 0: one, no id")
    ap.add_argument("--people", action="store_true", help="play every person of the one file as a body of its own, "
                                                          "from the frame each is first seen in (for stream.bodies=true)")
    ap.add_argument("--truth", default=None, help="write the true label of every frame sent here (frame,label CSV; "
                                                  "with --bodies or --people body,frame,label)")
    args = ap.parse_args(argv)
    try:
        if args.bodies < 0:  # before the recordings are read
            raise HaulError(f"--bodies: must be from 0 to the number of recordings played, got {args.bodies}")
        if args.people and args.bodies:
            raise HaulError("--people: the people are the file's; leave --bodies out")
        recs = recordings(args.source, args.files, [s for s in args.subjects.split(",") if s], args.seed, args.fps,
                          people=args.people)
        if len({r.skeleton for r in recs}) > 1:
            raise HaulError(f"the recordings have different skeleton models: {sorted({r.skeleton for r in recs})}")
        if args.bodies > len(recs):
            raise HaulError(f"--bodies: must be from 0 to the {len(recs)} recordings played, got {args.bodies}")
        if args.people:  # a person each, with the file's ids, from the frame each is first seen in
            people, ids, starts = [[r] for r in recs], [r.meta["body"] for r in recs], [r.meta["first_frame"] for r in recs]
        else:
            people = [recs[b::args.bodies] for b in range(args.bodies)] if args.bodies else [recs]
            ids, starts = list(range(1, len(people) + 1)), None
        with_ids = bool(args.bodies or args.people)
        if args.truth:
            from haul.io import atomic_write_text

            rows = ["body,frame,label\n" if with_ids else "frame,label\n"]
            for b, mine in zip(ids, people):
                lead = f"{b}," if with_ids else ""
                rows += [f"{lead}{i},{lab}\n" for i, lab in enumerate(r.label for r in mine for _ in range(r.n_frames))]
            atomic_write_text(args.truth, "".join(rows))
    except (HaulError, OSError) as exc:
        print(f"haul.emit: error: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # a consumer that stops reading ends this quietly
    print(f"haul.emit: {len(recs)} recordings, {sum(r.n_frames for r in recs)} frames of skeleton "
          f"{recs[0].skeleton}", file=sys.stderr, flush=True)
    out, start = sys.stdout, time.monotonic()
    for t, frame in _sensor_frames(people, args.up, args.units, ids, starts):
        if args.realtime:
            time.sleep(max(0.0, start + t - time.monotonic()))
        # microseconds, rounded up: a frame is never stamped a hair before its time, where a
        # receiver's clock (haul.stream.FrameClock) would wait for the next frame to reach it
        stamp = f"{math.ceil(t * 1e6 - 1e-3) / 1e6:.6f} " if args.timestamps else ""
        for body, line in frame:
            out.write(stamp + (f"{body} " if with_ids else "") + line + "\n")
        if args.realtime:
            out.flush()
    out.flush()
    return 0


def _sensor_frames(people: List[List[SkeletonRecord]], up: str, units: str, ids: Optional[Sequence] = None,
                   starts: Optional[Sequence[int]] = None) -> Iterator:
    """``(t, [(body, line), ...])`` for every sensor frame: the time (seconds, from the
    recordings' rates) and a line of every person (body ``ids``, default ``1..``) who has a frame
    then, each person from its sensor frame ``starts`` (default 0)."""
    ids = list(range(1, len(people) + 1)) if ids is None else list(ids)
    starts = [0] * len(people) if starts is None else list(starts)
    streams = [[None] * k + [(float(r.fps), line) for r in mine for line in frame_lines(r.positions, up, units)]
               for k, mine in zip(starts, people)]
    t = 0.0
    for k in range(max(len(s) for s in streams)):
        here = [(b, s[k]) for b, s in zip(ids, streams) if k < len(s) and s[k] is not None]
        yield t, [(b, line) for b, (_, line) in here]
        rates = [fps for _, (fps, _) in here] or [float(people[0][0].fps)]  # nobody seen: a frame of the file
        t += 1.0 / min(rates)


if __name__ == "__main__":
    sys.exit(main())
