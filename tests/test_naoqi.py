"""task=perform and the simulated NAO: limit checks, dry run, and the client against a qi ALMotion
served on loopback by haul's DART standing simulation (the real qi protocol)."""
import json
import subprocess
import sys

import numpy as np
import pytest

qi = pytest.importorskip("qi", reason="qi (LibQi Python bindings) is not installed: pip install 'haul[robot]'")
pytest.importorskip("dartpy", reason="dartpy (DART 6.x) is not installed")

from haul.naoqi.client import find_motions, normalize_address, perform  # noqa: E402
from haul.naoqi.sim_server import SimServer  # noqa: E402
from haul.naoqi.validate import MotionRefused, check_call, nao_limits  # noqa: E402
from haul.playback.standing import NEUTRAL_STANCE  # noqa: E402
from haul.robots import export  # noqa: E402
from haul.robots.nao_description import NAOQI_ORDER  # noqa: E402

FPS = 30.0
NAMES = list(NAOQI_ORDER)
qi.logging.setLevel(qi.logging.WARNING)


def motion(seconds=1.5, changes=None, ramp_s=0.5):
    """Neutral stance with ``changes`` (joint -> angle) reached by a cosine ramp in ``ramp_s``, (T, 26)."""
    T = int(round(seconds * FPS))
    base = np.array([NEUTRAL_STANCE[n] for n in NAMES])
    q = np.repeat(base[None], T, axis=0)
    s = 0.5 - 0.5 * np.cos(np.pi * np.clip(np.arange(T) / (ramp_s * FPS), 0, 1))
    for n, v in (changes or {}).items():
        q[:, NAMES.index(n)] = base[NAMES.index(n)] + s * (v - base[NAMES.index(n)])
    return q


def write(path, q):
    return export.naoqi_json(path, NAMES, q, FPS, metadata={"class": path.stem})


@pytest.fixture
def files(tmp_path):
    robot = tmp_path / "run" / "robot"
    good = write(robot / "wave_naoqi.json", motion(changes={"RShoulderPitch": -0.5, "HeadYaw": 0.4}))
    d = json.loads(good.read_text())
    d["angleLists"][NAMES.index("HeadYaw")][10] = 2.2  # beyond HeadYaw's 2.0857 rad
    bad = tmp_path / "bad_naoqi.json"
    bad.write_text(json.dumps(d))
    # within every limit (acceleration included), yet the lean puts the centre of mass far ahead of the toes
    topple = write(tmp_path / "topple_naoqi.json",
                   motion(seconds=2.5, changes={"LAnklePitch": -1.0, "RAnklePitch": -1.0}, ramp_s=1.0))
    return {"run": tmp_path / "run", "good": good, "bad": bad, "topple": topple}


def test_validator_refuses_every_broken_limit():
    lim = nao_limits()
    ok = check_call(["HeadYaw"], [[0.1, 0.2]], [[1.0, 1.1]], limits=lim)
    assert ok["joints"] == 1 and ok["worst_velocity_ratio"] == pytest.approx(1.0 / 8.26797, rel=1e-4)
    cases = [
        ((["Tail"], [[0.1]], [[1.0]]), {}, "unknown joint"),
        ((["HeadYaw", "HeadYaw"], [[0.1], [0.1]], [[1.0], [1.0]]), {}, "listed twice"),
        ((["HeadYaw"], [[2.2]], [[1.0]]), {}, "outside its limits"),
        ((["HeadYaw"], [[0.0, 1.0]], [[1.0, 1.1]]), {}, "10 rad/s is above its velocity limit 8.268"),
        ((["HeadYaw"], [[0.0, 0.1]], [[1.0, 1.0]]), {}, "increase strictly"),
        ((["HeadYaw"], [[0.0]], [[0.0]]), {}, "start above 0"),
        ((["HeadYaw"], [[0.0, 0.1]], [[1.0]]), {}, "2 angles but 1 times"),
        ((["HeadYaw"], [[float("nan")]], [[1.0]]), {}, "non-finite"),
        ((["HeadYaw"], [[2.0]], [[0.1]]), {"start": {"HeadYaw": 0.0}}, "from the current posture"),
        ((["HeadYaw"], [[0.0, 0.5, 0.0]], [[1.0, 1.1, 1.2]]), {"limits": nao_limits(acceleration=50.0)}, "acceleration"),
    ]
    for args, kw, msg in cases:
        with pytest.raises(MotionRefused, match=msg):
            check_call(*args, **{"limits": lim, **kw})
    with pytest.raises(MotionRefused, match="acceleration 100 rad/s\\^2 is above its limit"):  # the robot stage's limits
        check_call(["HeadYaw"], [[0.0, 0.5, 0.0]], [[1.0, 1.1, 1.2]], limits=lim)
    assert check_call(["HeadYaw"], [[0.0, 0.05, 0.0]], [[1.0, 1.1, 1.2]], limits=lim)["acceleration_checked"] is True


