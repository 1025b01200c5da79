"""Online recognition: label a long, unsegmented recording window by window.

:func:`label_stream` slides a window of ``window`` frames with step ``hop`` over the raw
positions, labels each window with a :class:`haul.fast.FastRecognizer` (normalisation,
features, Fisher vector and linear classifier of that window alone), and gives every frame the
class with the highest summed score over the windows covering it (the last ``smooth`` windows'
scores are averaged first, so isolated flips are damped).  :func:`timeline_png` draws the
per-frame labels (and the truth, when known) as coloured bands.

:class:`OnlineRecognizer` does the same on a live stream, frame by frame as the frames arrive
(a Kinect, a socket, ``task=stream input=-``): each window is labelled as soon as its last
frame is in, with the scores of the windows before it only, and :meth:`OnlineRecognizer.finish`
adds the last, unaligned window at the end of the stream; :func:`label_stream` is an
:class:`OnlineRecognizer` fed a whole recording.  Frames without a skeleton (a NaN, or every
joint at zero) are filled over short gaps or make the window :data:`UNTRACKED`, and a stream at
another frame rate than the model's is resampled window by window (:class:`OnlineRecognizer`).
:class:`MultiBodyRecognizer` keeps one :class:`OnlineRecognizer` per body id, for a sensor that
tracks several people at once.

Example::

    online = OnlineRecognizer(fast, "kinect20", window=30, hop=5)
    for frame in frames:                  # (20, 3) joint positions each
        w = online.push(frame)
        if w is not None:
            print(w["start"], w["end"], w["label"])
    online.finish()
"""
from __future__ import annotations

import itertools
import math
import time
from array import array
from collections import deque
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from haul.data.gaps import fill_gaps, frame_validity
from haul.data.resample import interp_frames
from haul.errors import ConfigError
from haul.schema import StreamConfig
from haul.skeleton.shared import shared_sources

__all__ = ["ClockFollower", "FrameClock", "LiveSwitch", "MultiBodyRecognizer", "OnlineRecognizer", "UNTRACKED", "WEIGHTS",
           "frame_accuracy", "input_frames", "label_stream", "live_labels", "rate_ratio", "switch_path", "switch_penalty",
           "timeline_png", "window_profile", "window_starts"]

#: the label of a window (and of a frame) without enough tracked skeleton frames
UNTRACKED = "untracked"

#: ``stream.weight``: how a window's scores count for the frames it covers (:func:`window_profile`)
WEIGHTS = ("flat", "tail", "triangle")


def window_profile(weight: str, n: int) -> np.ndarray:
    """A window's weight on each of its ``n`` frames, shape (n,) (``stream.weight``).

    ``flat``: 1 on every frame.  ``tail``: ``k + 1`` on its ``k``-th frame, in proportion to the
    distance from its start, for a model that names the action a window *ends* in
    (``mode.train_transitions``): a frame near a window's start is then more often of the action
    before.  ``triangle``: ``min(k, n - 1 - k) + 1``, in proportion to the distance from the
    nearer end."""
    if weight not in WEIGHTS:
        raise ConfigError("stream.weight", f"must be one of {', '.join(WEIGHTS)}, got {weight!r}")
    if weight == "flat":
        return np.ones(n)
    k = np.arange(n, dtype=np.float64)
    return k + 1.0 if weight == "tail" else np.minimum(k, n - 1 - k) + 1.0


def window_starts(T: int, window: int, hop: int, keys: Tuple[str, str] = ("stream.window", "stream.hop")) -> List[int]:
    """Start frames of the windows over ``T`` frames (the last window ends at ``T``); ``keys``:
    the config keys of ``window`` and ``hop`` an error names."""
    if window < 2:
        raise ConfigError(keys[0], f"must be >= 2 frames, got {window}")
    if hop < 1:
        raise ConfigError(keys[1], f"must be >= 1 frame, got {hop}")
    if T <= window:
        return [0]
    starts = list(range(0, T - window + 1, hop))
    if starts[-1] != T - window:
        starts.append(T - window)
    return starts


def rate_ratio(model_fps: Optional[float], fps: Optional[float]) -> float:
    """The model's frame rate over a stream's, ``model_fps / fps``; 1.0 when either is unknown or
    they agree to 1e-6."""
    rate = float(model_fps) / float(fps) if fps and model_fps else 1.0
    return 1.0 if abs(rate - 1.0) < 1e-6 else rate


def input_frames(window: int, hop: int, model_fps: Optional[float], fps: Optional[float]) -> Tuple[int, int]:
    """A window and hop of ``window`` and ``hop`` frames at the model's rate ``model_fps``, in
    frames of a stream at ``fps``: ``round((window - 1) / rate) + 1`` and ``max(1, round(hop / rate))``
    for ``rate`` = :func:`rate_ratio` (the same span of time); unchanged when either rate is unknown."""
    rate = rate_ratio(model_fps, fps)
    if rate == 1.0:
        return int(window), int(hop)
    return int(round((int(window) - 1) / rate)) + 1, max(1, int(round(int(hop) / rate)))


def label_stream(fast, positions: np.ndarray, skeleton: str, *, window: int, hop: int, smooth: int = 1,
                 fps: Optional[float] = None, max_gap: int = StreamConfig.max_gap,
                 min_tracked: float = StreamConfig.min_tracked, switch: float = StreamConfig.switch,
                 live_window: Optional[int] = StreamConfig.live_window, live_hop: int = StreamConfig.live_hop,
                 live_switch: float = StreamConfig.live_switch, times: Optional[np.ndarray] = None,
                 max_pause: Optional[float] = StreamConfig.max_pause, weight: str = StreamConfig.weight,
                 live_lag: float = StreamConfig.live_lag,
                 clock_restart: Optional[float] = StreamConfig.clock_restart, scores: bool = False) -> Dict:
    """Per-window and per-frame labels of one long recording.

    Parameters
    ----------
    fast : haul.fast.FastRecognizer
    positions : ndarray, shape (T, J, 3)
        Raw joint positions of skeleton model ``skeleton`` (haul's z-up frame, as records);
        a frame with a NaN or all zero is untracked (:class:`OnlineRecognizer`).
    window, hop : int
        Frames per window and between window starts, at the model's rate (as
        :class:`OnlineRecognizer`; the stream's own frames when ``fps`` is None).
    smooth : int
        Average the scores of this many consecutive windows (1: none).
    fps, max_gap, min_tracked, switch, live_window, live_hop, live_switch, max_pause, weight, live_lag, clock_restart
        As :class:`OnlineRecognizer`; with ``live_lag`` > 0, also the label each frame is given that
        many seconds after it (``lagged_labels``).
    times : ndarray, shape (T,), optional
        Each frame's time in seconds, increasing (a sensor's timestamps): the frames are put on
        the model's clock first (``OnlineRecognizer.push(frame, t)``; ``fps`` must be None).
    scores : bool
        Also each live window's class scores and tracked frames (``live_scores``, ``live_tracked``).

    Returns
    -------
    dict
        ``frame_labels`` (list of str, one per frame counted: T, or with ``times`` those of the
        model's clock), ``windows`` (list of {start, end, label}), ``ms_per_window`` (list of
        float: wall milliseconds of each window's labelling), ``live_windows`` and
        ``ms_per_live_window`` (the same of :attr:`OnlineRecognizer.live_windows`, whose labels a
        live stream shows as its frames come: :func:`live_labels`) and ``times``
        (:meth:`OnlineRecognizer.frame_times`: None without ``times``); with ``live_lag`` > 0,
        ``lagged_labels`` (one per frame counted: its lagged label, None for a frame the stream
        ended too soon after, or no live window covered by then); with ``scores``,
        ``live_scores`` (one per live window: ndarray of shape (n_classes,), None for an
        untracked one) and ``live_tracked`` (int: its tracked frames).
    """
    T = int(positions.shape[0])
    if T == 0:
        raise ConfigError("input", "the recording has no frame")
    online = OnlineRecognizer(fast, skeleton, window=window, hop=hop, smooth=smooth, fps=fps, max_gap=max_gap,
                              min_tracked=min_tracked, switch=switch, live_window=live_window, live_hop=live_hop,
                              live_switch=live_switch, max_pause=max_pause, weight=weight, live_lag=live_lag,
                              clock_restart=clock_restart,
                              live_memory=None if live_lag or scores else StreamConfig.live_memory)
    if times is None:
        online.extend(positions)
    else:
        for f, t in zip(positions, times):
            online.push(f, float(t))
    online.finish()
    every, lives = online.windows, online.live_windows  # each made once from the packed numbers
    windows = [{"start": w["start"], "end": w["end"], "label": w["label"]} for w in every]
    live = [{"start": w["start"], "end": w["end"], "label": w["label"]} for w in lives]
    return {"frame_labels": online.frame_labels(), "windows": windows, "ms_per_window": [w["ms"] for w in every],
            "live_windows": live, "ms_per_live_window": [w["ms"] for w in lives],
            "times": online.frame_times(),
            **({"lagged_labels": online.lagged_labels()} if live_lag else {}),
            **({"live_scores": [online.live_window_scores(k) for k in range(online.n_live)],
                "live_tracked": [w["tracked"] for w in lives]} if scores else {})}


