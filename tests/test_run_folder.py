"""All-or-nothing run folders (issue 9, part 2): a run folder always holds exactly one complete run."""
import hashlib
import os
import random
import resource
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from haul.errors import HaulError
from haul.io import KILL_AT_ENV, PAUSE_ENV, RunFolder, RunOutputs
from tests.test_app import haul

REPO = Path(__file__).resolve().parents[1]
FILES = ["metrics.json", "config.yaml", "model.pt", ".hydra/overrides.yaml", "trajectories/a.npz", "robot/b.json"]
STEPS = ["write", "fsync", "link", "switch", "converted", "switched", "done"]

# A child process that publishes run TAG into FOLDER; it may be killed anywhere.
CHILD = textwrap.dedent("""
    import os, signal, sys
    from haul.io import RunOutputs
    folder, tag, kill_at = sys.argv[1], sys.argv[2], os.environ.get("HAUL_TEST_KILL_AT")
    files = sys.argv[3].split(",")
    out = RunOutputs(folder)
    for i, name in enumerate(files):
        out.path(name).write_text(f"{tag}:{name}")
        if kill_at == "write" and i == len(files) // 2:
            os.kill(os.getpid(), signal.SIGKILL)
    out.commit()
""")


def publish(folder, tag, *, env=None, wait=True):
    e = dict(os.environ, **(env or {}))
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(folder), tag, ",".join(FILES)], env=e, cwd=REPO)
    if wait:
        p.wait(timeout=120)
    return p


def contents(folder: Path):
    """{relative path: text} of every file the run folder shows."""
    if not os.path.lexists(folder):
        return None
    return {str(p.relative_to(folder)): p.read_text() for p in sorted(folder.rglob("*")) if p.is_file()}


def assert_one_complete_run(folder: Path, tags):
    got = contents(folder)
    complete = {t: {n: f"{t}:{n}" for n in FILES} for t in tags}
    assert got in list(complete.values()), f"{folder} holds a mix or a partial run: {got}"
    return next(t for t, c in complete.items() if c == got)


def assert_no_leftovers(folder: Path):
    store = folder.parent / f".{folder.name}.haul"
    rest = sorted(p.name for p in store.iterdir() if p.name != "lock")
    assert len(rest) == 1 and (store / rest[0]).resolve() == folder.resolve(), rest


def test_kill_at_every_publishing_step_leaves_one_complete_run(tmp_path):
    folder = tmp_path / "run"
    assert publish(folder, "old").returncode == 0
    assert_one_complete_run(folder, ["old"])
    for step in STEPS:
        p = publish(folder, f"new-{step}", env={KILL_AT_ENV: step})
        killed = p.returncode == -signal.SIGKILL
        assert killed or step == "converted", (step, p.returncode)  # a link folder is never "converted"
        held = assert_one_complete_run(folder, ["old", f"new-{step}"])
        assert held == ("old" if step in ("write", "fsync", "link", "switch") else f"new-{step}"), step
        # the next run into the folder removes the killed run's leftovers
        assert publish(folder, "old").returncode == 0
        assert_one_complete_run(folder, ["old"])
        assert_no_leftovers(folder)


def test_kill_at_random_moments(tmp_path):
    folder = tmp_path / "run"
    publish(folder, "r0")
    rng = random.Random(0)
    tags = ["r0"]
    for i in range(1, 9):
        tag = f"r{i}"
        p = publish(folder, tag, env={PAUSE_ENV: "0.03"}, wait=False)
        try:
            p.wait(timeout=rng.uniform(0.2, 1.5))
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGKILL)
            p.wait()
        tags.append(tag)
        assert_one_complete_run(folder, tags)


def test_an_older_real_folder_is_converted_and_recovered(tmp_path):
    folder = tmp_path / "run"
    for n in FILES:
        (folder / n).parent.mkdir(parents=True, exist_ok=True)
        (folder / n).write_text(f"legacy:{n}")
    p = publish(folder, "new", env={KILL_AT_ENV: "converted"})
    assert p.returncode == -signal.SIGKILL
    assert not os.path.lexists(folder)  # killed between the two renames of the one-time conversion
    RunFolder(folder).acquire().release(published=False)  # the next run puts it back first
    assert_one_complete_run(folder, ["legacy"])
    assert publish(folder, "new").returncode == 0
    assert_one_complete_run(folder, ["new"])
    assert_no_leftovers(folder)


def test_a_second_live_run_is_refused(tmp_path):
    folder = tmp_path / "run"
    first = RunOutputs(folder)
    with pytest.raises(HaulError, match=r"in use by another haul run \(pid \d+\)"):
        RunOutputs(folder)
    p = haul(f"hydra.run.dir={folder}", "task=summary", cwd=tmp_path, check=False)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(err) == 1 and "in use by another haul run" in err[0], p.stderr
    first.path("metrics.json").write_text("{}")
    first.commit()
    assert contents(folder) == {"metrics.json": "{}"}
    assert_no_leftovers(folder)


