"""``task=stream model=PATH input=FILE``: label a long, unsegmented recording window by window.

The file is read by the source of the model's training data (its dataset config in the model
file, as ``task=classify`` reads its inputs), or by ``+dataset=NAME``'s when given.

Needs a model.pt from a run with ``encoder=fisher classifier=linear_svm`` or ``classifier=fv_nbnn`` (its fast path).
Writes ``frame_labels.csv`` (frame, label: the best path of the covering windows' scores, a
change of class costing ``stream.switch`` seconds of the median lead), ``live_labels.csv`` (frame,
live_label: the label on screen as the frame came; with ``stream.live_lag``, lagged_label: the
frame's label that long after it), ``stream.json`` (windows and timings) and ``timeline.png``
(those labels a row each, and a labelled file's truth), ``report.html`` (the run's page:
:func:`haul.report.run_page.render`); with ``stream.format=jsonl``, also
``live_windows.jsonl`` (each live window as ``input=-`` prints it then, with its class scores:
:func:`_window_json`); the window and hop are ``stream.window`` / ``stream.hop`` (frames at the model's
rate: the same time at any input rate; ``window_input_frames`` in ``metrics.json``).

``input=-`` reads a live stream from standard input instead, one frame per line: the ``x y z``
of every joint of skeleton model ``stream.skeleton`` (default: the model's training skeleton),
in its joint order, separated by spaces or commas; blank lines and lines starting with ``#``
are skipped.  The label of each *live* window is printed to standard output as soon as its last
frame is read (``start end label ms``; with ``stream.format=jsonl`` a JSON object per line, with
the window's class scores: :func:`_window_json`), through :class:`haul.stream.OnlineRecognizer`:
a window of ``stream.live_window`` frames every ``stream.live_hop`` (20 and 1 at the model's rate:
1.3 s of a 15 fps model), shorter than the frame labels' windows so that the label on screen
follows a change of action sooner (``stream.live_window=null``: the frame labels' windows);
``stream.live_switch`` > 0 makes the printed label steadier (:class:`haul.stream.LiveSwitch`), and
``stream.live_lag`` > 0 adds to each line the frame that many seconds before the window's last and
its label from the live windows over it so far, more often right (a ``lagged_frame`` and a
``lagged_label`` in jsonl; :meth:`haul.stream.OnlineRecognizer.lagged_label`).  The
files above are written at the end of the stream, ``stream.json`` with the live windows too; the
stream ends with its input, or with Ctrl-C or SIGTERM (:class:`StopSignals`: the frames read so
far make a whole run, ``ended_by`` in ``metrics.json``).  A bad line after the first frame is
skipped with a warning (``stream.bad_lines=skip``; ``stop`` ends the session there, ``error`` fails
it), and ``stream.max_bad_lines`` of them in a row end it; a bad first line is an error (the
options do not fit the lines); with times, ``stream.clock_restart`` takes a time far back as the
sensor's clock restarting, ``stream.max_pause`` a time far ahead as its clock jumping, and the
times go on from where they were.  The lines read are on disk as they come (``stream.journal``,
:mod:`haul.tasks.live_journal`): the run's ``live_input.txt``, and for a session killed or failed
before it wrote its files, ``stream.recover=RUN`` labels them into a run (:func:`_recover`;
``stream.snapshot=true``: what a session, running or not, has read so far, the session untouched).  For
example, from a Kinect bridge::

    kinect_bridge | python -m haul task=stream model=outputs/.../model.pt input=- stream.fps=30

The frames are in the sensor's space, y up (``stream.up=y``: a Kinect's camera space, metres, as
every dataset file haul reads), and turned into haul's z-up frame as the sources turn files;
``stream.up=z`` takes frames already in haul's frame (a :class:`haul.data.record.SkeletonRecord`'s
``positions``), ``stream.up=-y`` a camera space with y down (the Azure Kinect's), and
``stream.units=mm`` millimetres.  ``stream.skeleton`` may be another sensor's layout than the
model's (``kinect25``: Kinect v2; ``azure_kinect32``): the model sees the shared skeleton's joints.
With ``stream.columns=4`` every joint has a fourth number, the sensor's tracking state, and a
frame in which a joint of the shared skeleton is below ``stream.min_state`` is a lost frame.
With ``stream.timestamps=true`` each line starts with the frame's time in seconds, and the frames
are put on the model's rate by their times (:class:`haul.stream.FrameClock`: dropped frames and an
uneven rate); each window's line then ends with the times of its first and last frame.  With
``stream.bodies=true`` each line is one body's frame, its id (an integer) after the time: every
person the sensor tracks is labelled apart (:class:`haul.stream.MultiBodyRecognizer`), each
window's line starts with the body's id, and ``frame_labels.csv`` has a ``body`` column; with
times, a body not seen for ``stream.body_timeout`` seconds has left (its last window labelled
then; its id again is a new body, ``ID#2``).  For a file, ``stream.bodies=true`` labels every
person in it instead (a source whose files can hold several, ``multi_body``: each person a
record of its ``read_bodies``, from the file's frame first seen in; ``frame_labels.csv``, its
windows and live windows count the file's frames, and ``metrics.json`` has its accuracies of a
labelled file).  A
frame whose numbers are all zero, or hold a ``nan``, has no skeleton (the sensor lost the
person): short gaps are interpolated, and windows without enough tracked frames are labelled
``untracked`` (``stream.max_gap``, ``stream.min_tracked``).  ``stream.fps`` is the
rate of the input (a file's own rate when null); each window is resampled to the rate the model
was trained at (``fps`` in ``metrics.json``), so that a 30 fps Kinect meets a model of 15 fps
recordings at the speeds it learnt.
"""
from __future__ import annotations

import json
import math
import shutil
import signal
import sys
from pathlib import Path
from typing import Callable, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

import numpy as np
from omegaconf import OmegaConf