def live_labels(windows: Sequence[Mapping], n: int) -> List[Optional[str]]:
    """The label on screen at each of ``n`` frames for a person watching a live stream's output:
    that of the last of ``windows`` (dicts with ``end`` and ``label``: :attr:`OnlineRecognizer.live_windows`)
    printed by then, a window being printed as its last frame comes; None before the first."""
    out: List[Optional[str]] = [None] * n
    ends = sorted((int(w["end"]), i) for i, w in enumerate(windows))
    k, shown = 0, None
    for t in range(n):
        while k < len(ends) and ends[k][0] - 1 <= t:
            shown = windows[ends[k][1]]["label"]
            k += 1
        out[t] = shown
    return out


def pause_limit(max_pause: Optional[float]) -> Optional[float]:
    """``stream.max_pause`` checked: seconds > 0, or None."""
    if max_pause is not None and not float(max_pause) > 0:
        raise ConfigError("stream.max_pause", f"must be a number of seconds > 0 (or null), got {max_pause}")
    return None if max_pause is None else float(max_pause)


class ClockFollower:
    """A sensor's timestamps, followed on where its clock restarts or jumps ahead.

    A Kinect unplugged and plugged in again starts its clock anew (the times go back by
    minutes), and a corrupted time or a clock set forward jumps far ahead: neither is a pause of
    the person.  A time more than ``restart`` seconds before the last one, or more than
    ``max_pause`` seconds after it, is taken as such a jump: it, and every time after it, is
    shifted to follow on one step (the last step between two times; 1/30 s before there is
    one) after the last time.  :meth:`place` gives a time on the followed clock and changes
    nothing; :meth:`commit` takes it, so that a frame refused in between (a bad line, a time
    not after the one before) leaves the clock as it was.

    Parameters
    ----------
    restart : float, optional
        Seconds back that are a restart (``stream.clock_restart``); None: no time going back
        is followed on (the frame's own check refuses it).
    max_pause : float, optional
        Seconds ahead that are a jump (``stream.max_pause``); None: any pause is a pause.

    Attributes
    ----------
    last : float
        The last time taken, on the followed clock (``-inf`` before the first).
    shift : float
        Added to the sensor's times since the last jump.
    jumps : list of (float, float)
        Every jump taken: the last time before it and the jump's time on the clock until then.

    Examples
    --------
    >>> c = ClockFollower(restart=1.0, max_pause=600.0)
    >>> for t in (10.0, 10.1, 0.0, 0.1):  # unplugged after 10.1 s: the clock starts again at 0
    ...     placed, jumped = c.place(t)
    ...     c.commit(t, placed, jumped)
    >>> round(c.last, 6), c.jumps
    (10.3, [(10.1, 0.0)])
    """

    def __init__(self, restart: Optional[float] = StreamConfig.clock_restart,
                 max_pause: Optional[float] = StreamConfig.max_pause) -> None:
        if restart is not None and not float(restart) > 0:
            raise ConfigError("stream.clock_restart", f"must be a number of seconds > 0 (or null: a time going back is "
                                                      f"refused), got {restart}")
        self.restart = None if restart is None else float(restart)
        self.max_pause = pause_limit(max_pause)
        self.last, self.shift = -math.inf, 0.0
        self._step: Optional[float] = None
        self.jumps: List[Tuple[float, float]] = []
        self._marks: List[Tuple[float, float]] = []  # every jump: its time on the followed clock, the shift from there

    def place(self, t: float) -> Tuple[float, bool]:
        """The time ``t`` of the sensor's clock on the followed clock, and whether it is a jump
        (a restart or a jump ahead); nothing changes until :meth:`commit`."""
        placed, last = float(t) + self.shift, self.last
        if (self.restart is not None and placed < last - self.restart) or \
                (self.max_pause is not None and -math.inf < last < placed - self.max_pause):
            return last + (self._step or 1.0 / 30), True
        return placed, False

    def commit(self, t: float, placed: float, jumped: bool) -> None:
        """Take the sensor's time ``t`` as :meth:`place` placed it."""
        if jumped:
            self.jumps.append((self.last, float(t) + self.shift))
            self.shift = placed - float(t)
            self._marks.append((placed, self.shift))
        elif placed > self.last > -math.inf:
            self._step = placed - self.last
        self.last = placed

    def sensor_time(self, t) -> np.ndarray:
        """Time(s) ``t`` of the followed clock on the sensor's own clock, as it gave them (the
        shift in effect at each: that of the last jump at or before it; a time between the last
        before a jump and the jump's own is on the clock before it)."""
        t = np.asarray(t, np.float64)
        if not self._marks:
            return t.copy()
        at, shift = (np.array(c) for c in zip(*self._marks))
        return t - np.r_[0.0, shift][np.searchsorted(at, t, side="right")]


#: Seconds by which a frame's time may fall short of a grid time and still reach it (a
#: microsecond clock's rounding, e.g. a grid started at a time rounded up; 10 µs is a three
#: thousandth of a 30 fps frame): such a grid frame is the received one.
TIME_TOLERANCE = 1e-5