def test_a_kept_live_session_survives_every_clean_up_until_it_is_removed(tmp_path):
    """A version folder holding a live session's input (haul.io.JOURNAL) is kept by abort, by the
    next run's clean-up, by its publish and by release: only stream.recover removes it."""
    from haul.io import JOURNAL, abandon_prepared, kept_session, prepare_run_folder, prepared

    folder = tmp_path / "a" / "run"
    session = RunOutputs(folder)
    session.path(JOURNAL).write_text("1 2 3\n")
    session.path("haul.log").write_text("")
    session.abort()  # a failed session
    kept = session.staging
    assert kept_session(kept) and (kept / JOURNAL).read_text() == "1 2 3\n" and not os.path.lexists(folder)
    other = RunOutputs(folder)  # a killed run's leftover (no journal) goes, the session stays
    other.path("x.txt").write_text("x")
    other.folder.release(published=False)
    later = RunOutputs(folder)
    assert not other.staging.exists() and kept.is_dir()
    later.path("metrics.json").write_text("{}")
    later.commit()
    assert contents(folder) == {"metrics.json": "{}"} and kept_session(kept)
    staging = prepare_run_folder(folder)  # the app's way: a failure outside the task abandons its staging
    Path(staging, JOURNAL).write_text("4 5 6\n")
    assert prepared(staging) is not None
    abandon_prepared()
    assert kept_session(Path(staging)) and kept_session(kept) and contents(folder) == {"metrics.json": "{}"}
    lone = RunOutputs(tmp_path / "b" / "run")  # nothing ever published there: the folders to it stay too
    lone.path(JOURNAL).write_text("x\n")
    lone.abort()
    assert kept_session(lone.staging)


def test_nothing_published_leaves_no_folder(tmp_path):
    out = RunOutputs(tmp_path / "a" / "b" / "run")
    out.path("x.txt").write_text("x")
    out.abort()
    assert list(tmp_path.iterdir()) == []


def _hashes(folder: Path):
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _limit_file_size():
    resource.setrlimit(resource.RLIMIT_FSIZE, (3000, 3000))


@pytest.mark.slow  # four app processes (about 20 s); CI runs it, the default run keeps the kill-at-every-step test
def test_failed_killed_and_full_disk_runs_leave_the_earlier_run_untouched(tmp_path):
    folder = tmp_path / "run"
    small = ["task=summary", "dataset.options.n_subjects=2", "dataset.options.n_reps=1"]
    haul(f"hydra.run.dir={folder}", *small, cwd=tmp_path)
    before = _hashes(folder)
    assert {".hydra/overrides.yaml", ".hydra/config.yaml", "haul.log", "config.yaml", "metrics.json"} <= set(before)
    # fails after loading (unknown class), is killed while switching, hits a file size limit
    p = haul(f"hydra.run.dir={folder}", *small, "dataset.classes=[nosuch]", cwd=tmp_path, check=False)
    assert p.returncode == 2 and "dataset.classes" in p.stderr
    p = haul(f"hydra.run.dir={folder}", *small, cwd=tmp_path, check=False, env={KILL_AT_ENV: "switch"})
    assert p.returncode == -signal.SIGKILL
    assert _hashes(folder) == before
    # SIGTERM at the same point unwinds: the staged run is removed at once (and so is the killed one's)
    p = haul(f"hydra.run.dir={folder}", *small, cwd=tmp_path, check=False,
             env={KILL_AT_ENV: "switch", "HAUL_TEST_SIGNAL": "TERM"})
    assert p.returncode == 128 + signal.SIGTERM and _hashes(folder) == before
    # Ctrl-C there: the same, with one line saying so and no traceback
    p = haul(f"hydra.run.dir={folder}", *small, cwd=tmp_path, check=False,
             env={KILL_AT_ENV: "switch", "HAUL_TEST_SIGNAL": "INT"})
    err = p.stderr.strip().splitlines()
    assert p.returncode == 128 + signal.SIGINT and _hashes(folder) == before, p.stderr
    assert err[-1] == "haul: interrupted (SIGINT): nothing of this run was kept" and "Traceback" not in p.stderr
    assert_no_leftovers(folder)
    e = dict(os.environ, HYDRA_FULL_ERROR="0")
    p = subprocess.run([sys.executable, "-m", "haul", f"hydra.run.dir={folder}", *small, "dataset.options.n_reps=2"],
                       cwd=tmp_path, env=e, capture_output=True, text=True, preexec_fn=_limit_file_size, timeout=300)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(err) == 1 and "file size limit" in err[0] and "nothing was published" in err[0], p.stderr
    assert _hashes(folder) == before
    store = tmp_path / ".run.haul"
    assert sorted(x.name for x in store.iterdir() if x.name != "lock") == [folder.resolve().name]


@pytest.mark.skipif(os.geteuid() == 0 and not shutil.which("setpriv"), reason="needs a non-root user (setpriv)")
def test_read_only_folder_is_a_clean_error(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(tmp_path, 0o755)
    os.chmod(ro, 0o555)
    cmd = [sys.executable, "-m", "haul", f"hydra.run.dir={ro / 'run'}", "task=summary"]
    if os.geteuid() == 0:  # root writes anywhere: run as nobody
        cmd = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", *cmd]
    e = dict(os.environ, HYDRA_FULL_ERROR="0", HOME=str(tmp_path))
    p = subprocess.run(cmd, cwd=ro, env=e, capture_output=True, text=True, timeout=300)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(err) == 1 and "cannot write" in err[0] and str(ro) in err[0], p.stderr
    assert list(ro.iterdir()) == []


def test_a_folder_of_other_files_or_the_current_folder_is_refused(tmp_path, monkeypatch):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    with pytest.raises(HaulError, match="holds other files"):
        RunOutputs(mine)
    monkeypatch.chdir(mine)
    with pytest.raises(HaulError, match="current folder"):
        RunOutputs(".")
    assert (mine / "thesis.tex").read_text() == "precious" and sorted(p.name for p in tmp_path.iterdir()) == ["mine"]