from haul.data.dataset import make_source
from haul.data.sanity import MAX_COORD
from haul.data.textio import is_number, quote
from haul.data.sources.kinect import _to_canonical
from haul.errors import ConfigError, DataFormatError, HaulError
from haul.fast import FastRecognizer
from haul.io import JOURNAL, RunFolder
from haul.model_io import load_model
from haul.pipeline.inputs import by_model, input_dataset, read_input
from haul.registry import RegistryError
from haul.schema import StreamConfig
from haul.skeleton.shared import shared_sources
from haul.stream import (UNTRACKED, ClockFollower, MultiBodyRecognizer, OnlineRecognizer, frame_accuracy, input_frames,
                         label_stream, live_labels, timeline_png)
from haul.tasks.context import RunContext
from haul.tasks.live_journal import (KEPT_INPUT, Journal, find_kept, journal_header, kept_below, kept_lines, owner_folder,
                                     session_config)


def load_fast(path: Path, registries, payload: Optional[Dict] = None) -> Tuple[FastRecognizer, object]:
    """The fast recognizer stored in a model file (``fast`` entry of the payload; ``payload``: the
    file's, already loaded), and the skeleton model its training records had (None when the file
    does not say)."""
    payload = load_model(path) if payload is None else payload
    if not payload.get("fast"):
        raise ConfigError("model", f"{path} has no fast path; train it with encoder=fisher classifier=linear_svm (or fv_nbnn)")
    try:
        return FastRecognizer.from_plain(payload["fast"], registries), payload.get("skeleton")
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise HaulError(f"{path}: damaged haul model file (fast path: {type(exc).__name__}: {exc})") from None


#: ``stream.up``: the turn of a line's (x, y, z) into a Kinect's camera space (y up), or None for
#: frames already in haul's z-up frame.  ``-y`` is a camera with y down (the Azure Kinect's depth
#: camera: x right, y down, z forward), turned half a turn about its z axis: a rotation, so left
#: and right stay the subject's own.
_UP = {"y": np.array([1.0, 1.0, 1.0]), "-y": np.array([-1.0, -1.0, 1.0]), "z": None}
#: ``stream.units``: metres per unit of the lines' coordinates
_UNITS = {"m": 1.0, "mm": 1e-3}


