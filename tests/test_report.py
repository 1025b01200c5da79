"""report.html per run and per sweep, checked in headless Chromium (skips when it is absent)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from haul.report.run_page import render, render_folder
from haul.report.sweep_page import console_table, jobs, swept, write_sweep_report
from tests.browser import assert_page_ok, load

CLASSES = ["squat", "wave left"]


def _png(path: Path, w=320, h=200, colour=(40, 110, 220)):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", (w, h), colour).save(path)


def _gif(path: Path, w=200, h=160):
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = [Image.new("RGB", (w, h), (20 * i, 80, 160)) for i in range(3)]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=100, loop=0)


def robot_entry(k: int) -> dict:
    return {"ik": {"error_before_mean": 0.005 + k, "error_after_mean": 0.001, "violations_after": k,
                   "per_keypoint_after": {f"kp{i}": 0.001 for i in range(12)}, "keypoints": ["head", "wrist"]},
            "fps": 30.0, "frames": 200, "export_warnings": [],
            "playback": {"engine": "dart", "tracking_error": {"mean_rad": 1e-4 * (k + 1), "max_rad": 0.01}},
            "feasibility": {"feasible": k == 0, "margin_m": 0.02 - 0.03 * k}}


def fake_run(root: Path, accuracy=0.875) -> dict:
    _png(root / "confusion.png", 300, 300)
    _png(root / "generalisation.png")
    _png(root / "generalisation_average.png")
    for c in CLASSES:
        stem = c.replace(" ", "_")
        _png(root / f"trajectories/{stem}_gmr.png")
        _gif(root / f"trajectories/{stem}.gif")
        _gif(root / f"robot/{stem}.gif", 300, 150)
    return {"task": "run", "dataset": "synthetic", "mode": "individual", "protocol": "split", "classes": CLASSES,
            "counts": {"total": 24, "train": 16, "test": 8}, "accuracy": accuracy,
            "per_class_accuracy": {"squat": 1.0, "wave left": 0.75}, "confusion": [[4, 0], [1, 3]],
            "class_names": CLASSES, "test_instances": 8, "classify_ms_per_activity": 12.5,
            "folds": [{"fold": "split", "test_subjects": ["5"], "n_test": 8, "accuracy": accuracy}],
            "timings": {"load": 1.5, "encode": 3.25, "total": 6.0},
            "trajectory": {"classes": {c: {"reproduction_rmse": 0.02, "n_demos": 12} for c in CLASSES}},
            "robot": {"name": "nao", "playback": "dart", "ik_error_after_mean_m": 0.001,
                      "classes": {c: robot_entry(i) for i, c in enumerate(CLASSES)}}}


def test_run_page_holds_every_section(tmp_path):
    m = fake_run(tmp_path)
    text = render(tmp_path, m, {"task": {"name": "run"}, "encoder": {"name": "gmm", "K": 10}}, ["encoder.K=10"])
    for s in ("87.50%", "Per-class accuracy", "confusion.png", "GMR mean", "generalisation_average.png",
              "trajectories/wave_left.gif", "robot/wave_left.gif", "Timings", "encoder.K=10", "gmm, K=10"):
        assert s in text, s
    # the robot tables are built from whatever keys exist: a new section appears as it is added
    assert "<h3>feasibility</h3>" in text and "margin_m" in text and "tracking_error.mean_rad" in text
    assert "per_keypoint_after" not in text  # 12 keypoints: too many columns, left to metrics.json
    assert "same for every class: " in text and "engine dart" in text
    assert '<td class="n bad">1</td>' in text  # a limit violation is flagged


def test_run_page_in_a_browser(tmp_path):
    m = fake_run(tmp_path)
    (tmp_path / "metrics.json").write_text(json.dumps(m))
    page = render_folder(tmp_path)
    res = assert_page_ok(page, ["87.50%", "Robot feasibility", "feasibility"], "report_run_unit.png")
    assert len(res["images"]) == 3 + 3 * len(CLASSES)


def test_browser_check_sees_a_broken_image(tmp_path):
    m = fake_run(tmp_path)
    (tmp_path / "metrics.json").write_text(json.dumps(m))
    page = render_folder(tmp_path)
    (tmp_path / "robot" / "squat.gif").write_bytes(b"not a gif")
    res = load(page)
    broken = [i["src"] for i in res["images"] if not (i["complete"] and i["naturalWidth"] > 0)]
    assert broken == ["robot/squat.gif"]


def fake_sweep(root: Path):
    n = 0
    for K in (5, 10):
        for mode in ("individual", "batch"):
            d = root / f"{n}_encoder.K={K},mode={mode}"
            (d / ".hydra").mkdir(parents=True)
            (d / ".hydra" / "overrides.yaml").write_text(f"- +dataset=synthetic\n- encoder.K={K}\n- mode={mode}\n")
            m = fake_run(d, accuracy=0.8 + 0.01 * K + (0.05 if mode == "individual" else 0))
            m.update({"mode": mode, "representation": {"encoder": "gmm", "K": K}})
            (d / "metrics.json").write_text(json.dumps(m))
            render_folder(d)
            n += 1


def test_sweep_page_table_plot_and_links(tmp_path):
    fake_sweep(tmp_path)
    js = jobs(tmp_path)
    assert [j["num"] for j in js] == [0, 1, 2, 3] and swept(js) == ["encoder.K", "mode"]
    summary = write_sweep_report(tmp_path)
    assert summary.splitlines()[-1] == f"sweep report: {tmp_path / 'report.html'}"
    assert "| Individual mode | 90.00% | 95.00% |" in summary
    table = console_table(js, swept(js)).splitlines()
    assert table[0].split() == ["job", "encoder.K", "mode", "accuracy", "seconds"] and len(table) == 6
    for f in ("report.html", "accuracy.png", "accuracy_table.md", "accuracy_table.csv"):
        assert (tmp_path / f).is_file(), f
    html = (tmp_path / "report.html").read_text()
    assert 'href="0_encoder.K=5,mode=individual/report.html"' in html
    res = assert_page_ok(tmp_path / "report.html", ["95.00%", "encoder.K", "Jobs"], "report_sweep_unit.png")
    assert [i["src"] for i in res["images"]] == ["accuracy.png"]


def test_a_sweep_of_streams_is_scored_by_the_frames_labelled_right(tmp_path):
    """``python -m haul -m task=stream ... stream.switch=0,0.75``: the jobs have no test accuracy,
    but a labelled file's frame_accuracy, which the sweep's page, plot and console table use."""
    for n, (switch, acc) in enumerate((("0", 0.5), ("0.75", 0.625), ("1.5", None))):
        d = tmp_path / f"{n}_stream.switch={switch}"
        (d / ".hydra").mkdir(parents=True)
        (d / ".hydra" / "overrides.yaml").write_text(f"- task=stream\n- stream.switch={switch}\n")
        m = {"task": "stream", "dataset": "csv", "timings": {"total": 1.0}}
        if acc is not None:  # the last job streamed an unlabelled file
            m["frame_accuracy"] = acc
        (d / "metrics.json").write_text(json.dumps(m))
    js = jobs(tmp_path)
    summary = write_sweep_report(tmp_path)
    rows = console_table(js, swept(js)).splitlines()
    assert [r.split()[-2] for r in rows[2:]] == ["50.00%", "62.50%", "—"]
    html = (tmp_path / "report.html").read_text()
    assert "3 jobs, 2 with a frame-wise accuracy" in html and "62.50%</b>" in html and "job 1</a>" in html
    assert (tmp_path / "accuracy.png").is_file() and not (tmp_path / "accuracy_table.md").exists()
    assert summary.splitlines()[-1] == f"sweep report: {tmp_path / 'report.html'}"


def test_a_sweep_jobs_folder_is_one_folder_whatever_its_overrides_hold(tmp_path):
    """An override with a path (``input=/data/a.txt``) gave folders inside folders, out of the
    sweep report's sight; a long one would pass the file system's 255 bytes."""
    from haul.io import MAX_JOB_NAME, job_folder_name, stage_sweep_job

    assert job_folder_name("0_input=/data/a.txt,model=../m.pt") == "0_input=_data_a.txt,model=.._m.pt"
    long_a, long_b = (job_folder_name("1_input=" + "x" * 300 + tail) for tail in ("a", "b"))
    assert len(long_a.encode()) == MAX_JOB_NAME and long_a != long_b and long_a.startswith("1_input=xxx")
    staging = Path(stage_sweep_job(str(tmp_path), "2_input=/data/a b#1.txt"))
    # the job's staging folder (published as tmp_path / NAME): right under the sweep's folder
    assert staging.parent.parent == tmp_path and staging.parent.name == ".2_input=_data_a b#1.txt.haul"
    d = tmp_path / "2_input=_data_a b#1.txt"
    (d / ".hydra").mkdir(parents=True, exist_ok=True)
    (d / "metrics.json").write_text(json.dumps({"accuracy": 0.5, "dataset": "x", "timings": {"total": 1.0}}))
    (d / "report.html").write_text("<html></html>")
    write_sweep_report(tmp_path)
    assert 'href="2_input=_data_a%20b%231.txt/report.html"' in (tmp_path / "report.html").read_text()


@pytest.mark.slow
def test_sweep_end_to_end_pages_and_console(tmp_path):
    """A real two-job sweep: [job N] lines, the summary table last, both kinds of page in a browser."""
    sweep = tmp_path / "sweep"
    env = dict(os.environ)
    env.pop("HAUL_CONFIG_DIR", None)
    p = subprocess.run([sys.executable, "-m", "haul", "-m", "dataset.options.n_reps=2",
                        "dataset.classes=[squat,wave_left,punch]", "trajectory.plot_classes=1", "playback=none",
                        "encoder.K=3,5", f"hydra.sweep.dir={sweep}"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    lines = p.stdout.splitlines()
    assert lines[-1] == f"sweep report: {sweep / 'report.html'}"
    assert any(ln.startswith("[job 0] encode: ") and ln.endswith(" s") for ln in lines)
    assert any(ln.startswith("[job 1] results in ") for ln in lines)
    job_lines = [ln for ln in lines[:lines.index(next(ln for ln in lines if ln.startswith("sweep summary")))]
                 if "][HYDRA]" not in ln]  # the launcher's own lines
    assert all(ln.startswith("[job ") for ln in job_lines), [ln for ln in job_lines if not ln.startswith("[job ")]
    m = json.loads(next(sweep.glob("0_*/metrics.json")).read_text())
    assert_page_ok(sweep / "report.html", [f"{100 * m['accuracy']:.2f}%"], "report_sweep.png")
    job_page = next(sweep.glob("0_*/report.html"))
    res = assert_page_ok(job_page, [f"{100 * m['accuracy']:.2f}%", "Robot feasibility"], "report_run.png")
    srcs = {i["src"] for i in res["images"]}
    assert {"confusion.png", "generalisation.png"} <= srcs and any(s.startswith("robot/") for s in srcs)


@pytest.mark.slow
def test_run_on_a_terminal_shows_bars_and_ends_with_its_folder(tmp_path):
    """stderr on a pseudo-terminal: tqdm bars for the long stages; stdout's last line names the folder."""
    import pty
    import threading

    run_dir = tmp_path / "run"
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))  # a 120-column terminal
    chunks = []
    reader = threading.Thread(target=lambda: _drain(master, chunks), daemon=True)
    reader.start()
    p = subprocess.run([sys.executable, "-m", "haul", "dataset.options.n_reps=2", "dataset.classes=[squat,punch]",
                        "trajectory.plot_classes=1", "playback=none", f"hydra.run.dir={run_dir}"],
                       cwd=tmp_path, stdout=subprocess.PIPE, stderr=slave, text=True, timeout=900)
    os.close(slave)
    reader.join(timeout=10)
    err = b"".join(chunks).decode(errors="replace")
    assert p.returncode == 0, err[-3000:]
    assert p.stdout.splitlines()[-1] == f"results in {run_dir}"
    for stage in ("encode (EM)", "trajectories: generate", "robot: IK, playback, GIFs"):
        assert stage in err, f"no progress bar for {stage!r}"
    assert (run_dir / "report.html").is_file()


def _drain(fd, chunks):
    while True:
        try:
            data = os.read(fd, 65536)
        except OSError:
            return
        if not data:
            return
        chunks.append(data)


def test_pages_cope_with_missing_stages_and_the_cli(tmp_path, capsys):
    from haul.report.__main__ import main

    text = render(tmp_path, {"task": "imitate", "dataset": "synthetic"}, {})
    assert "<html" in text and "Robot feasibility" not in text and "Action labels" not in text
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "metrics.json").write_text(json.dumps(fake_run(tmp_path / "run")))
    assert main([str(tmp_path / "run")]) == 0 and (tmp_path / "run" / "report.html").is_file()
    assert main([str(tmp_path)]) == 0 and (tmp_path / "report.html").is_file()  # a folder of runs
    assert main([str(tmp_path / "nothing")]) == 2 and main([]) == 2