def test_dry_run_checks_and_refuses_without_connecting(files):
    assert find_motions(files["run"]) == [files["good"]]
    rep = perform(find_motions(files["run"]), address=None, dry_run=True, echo=lambda s: None)
    assert rep["dry_run"] and rep["files"][0]["check"]["keyframes"] == 45 and not rep["files"][0]["played"]
    with pytest.raises(MotionRefused, match=r"1 of 2 .*nothing was played.*'HeadYaw' keyframe 10: 2.2 rad"):
        perform([files["good"], files["bad"]], address="tcp://127.0.0.1:1", dry_run=False, echo=lambda s: None)
    assert normalize_address("10.0.0.7") == "tcp://10.0.0.7:9559"


def test_client_plays_on_the_simulated_nao_over_qi(files):
    with SimServer() as srv:
        assert srv.endpoint.startswith("tcp://127.0.0.1:")
        rep = perform([files["good"], files["topple"]], address=srv.endpoint, echo=lambda s: None)
        assert [f["played"] for f in rep["files"]] == [True, True] and rep["stiffness_min"] == 1.0
        log = srv.motion.log
        assert [r["call"] for r in log] == ["wakeUp", "angleInterpolation", "angleInterpolation", "rest"]
        wave, topple = log[1], log[2]
        assert wave["accepted"] and wave["keyframes"] == 45 and wave["fell"] is False
        assert wave["max_torso_tilt_deg"] < 5 and wave["tracking_error_max_rad"] < 0.05
        assert topple["fell"] is True and "tilt" in topple["fall_reason"]
        assert srv.motion.fallen and srv.motion.angles["LAnklePitch"] == NEUTRAL_STANCE["LAnklePitch"]
        assert not srv.motion.robotIsWakeUp()
        # the server checks every call itself: asleep, then out of limits
        s = qi.Session()
        s.connect(srv.endpoint)
        m = s.service("ALMotion")
        with pytest.raises(RuntimeError, match="wakeUp first"):
            m.angleInterpolation(["HeadYaw"], [[0.1]], [[1.0]], True)
        m.wakeUp()
        with pytest.raises(RuntimeError, match="outside its limits"):
            m.angleInterpolation("HeadYaw", 3.0, 1.0, True)
        last = json.loads(m.haulLog())[-1]
        assert last["accepted"] is False and "HeadYaw" in last["reason"]
        s.close()


def test_app_task_perform_against_the_simulated_nao(files, tmp_path):
    with SimServer(physics=False) as srv:
        cmd = [sys.executable, "-m", "haul", "task=perform", f"input={files['run']}",
               f"perform.address={srv.endpoint}", f"hydra.run.dir={tmp_path / 'out'}"]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr[-2000:]
        assert "played wave_naoqi.json" in p.stdout
        assert [r["call"] for r in srv.motion.log] == ["wakeUp", "angleInterpolation", "rest"]
        m = json.loads((tmp_path / "out" / "metrics.json").read_text())
        assert m["task"] == "perform" and m["perform"]["files"][0]["played"]


@pytest.mark.slow
def test_app_task_perform_refuses_a_bad_file(files, tmp_path):
    with SimServer(physics=False) as srv:
        cmd = [sys.executable, "-m", "haul", "task=perform", f"input={files['bad']}",
               f"perform.address={srv.endpoint}", f"hydra.run.dir={tmp_path / 'out'}"]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and "haul: error:" in p.stderr and "outside its limits" in p.stderr
        assert srv.motion.log == []  # nothing reached the robot


def test_sim_server_cli_prints_its_endpoint():
    p = subprocess.Popen([sys.executable, "-m", "haul.naoqi.sim_server", "--no-physics"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        for _ in range(5):  # qi may print a warning line first
            line = p.stdout.readline()
            if line.startswith("haul"):
                break
        assert line.startswith("haul simulated NAO: ALMotion at tcp://127.0.0.1:"), line
        s = qi.Session()
        s.connect(line.split(" at ")[1].strip())
        assert len(s.service("ALMotion").getBodyNames("Body")) == 26
        s.close()
    finally:
        p.terminate()
        p.wait(timeout=20)


def test_a_run_folder_without_robot_files_says_why(tmp_path):
    from haul.errors import ConfigError

    (tmp_path / "metrics.json").write_text("{}")  # a run of trajectory.enabled=false
    with pytest.raises(ConfigError, match=r"no \*_naoqi\.json in .*; this run has no robot/ folder: .*trajectory\.enabled"):
        find_motions(tmp_path)
    (tmp_path / "metrics.json").unlink()
    with pytest.raises(ConfigError) as ei:  # a plain folder: no word of a run
        find_motions(tmp_path)
    assert "robot/ folder" not in str(ei.value)