def stdin_frames(lines: Iterable[str], n_joints: int, name: str = "<stdin>", up: str = StreamConfig.up,
                 units: str = StreamConfig.units, columns: int = StreamConfig.columns,
                 min_state: float = StreamConfig.min_state, required: Optional[Sequence[int]] = None,
                 timestamps: bool = StreamConfig.timestamps, bodies: bool = StreamConfig.bodies,
                 on_bad: Optional[Callable[[DataFormatError], None]] = None, restart: Optional[float] = None,
                 max_pause: Optional[float] = None, on_restart: Optional[Callable[[int, float, float], None]] = None,
                 clock: Optional[ClockFollower] = None) -> Iterator:
    """Frames in haul's z-up frame, metres, from text lines of ``columns`` numbers per joint.

    Parameters
    ----------
    lines : iterable of str
        One frame per line (module docstring); blank lines and ``#`` comments are skipped.
    n_joints : int
        Joints per frame, J.
    up : {"y", "-y", "z"}
        The lines' vertical axis (``_UP``).
    units : {"m", "mm"}
    columns : {3, 4}
        ``x y z`` per joint, or ``x y z state``: the sensor's tracking state of the joint (a
        Kinect's 0 not tracked, 1 inferred, 2 tracked; an Azure Kinect's confidence 0 none,
        1 low, 2 medium, 3 high).
    min_state : float
        With ``columns=4``, a frame in which a joint of ``required`` has a lower state has no
        skeleton: it comes out all ``nan``, for the recognizer to fill or skip as a lost frame.
    required : sequence of int, optional
        The joints the features use (default: every joint).
    timestamps : bool
        Each line starts with the frame's time in seconds, increasing from line to line (with
        ``bodies``: increasing from each body's line to its next, and never decreasing, as the
        bodies of one sensor frame share its time).
    bodies : bool
        Each line holds one body's frame, its id (a non-negative integer of at most 20 digits,
        a Kinect v2's 64-bit tracking id) after the time, or first without times.
    on_bad : callable, optional
        Called with the :class:`haul.errors.DataFormatError` of a bad line, which is then skipped
        (it may raise to end the frames); without it, a bad line raises that error.  A skipped
        line changes nothing: the next line's time is checked against the last good line's.
    restart : float, optional
        With ``timestamps``: a time more than this many seconds before the last good line's is
        the sensor's clock restarting (a sensor unplugged and plugged in again), not a bad line:
        that line and the later ones are shifted to follow on, one step (the last step between
        two lines' times) after the last good line.  None: such a line is bad too.
    max_pause : float, optional
        With ``timestamps``: a time more than this many seconds after the last good line's is the
        clock jumping ahead (a corrupted time, a clock set forward), followed on as a restart is,
        not a pause of that length to fill with untracked frames.  None: any pause is a pause.
    on_restart : callable, optional
        Called with the line number, the last good line's time and the line's own time (on the
        clock before this jump) at every restart or jump ahead.
    clock : ClockFollower, optional
        The follower of the lines' times to use (default: a new one of ``restart`` and
        ``max_pause``, which it then replaces): its :meth:`~haul.stream.ClockFollower.sensor_time`
        gives a time yielded on the sensor's own clock.

    Yields
    ------
    ndarray, shape (J, 3), float64; or, with ``timestamps`` or ``bodies``, a tuple of those of
    the time (float) and the body id (str, its digits without leading zeros) that are on, then
    the frame: ``(t, frame)``, ``(body, frame)`` or ``(t, body, frame)``
        A frame with a ``nan`` is kept, untracked; anything else wrong raises a
        :class:`haul.errors.DataFormatError` naming the line.
    """
    for key, value, allowed in (("stream.up", up, _UP), ("stream.units", units, _UNITS), ("stream.columns", columns, (3, 4))):
        if value not in allowed:
            raise ConfigError(key, f"{value!r}; expected one of {', '.join(map(str, allowed))}"
                              + (" (y: a Kinect's camera space, y up; -y: y down, as the Azure Kinect; z: haul's z-up frame)"
                                 if key == "stream.up" else ""))
    nt = 1 if timestamps else 0  # numbers before the body id
    want, turn, scale = nt + (1 if bodies else 0) + columns * n_joints, _UP[up], _UNITS[units]
    need = np.arange(n_joints) if required is None else np.asarray(required, np.int64)
    what = ", then ".join((["the time"] if timestamps else []) + (["the body id"] if bodies else [])
                          + ["x y z" if columns == 3 else "x y z state"])
    clock = ClockFollower(restart, max_pause) if clock is None else clock  # the good lines' times, followed on
    last_of = {}  # each body's last good line's time (on the followed clock)

    def parse(i: int, text: str):
        fields = text.replace(",", " ").split()
        if len(fields) != want:
            raise DataFormatError(name, i, f"{len(fields)} numbers; expected {want} ({what} of {n_joints} joints)")
        body = None
        if bodies:
            tok = fields.pop(nt)
            if not (tok.isascii() and tok.isdigit() and len(tok) <= 20):
                raise DataFormatError(name, i, f"body id {quote(tok)} is not a non-negative integer of at most 20 digits; "
                                               f"expected {what}")
            body = str(int(tok))
        bad = next((f for f in fields if not is_number(f)), None)  # ASCII decimals only, as the sources read files
        if bad is not None:
            raise DataFormatError(name, i, f"{quote(bad)} is not a number; expected {want} numbers ({what})")
        v = np.array([float(f) for f in fields])
        t = jumped = None
        if timestamps:
            raw = float(v[0])
            if not math.isfinite(raw):
                raise DataFormatError(name, i, f"time {fields[0]!r} is not a finite number; expected the frame's "
                                               "time in seconds first")
            t, jumped = clock.place(raw)  # the sensor's clock restarted, or jumped ahead: followed on
            last, before = clock.last, last_of.get(body, -math.inf)
            if not (t > before and t >= last):
                whose = f"body {body}'s previous frame's ({before:g} s)" if t <= before and bodies else \
                    f"the previous frame's ({last:g} s)"
                raise DataFormatError(name, i, f"time {fields[0]!r} is not after {whose}; expected increasing times in "
                                               "seconds" + (" (the bodies of one frame at the same time)" if bodies else ""))
        v = v[nt:].reshape(n_joints, columns)
        p = v[:, :3] * scale
        if np.isinf(p).any() or (np.abs(np.nan_to_num(p)) > MAX_COORD).any():
            raise DataFormatError(name, i, f"a coordinate is infinite or beyond {MAX_COORD:g} m; expected {want} "
                                           f"numbers, coordinates in {units} (nan for an untracked frame)")
        if columns == 4:
            state = v[need, 3]
            if not np.isfinite(state).all():
                raise DataFormatError(name, i, "a joint's tracking state is not a finite number; expected x y z state")
            if (state < min_state).any():
                p = np.full_like(p, np.nan)  # a joint the features need is lost: the frame has no skeleton
        if timestamps:  # a good line: its time is the one the next must follow
            if jumped and on_restart is not None:
                on_restart(i, clock.last, raw + clock.shift)  # the line's time on the clock until now
            clock.commit(raw, t, jumped)
            last_of[body] = t
        p = p if turn is None else _to_canonical(p * turn)
        head = ((t,) if timestamps else ()) + ((body,) if bodies else ())
        return head + (p,) if head else p

    for i, line in enumerate(lines, 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        try:
            item = parse(i, text)
        except DataFormatError as exc:
            if on_bad is None:
                raise
            on_bad(exc)
            continue
        yield item


#: The ``stream`` options of a live session (``input=-``) alone: a file input warns when one is set.
STDIN_ONLY = ("skeleton", "up", "units", "columns", "min_state", "timestamps", "body_timeout", "bad_lines",
              "max_bad_lines", "clock_restart", "max_pause", "journal", "journal_sync", "live_memory", "snapshot")

#: Bad lines of a live session shown on standard error one by one; the later ones are only counted.
SHOWN_BAD_LINES = 10


class _BadEnd(Exception):
    """A bad line ends a live session (``stream.bad_lines=stop``, or ``stream.max_bad_lines`` in a row)."""


def _live(ctx: RunContext, fast: FastRecognizer, trained_skeleton, s=None, lines: Optional[Iterable[str]] = None) -> None:
    """``input=-``: label the frames of standard input as they arrive (with ``stream.bodies``,
    every body apart: :class:`haul.stream.MultiBodyRecognizer`).

    ``s`` and ``lines`` replay a kept session instead (``stream.recover``): its ``stream``
    options and its lines; nothing is printed for its windows and no journal is written."""
    cfg = ctx.cfg
    replay = lines is not None
    s = cfg.stream if s is None else s
    name = s.skeleton or trained_skeleton
    if not name:
        raise ConfigError("stream.skeleton", "input=- needs the skeleton model of the frames (e.g. stream.skeleton=kinect20)")
    try:
        model = ctx.registries.skeletons.get(str(name))
    except RegistryError as exc:  # not a registered skeleton model
        raise ConfigError("stream.skeleton", str(exc)) from None
    timed, multi = bool(s.timestamps), bool(s.bodies)
    if s.format not in ("text", "jsonl", "status"):
        raise ConfigError("stream.format", f"{s.format!r}; expected text (start end label ms per line), jsonl "
                                           "(a JSON object per window) or status (one line for a person to read)")
    if timed and s.fps is not None:
        raise ConfigError("stream.fps", "with stream.timestamps=true the frames' times give their rate; leave stream.fps null")
    policy, max_bad = str(s.bad_lines), int(s.max_bad_lines)
    if policy not in ("skip", "stop", "error"):
        raise ConfigError("stream.bad_lines", f"{policy!r}; expected skip (a warning, the line skipped), stop (the "
                                              "session ends there, its frames kept) or error (exit status 2)")
    if max_bad < 1:
        raise ConfigError("stream.max_bad_lines", f"{max_bad}; expected at least 1 (bad lines in a row that end a session)")
    extra = {"expire": None if s.body_timeout is None else float(s.body_timeout)} if multi else {}
    options = _options(s, None)  # checked by the recognizer, max_pause and clock_restart included
    online = (MultiBodyRecognizer if multi else OnlineRecognizer)(fast, str(name), **options, **extra,
                                                                  live_memory=s.live_memory)
    out = sys.stdout
    shown = 0
    status = StatusLine(out, fps=float(s.fps or fast.fps or 30.0)) if s.format == "status" and not replay else None

    def show() -> None:  # the live windows completed since the last call, one line each
        nonlocal shown
        n = online.n_live
        for i in range(shown, n if not replay else 0):
            w = online.live_window_at(i)
            own = online.bodies[w["body"]] if multi else online
            clock = own.clock
            if status is not None:  # a body that has left (stream.body_timeout) leaves the line
                status.update(w.get("body"), w["label"], w["end"], left=multi and own.finished and not online.finished)
                continue
            lagged = None
            if own.live_lag:  # stream.live_lag: the frame that long before the window's last, and its label then
                back = w["end"] - 1 - own.lag_frames(own.live_lag)
                lagged = (back, own.lagged_label(now=w["end"])) if back >= 0 else (None, None)
            if s.format == "jsonl":
                obj = _window_json(w, online.live_window_scores(i), fast.classes, clock)
                if lagged is not None:
                    obj.update(lagged_frame=lagged[0], lagged_label=lagged[1])
                out.write(json.dumps(obj) + "\n")
                continue
            times = f" {clock.time(w['start']):.3f} {clock.time(w['end'] - 1):.3f}" if timed else ""
            body = f"{w['body']} " if multi else ""
            tail = "" if lagged is None else f" {'-' if lagged[0] is None else lagged[0]} {lagged[1] or '-'}"
            out.write(f"{body}{w['start']} {w['end']} {w['label']} {w['ms']:.2f}{times}{tail}\n")
        if n > shown and not replay:
            if status is not None:
                status.draw()
            out.flush()
        shown = n

    def warn(text: str) -> None:
        if status is not None:  # on a line of its own, the status drawn again below it
            status.close()
        print(text, file=sys.stderr, flush=True)

    bad = {"count": 0, "row": 0, "first": None}

    def on_bad(exc: DataFormatError) -> None:  # stream.bad_lines: a bad line after the first frame
        if policy == "error" or not pushed:
            raise exc
        bad["count"] += 1
        bad["row"] += 1
        bad["first"] = bad["first"] or str(exc)
        if not replay and bad["count"] <= SHOWN_BAD_LINES:
            warn(f"haul: warning: {exc}; the line is skipped"
                 + (" (further bad lines are counted: bad_lines in metrics.json)" if bad["count"] == SHOWN_BAD_LINES else ""))
        if policy == "stop" or bad["row"] >= max_bad:
            raise _BadEnd(f"{'a bad line' if policy == 'stop' else f'{max_bad} bad lines in a row'}, the last {exc}")

    from threadpoolctl import threadpool_limits

    journal = None
    if replay:
        source = lines
    else:
        if hasattr(sys.stdin, "reconfigure"):  # a byte that is not UTF-8 is a bad number on its line, not a crash
            sys.stdin.reconfigure(errors="replace")
        source = sys.stdin
        if s.journal:
            sync = s.journal_sync
            if sync is not None and not float(sync) > 0:
                raise ConfigError("stream.journal_sync", f"{sync}; expected seconds > 0 between two fsync of the "
                                                         "session's input, or null (none)")
            journal = Journal(sys.stdin, ctx.outputs.path(JOURNAL), journal_header(), warn,
                              sync=None if sync is None else float(sync))
            source = journal
    jumps = []

    def on_restart(line: int, before: float, t: float) -> None:
        jumps.append(line)
        if not replay:
            what = ("went back", "the sensor's clock restarting (stream.clock_restart)") if t < before else \
                ("jumped ahead", "the clock jumping, not a pause (stream.max_pause)")
            warn(f"haul: warning: <stdin>:{line}: the time {what[0]} from {before:g} s to {t:g} s: taken as {what[1]}; "
                 f"the times from here on follow on from {before:g} s")

    follower = ClockFollower(options["clock_restart"], options["max_pause"])  # both checked by the recognizer
    frames = stdin_frames(source, model.n_joints, up=str(s.up), units=str(s.units), columns=int(s.columns),
                          min_state=float(s.min_state), required=shared_sources(model), timestamps=timed, bodies=multi,
                          on_bad=on_bad, on_restart=on_restart, clock=follower)
    pushed, bad_end = 0, None
    try:
        # a replay is a run as any other: Ctrl-C drops it, and the kept session stays
        stop = _NoStop() if replay else StopSignals()
        with ctx.timer("stream"), threadpool_limits(max(1, int(cfg.threads))), stop:
            try:
                for item in stop.items(frames):
                    *head, frame = item if isinstance(item, tuple) else (item,)
                    t = head[0] if timed else None
                    if multi:
                        online.push(head[-1], frame, t)
                    else:
                        online.push(frame, t)
                    pushed += 1
                    bad["row"] = 0
                    if journal is not None:
                        journal.commit()  # on disk before its label is shown
                        if pushed == 1 and journal.started:
                            warn(f"haul: live session: its input is kept as it comes; if haul is killed, python -m "
                                 f"haul task=stream stream.recover={ctx.run_dir} labels what it read")
                    show()
            except _BadEnd as exc:
                bad_end = str(exc)
                warn(f"haul: warning: the session ends at {exc}; the frames before are kept")
            online.finish()
            show()
    except HaulError as exc:
        if journal is not None and journal.started:  # kept in the staging folder: haul.io leaves it
            journal.close()
            raise HaulError(f"{exc}; the session's {pushed} frames read are kept: python -m haul task=stream "
                            f"stream.recover={ctx.run_dir} labels them") from None
        raise
    except BaseException:
        if journal is not None and journal.started:
            journal.close()
            warn(f"haul: the session's {pushed} frames read are kept: python -m haul task=stream "
                 f"stream.recover={ctx.run_dir} labels them")
        raise
    finally:
        if status is not None:  # the line ends before what comes after it (an error, the summary)
            status.close()
    ctx.metrics["ended_by"] = (stop.stopped or ("bad input: " + bad_end if bad_end else "end of input"))
    ctx.metrics["bad_lines"] = bad["count"]
    if timed:
        ctx.metrics["clock_jumps"] = jumps  # the lines at which the clock went back or jumped ahead, followed on
    ctx.metrics["first_bad_line"] = bad["first"]
    if journal is not None:
        kept = journal.finish()
        ctx.metrics["live_input"] = kept.name if kept is not None else None
        ctx.metrics["live_input_syncs"] = journal.syncs
        if journal.error is not None:
            ctx.metrics["live_input_error"] = str(journal.error)
    streams = online.bodies if multi else {None: online}
    if not any(o.n_frames for o in streams.values()):
        raise ConfigError("input", "standard input held no frame" + (f" before {stop.stopped}" if stop.stopped else ""))
    fps = float(s.fps or fast.fps or 0.0)
    busiest = max(streams.values(), key=lambda o: o.n_frames)
    if timed and busiest.clock.received_fps:  # the rate the frames came at (of the body seen longest)
        fps = busiest.clock.received_fps
    windows = online.windows
    _write(ctx, fast, "<stdin>", {b: o.frame_labels() for b, o in streams.items()}, windows,
           [w["ms"] for w in windows], fps, times={b: o.frame_times() for b, o in streams.items()} if timed else None,
           sensor_time=follower.sensor_time,
           live=online.live_windows, s=s, shown={b: live_labels(o.live_windows, o.n_frames) for b, o in streams.items()},
           lagged={b: o.lagged_labels() for b, o in streams.items()} if float(s.live_lag) else None)


def _recover(ctx: RunContext) -> None:
    """``stream.recover=RUN``: label the input a live session kept, with its own options, into this run."""
    cfg = ctx.cfg
    where = Path(str(cfg.stream.recover))
    kept = find_kept(where)
    if not kept:
        below = kept_below(where) if where.is_dir() else []
        raise ConfigError("stream.recover", f"{where} holds no live session to recover (a session killed or failed "
                                            f"before it wrote its files leaves {RunFolder(where).store}/run-*/{JOURNAL})"
                          + (f"; run folders under it that do: {', '.join(map(str, below))}" if below else ""))
    version = kept[-1]
    session, cwd = session_config(version)
    owner = owner_folder(version)
    snapshot, folder = bool(cfg.stream.snapshot), None
    if snapshot:  # a look at a session, running or kept: nothing of it is locked, changed or removed
        if owner.resolve() == Path(ctx.run_dir).resolve():
            raise ConfigError("stream.snapshot", f"a snapshot of {owner} goes into a run folder of its own, not "
                                                 "the session's (leave hydra.run.dir)")
    elif owner.resolve() != Path(ctx.run_dir).resolve():  # lock it: a session still running is not recovered
        folder = RunFolder(owner).acquire()

    def done(published: bool) -> None:
        if published:
            shutil.rmtree(version, ignore_errors=True)
        if folder is not None:
            folder.release(published=False)

    if not snapshot:
        ctx.outputs.at_end.append(done)
    model = Path(str(cfg.model or session.model))
    if not model.is_absolute():
        model = cwd / model
    if not model.is_file():
        raise ConfigError("model", f"the session's model {model} is not a file; give model=PATH")
    with ctx.timer("load_model"):
        fast, trained = load_fast(model, ctx.registries)
    lines = kept_lines(version)
    _live(ctx, fast, trained, s=session.stream, lines=lines)
    shutil.copy2(version / JOURNAL, ctx.outputs.path(KEPT_INPUT))
    shutil.copy2(version / ".hydra" / "config.yaml", ctx.outputs.path("session_config.yaml"))  # the options it ran with
    ctx.metrics.update(model=str(model), recovered_from=str(version), live_input=KEPT_INPUT,
                       ended_by="a snapshot of the session's frames so far (stream.snapshot)" if snapshot else
                       "killed or failed before it wrote its files (recovered by stream.recover)")
    ctx.echo(f"{version}: {'a snapshot of' if snapshot else 'recovered'} a live session's {ctx.metrics['frames']} frames, "
             f"{ctx.metrics['windows']} windows")


class _NoStop:
    """:class:`StopSignals`' interface without its handlers (a replay)."""

    stopped: Optional[str] = None

    def __enter__(self) -> "_NoStop":
        return self

    def __exit__(self, *exc) -> None:
        return None

    @staticmethod
    def items(it: Iterable) -> Iterable:
        return it


class _Stop(BaseException):
    """Raised by :class:`StopSignals`' handler while the next frame is awaited."""


class StopSignals:
    """SIGINT (Ctrl-C) and SIGTERM end a live stream the way the end of its input does.

    A live session has no end of its own: it is stopped by Ctrl-C, or by a service manager's
    SIGTERM.  Within this context, such a signal stops :meth:`items` before its next item, and
    the frames read so far are labelled and written as a whole run.  The signal is acted on at
    once while the next line is awaited (a sensor gone quiet) and after the current frame
    otherwise, so a frame is never half pushed.  A second signal after the context (while the
    files are written) aborts the run as usual.  In a thread other than the main one, where
    Python cannot set handlers, nothing changes.

    Attributes
    ----------
    stopped : str or None
        The name of the signal that stopped the stream (``"SIGINT"``, ``"SIGTERM"``), else None.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.stopped: Optional[str] = None
        self._waiting = False
        self._old: Dict = {}

    def __enter__(self) -> "StopSignals":
        try:
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
        except ValueError:  # not the main thread
            pass
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def _handle(self, signum, frame) -> None:
        self.stopped = self.stopped or signal.Signals(signum).name
        if self._waiting:
            raise _Stop()

    def items(self, it: Iterable) -> Iterator:
        """The items of ``it`` until it ends or a signal comes."""
        it = iter(it)
        try:
            while self.stopped is None:
                self._waiting = True
                try:
                    item = next(it, _Stop)
                finally:
                    self._waiting = False
                if item is _Stop:
                    return
                yield item
        except _Stop:
            return


class StatusLine:
    """``stream.format=status``: one line on ``out`` for a person watching a live session, drawn
    again in place (a carriage return, then the line, padded over the one before) when what it
    says changes: the label on screen of each body and for how long it has been, e.g.
    ``wave_right 2.4 s`` or ``1: wave_right 2.4 s | 2: kick_front 0.3 s``.  The seconds count the
    live windows' frames at ``fps``; a body that has left (``stream.body_timeout``) is taken off
    the line.  :meth:`close` ends the line."""

    def __init__(self, out, fps: float) -> None:
        self.out, self.fps = out, float(fps)
        self._now: Dict = {}  # body (None without bodies) -> [label, first frame it was shown at, last end]
        self._width = 0
        self._drawn = ""

    def update(self, body, label: str, end: int, left: bool = False) -> None:
        """A live window of ``body`` ending at frame ``end`` shows ``label`` (``left``: the body's
        last, it has left)."""
        if left:
            self._now.pop(body, None)
            return
        cur = self._now.get(body)
        if cur is None or cur[0] != label:
            self._now[body] = [label, end, end]
        else:
            cur[2] = end

    def text(self) -> str:
        """The line as it stands (tenths of a second, so it changes ten times a second at most)."""
        def one(body, label, since, end):
            return f"{'' if body is None else f'{body}: '}{label} {(end - since) / self.fps:.1f} s"

        return " | ".join(one(b, *v) for b, v in self._now.items())

    def draw(self) -> None:
        line = self.text()
        if line != self._drawn:
            self.out.write("\r" + line.ljust(self._width))
            self._width, self._drawn = max(self._width, len(line), 1), line

    def close(self) -> None:
        """End the line (a warning or the end of the session comes next); a change after it is
        drawn on a new line."""
        if self._width:  # something was drawn (a line all bodies left is blank, and ended too)
            self.out.write("\n")
            self.out.flush()
        self._drawn, self._width = "", 0


def _window_json(w: Dict, scores: Optional[np.ndarray], classes: Sequence[str], clock) -> Dict:
    """``stream.format=jsonl``: live window ``w`` as one JSON object: ``body`` (with
    ``stream.bodies``), ``start``, ``end`` (frames ``[start, end)``), ``t_start``, ``t_end`` (with
    ``stream.timestamps``, ``clock`` the body's :class:`haul.stream.FrameClock`: seconds of its
    first and last frame), ``label`` (the label shown: with ``stream.live_switch`` that of
    :class:`haul.stream.LiveSwitch`, not always the best of ``scores``), ``tracked``, ``ms`` and
    ``scores`` (the window's own class scores, null for an untracked window)."""
    obj = {"body": w["body"]} if "body" in w else {}
    obj.update(start=w["start"], end=w["end"])
    if clock is not None:
        obj.update(t_start=round(float(clock.time(w["start"])), 6), t_end=round(float(clock.time(w["end"] - 1)), 6))
    obj.update(label=w["label"], tracked=w["tracked"], ms=round(w["ms"], 3),
               scores=None if scores is None else {c: round(float(v), 6) for c, v in zip(classes, scores)})
    return obj


def _accuracies(labels: Sequence[str], shown: Sequence, lagged: Sequence, truth: Sequence[str]) -> Dict:
    """The frame-wise accuracies of a labelled file's frames against their ``truth``:
    ``frame_accuracy`` of the frame labels, ``live_frame_accuracy`` of the labels as seen live
    (frames before the first live window left out) and, with ``lagged`` (``stream.live_lag``),
    ``lagged_frame_accuracy`` (frames never given one left out); None where no frame counts."""

    def acc(got: Sequence) -> Optional[float]:
        seen = [(p, t) for p, t in zip(got, truth) if p is not None]
        return frame_accuracy([p for p, _ in seen], [t for _, t in seen]) if seen else None

    out = {"frame_accuracy": frame_accuracy(list(labels), list(truth)), "live_frame_accuracy": acc(shown)}
    if len(lagged):
        out["lagged_frame_accuracy"] = acc(lagged)
    return out


def _options(s, file_fps: Optional[float]) -> Dict:
    """The :class:`haul.stream.OnlineRecognizer` keywords of ``cfg.stream`` (``fps``: the input's
    rate, ``stream.fps`` or else ``file_fps``)."""
    fps = s.fps if s.fps is not None else file_fps
    return {"window": int(s.window), "hop": int(s.hop), "smooth": int(s.smooth),
            "fps": None if fps is None else float(fps), "max_gap": int(s.max_gap), "min_tracked": float(s.min_tracked),
            "switch": float(s.switch), "weight": str(s.weight), "live_window": None if s.live_window is None else int(s.live_window),
            "live_hop": int(s.live_hop), "live_switch": float(s.live_switch), "live_lag": float(s.live_lag),
            "max_pause": None if s.max_pause is None else float(s.max_pause),
            "clock_restart": None if s.clock_restart is None else float(s.clock_restart)}


def _frames_csv(per: Dict, when: Optional[Dict], columns: Dict[str, Dict], sensor: Optional[Dict] = None,
                first: Optional[Dict] = None) -> str:
    """A CSV of one row per frame: ``body`` (when ``per`` has bodies), ``frame`` (counted from
    ``first``, a dict as ``per``, by default 0: a file's body from the file's frame it is first
    seen in), ``time`` and ``sensor_time`` (with ``when``: the frames' times, and ``sensor``, those
    on the sensor's own clock, by default the same; dicts as ``per``) and ``columns`` (name to a
    dict as ``per`` of one value per frame; None an empty cell)."""
    multi = list(per) != [None]
    head = ["body"] * multi + ["frame"] + ["time", "sensor_time"] * (when is not None) + list(columns)
    sensor = when if sensor is None else sensor
    rows = [",".join(head) + "\n"]
    for b, labs in per.items():
        lead, at = f"{b}," if multi else "", 0 if first is None else first[b]
        cols = [columns[c][b] for c in columns]
        for i in range(len(labs)):
            t = "" if when is None else f"{when[b][i]:.4f},{sensor[b][i]:.4f},"
            rows.append(f"{lead}{at + i},{t}" + ",".join("" if c[i] is None else str(c[i]) for c in cols) + "\n")
    return "".join(rows)


def _write(ctx: RunContext, fast: FastRecognizer, name: str, labels, windows: List, ms: List[float],
           fps: float, times=None, live: Optional[List] = None, s=None, shown=None, lagged=None,
           truth: Optional[Sequence[str]] = None, sensor_time: Optional[Callable] = None,
           first: Optional[Dict] = None) -> None:
    """frame_labels.csv, live_labels.csv, timeline.png, stream.json and the metrics of a labelled stream.

    ``labels`` is the label of every frame (list of str), or a dict of body id to those of
    that body's frames (``stream.bodies``: a ``body`` column and a timeline row per body; the
    key None is a stream without bodies).  ``fps`` is the input's rate; ``times`` (an array,
    or a dict as ``labels``) the times of the frames labelled when they are timestamped frames
    put on the model's rate (a ``time`` column, and ``sensor_time``: those times through
    ``sensor_time``, the sensor's own clock across its jumps; the frames and windows are then the model's);
    ``live`` the live windows (:attr:`haul.stream.OnlineRecognizer.live_windows`, with a
    ``body`` key with bodies); ``s`` the ``stream`` options (default ``cfg.stream``; a recovered
    session's own); ``shown`` (a list, or a dict as ``labels``) the label on screen at each frame
    as it came (:func:`haul.stream.live_labels`; None before the first live window; default:
    none); ``lagged`` (the same) each frame's label ``stream.live_lag`` after it
    (:meth:`haul.stream.OnlineRecognizer.lagged_labels`); ``truth`` a labelled file's label of
    every frame (a row of the timeline); ``first`` (a dict as ``labels``) the input frame each
    body's first is (``stream.bodies`` for a file: its ``frame`` column and timeline rows count
    from it; default 0).

    ``live_labels.csv`` has, per frame, ``shown`` (``live_label``; an empty cell for None) and with
    ``lagged`` its ``lagged_label``."""
    s = ctx.cfg.stream if s is None else s
    per = labels if isinstance(labels, dict) else {None: labels}
    when = times if isinstance(times, dict) or times is None else {None: times}
    multi = list(per) != [None]
    sensor = None if when is None or sensor_time is None else {b: sensor_time(t) for b, t in when.items()}
    ctx.outputs.write_text("frame_labels.csv", _frames_csv(per, when, {"label": per}, sensor, first))
    # as seen live: the label on screen at each frame (stream.live_lag: and the one that long after it)
    shown = shown if isinstance(shown, dict) else {None: shown} if shown is not None else \
        {b: [None] * len(labs) for b, labs in per.items()}
    late = None if lagged is None else lagged if isinstance(lagged, dict) else {None: lagged}
    ctx.outputs.write_text("live_labels.csv", _frames_csv(per, when, {"live_label": shown, **(
        {"lagged_label": late} if late is not None else {})}, sensor, first))
    lw = None if s.live_window is None else int(s.live_window)
    if when is None:
        frame_fps = fps
        win, hop = input_frames(int(s.window), int(s.hop), fast.fps, fps or None)
        lwin, lhop = (win, hop) if lw is None else input_frames(lw, int(s.live_hop), fast.fps, fps or None)
    else:
        frame_fps, win, hop = float(fast.fps), int(s.window), int(s.hop)
        lwin, lhop = (win, hop) if lw is None else (lw, int(s.live_hop))
    all_labels = [l for labs in per.values() for l in labs]
    title = f"{Path(name).name}: {len(windows)} windows of {win} frames, hop {hop}"
    lag_row = f"live, {float(s.live_lag):g} s late"
    if multi:  # rows per body (its frame labels, those seen live, stream.live_lag's), on the input's clock with times
        t0 = min((when[b][0] for b in per if len(per[b])), default=0.0) if when is not None else 0.0
        rows, starts = {}, {}
        for b, labs in per.items():
            mine = {f"body {b}": labs, f"body {b} live": shown[b], **({f"body {b} {lag_row}": late[b]} if late else {})}
            rows.update(mine)
            if when is not None and len(labs):
                starts.update({name: float(when[b][0] - t0) for name in mine})
            elif first is not None and frame_fps:  # a file's bodies: from the frame each is first seen in
                starts.update({name: first[b] / frame_fps for name in mine})
        timeline_png(ctx.outputs.path("timeline.png"), rows, fast.classes, fps=frame_fps, title=title,
                     starts=starts or None)
    else:  # the frame labels, those seen live (and stream.live_lag's) and a labelled file's truth
        rows = {"frame labels": all_labels, "live": shown[None], **({lag_row: late[None]} if late is not None else {})}
        timeline_png(ctx.outputs.path("timeline.png"), rows, fast.classes, fps=frame_fps, title=title, truth=truth)
    live = windows if live is None else live
    ctx.outputs.write_json("stream.json", {"windows": windows, "ms_per_window": ms, "live_windows": live})
    ctx.metrics.update({"task": "stream", "model": str(ctx.cfg.model), "input": name, "frames": len(all_labels),
                        "windows": len(windows), "window": int(s.window), "hop": int(s.hop),
                        "window_input_frames": win, "hop_input_frames": hop,
                        "switch": float(s.switch), "weight": str(s.weight), "live_lag": float(s.live_lag),
                        "live_window": lw, "live_hop": None if lw is None else int(s.live_hop),
                        "live_window_input_frames": lwin, "live_hop_input_frames": lhop, "live_windows": len(live),
                        "ms_per_live_window_median": float(np.median([w["ms"] for w in live])) if live else None,
                        "window_s": (win - 1) / frame_fps if frame_fps else None,
                        "timestamps": when is not None,
                        "ms_per_window_median": float(np.median(ms)), "classes": fast.classes,
                        "fps": fast.fps, "input_fps": fps or None,
                        "untracked_frames": sum(l == UNTRACKED for l in all_labels),
                        "untracked_windows": sum(w["label"] == UNTRACKED for w in windows)})
    if multi:
        ctx.metrics["bodies"] = {b: {"frames": len(labs), "windows": sum(w["body"] == b for w in windows),
                                     "untracked_windows": sum(w["body"] == b and w["label"] == UNTRACKED for w in windows),
                                     **({"first_time": float(when[b][0])} if when is not None and len(labs) else {}),
                                     **({"first_frame": first[b]} if first is not None else {})}
                                 for b, labs in per.items()}


def run(ctx: RunContext) -> None:
    """The task: a file, a live session or a recovered one labelled, then the run's ``report.html``."""
    from haul.report.run_page import write_run_page

    _label(ctx)
    write_run_page(ctx)


def _label(ctx: RunContext) -> None:
    cfg = ctx.cfg
    if cfg.stream.recover:
        _recover(ctx)
        return
    if not cfg.model:
        raise ConfigError("model", "task=stream needs model=PATH (a model.pt of an encoder=fisher run)")
    if not cfg.input:
        raise ConfigError("input", "task=stream needs input=FILE (one long recording in the format of the model's dataset, "
                                   "or of +dataset=NAME's source) "
                                   "or input=- (frames on standard input)")
    if str(cfg.input) == "-":
        with ctx.timer("load_model"):
            fast, trained = load_fast(Path(cfg.model), ctx.registries)
        _live(ctx, fast, trained)
        stopped = ctx.metrics["ended_by"]
        ctx.echo(f"<stdin>: {ctx.metrics['frames']} frames, {ctx.metrics['windows']} windows, "
                 f"{ctx.metrics['ms_per_window_median']:.2f} ms per window (median)"
                 + ("" if stopped == "end of input" else f"; stopped by {stopped}, the frames so far kept"))
        return
    inp = Path(cfg.input)
    if not inp.is_file():
        raise ConfigError("input", f"{inp} is not a file")
    s = cfg.stream
    if s.format not in ("text", "jsonl"):
        raise ConfigError("stream.format", f"{s.format!r}; expected text or jsonl (a file input: also live_windows.jsonl, "
                                           "the live windows with their class scores)"
                          + ("; status is the line of a live session, input=-" if s.format == "status" else ""))
    with ctx.timer("load_model"):
        payload = load_model(Path(cfg.model))
        fast, _ = load_fast(Path(cfg.model), ctx.registries, payload)
    # the file is read as the model's training data was (its dataset config), unless +dataset names another
    dcfg = input_dataset(cfg, payload, inp)
    source = make_source(dcfg, ctx.registries, progress=False)
    multi = bool(s.bodies)
    if multi and not getattr(source, "multi_body", False):
        several = [n for n in ctx.registries.sources.names() if getattr(ctx.registries.sources.get(n), "multi_body", False)]
        raise ConfigError("stream.bodies", f"the '{dcfg.source}' source holds one person per file; a file's every "
                                           f"person is labelled for a source whose files hold several ({', '.join(several)})")
    with ctx.timer("load"):
        records = read_input(source, inp, dcfg.source, bodies=multi, model_source=by_model(payload))
    if not records:
        raise ConfigError("input", f"no usable recording in {inp} for source '{dcfg.source}'")
    jsonl = s.format == "jsonl"
    windows, ms, live, objs = [], [], [], []
    # per body (stream.bodies: each person of the file; else None, the file's segments one after another)
    labels, shown, lagged, truth, first = {}, {}, {}, {}, {}
    from threadpoolctl import threadpool_limits

    with ctx.timer("stream"), threadpool_limits(max(1, int(cfg.threads))):  # NumPy's BLAS as torch: cfg.threads
        for r in records:  # a file with several segments is streamed segment after segment
            # a record with times (UTKinect's tracked frames by id, resample_fps=null): on an even grid at its
            # rate first, as the recordings are classified; the frames counted are then the grid's
            out = label_stream(fast, r.uniform_positions(), r.skeleton, **_options(s, float(r.fps)), scores=jsonl)
            b = r.meta["body"] if multi else None
            mine = labels.setdefault(b, [])
            first.setdefault(b, int(r.meta.get("first_frame", 0)) if multi else 0)
            # the windows in the file's frames: after the segments before, or from the body's first frame
            base, tag = len(mine) + first[b], ({"body": b} if multi else {})
            mine += out["frame_labels"]
            truth.setdefault(b, []).extend([r.label] * len(out["frame_labels"]))  # the file's label of every frame counted
            windows += [{**tag, **w, "start": w["start"] + base, "end": w["end"] + base} for w in out["windows"]]
            ms += out["ms_per_window"]
            mine_live = [{**tag, **w, "start": w["start"] + base, "end": w["end"] + base, "ms": t}
                         for w, t in zip(out["live_windows"], out["ms_per_live_window"])]
            live += mine_live
            shown.setdefault(b, []).extend(live_labels(out["live_windows"], len(out["frame_labels"])))
            lagged.setdefault(b, []).extend(out.get("lagged_labels", []))
            if jsonl:  # what input=- prints with stream.format=jsonl, the segment's frames after the ones before
                objs += [json.dumps(_window_json(dict(w, tracked=k), sc, fast.classes, None)) + "\n"
                         for w, sc, k in zip(mine_live, out["live_scores"], out["live_tracked"])]
    if jsonl:
        ctx.outputs.write_text("live_windows.jsonl", "".join(objs))
    labelled = all(t in fast.classes for labs in truth.values() for t in labs)
    one = (lambda d: d) if multi else (lambda d: d[None])
    _write(ctx, fast, str(inp), one(labels), windows, ms, float(s.fps or records[0].fps), live=live, shown=one(shown),
           lagged=one(lagged) if float(s.live_lag) else None, truth=one(truth) if labelled and not multi else None,
           first=first if multi else None)
    if labelled:  # a labelled file: frame-wise accuracy against its label (stream.bodies: every body's, and each's)
        pool = lambda d: [x for b in labels for x in d[b]]  # noqa: E731
        ctx.metrics.update(_accuracies(pool(labels), pool(shown), pool(lagged), pool(truth)))
        if multi:
            for b in labels:
                ctx.metrics["bodies"][b].update(_accuracies(labels[b], shown[b], lagged[b], truth[b]))
    ignored = [k for k in STDIN_ONLY if s[k] != getattr(StreamConfig, k)]
    if ignored:  # set for a live session, not a file: said (once the run has done, so an error stays one line)
        ctx.metrics["ignored_options"] = [f"stream.{k}" for k in ignored]
        print(f"haul: warning: {', '.join(f'stream.{k}' for k in ignored)} only apply to input=- (a live session); "
              f"ignored for the file {inp}", file=sys.stderr, flush=True)
    people = f" of {len(labels)} {'person' if len(labels) == 1 else 'people'}" if multi else ""
    ctx.echo(f"{inp}: {ctx.metrics['frames']} frames{people}, {len(windows)} windows, {np.median(ms):.2f} ms per window (median); "
             f"labels in {ctx.outputs.path('frame_labels.csv').name} (as seen live: live_labels.csv), timeline in timeline.png")