class FrameClock:
    """Timestamped frames in, frames on an even grid of ``fps`` out: a live sensor's uneven rate
    and dropped frames put on the model's clock.

    The grid starts at the first frame's time, ``t0 + n / fps``.  A grid time between two
    received frames gets their linear interpolation (exactly a received frame at its own time,
    or up to :data:`TIME_TOLERANCE` before it),
    when both are tracked and they are at most ``max_gap + 1`` grid steps apart, the gaps
    :class:`OnlineRecognizer` fills; otherwise a frame of ``nan`` (untracked).

    Parameters
    ----------
    fps : float
        Rate of the grid (the model's).
    max_gap : int
        Longest run of grid frames interpolated between two received frames.
    max_pause : float, optional
        Longest time between two received frames, seconds (``stream.max_pause``): a frame later
        than that is refused (ValueError), not met with that long a run of untracked grid frames
        (a corrupted time a day ahead would fill memory).  None: any.
    """

    def __init__(self, fps: float, max_gap: int = StreamConfig.max_gap,
                 max_pause: Optional[float] = StreamConfig.max_pause) -> None:
        if not float(fps) > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.fps, self.max_gap, self.max_pause = float(fps), int(max_gap), pause_limit(max_pause)
        self.t0: Optional[float] = None
        self.n = 0  # grid frames given so far
        self.received = 0
        self._last: Optional[Tuple[float, np.ndarray, bool]] = None  # time, frame, tracked of the last received

    @property
    def last_time(self) -> Optional[float]:
        """Time of the last frame received (None before the first)."""
        return None if self._last is None else self._last[0]

    @property
    def received_fps(self) -> Optional[float]:
        """The mean rate the frames were received at, frames per second (None before two)."""
        return (self.received - 1) / (self._last[0] - self.t0) if self.received > 1 else None

    def time(self, n) -> np.ndarray:
        """Time of grid frame(s) ``n``, seconds on the input's clock."""
        return self.t0 + np.asarray(n, np.float64) / self.fps

    def push(self, t: float, frame: np.ndarray) -> np.ndarray:
        """The grid frames up to time ``t`` that frame (J, 3) at ``t`` completes, shape (n, J, 3)
        (n may be 0); ``t`` must be after the last frame's time."""
        t, frame = float(t), np.asarray(frame, np.float64)
        if not math.isfinite(t):
            raise ValueError(f"a frame's time must be a finite number of seconds, got {t}")
        tracked = bool(frame_validity(frame[None])[0])
        if self._last is None:
            self.received += 1
            self.t0, self.n, self._last = t, 1, (t, frame, tracked)
            return (frame if tracked else np.full_like(frame, np.nan))[None]
        tp, fp, kp = self._last
        if not t > tp:
            raise ValueError(f"a frame's time {t:g} s is not after the previous frame's {tp:g} s")
        if self.max_pause is not None and t - tp > self.max_pause:
            raise ValueError(f"a frame's time {t:g} s is {t - tp:g} s after the previous frame's, more than max_pause "
                             f"({self.max_pause:g} s): a clock that jumped, not a pause to fill with untracked frames "
                             "(OnlineRecognizer follows such a jump on: ClockFollower)")
        self.received += 1  # a frame refused above is not counted
        t0, fps = self.t0, self.fps
        reach = t + TIME_TOLERANCE  # a grid time a clock's rounding after t is t's
        hi = int(math.floor((reach - t0) * fps))  # the last grid time <= reach, as time() computes it
        while t0 + (hi + 1) / fps <= reach:
            hi += 1
        while hi >= self.n and t0 + hi / fps > reach:
            hi -= 1
        self._last = (t, frame, tracked)
        if hi < self.n:
            return np.empty((0,) + frame.shape)
        grid = self.time(np.arange(self.n, hi + 1))
        self.n = hi + 1
        if kp and tracked and (t - tp) * fps <= self.max_gap + 1 + 1e-9:
            return interp_frames(grid, np.array([tp, t]), np.stack([fp, frame]))  # the frame itself at its own time
        out = np.full((len(grid),) + frame.shape, np.nan)
        if tracked and abs(grid[-1] - t) <= TIME_TOLERANCE:
            out[-1] = frame
        return out


def switch_path(scores: np.ndarray, penalty: float) -> np.ndarray:
    """The class of every frame that maximises the frames' summed scores minus ``penalty`` for
    every change of class (Viterbi), shape (T,); each frame's argmax for ``penalty`` 0.

    Parameters
    ----------
    scores : ndarray, shape (T, n_classes)
    penalty : float
        The score a change of class costs, in units of the scores times frames.
    """
    scores = np.asarray(scores, np.float64)
    if scores.ndim != 2:
        raise ValueError(f"scores must be of shape (T, n_classes), got {scores.shape}")
    if not (math.isfinite(penalty) and penalty >= 0.0):
        raise ValueError(f"penalty must be a finite number >= 0, got {penalty}")
    if penalty == 0.0 or len(scores) < 2:
        return scores.argmax(1)
    T, C = scores.shape
    back = np.empty((T, C), np.int64)
    v, stay = scores[0].copy(), np.arange(C)
    for t in range(1, T):
        j = int(v.argmax())
        switch = v[j] - penalty
        back[t] = np.where(v >= switch, stay, j)
        v = np.maximum(v, switch) + scores[t]
    path = np.empty(T, np.int64)
    path[-1] = int(v.argmax())
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path


def switch_penalty(scores: np.ndarray, seconds: float, fps: float) -> float:
    """The :func:`switch_path` penalty of ``stream.switch``: ``seconds`` at ``fps`` of the median
    lead of the best class over the second in ``scores``, shape (T, n_classes) (so the same for
    any scale of the scores and any frame rate)."""
    top = np.sort(np.asarray(scores, np.float64), 1)
    return float(seconds) * float(fps) * float(np.median(top[:, -1] - top[:, -2]))


class LiveSwitch:
    """The live counterpart of :func:`switch_path`: the label to show after each live window,
    from the scores of the windows so far only.

    :func:`switch_path` labels a whole stream at its end, each change of class costing a
    penalty.  A live display cannot wait for the end; what it can show after each window is the
    class the best path *so far* ends in: the Viterbi recursion ``v = max(v, max(v) - penalty) +
    scores`` run forward, without the backtracking.  A class then takes over only once its lead
    since the change has paid the penalty, so one stray window does not flip the label on screen,
    and a real change of action shows after a delay of about the penalty over the new class's
    lead.  The penalty is ``seconds`` at ``rate`` windows per second of the median lead of the best
    class over the second, over the last ``memory`` windows (the stream's own scale, as
    :func:`switch_penalty`; it is known only causally here, from the windows so far).

    Parameters
    ----------
    seconds : float
        ``stream.live_switch``; 0: each window's own best class (no memory).
    rate : float
        Windows per second (the live windows' hop as a rate).
    memory : int
        Windows whose leads give the median.

    Examples
    --------
    >>> dec = LiveSwitch(0.5, rate=15.0)
    >>> [dec.step(s) for s in np.array([[1.0, 0.0], [0.0, 0.2], [1.0, 0.0]])]
    [0, 0, 0]
    """

    def __init__(self, seconds: float, rate: float, memory: int = 2048) -> None:
        if not (math.isfinite(float(seconds)) and float(seconds) >= 0.0):
            raise ConfigError("stream.live_switch", f"must be a number of seconds >= 0, got {seconds}")
        if not float(rate) > 0:
            raise ValueError(f"rate must be a positive number of windows per second, got {rate}")
        self.seconds, self.rate = float(seconds), float(rate)
        self._leads = np.empty(int(memory))
        self._n = 0  # leads seen (the ring holds the last memory of them)
        self._v: Optional[np.ndarray] = None

    def reset(self) -> None:
        """A lost skeleton: the windows after it start a new path (the leads' scale is kept)."""
        self._v = None

    def step(self, scores: np.ndarray) -> int:
        """The class index to show after a window of class scores ``scores``, shape (n_classes,)."""
        scores = np.asarray(scores, np.float64)
        if self.seconds == 0.0 or scores.shape[0] < 2:
            return int(scores.argmax())
        top = np.partition(scores, -2)[-2:]
        self._leads[self._n % len(self._leads)] = top[1] - top[0]
        self._n += 1
        if self._v is None:
            self._v = scores.copy()
        else:
            penalty = self.seconds * self.rate * float(np.median(self._leads[:min(self._n, len(self._leads))]))
            v = self._v
            v = np.maximum(v, v.max() - penalty) + scores
            self._v = v - v.max()  # only differences matter; kept bounded
        return int(self._v.argmax())


