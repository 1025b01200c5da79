"""Console feedback: bars only when on, one line per stage under multirun, job-number prefixes."""
import io
from contextlib import redirect_stderr
from types import SimpleNamespace

from haul.progress import ConsoleTimer, busy, progress, stage_group, with_job


def test_progress_is_the_plain_iterable_when_off():
    items = [1, 2, 3]
    assert progress(items, "x", SimpleNamespace(progress=False)) is items
    assert progress(items, "x", None) is items


def test_progress_bar_when_on():
    err = io.StringIO()
    with redirect_stderr(err):
        out = list(progress(range(4), "encode", SimpleNamespace(progress=True), unit="sample"))
    assert out == [0, 1, 2, 3]


def test_busy_runs_the_body_and_stops_its_thread():
    import threading

    with busy(SimpleNamespace(progress=True), "EM"):
        assert any(t.name == "haul-busy-EM" for t in threading.enumerate())
    assert not any(t.name == "haul-busy-EM" for t in threading.enumerate())
    with busy(SimpleNamespace(progress=False), "EM"):
        pass


def test_console_timer_one_line_per_stage_group():
    lines = []
    t = ConsoleTimer(lines.append)
    with t("total"):
        for name in ("load", "preprocess", "encode", "classify", "classify_timing",
                     "trajectory_learn", "trajectory_curves", "robot_ik", "robot_gif", "robot_ik", "report"):
            with t(name):
                pass
    assert [ln.split(":")[0] for ln in lines] == ["load", "preprocess", "encode", "classify", "trajectory",
                                                   "robot", "report", "total"]
    assert all(ln.endswith(" s") for ln in lines)
    assert set(t.as_dict()) >= {"load", "robot_ik", "total"}  # metrics keep every timed section
    assert stage_group("trajectory_generate") == "trajectory"


def test_job_prefix_on_every_line():
    assert with_job("a\nb", job=3) == "[job 3] a\n[job 3] b"
    assert with_job("a") == "a"  # not under multirun