class OnlineRecognizer:
    """Label a live skeleton stream as its frames arrive (module docstring).

    A live sensor loses the skeleton now and then (the person turns away, leaves the field of
    view, is occluded): a frame with a NaN or with every joint at zero is *untracked*.  Inside a
    window, runs of at most ``max_gap`` untracked frames are interpolated and the longest usable
    run is kept, as the dataset sources do with files (:func:`haul.data.gaps.fill_gaps`); a
    window whose usable run is shorter than ``min_tracked`` of its frames is labelled
    :data:`UNTRACKED`, with no scores, and the smoothing starts again after it.

    A stream at another frame rate than the model's training records (a Kinect at 30 fps, a
    model of MSR Action3D at 15 fps) would give velocities and durations the classifier never
    saw: with ``fps`` given and the model's rate known (``fast.fps``), every window is resampled
    to the model's rate before it is labelled.  ``window`` and ``hop`` count frames at the
    model's rate, so that a window spans the time it spans on the training recordings at any
    input rate: with a 15 fps model, ``window=30, hop=5`` on a 30 fps stream are windows of 59 of
    its frames every 10 (:attr:`window`, :attr:`hop`); without ``fps`` they are the stream's own.

    Parameters
    ----------
    fast : haul.fast.FastRecognizer
    skeleton : str
        Skeleton model of the frames (a name of the skeleton registry).
    window, hop : int
        Frames per window and between window starts, at the model's rate (above).
    smooth : int
        Windows whose scores are averaged (1: none).
    fps : float, optional
        Frame rate of the pushed frames; None: the model's own (no resampling).
    max_gap : int
        Longest run of untracked frames interpolated inside a window.
    min_tracked : float
        Fraction of a window's frames its usable run must cover (0 < min_tracked <= 1).
    switch : float
        Seconds of a typical lead that a change of class costs when the frames' labels are
        made (:meth:`frame_labels`); 0: each frame its best class.
    weight : str
        How a window's scores count for the frames it covers in :meth:`frame_scores`:
        ``flat``, ``tail`` or ``triangle`` (:func:`window_profile`).
    live_window, live_hop : int
        The windows whose labels are shown as the frames come (:attr:`live_windows`): a window of
        ``live_window`` frames every ``live_hop`` frames (at the model's rate, as ``window``),
        labelled by its own scores alone.  Shorter than ``window``, so that the label on screen
        follows a change of action sooner; the frame labels (:meth:`frame_labels`) keep the
        longer windows, which they see on both sides of a frame.  ``live_window`` None: the
        live windows are :attr:`windows`.
    live_switch : float
        Seconds of a typical lead that a change of the live label costs (:class:`LiveSwitch`, from
        the live windows so far): a live window's ``label`` is then the class the best path over
        the live windows so far ends in, not its own best class, so that one stray window does
        not flip the label on screen; 0: its own best class.  With ``live_window`` None it is the
        windows' labels that it decides.
    live_memory : int, optional
        Keep the class scores of the last ``live_memory`` live windows only (None: of all;
        ``stream.live_memory``).  A live display reads a window's scores as it comes, and the
        scores are most of what a long session holds; the live windows themselves (labels,
        times) are all kept.
    live_lag : float
        Seconds back of the frame :meth:`lagged_label` names by default (``stream.live_lag``; 0:
        the live window's own label).
    max_pause : float, optional
        Timestamped frames: the longest time between two, seconds; a later frame is the
        sensor's clock jumping ahead, and its time and the later ones follow on from the last
        (:class:`ClockFollower`; :attr:`clock_jumps`), not a pause to fill with untracked
        frames; None: any pause is one (``stream.max_pause``).
    clock_restart : float, optional
        Timestamped frames: a time more than this many seconds before the last is the sensor's
        clock restarting (unplugged and plugged in again), followed on as a jump ahead is; a
        time going back less is refused (ValueError); None: every time going back is
        (``stream.clock_restart``).

    Attributes
    ----------
    window, hop : int
        The same in the stream's frames: ``round((window - 1) / rate) + 1`` and
        ``max(1, round(hop / rate))`` for ``rate`` the model's frame rate over the stream's.
    n_frames : int
        Frames pushed so far.
    follower : ClockFollower
        The sensor's times followed on (``max_pause``, ``clock_restart``); its ``jumps`` are
        every restart and jump ahead met so far (:attr:`clock_jumps`).
    windows : list of dict
        Every window labelled so far: ``start``, ``end`` (frames ``[start, end)``), ``label``
        (:data:`UNTRACKED` for a window without enough tracked frames), ``tracked`` (its usable
        frames) and ``ms`` (wall milliseconds of its labelling).  Kept as packed numbers (about
        30 bytes and 8 per class each), so a session of hours holds little; the list is made
        on each access: in a loop, use :attr:`n_windows` and :meth:`window_at`.
    live_windows : list of dict
        The same of the live windows (``live_window``), each labelled as its last frame comes:
        what a live display shows (:attr:`live_label`, :func:`live_labels`).  There is one per
        frame or two, so they are kept as packed numbers (about 30 bytes and 4 per class each;
        their scores as float32), and this list is made on each access: in a loop, use
        :attr:`n_live` and :meth:`live_window_at`.
    """

    def __init__(self, fast, skeleton: str, *, window: int, hop: int, smooth: int = 1, fps: Optional[float] = None,
                 max_gap: int = StreamConfig.max_gap, min_tracked: float = StreamConfig.min_tracked,
                 switch: float = StreamConfig.switch, live_window: Optional[int] = StreamConfig.live_window,
                 live_hop: int = StreamConfig.live_hop, live_switch: float = StreamConfig.live_switch,
                 live_memory: Optional[int] = StreamConfig.live_memory,
                 max_pause: Optional[float] = StreamConfig.max_pause, weight: str = StreamConfig.weight,
                 live_lag: float = StreamConfig.live_lag,
                 clock_restart: Optional[float] = StreamConfig.clock_restart) -> None:
        window_starts(0, int(window), int(hop))  # the same checks of window and hop
        window_profile(weight, 0)  # the check of weight
        #: the sensor's times followed on at a restart or jump (:class:`ClockFollower`); checked now,
        #: though the clock comes with the first timestamp
        self.follower: Optional[ClockFollower] = ClockFollower(clock_restart, max_pause)
        self.max_pause = self.follower.max_pause
        if live_window is not None:
            window_starts(0, int(live_window), int(live_hop), ("stream.live_window", "stream.live_hop"))
        if smooth < 1:
            raise ConfigError("stream.smooth", f"must be >= 1, got {smooth}")
        if fps is not None and not float(fps) > 0:
            raise ConfigError("stream.fps", f"must be a positive frame rate in Hz (or null), got {fps}")
        if int(max_gap) < 0:
            raise ConfigError("stream.max_gap", f"must be >= 0 frames, got {max_gap}")
        if not 0.0 < float(min_tracked) <= 1.0:
            raise ConfigError("stream.min_tracked", f"must be a fraction in (0, 1], got {min_tracked}")
        if not (math.isfinite(float(switch)) and float(switch) >= 0.0):
            raise ConfigError("stream.switch", f"must be a number of seconds >= 0, got {switch}")
        if UNTRACKED in fast.classes:
            raise ConfigError("model", f"the model has a class named {UNTRACKED!r}, the label of windows without a skeleton")
        self.fast, self.skeleton = fast, skeleton
        self.smooth = int(smooth)
        self.max_gap, self.min_tracked, self.switch = int(max_gap), float(min_tracked), float(switch)
        self.weight = str(weight)
        model_fps = getattr(fast, "fps", None)
        self._fps = fps if fps is not None else model_fps  # the rate of the frames pushed (None: unknown)
        #: the model's rate over the stream's: windows are resampled by it (1.0: not at all)
        self.rate = rate_ratio(model_fps, fps)
        self.window, self.hop = input_frames(window, hop, model_fps, fps)
        #: the live windows in the stream's frames (as :attr:`window`, :attr:`hop`); None: :attr:`windows`
        self.live_window, self.live_hop = (None, None) if live_window is None else \
            input_frames(live_window, live_hop, model_fps, fps)
        self._frames: deque = deque(maxlen=max(self.window, self.live_window or 0))
        shown_hop = self.hop if self.live_window is None else self.live_hop  # frames between the shown labels
        #: the decoder of the label on screen (:class:`LiveSwitch`)
        self.live_decoder = LiveSwitch(live_switch, (self._fps or 30.0) / shown_hop)
        # the live windows, packed: start, end, label index (-1: untracked), tracked frames, ms; scores float32
        self._live_cols = (array("q"), array("q"), array("h"), array("l"), array("f"))
        if live_memory is not None and int(live_memory) < 1:
            raise ConfigError("stream.live_memory", f"must be a number of live windows >= 1 (or null), got {live_memory}")
        self.live_memory = None if live_memory is None else int(live_memory)
        # the live windows' scores: all of them (packed), or a ring of the last live_memory
        self._live_scores = array("f") if live_memory is None else \
            np.full((self.live_memory, len(fast.classes)), np.nan, np.float32)
        self._tracked = bytearray()  # every frame pushed: tracked (1) or not (0)
        self._recent: deque = deque(maxlen=self.smooth)  # raw scores of the last windows
        # the windows, packed as the live ones; their smoothed scores float64 (nan: untracked)
        self._win_cols = (array("q"), array("q"), array("h"), array("l"), array("d"))
        self._win_scores = array("d")
        model = fast.skeleton_model(skeleton)
        self._shape = (model.n_joints, 3)
        self._unused = np.ones(model.n_joints, bool)  # joints the shared skeleton does not use
        self._unused[shared_sources(model)] = False
        self.n_frames = 0
        #: the :class:`FrameClock` of timestamped frames (None until a frame with a time is pushed)
        self.clock: Optional[FrameClock] = None
        self._finished = False
        self.live_lag = float(live_lag)
        self._lag = self.lag_frames(self.live_lag)  # checked now: within the live windows whose scores are kept
        # with live_lag: lagged_label() as each frame came, a class index (-1: None, -2: untracked)
        self._lagged = array("h") if self.live_lag else None
        self._index = {c: i for i, c in enumerate(fast.classes)}

    def push(self, frame: np.ndarray, t: Optional[float] = None) -> Optional[Dict]:
        """Add one frame (J, 3); the window it completes, if any (:meth:`_label`'s dict), else None.

        With ``t``, the frame's time in seconds (a sensor's timestamp; every frame then has one,
        increasing), the frames are put on the model's clock first (:class:`FrameClock`), so an
        uneven rate and dropped frames are accounted for; the frames and windows counted are
        then those of the model's rate (:meth:`frame_times`), and when one frame completes more
        than one window the last is returned (all are in :attr:`windows`)."""
        if self._finished:
            raise RuntimeError("OnlineRecognizer.push after finish()")
        frame = np.asarray(frame, np.float64)
        if frame.shape != self._shape:
            raise ValueError(f"frame {self.n_frames} has shape {frame.shape}; a frame of skeleton {self.skeleton} "
                             f"is {self._shape}")
        if self._unused.any():  # joints the shared skeleton does not use (weight 0) neither track nor lose a frame
            frame = frame.copy()
            frame[self._unused] = 0.0
        if t is None:
            if self.clock is not None:
                raise ValueError("a frame without a time after frames with one")
            return self._add(frame)
        if self.clock is None:
            if self.n_frames:
                raise ValueError("a frame with a time after frames without one")
            if self.rate != 1.0:
                raise ConfigError("stream.fps", "timestamped frames are put on the model's rate by their times; "
                                                "leave fps null")
            if not getattr(self.fast, "fps", None):
                raise ConfigError("model", "timestamped frames need the model's frame rate; this model file does not "
                                           "keep it (train it again)")
            self.clock = FrameClock(float(self.fast.fps), self.max_gap, self.max_pause)
        placed, jumped = (float(t), False) if self.follower is None else self.follower.place(t)
        grid = self.clock.push(placed, frame)  # a time not after the last is refused here, the follower untouched
        if self.follower is not None:
            self.follower.commit(t, placed, jumped)
        last = None
        for f in grid:
            last = self._add(f) or last
        return last

    @property
    def finished(self) -> bool:
        """Whether :meth:`finish` was called (no frame can be pushed any more)."""
        return self._finished

    @property
    def n_windows(self) -> int:
        """Windows labelled so far."""
        return len(self._win_cols[0])

    def window_at(self, k: int) -> Dict:
        """Window ``k`` of :attr:`windows` (``start``, ``end``, ``label``, ``tracked``, ``ms``)."""
        return self._unpack(self._win_cols, k)

    @property
    def windows(self) -> List[Dict]:
        """Every window labelled so far (class docstring), made on each access."""
        return [self.window_at(k) for k in range(self.n_windows)]

    @property
    def scores(self) -> List[Optional[np.ndarray]]:
        """The (smoothed) class scores of every window in :attr:`windows`, each of shape
        (n_classes,), or None for an untracked window."""
        return [self.window_scores(k) for k in range(self.n_windows)]

    def window_scores(self, k: int) -> Optional[np.ndarray]:
        """The (smoothed) class scores of window ``k`` of :attr:`windows` (:attr:`scores` ``[k]``),
        shape (n_classes,), or None for an untracked window."""
        if self._win_cols[2][k] < 0:
            return None
        C = len(self.fast.classes)
        return np.array(self._win_scores[k * C:(k + 1) * C], np.float64)

    @property
    def n_live(self) -> int:
        """Live windows so far."""
        return self.n_windows if self.live_window is None else len(self._live_cols[0])

    def live_window_at(self, k: int) -> Dict:
        """Live window ``k`` (``start``, ``end``, ``label``, ``tracked``, ``ms``), as in :attr:`windows`."""
        return self._unpack(self._win_cols if self.live_window is None else self._live_cols, k)

    def _unpack(self, cols, k: int) -> Dict:
        start, end, label, tracked, ms = (c[k] for c in cols)
        return {"start": start, "end": end, "label": UNTRACKED if label < 0 else self.fast.classes[label],
                "tracked": tracked, "ms": float(ms)}

    @property
    def live_windows(self) -> List[Dict]:
        """The live windows so far (class docstring); :attr:`windows` when ``live_window`` is None."""
        return [self.live_window_at(k) for k in range(self.n_live)]

    def live_window_scores(self, k: int) -> Optional[np.ndarray]:
        """The class scores of live window ``k``, shape (n_classes,) (float32 numbers as float64);
        None for an untracked window."""
        if self.live_window is None:
            return self.window_scores(k)
        if self._live_cols[2][k] < 0:
            return None
        C = len(self.fast.classes)
        if self.live_memory is None:
            return np.asarray(self._live_scores[k * C:(k + 1) * C], np.float64)
        if not self.n_live - self.live_memory <= k < self.n_live:
            raise IndexError(f"live window {k}: only the scores of the last {self.live_memory} live windows are kept "
                             f"(live_memory), of {self.n_live}")
        return self._live_scores[k % self.live_memory].astype(np.float64)

    @property
    def live_label(self) -> Optional[str]:
        """The label to show now: that of the last live window (None before the first)."""
        return self.live_window_at(self.n_live - 1)["label"] if self.n_live else None

    def lag_frames(self, seconds: float) -> int:
        """A lag of ``seconds`` in the stream's frames, at ``fps`` (else the model's rate, else
        30 fps); a ConfigError (``stream.live_lag``) for one below 0 or beyond the live windows
        whose scores are kept (``live_memory``)."""
        if not (math.isfinite(float(seconds)) and float(seconds) >= 0.0):
            raise ConfigError("stream.live_lag", f"must be a number of seconds >= 0, got {seconds}")
        lag = int(round(float(seconds) * (self._fps or self.fast.fps or 30.0)))
        if self.live_memory is not None:
            hop = self.hop if self.live_window is None else self.live_hop
            # every live window over a frame this far back is still kept (one hop less for the
            # last, unaligned window that finish() adds)
            kept = max(0, (self.live_memory - 2) * hop)
            if lag > kept:
                raise ConfigError("stream.live_lag", f"{seconds} s is {lag} frames; the scores of the last "
                                                     f"{self.live_memory} live windows (stream.live_memory) cover "
                                                     f"{kept} frames back")
        return lag

    def lagged_label(self, seconds: Optional[float] = None, now: Optional[int] = None) -> Optional[str]:
        """The label of the frame ``seconds`` (default ``live_lag``) before the last one pushed
        (or before frame ``now - 1``), from the live windows that cover it and had ended by then:
        the best class of their mean scores.

        A label a moment behind is more often right than the live one: a live window just
        after a change of action still holds the end of the one before, and the windows that
        come after a frame see it from later on too.  ``seconds`` 0 is the live window's own
        best class (:attr:`live_label` without ``live_switch``); a lag of a live window's span
        (``(live_window - 1) / fps``) or more takes every live window over the frame.  For a
        robot that can act a little late (``stream.live_lag``); ``experiments/stream_cv.py
        --lag`` measures the accuracy of every lag.  The lag counts the stream's frames
        (:meth:`lag_frames`); with ``now`` well before the last frame, the live windows it needs
        must still have their scores (``live_memory``; an IndexError says so).

        Returns
        -------
        str or None
            None when no live window covers that frame yet (or it is before the stream);
            :data:`UNTRACKED` for an untracked frame, or one only untracked windows cover.
        """
        now = self.n_frames if now is None else int(now)
        f = now - 1 - self.lag_frames(self.live_lag if seconds is None else seconds)
        if f < 0:
            return None
        if not self._tracked[f]:
            return UNTRACKED
        cols = self._win_cols if self.live_window is None else self._live_cols
        total, seen, k = None, False, self.n_live - 1
        while k >= 0 and cols[1][k] > now:  # ended after ``now``
            k -= 1
        while k >= 0 and cols[1][k] > f:  # the live windows end in order: those before k cannot cover f
            if cols[0][k] <= f:
                seen = True
                sc = self.live_window_scores(k)
                if sc is not None:
                    total = sc if total is None else total + sc
            k -= 1
        if total is None:
            return UNTRACKED if seen else None
        return self.fast.classes[int(np.argmax(total))]

    def lagged_labels(self) -> List[Optional[str]]:
        """The label of every frame counted as :meth:`lagged_label` gave it ``live_lag`` seconds
        after the frame (:meth:`lag_frames` frames), when the frame that far on was pushed: what a
        robot acting that late does, frame by frame.  None for a frame of the last lag, which
        the stream ended too soon after, and for one no live window covered by then; kept as one
        small number a frame.  A ValueError without ``live_lag`` (nothing is kept then)."""
        if self._lagged is None:
            raise ValueError("lagged_labels() needs an OnlineRecognizer with live_lag > 0 (stream.live_lag)")
        names = [UNTRACKED, None] + list(self.fast.classes)  # code c is names[c + 2]
        got = [names[c + 2] for c in self._lagged[self._lag:]]
        return got + [None] * min(self._lag, len(self._lagged))

    @property
    def clock_jumps(self) -> List[Tuple[float, float]]:
        """Every restart and jump ahead of the sensor's clock followed on so far: the last time
        before it and the jump's time on the clock until then (:attr:`ClockFollower.jumps`); the
        times of :meth:`frame_times` follow on across them."""
        return [] if self.follower is None else list(self.follower.jumps)

    def frame_times(self, sensor: bool = False) -> Optional[np.ndarray]:
        """Times of the frames counted, seconds on the input's clock, shape (n_frames,); None when
        the frames had no times.  They follow on across the sensor's clock jumps
        (:attr:`clock_jumps`); ``sensor``: on the sensor's own clock instead, as it gave them
        (:meth:`ClockFollower.sensor_time`; a body of a :class:`MultiBodyRecognizer` has its
        ``follower``'s)."""
        if self.clock is None:
            return None
        times = self.clock.time(np.arange(self.n_frames))
        return self.follower.sensor_time(times) if sensor and self.follower is not None else times

    def _add(self, frame: np.ndarray) -> Optional[Dict]:
        self._frames.append(frame)
        self._tracked.append(int(frame_validity(frame[None])[0]))
        self.n_frames += 1
        n, w, lw = self.n_frames, self.window, self.live_window
        out = self._label(n - w, n) if n >= w and (n - w) % self.hop == 0 else None
        if lw is not None and n >= lw and (n - lw) % self.live_hop == 0:
            self._label_live(n - lw, n)
        if self._lagged is not None:  # the label of the frame live_lag back, as it stands now
            got = self.lagged_label(now=n)
            self._lagged.append(-1 if got is None else -2 if got == UNTRACKED else self._index[got])
        return out

    def extend(self, frames: np.ndarray) -> List[Dict]:
        """:meth:`push` every frame of ``frames`` (T, J, 3); the windows they complete."""
        out = [self.push(f) for f in frames]
        return [w for w in out if w is not None]

    def finish(self) -> Optional[Dict]:
        """End of the stream: a last window ending on the last frame when the windows so far are
        not aligned on it, or the only one of a stream shorter than a window (the windows of
        :func:`window_starts`); None when there is none to add."""
        if self._finished:
            return None
        self._finished = True
        n, w = self.n_frames, self.window
        if n == 0:
            return None
        if n < w or (n - w) % self.hop != 0:
            return self._label(max(n - w, 0), n)
        return None

    def frame_scores(self) -> np.ndarray:
        """The (smoothed) scores of the labelled windows that cover each frame, averaged, shape
        (n_frames, n_classes), a window's scores weighted on each of its frames by ``weight``
        (:func:`window_profile`; ``flat``: the plain mean); ``nan`` for an untracked frame and
        for one that no labelled window covers."""
        C, T = len(self.fast.classes), self.n_frames
        scored = np.frombuffer(self._win_cols[2], np.int16) >= 0  # the windows with scores
        start, end = (np.frombuffer(c, np.int64)[scored] for c in self._win_cols[:2])
        scores = np.frombuffer(self._win_scores, np.float64).reshape(-1, C)[scored]
        if self.weight == "flat":
            # every window adds its scores to the frames [start, end): as differences at its ends, summed over the frames
            step = np.zeros((T + 1, C + 1))
            np.add.at(step, start, np.c_[scores, np.ones(len(start))])
            np.subtract.at(step, end, np.c_[scores, np.ones(len(end))])
            total = np.cumsum(step[:T], 0)
            acc, count = total[:, :C], np.rint(total[:, C])
        else:  # the windows of each length at once, frame k of each with its weight
            acc, count = np.zeros((T, C)), np.zeros(T)
            length = end - start
            for n in np.unique(length):
                at, sc = start[length == n], scores[length == n]
                for k, p in enumerate(window_profile(self.weight, int(n))):
                    np.add.at(acc, at + k, p * sc)
                    np.add.at(count, at + k, p)
        ok = (count > 0) & np.frombuffer(self._tracked, np.uint8).astype(bool)
        out = np.full_like(acc, np.nan)
        out[ok] = acc[ok] / count[ok, None]
        return out

    def frame_labels(self) -> List[str]:
        """The class of every frame pushed; :data:`UNTRACKED` for an untracked frame and for one
        that no labelled window covers.

        With ``switch`` 0, each frame's best class in :meth:`frame_scores`.  With ``switch`` > 0,
        the labelled frames' labels are the path of :func:`switch_path` over them in order (the
        untracked frames left out), a change of class costing ``switch`` seconds of the stream's
        median lead of the best class over the second, at the rate of the frames pushed
        (``fps``; else the model's, else 30 fps); a class must then lead for longer than a moment
        to take over, as actions last seconds.  The labels are of the stream so far: a later
        window can change those of the frames it covers, and with ``switch`` > 0 those of earlier
        frames too."""
        sc = self.frame_scores()
        ok = ~np.isnan(sc[:, 0]) if len(sc) else np.zeros(0, bool)
        best = np.zeros(self.n_frames, np.int64)
        best[ok] = sc[ok].argmax(1)
        if self.switch > 0 and ok.sum() > 1:
            best[ok] = switch_path(sc[ok], switch_penalty(sc[ok], self.switch, self._fps or self.fast.fps or 30.0))
        return [self.fast.classes[i] if k else UNTRACKED for i, k in zip(best, ok)]

    def _usable(self, valid: np.ndarray) -> Optional[np.ndarray]:
        """The buffered frames to label, (T', J, 3), given which are tracked (``valid``): gaps
        filled, resampled to the model's rate; None when too few are tracked."""
        buf = self._frames  # the buffer ends on the window's last frame
        frames = np.stack(list(itertools.islice(buf, len(buf) - len(valid), len(buf))))
        if not valid.all():
            frames, _ = fill_gaps(frames, valid, self.max_gap)
            if frames.shape[0] < max(2, math.ceil(self.min_tracked * len(valid) - 1e-9)):
                return None
        if self.rate != 1.0:
            T = frames.shape[0]
            n = max(2, int(round((T - 1) * self.rate)) + 1)
            frames = interp_frames(np.linspace(0.0, T - 1, n), np.arange(T), frames)
        return frames

    def _label(self, start: int, end: int) -> Dict:
        """Label the buffered frames ``[start, end)``: ``start``, ``end``, ``label`` (of the
        scores averaged over the last ``smooth`` windows), ``scores`` (those, ndarray of shape
        (n_classes,), or None for an untracked window), ``tracked`` and ``ms``."""
        t0 = time.perf_counter()
        raw, tracked = self._score(start, end)
        if raw is None:
            self._recent.clear()  # the person was lost: the scores before do not smooth those after
            if self.live_window is None:
                self.live_decoder.reset()
            sc, best = None, -1
        else:
            self._recent.append(raw)
            sc = np.mean(self._recent, 0) if len(self._recent) > 1 else self._recent[0]
            best = self.live_decoder.step(sc) if self.live_window is None else int(np.argmax(sc))
        ms = 1000.0 * (time.perf_counter() - t0)
        self._win_scores.extend(np.full(len(self.fast.classes), np.nan) if sc is None else np.asarray(sc, np.float64))
        for col, v in zip(self._win_cols, (start, end, best, tracked, ms)):
            col.append(v)
        label = UNTRACKED if best < 0 else self.fast.classes[best]
        return {"start": int(start), "end": int(end), "label": label, "scores": sc, "tracked": tracked, "ms": ms}

    def _score(self, start: int, end: int) -> Tuple[Optional[np.ndarray], int]:
        """The raw class scores of the buffered frames ``[start, end)`` (None when too few are
        tracked: :meth:`_usable`) and the number of tracked frames among them."""
        valid = np.frombuffer(self._tracked, np.uint8)[start:end].astype(bool)
        frames = self._usable(valid)
        raw = None if frames is None else np.asarray(self.fast.score_positions(frames, self.skeleton), np.float64)
        return raw, int(valid.sum())

    def _label_live(self, start: int, end: int) -> None:
        """Label the live window ``[start, end)``: by its own scores, through :attr:`live_decoder`
        (:attr:`live_windows`)."""
        t0 = time.perf_counter()
        raw, tracked = self._score(start, end)
        C = len(self.fast.classes)
        if raw is None:
            self.live_decoder.reset()
        row = (np.full(C, np.nan) if raw is None else raw).astype(np.float32)
        if self.live_memory is None:
            self._live_scores.frombytes(row.tobytes())
        else:
            self._live_scores[len(self._live_cols[0]) % self.live_memory] = row
        for col, v in zip(self._live_cols, (start, end, -1 if raw is None else self.live_decoder.step(raw), tracked,
                                            1000.0 * (time.perf_counter() - t0))):
            col.append(v)


class MultiBodyRecognizer:
    """Label every person a sensor tracks: one :class:`OnlineRecognizer` per body id.

    A Kinect tracks up to six people at once, and its body tracker gives each frame's bodies
    with an id that stays with a person while they are tracked (a Kinect v2's 64-bit tracking
    id, an Azure Kinect's body id).  Each id gets its own recognizer, made with the same
    options when the id is first seen, so one person's frames never enter another's windows.

    Without times, a body's frames are taken as consecutive frames of its own stream (at
    ``fps``): the frames in which a sensor did not see it are closed up.  With times
    (``push(body, frame, t)``) every body is put on the model's clock from its first time, so
    the time it was not seen is a hole, filled or :data:`UNTRACKED` as a lost frame.

    A person who walks away is no longer reported by the sensor.  With times and ``expire``,
    a body not seen for ``expire`` seconds of the other bodies' times has left: its stream is
    finished then (its last window labelled, not at the end of the whole stream), and its id
    seen again later is a new body, ``ID#2`` (then ``ID#3``, ...).  A body seen again after more
    than ``max_pause`` seconds has left too, with ``expire`` None.

    The sensor's clock is one for all bodies: a restart or a jump ahead (``clock_restart``,
    ``max_pause``) is followed on for all of them at once (:attr:`follower`).

    Parameters
    ----------
    fast, skeleton, window, hop, smooth, fps, max_gap, min_tracked, switch, live_window, live_hop, weight, live_lag
        As :class:`OnlineRecognizer`, for every body.
    max_pause, clock_restart
        As :class:`OnlineRecognizer`, for the sensor's clock.
    expire : float, optional
        Seconds after which a body not seen has left (only for frames with times); None: never.

    Attributes
    ----------
    bodies : dict of str to OnlineRecognizer
        The recognizer of every body seen, in the order they were first seen, by id (``ID#2``
        for an id seen again after it left).
    windows : list of dict
        Every window labelled so far, of all bodies, in the order they were labelled: the
        windows of :attr:`OnlineRecognizer.windows` with a ``body`` key.
    live_windows : list of dict
        The same of :attr:`OnlineRecognizer.live_windows`: what a live display shows, body by
        body (made on each access, from packed numbers: in a loop, use :attr:`n_live` and
        :meth:`live_window_at`).
    follower : ClockFollower
        The sensor's times followed on, for every body (its bodies' own are off).
    """

    def __init__(self, fast, skeleton: str, *, expire: Optional[float] = StreamConfig.body_timeout, **options) -> None:
        #: the options' checks, before any body is seen; and the clock of all bodies
        self.follower = OnlineRecognizer(fast, skeleton, **options).follower
        if expire is not None and not (math.isfinite(float(expire)) and float(expire) > 0):
            raise ConfigError("stream.body_timeout", f"must be a positive number of seconds (or null), got {expire}")
        self.fast, self.skeleton, self.options = fast, skeleton, options
        self.expire = None if expire is None else float(expire)
        self.bodies: Dict[str, OnlineRecognizer] = {}
        # every window and live window: its body (a reference to the key, 8 bytes) and its index among that body's
        self._win_body: List[str] = []
        self._win_k = array("q")
        self._live_body: List[str] = []
        self._live_k = array("q")
        self._key: Dict[str, str] = {}  # each id's current body
        self._seen: Dict[str, float] = {}  # the bodies not left yet with times: the last time each was seen
        self._finished = False

    def push(self, body, frame: np.ndarray, t: Optional[float] = None) -> List[Dict]:
        """Add one frame (J, 3) of body ``body`` (any id; kept as ``str(body)``), at time ``t``
        (seconds) when the frames have times; the windows it completes (usually none or one),
        each as :meth:`OnlineRecognizer.push` gives it (with its ``scores``) and its ``body``."""
        if self._finished:
            raise RuntimeError("MultiBodyRecognizer.push after finish()")
        out, placed, jumped = [], None, False
        if t is not None:
            placed, jumped = self.follower.place(t)
        if placed is not None and self.expire is not None:  # the bodies not seen for too long have left
            for k in [k for k, last in self._seen.items() if placed - last > self.expire]:
                del self._seen[k]
                out += self._end(k)
        raw = str(body)
        key = self._key.get(raw, raw)
        pause = self.follower.max_pause
        if placed is not None and pause is not None and key in self._seen and placed - self._seen[key] > pause:
            del self._seen[key]  # not seen for longer than a pause: it left
            out += self._end(key)
        if key in self.bodies and self.bodies[key].finished:  # it left, and is back: a new body
            key = f"{raw}#{sum(k == raw or k.startswith(raw + '#') for k in self.bodies) + 1}"
        self._key[raw] = key
        online = self.bodies.get(key)
        if online is None:
            online = self.bodies[key] = OnlineRecognizer(self.fast, self.skeleton, **self.options)
            online.follower = None  # the sensor's clock is followed here, for all bodies
        n = online.n_windows, online.n_live
        online.push(frame, placed)
        if placed is not None:
            self.follower.commit(t, placed, jumped)
            self._seen[key] = placed
        return out + self._new(key, online, n)

    @property
    def windows(self) -> List[Dict]:
        """Every window so far, of all bodies, with its ``body`` (class docstring; made on each access)."""
        return [dict(self.bodies[key].window_at(k), body=key) for key, k in zip(self._win_body, self._win_k)]

    @property
    def n_live(self) -> int:
        """Live windows so far, of all bodies."""
        return len(self._live_k)

    def live_window_at(self, i: int) -> Dict:
        """Live window ``i`` of all bodies' (in the order they were labelled), with its ``body``."""
        key = self._live_body[i]
        return dict(self.bodies[key].live_window_at(self._live_k[i]), body=key)

    def live_window_scores(self, i: int) -> Optional[np.ndarray]:
        """The class scores of live window ``i`` (:meth:`OnlineRecognizer.live_window_scores`)."""
        return self.bodies[self._live_body[i]].live_window_scores(self._live_k[i])

    @property
    def live_windows(self) -> List[Dict]:
        """Every live window so far, of all bodies, with its ``body`` (class docstring)."""
        return [self.live_window_at(i) for i in range(self.n_live)]

    @property
    def finished(self) -> bool:
        """Whether :meth:`finish` was called (a body that has left is finished before)."""
        return self._finished

    def finish(self) -> List[Dict]:
        """End of the stream: :meth:`OnlineRecognizer.finish` of every body; the last windows it
        adds."""
        self._finished = True
        out = []
        for key in self.bodies:
            out += self._end(key)
        return out

    def _end(self, key: str) -> List[Dict]:
        """:meth:`OnlineRecognizer.finish` of body ``key``: its last windows."""
        online = self.bodies[key]
        n = online.n_windows, online.n_live
        online.finish()
        return self._new(key, online, n)

    def _new(self, key: str, online: OnlineRecognizer, n: Tuple[int, int]) -> List[Dict]:
        """The windows and live windows of body ``key`` after its first ``n`` (of each), with
        their body, kept in :attr:`windows` and :attr:`live_windows`; the windows are returned
        with their scores too."""
        self._live_body += [key] * (online.n_live - n[1])
        self._live_k.extend(range(n[1], online.n_live))
        self._win_body += [key] * (online.n_windows - n[0])
        self._win_k.extend(range(n[0], online.n_windows))
        return [dict(online.window_at(k), body=key, scores=online.window_scores(k)) for k in range(n[0], online.n_windows)]


def frame_accuracy(pred: Sequence[str], truth: Sequence[str]) -> float:
    """Fraction of frames whose label is right (frames with an empty truth are skipped)."""
    pairs = [(p, t) for p, t in zip(pred, truth) if t]
    return float(np.mean([p == t for p, t in pairs])) if pairs else float("nan")


def timeline_png(path: Path, frame_labels, classes: Sequence[str], *,
                 truth: Optional[Sequence[str]] = None, fps: float = 0.0, title: str = "",
                 starts: Optional[Mapping[str, float]] = None) -> Path:
    """Per-frame labels as coloured bands (one row, two with ``truth``), legend by class.

    ``frame_labels`` is a sequence of str, or a mapping of row names to sequences (one row each:
    the bodies of a :class:`MultiBodyRecognizer`; the frame labels and those seen live); a
    label None is a frame with no label yet (white); ``starts`` gives a row's first frame's place
    on the axis (seconds with ``fps``, else frames; default 0)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    classes = list(classes)
    idx = {c: i for i, c in enumerate(classes)}
    # frames of no class (UNTRACKED) in light grey, not in the first class's colour
    # and a frame of no label yet (None: a live row before its first window) white
    colours = ListedColormap(plt.get_cmap("tab20")(np.linspace(0, 1, max(len(classes), 2))))
    cmap = colours.with_extremes(under="0.85", bad="white")
    rows = list(frame_labels.items()) if isinstance(frame_labels, Mapping) else [("predicted", frame_labels)]
    if not rows:
        raise ValueError("timeline_png needs at least one row of frame labels")
    rows += [("truth", truth)] if truth is not None else []
    starts = dict(starts or {})
    span = [(starts.get(name, 0.0), starts.get(name, 0.0) + (len(labs) / fps if fps > 0 else len(labs))) for name, labs in rows]
    fig, axes = plt.subplots(len(rows), 1, figsize=(11, 1.0 + 0.8 * len(rows)), squeeze=False, sharex=True)
    for ax, (name, labs), (x0, x1) in zip(axes[:, 0], rows, span):
        codes = np.array([[np.nan if l is None else idx.get(l, -1) for l in labs]], float)
        ax.imshow(codes, aspect="auto", cmap=cmap, vmin=0, vmax=max(len(classes) - 1, 1), extent=(x0, x1, 0, 1),
                  interpolation="nearest")
        ax.set_yticks([])
        ax.set_ylabel(name, rotation=0, ha="right", va="center")
    axes[-1, 0].set_xlim(min(a for a, _ in span), max(b for _, b in span))
    axes[-1, 0].set_xlabel("seconds" if fps > 0 else "frame")
    seen = set().union(*(set(labs) for _, labs in rows))
    present = [c for c in classes if c in seen]
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(idx[c])) for c in present]
    if UNTRACKED in seen:
        present, handles = present + [UNTRACKED], handles + [plt.Rectangle((0, 0), 1, 1, color="0.85")]
    if None in seen:
        present, handles = present + ["no label yet"], handles + [plt.Rectangle((0, 0), 1, 1, fc="white", ec="0.6")]
    fig.legend(handles, present, loc="lower center", ncol=min(len(present), 6), fontsize=7, frameon=False)
    if title:
        axes[0, 0].set_title(title, fontsize=9)
    fig.tight_layout(rect=(0, 0.12 + 0.03 * (len(present) // 6), 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
