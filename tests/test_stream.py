"""task=stream: window-by-window labelling of a long recording with the fisher fast path."""
import json
import os
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from haul.data.record import median_fps
from haul.errors import ConfigError
from haul.fast import FastRecognizer
from haul.recognition import Recognizer
from haul.registry import get_registries
from haul.stream import frame_accuracy, label_stream, live_labels, timeline_png, window_starts

CLASSES = ["squat", "wave_right", "kick_front"]
CFG = {"skeleton": {"name": "shared", "center": "frame", "scale": "height", "body_frame": "heading", "reference_frames": 10},
       "features": {"name": "combined"}, "aligner": {"name": "dtw", "length": 50},
       "encoder": {"name": "fisher", "K": 4}, "classifier": {"name": "linear_svm", "C": 1.0},
       "mode": {"name": "individual"}, "seed": 0, "device": "cpu"}


@pytest.fixture(scope="module")
def trained():
    from haul.data.synthetic import SyntheticSource

    recs = SyntheticSource(progress=False, n_subjects=4, n_reps=3, classes=CLASSES).load()
    train = [r for r in recs if r.subject in ("1", "2", "3")]
    test = [r for r in recs if r.subject == "4"]
    rec = Recognizer(OmegaConf.create(CFG), get_registries())
    rec.fps_ = median_fps(train)  # as the app's label stage and ActionRecognizer.fit do
    xi = rec.preprocess(train)
    samples = rec.samples(xi, [r.label for r in train], [r.subject for r in train])
    reps = rec.represent(samples, keep=True, fit_on=range(len(samples)))
    rec.fit(reps, [s.label for s in samples])
    return rec, test


def test_window_starts_cover_the_recording():
    assert window_starts(10, 30, 5) == [0]
    assert window_starts(100, 30, 20) == [0, 20, 40, 60, 70]
    with pytest.raises(ConfigError, match="stream.hop"):
        window_starts(100, 30, 0)


def test_fast_path_agrees_with_the_recognizer_and_survives_plain_data(trained):
    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    assert fast.predict_records(test) == rec.predict_records(test)
    back = FastRecognizer.from_plain(fast.to_plain(), get_registries())
    assert back.predict_records(test) == fast.predict_records(test)
    assert np.mean([p == r.label for p, r in zip(fast.predict_records(test), test)]) >= 0.8


def test_stream_labels_concatenated_activities(trained, tmp_path):
    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    order = [test[i] for i in np.random.default_rng(0).permutation(len(test))]
    pos = np.concatenate([r.positions for r in order])
    truth = [r.label for r in order for _ in range(r.n_frames)]
    out = label_stream(fast, pos, order[0].skeleton, window=40, hop=10, smooth=1)
    assert len(out["frame_labels"]) == len(pos) and len(out["windows"]) == len(window_starts(len(pos), 40, 10))
    assert frame_accuracy(out["frame_labels"], truth) >= 0.6
    # a constant wrong answer would score about 1/3
    assert frame_accuracy([CLASSES[0]] * len(truth), truth) < 0.5
    png = timeline_png(tmp_path / "t.png", out["frame_labels"], fast.classes, truth=truth, fps=30.0)
    assert png.stat().st_size > 1000


def test_stream_task_end_to_end(trained, tmp_path):
    from haul.model_io import save_model
    from haul.skeleton.models import MODELS
    from tests.test_app import haul

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload())
    joints = MODELS[test[0].skeleton].joints
    pos = np.concatenate([r.positions for r in test[:4]])
    header = ",".join(f"{j}_{a}" for j in joints for a in "xyz")
    inp = tmp_path / "squat__4__1.csv"  # labelled (as squat throughout): the accuracies are in the metrics
    np.savetxt(inp, pos.reshape(len(pos), -1), delimiter=",", header=header, comments="", fmt="%.5f")
    run = tmp_path / "run"
    # with stream.format=jsonl (live_windows.jsonl) and two options of a live session alone (named in a warning)
    p = haul("task=stream", "+dataset=csv", f"model={tmp_path / 'model.pt'}", f"input={inp}", "stream.window=30",
             "stream.hop=10", "stream.weight=tail", "stream.live_lag=0.5", "stream.format=jsonl", "stream.body_timeout=2",
             "stream.up=z", f"hydra.run.dir={run}", cwd=tmp_path)
    lines = (run / "frame_labels.csv").read_text().splitlines()
    assert lines[0] == "frame,label" and len(lines) == len(pos) + 1
    m = json.loads((run / "metrics.json").read_text())
    assert m["frames"] == len(pos) and m["ms_per_window_median"] > 0 and m["ms_per_live_window_median"] > 0
    assert (run / "timeline.png").stat().st_size > 1000
    ref = label_stream(FastRecognizer.from_recognizer(rec), pos.astype(np.float64), test[0].skeleton, window=30, hop=10,
                       weight="tail")
    assert m["weight"] == "tail" and m["switch"] == 0.75 and m["live_lag"] == 0.5
    lagged = label_stream(FastRecognizer.from_recognizer(rec), pos.astype(np.float64), test[0].skeleton, window=30, hop=10,
                          live_lag=0.5)["lagged_labels"]
    assert lagged[-15:] == [None] * 15 and m["lagged_frame_accuracy"] == \
        pytest.approx(np.mean([l == "squat" for l in lagged if l is not None]))
    bad = haul("task=stream", "+dataset=csv", f"model={tmp_path / 'model.pt'}", f"input={inp}", "stream.weight=end",
               f"hydra.run.dir={tmp_path / 'bad'}", cwd=tmp_path, check=False)
    err = [l for l in bad.stderr.splitlines() if l.strip()]
    assert bad.returncode == 2 and len(err) == 1 and "stream.weight" in err[0] and "got 'end'" in err[0], bad.stderr
    assert not (tmp_path / "bad" / "metrics.json").exists()
    assert [l.split(",")[1] for l in lines[1:]] == ref["frame_labels"]
    assert m["frame_accuracy"] == pytest.approx(np.mean([l == "squat" for l in ref["frame_labels"]]))
    shown = live_labels(ref["live_windows"], len(pos))  # as seen live: from the 20th frame on
    assert shown[18] is None and m["live_frame_accuracy"] == pytest.approx(np.mean([l == "squat" for l in shown[19:]]))
    assert m["live_windows"] == len(pos) - 19 and m["live_window_input_frames"] == 20
    # live_labels.csv: each frame's label as seen live and stream.live_lag's, an empty cell for none
    rows = [r.split(",") for r in (run / "live_labels.csv").read_text().splitlines()]
    assert rows[0] == ["frame", "live_label", "lagged_label"] and len(rows) == len(pos) + 1
    assert [r[0] for r in rows[1:]] == [str(i) for i in range(len(pos))]
    assert [r[1] or None for r in rows[1:]] == shown and [r[2] or None for r in rows[1:]] == lagged
    assert _png_size(run / "timeline.png")[1] == 100 + 80 * 4  # rows: frame labels, live, live 0.5 s late, truth
    page = (run / "report.html").read_text()  # the run's page: its accuracies, speed and timeline
    assert 'id="stream"' in page and 'src="timeline.png"' in page and f"{100 * m['frame_accuracy']:.2f}%" in page
    assert f"{100 * m['lagged_frame_accuracy']:.2f}%" in page and "encoder" not in page.split("Full config")[0]
    # options of a live session alone: said once, and the run goes on without them
    said = [ln for ln in p.stderr.splitlines() if "warning" in ln]
    assert len(said) == 1 and "stream.up, stream.body_timeout only apply to input=-" in said[0] and str(inp) in said[0]
    assert m["ignored_options"] == ["stream.up", "stream.body_timeout"]
    # stream.format=jsonl: the live windows as input=- prints them, with their scores, in live_windows.jsonl
    objs = [json.loads(ln) for ln in (run / "live_windows.jsonl").read_text().splitlines()]
    sref = label_stream(FastRecognizer.from_recognizer(rec), pos.astype(np.float64), test[0].skeleton, window=30, hop=10,
                        scores=True)
    assert [(o["start"], o["end"], o["label"]) for o in objs] == [(w["start"], w["end"], w["label"]) for w in ref["live_windows"]]
    assert all(set(o["scores"]) == set(rec.classes_) and max(o["scores"], key=o["scores"].get) == o["label"]
               and o["tracked"] == 20 and o["ms"] > 0 for o in objs)
    np.testing.assert_allclose([[o["scores"][c] for c in FastRecognizer.from_recognizer(rec).classes] for o in objs],
                               np.array(sref["live_scores"]), atol=1e-4)  # the file holds 5 decimals
    bad = haul("task=stream", "+dataset=csv", f"model={tmp_path / 'model.pt'}", f"input={inp}", "stream.format=json",
               f"hydra.run.dir={tmp_path / 'badf'}", cwd=tmp_path, check=False)
    assert bad.returncode == 2 and "stream.format" in bad.stderr and not (tmp_path / "badf" / "metrics.json").exists()


def test_stream_task_labels_every_person_of_a_file_apart(trained, tmp_path, monkeypatch, capsys):
    """``stream.bodies=true`` for a file whose frames hold two people (MSR Daily Activity 3D's
    two-skeleton frames, in no fixed order): each person is labelled as if alone, from the frame
    it is first seen in, with the accuracies of each against the file's label."""
    import haul.data.sources.kinect as kinect
    from haul.model_io import save_model
    from tests.test_source_kinect import msr_daily_text

    rec, test = trained
    # a model of MSR Daily Activity 3D data: its files are read by that source without +dataset
    save_model(tmp_path / "model.pt", rec.payload(), dataset={"name": "msr", "source": "msr", "options": {}})
    def walk_on(recs, at):  # the recordings one after another, each from where the one before ended, 5 frames between
        out = []
        for r in recs:
            p = r.positions.astype(np.float64)
            p = p - p[0].mean(axis=0) + (out[-1][-1].mean(axis=0) if out else np.asarray(at))
            if out:
                out.append(out[-1][-1] + (p[0] - out[-1][-1]) * np.linspace(0, 1, 7)[1:-1, None, None])
            out.append(p)
        return np.concatenate(out)

    a, b = walk_on(test[:4], [0.0, 3.0, 0.0]), walk_on(test[4:8], [1.5, 3.0, 0.0])  # b beside a
    enter = 25
    for p in (a, b):  # each one's frames follow on, and the two stand apart: one person each to the tracker
        assert np.linalg.norm(np.diff(p, axis=0), axis=-1).mean(axis=-1).max() < 0.3
    frames = [([_y_up(a[t])] if t < len(a) else []) + ([_y_up(b[t - enter])] if 0 <= t - enter < len(b) else [])
              for t in range(max(len(a), enter + len(b)))]
    frames = [f if t % 2 else f[::-1] for t, f in enumerate(frames)]
    inp = tmp_path / "data" / "a02_s04_e01_skeleton.txt"
    inp.parent.mkdir()
    inp.write_text(msr_daily_text(frames))
    monkeypatch.setattr(kinect, "MSR_DAILY_ACTIONS", ["wave_right"] * 16)  # the file's label, one the model knows
    run = tmp_path / "run"
    args = ["task=stream", f"model={tmp_path / 'model.pt'}", f"input={inp}", "stream.bodies=true",
            "stream.window=30", "stream.hop=10", "stream.live_lag=0.5", "stream.format=jsonl", f"hydra.run.dir={run}"]
    p = _stdin_run(args, "", tmp_path, monkeypatch, capsys)
    assert p.returncode == 0, p.stderr
    fast = FastRecognizer.from_recognizer(rec)
    m = json.loads((run / "metrics.json").read_text())
    rows = [r.split(",") for r in (run / "frame_labels.csv").read_text().splitlines()]
    live = [r.split(",") for r in (run / "live_labels.csv").read_text().splitlines()]
    assert rows[0] == ["body", "frame", "label"] and live[0] == ["body", "frame", "live_label", "lagged_label"]
    objs = [json.loads(ln) for ln in (run / "live_windows.jsonl").read_text().splitlines()]
    pooled = {"frames": [], "shown": [], "lagged": []}
    for body, pos, first in (("1", a, 0), ("2", b, enter)):
        ref = label_stream(fast, pos, test[0].skeleton, window=30, hop=10, live_lag=0.5)
        mine = [r for r in rows[1:] if r[0] == body]
        assert [int(r[1]) for r in mine] == list(range(first, first + len(pos)))  # the file's frames
        assert [r[2] for r in mine] == ref["frame_labels"]
        shown = live_labels(ref["live_windows"], len(pos))
        assert [r[2] or None for r in live[1:] if r[0] == body] == shown
        assert [r[3] or None for r in live[1:] if r[0] == body] == ref["lagged_labels"]
        assert [(o["start"], o["end"], o["label"]) for o in objs if o["body"] == body] == \
            [(w["start"] + first, w["end"] + first, w["label"]) for w in ref["live_windows"]]  # the file's frames
        sj = json.loads((run / "stream.json").read_text())
        assert [(w["start"], w["end"], w["label"]) for w in sj["windows"] if w["body"] == body] == \
            [(w["start"] + first, w["end"] + first, w["label"]) for w in ref["windows"]]
        got = m["bodies"][body]
        assert got["frames"] == len(pos) and got["first_frame"] == first and got["windows"] == len(ref["windows"])
        assert got["frame_accuracy"] == pytest.approx(np.mean([l == "wave_right" for l in ref["frame_labels"]]))
        assert got["live_frame_accuracy"] == pytest.approx(np.mean([l == "wave_right" for l in shown if l is not None]))
        pooled["frames"] += ref["frame_labels"]
        pooled["shown"] += [l for l in shown if l is not None]
        pooled["lagged"] += [l for l in ref["lagged_labels"] if l is not None]
    assert m["frames"] == len(a) + len(b) and "ignored_options" not in m
    assert f"{inp}: {len(a) + len(b)} frames of 2 people, {m['windows']} windows" in p.stdout + p.stderr
    for key, name in (("frames", "frame_accuracy"), ("shown", "live_frame_accuracy"), ("lagged", "lagged_frame_accuracy")):
        assert m[name] == pytest.approx(np.mean([l == "wave_right" for l in pooled[key]]))
    assert _png_size(run / "timeline.png")[1] == 100 + 80 * 6  # per body: frame labels, live, live 0.5 s late
    page = (run / "report.html").read_text()  # the run's page: a row per person, with its accuracies
    people = page.split("People (stream.bodies)")[1].split("</table>")[0]
    assert people.count("<tr>") == 3 and "first frame" in people and "0.5 s late" in people
    assert f"{100 * m['bodies']['2']['frame_accuracy']:.2f}%" in people and f">{enter}<" in people
    # the file played live by haul.emit --people, with times: each person as the file's, from its time first seen
    import contextlib
    import io

    import haul.emit

    monkeypatch.setattr(haul.emit.signal, "signal", lambda *a: None)  # this process's SIGPIPE stays pytest's
    sent = io.StringIO()
    with contextlib.redirect_stdout(sent):
        assert haul.emit.main(["--source", "msr", "--people", "--timestamps", str(inp),
                               "--truth", str(tmp_path / "truth.csv")]) == 0
    q = _stdin_run(["task=stream", f"model={tmp_path / 'model.pt'}", "input=-", "stream.bodies=true",
                    "stream.timestamps=true", "stream.skeleton=kinect20", "stream.window=30", "stream.hop=10",
                    f"hydra.run.dir={tmp_path / 'live'}"],
                   sent.getvalue(), tmp_path, monkeypatch, capsys)
    assert q.returncode == 0, q.stderr
    got = [r.split(",") for r in (tmp_path / "live" / "frame_labels.csv").read_text().splitlines()]
    assert got[0] == ["body", "frame", "time", "sensor_time", "label"]
    for body, first in (("1", 0), ("2", enter)):
        mine = [r for r in got[1:] if r[0] == body]
        assert [r[4] for r in mine] == [r[2] for r in rows[1:] if r[0] == body]
        assert float(mine[0][2]) == pytest.approx(first / 30.0, abs=1e-4)
    truth = (tmp_path / "truth.csv").read_text().splitlines()
    assert truth[0] == "body,frame,label" and len(truth) == 1 + len(a) + len(b)
    assert haul.emit.main(["--source", "msr", "--people", str(inp), str(inp)]) == 2
    assert haul.emit.main(["--source", "msr", "--people", "--bodies", "2", str(inp)]) == 2
    assert "--people" in capsys.readouterr().err
    # a source whose files hold one person: refused, naming the option, before anything is read or written
    one = tmp_path / "one" / "a01_s02_e01_skeleton3D.txt"
    one.parent.mkdir()
    one.write_text("not read\n")
    bad = _stdin_run(["task=stream", "+dataset=msr_action3d", f"model={tmp_path / 'model.pt'}", f"input={one}",
                      "stream.bodies=true", f"hydra.run.dir={tmp_path / 'bad'}"], "", tmp_path, monkeypatch, capsys)
    err = [l for l in bad.stderr.splitlines() if l.strip()]
    assert bad.returncode == 2 and len(err) == 1 and "stream.bodies" in err[0] and "one person per file" in err[0], bad.stderr
    assert all(n in err[0] for n in ("csv", "msr,", "ntu_rgbd")) and not (tmp_path / "bad" / "metrics.json").exists()
    # read by the model's own source, a file it cannot read says how to read it with another
    bad = _stdin_run(["task=stream", f"model={tmp_path / 'model.pt'}", f"input={one}", f"hydra.run.dir={tmp_path / 'bad1'}"],
                     "", tmp_path, monkeypatch, capsys)
    err = [l for l in bad.stderr.splitlines() if l.strip()]
    assert bad.returncode == 2 and len(err) == 1 and str(one) in err[0], bad.stderr
    assert "(read as the model's training data, by source 'msr'; +dataset=NAME reads it with another)" in err[0]
    # a source that cannot read the file: one line naming it, not a traceback
    bad = _stdin_run(["task=stream", "+dataset=synthetic", f"model={tmp_path / 'model.pt'}", f"input={inp}",
                      f"hydra.run.dir={tmp_path / 'bad2'}"], "", tmp_path, monkeypatch, capsys)
    err = [l for l in bad.stderr.splitlines() if l.strip()]
    assert bad.returncode == 2 and len(err) == 1 and "source 'synthetic' cannot read it" in err[0], bad.stderr


def test_stream_task_puts_a_files_tracked_frames_on_their_times_grid(trained, tmp_path):
    """A UTKinect joints file keeps only the frames the skeleton was tracked in; with
    ``resample_fps=null`` its records carry the frame ids as times, and ``task=stream`` labels them
    on the even grid of those times, as the recordings are classified."""
    from haul.data.sources.kinect import UTKinectSource
    from haul.model_io import save_model
    from tests.test_app import haul

    rec, test = trained
    assert test[0].skeleton == "kinect20"
    save_model(tmp_path / "model.pt", rec.payload())
    pos = np.concatenate([r.positions for r in test[:3]]).astype(np.float64)[::2]  # every other frame tracked
    ids = 2 * np.arange(len(pos))
    cam = np.stack([pos[..., 0], pos[..., 2], -pos[..., 1]], axis=-1)  # haul's z-up frame back to a Kinect's camera space
    root = tmp_path / "ut"
    (root / "joints").mkdir(parents=True)
    inp = root / "joints" / "joints_s01_e01.txt"
    inp.write_text("".join(f"{i} " + " ".join(f"{v:.6f}" for v in f.ravel()) + "\n" for i, f in zip(ids, cam)))
    (root / "actionLabel.txt").write_text(f"s01_e01\nsquat: 0 {ids[-1]}\n")
    run = tmp_path / "run"
    haul("task=stream", "+dataset=utkinect", "+dataset.options.resample_fps=null", f"model={tmp_path / 'model.pt'}",
         f"input={inp}", "stream.window=30", "stream.hop=10", f"hydra.run.dir={run}", cwd=tmp_path)
    (r,) = UTKinectSource(root, resample_fps=None, progress=False).read_file(inp)
    assert r.times is not None and r.n_frames == len(pos)
    grid = r.uniform_positions()
    assert len(grid) == ids[-1] + 1
    even = r.at_fps(r.fps)  # at its own rate: evenly spaced too (the fast path's predict_records, haul.emit)
    assert even.times is None and np.array_equal(even.positions, grid) and even.at_fps(r.fps) is even
    fast = FastRecognizer.from_recognizer(rec)
    assert fast.predict_records([r]) == [fast.predict(grid, "kinect20")]
    ref = label_stream(FastRecognizer.from_recognizer(rec), grid, "kinect20", window=30, hop=10)
    assert not (run / "live_windows.jsonl").exists()  # stream.format=text
    rows = (run / "frame_labels.csv").read_text().splitlines()
    assert [ln.split(",")[1] for ln in rows[1:]] == ref["frame_labels"]
    m = json.loads((run / "metrics.json").read_text())
    assert m["frames"] == len(grid) and m["windows"] == len(ref["windows"])
    assert m["frame_accuracy"] == pytest.approx(np.mean([l == "squat" for l in ref["frame_labels"]]))


def test_live_windows_are_the_short_windows_scored_alone_and_live_labels_what_is_on_screen(trained):
    from haul.stream import OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    sk = test[0].skeleton
    pos = np.concatenate([r.positions for r in test[:3]]).astype(np.float64)
    online = OnlineRecognizer(fast, sk, window=30, hop=5, live_window=12, live_hop=3)
    seen = []
    for f in pos:
        online.push(f)
        seen.append(online.live_label)
    online.finish()
    starts = list(range(0, len(pos) - 12 + 1, 3))
    assert [(w["start"], w["end"]) for w in online.live_windows] == [(k, k + 12) for k in starts]
    for k, w in zip(starts, online.live_windows):  # each by its own scores, not smoothed with the others
        sc = fast.score_positions(pos[k:k + 12], sk)
        assert w["label"] == fast.classes[int(np.argmax(sc))]
        np.testing.assert_allclose(online.live_window_scores(starts.index(k)), sc, rtol=1e-6, atol=1e-7)  # kept as float32
    # what a watcher sees at each frame: the live_label pushed up to it, before the unaligned last window of finish()
    assert live_labels(online.live_windows, len(pos)) == seen
    assert seen[10] is None and seen[11] == online.live_windows[0]["label"]
    # the frame labels are those of the 30-frame windows, with or without live windows
    plain = OnlineRecognizer(fast, sk, window=30, hop=5, live_window=None)
    plain.extend(pos)
    plain.finish()
    assert plain.live_windows == plain.windows and plain.frame_labels() == online.frame_labels()
    assert [w["label"] for w in plain.windows] == [w["label"] for w in online.windows]
    # at twice the model's rate, the live windows span the same time: 23 frames every 6
    fast30 = OnlineRecognizer(fast, sk, window=30, hop=5, live_window=12, live_hop=3, fps=2 * fast.fps)
    assert (fast30.live_window, fast30.live_hop) == (23, 6)
    with pytest.raises(ConfigError, match="stream.live_window"):
        OnlineRecognizer(fast, sk, window=30, hop=5, live_window=1)
    with pytest.raises(ConfigError, match="stream.live_hop"):
        OnlineRecognizer(fast, sk, window=30, hop=5, live_window=20, live_hop=0)


def test_live_labels_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(1, 40))
        wins = [{"end": int(e), "label": f"c{i}"} for i, e in enumerate(sorted(rng.integers(1, n + 5, int(rng.integers(0, 8)))))]
        want = []
        for t in range(n):
            done = [w for w in wins if w["end"] - 1 <= t]
            want.append(done[-1]["label"] if done else None)
        assert live_labels(wins, n) == want


def _viterbi(scores, penalty):
    """The best path of ``scores`` (T, C) with ``penalty`` per change of class, the textbook
    way: every pair of classes at every frame."""
    T, C = scores.shape
    v, back = scores[0].copy(), np.zeros((T, C), int)
    trans = -penalty * (1 - np.eye(C))  # trans[i, j]: from class i to class j
    for t in range(1, T):
        cand = v[:, None] + trans
        back[t] = cand.argmax(0)
        v = cand.max(0) + scores[t]
    path = [int(v.argmax())]
    for t in range(T - 1, 0, -1):
        path.append(int(back[t, path[-1]]))
    return path[::-1]


def _sliding_reference(fast, pos, skeleton, window, hop, smooth, switch=0.0):
    """Windows and per-frame labels of a recording the direct way: every window of
    window_starts scored on its own, the scores of the last ``smooth`` windows averaged, every
    frame given the highest mean over the windows that cover it, or with ``switch`` the best
    path over those means, a change of class costing ``switch`` seconds of the median lead."""
    T = len(pos)
    starts = window_starts(T, window, hop)
    raw = np.array([fast.score_positions(pos[s:s + window], skeleton) for s in starts], np.float64)
    S = np.stack([raw[max(0, i - smooth + 1):i + 1].mean(0) for i in range(len(raw))])
    acc, count = np.zeros((T, S.shape[1])), np.zeros(T)
    for s, sc in zip(starts, S):
        acc[s:s + window] += sc
        count[s:s + window] += 1
    mean = acc / count[:, None]
    top = np.sort(mean, 1)
    path = _viterbi(mean, switch * fast.fps * np.median(top[:, -1] - top[:, -2])) if switch else mean.argmax(1)
    windows = [{"start": s, "end": min(s + window, T), "label": fast.classes[int(np.argmax(sc))]} for s, sc in zip(starts, S)]
    return {"windows": windows, "frame_labels": [fast.classes[i] for i in path]}


def test_switch_path_is_the_best_path():
    from itertools import product

    from haul.stream import switch_path

    rng = np.random.default_rng(0)
    for _ in range(30):
        T, C = int(rng.integers(1, 8)), int(rng.integers(1, 4))
        sc, pen = rng.normal(size=(T, C)), float(rng.choice([0.0, 0.3, 1.0, 3.0]))

        def value(p):
            return sc[np.arange(T), p].sum() - pen * np.count_nonzero(np.diff(p))

        best = max(value(np.array(p)) for p in product(range(C), repeat=T))
        got = switch_path(sc, pen)
        assert got.shape == (T,) and np.isclose(value(got), best)
        assert list(got) == _viterbi(sc, pen)
    assert list(switch_path(np.array([[1.0, 0], [0, 1.1], [1.0, 0]]), 0.0)) == [0, 1, 0]
    assert list(switch_path(np.array([[1.0, 0], [0, 1.1], [1.0, 0]]), 1.0)) == [0, 0, 0]  # a blip costs two changes
    with pytest.raises(ValueError, match="shape"):
        switch_path(np.zeros(5), 1.0)
    with pytest.raises(ValueError, match="finite"):
        switch_path(np.zeros((5, 2)), float("nan"))


def test_live_switch_shows_the_class_the_best_path_so_far_ends_in():
    from haul.stream import LiveSwitch, switch_path

    rng = np.random.default_rng(1)
    # every window's scores a permutation of 0, 0.3, 1: the lead is always 0.7, so the penalty is
    # 0.5 s x 10 windows/s x 0.7 from the first window on, and the label shown after window k is
    # the last class of the best path over windows 0..k
    sc = np.array([rng.permutation([0.0, 0.3, 1.0]) for _ in range(60)])
    dec = LiveSwitch(0.5, rate=10.0)
    shown = [dec.step(row) for row in sc]
    assert shown == [int(switch_path(sc[:k + 1], 3.5)[-1]) for k in range(len(sc))]
    assert np.count_nonzero(np.diff(shown)) < np.count_nonzero(np.diff(sc.argmax(1)))  # steadier than the argmax
    # 0 s: each window's own best class; a reset (a lost skeleton) starts a new path
    zero = LiveSwitch(0.0, rate=10.0)
    assert [zero.step(row) for row in sc] == list(sc.argmax(1))
    held = LiveSwitch(10.0, rate=10.0)
    assert [held.step(r) for r in [[1.0, 0, 0]] * 5 + [[0, 1.0, 0]] * 2] == [0] * 7  # 2 windows do not pay 100
    held.reset()
    assert held.step(np.array([0, 1.0, 0])) == 1
    with pytest.raises(ConfigError, match="stream.live_switch"):
        LiveSwitch(-0.1, rate=10.0)


def test_online_recognizer_live_switch_decides_the_live_labels_from_the_live_windows_so_far(trained):
    from haul.stream import LiveSwitch, OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    sk = test[0].skeleton
    order = sorted(test, key=lambda r: r.label)  # the recordings of a class after one another: long runs of a class
    pos = np.concatenate([r.positions for r in order]).astype(np.float64)
    ends = np.cumsum([r.n_frames for r in order])
    b = int(ends[[k for k in range(len(order) - 1) if order[k].label != order[k + 1].label][0]])
    pos[b - 5:b + 20] = np.nan  # the skeleton lost at a change of action, for longer than max_gap
    out = {}
    for sw in (0.0, 0.5, 5.0):
        online = OnlineRecognizer(fast, sk, window=30, hop=5, live_window=12, live_hop=1, live_switch=sw)
        online.extend(pos)
        online.finish()
        out[sw] = [w["label"] for w in online.live_windows]
        # the same as replaying the decoder on the live windows' own scores (sw s at 1 window per frame)
        dec = LiveSwitch(sw, rate=float(fast.fps))
        want = []
        for k in range(online.n_live):
            sc = online.live_window_scores(k)  # kept as float32: no near tie here
            if sc is None:
                dec.reset()
            want.append("untracked" if sc is None else fast.classes[dec.step(sc)])
        assert out[sw] == want
        assert online.frame_labels() == out.setdefault("frames", online.frame_labels())  # the frame labels do not change
        # after the lost skeleton, a new path: the first window's own best class, however sticky the label was
        first = next(k for k in range(online.n_live) if online.live_window_at(k)["start"] >= b + 20)
        assert out[sw][first] == fast.classes[int(np.argmax(online.live_window_scores(first)))]
    assert "untracked" in out[0.0] and out[0.0] != out[0.5]
    before = max(k for k in range(len(out[5.0])) if online.live_window_at(k)["end"] <= b - 5)
    assert "untracked" != out[5.0][before] != out[5.0][first]  # the label before the loss was another class's

    def changes(labels):
        return sum(a != b for a, b in zip(labels, labels[1:]))

    assert changes(out[5.0]) < changes(out[0.5]) < changes(out[0.0])
    with pytest.raises(ConfigError, match="stream.live_switch"):
        OnlineRecognizer(fast, sk, window=30, hop=5, live_switch=float("nan"))


def test_live_memory_keeps_the_last_live_windows_scores_and_every_live_window(trained):
    from haul.stream import OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    sk = test[0].skeleton
    pos = np.concatenate([r.positions for r in test[:3]]).astype(np.float64)
    pos[60:80] = np.nan  # untracked live windows among them
    every = OnlineRecognizer(fast, sk, window=30, hop=5, live_memory=None)
    ring = OnlineRecognizer(fast, sk, window=30, hop=5, live_memory=8)
    for f in pos:
        every.push(f)
        ring.push(f)
        k = ring.n_live - 1
        if k >= 0:  # what a display reads as each window comes: the same scores
            a, b = every.live_window_scores(k), ring.live_window_scores(k)
            assert (a is None) == (b is None) and (a is None or np.array_equal(a, b))
    def no_ms(windows):
        return [{k: v for k, v in w.items() if k != "ms"} for w in windows]

    assert no_ms(ring.live_windows) == no_ms(every.live_windows) and ring.n_live > 8
    assert any(every.live_window_scores(k) is None for k in range(every.n_live))
    for k in range(ring.n_live - 8, ring.n_live):
        a, b = every.live_window_scores(k), ring.live_window_scores(k)
        assert (a is None and b is None) or np.array_equal(a, b)
    tracked = [k for k in range(ring.n_live - 8) if every.live_window_scores(k) is not None]
    with pytest.raises(IndexError, match="last 8 live windows"):
        ring.live_window_scores(tracked[-1])
    assert ring.frame_labels() == every.frame_labels()
    with pytest.raises(ConfigError, match="stream.live_memory"):
        OnlineRecognizer(fast, sk, window=30, hop=5, live_memory=0)


@pytest.mark.parametrize("window,hop,smooth", [(40, 10, 1), (30, 7, 3), (25, 5, 2)])
def test_online_recognizer_gives_the_windows_and_frame_labels_of_sliding_windows(trained, window, hop, smooth):
    from haul.stream import OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    pos = np.concatenate([r.positions for r in test])
    for T in (len(pos), window + 3 * hop, window + 3 * hop + 1, window - 4):  # unaligned, aligned, short
        ref = _sliding_reference(fast, pos[:T], test[0].skeleton, window, hop, smooth, switch=0.75)
        online = OnlineRecognizer(fast, test[0].skeleton, window=window, hop=hop, smooth=smooth)  # switch 0.75
        live = []
        for t in range(T):
            w = online.push(pos[t])
            if w is not None:
                assert w["end"] == t + 1  # labelled as soon as its last frame is in
                live.append(w)
        last = online.finish()
        got = live + ([last] if last is not None else [])
        assert [(w["start"], w["end"], w["label"]) for w in got] == \
            [(w["start"], w["end"], w["label"]) for w in ref["windows"]]
        assert online.frame_labels() == ref["frame_labels"]
        assert (last is None) == ((T - window) % hop == 0 and T >= window)
        assert online.finish() is None  # once
        out = label_stream(fast, pos[:T], test[0].skeleton, window=window, hop=hop, smooth=smooth)
        assert out["windows"] == ref["windows"] and out["frame_labels"] == ref["frame_labels"]
    # each frame its best class: the highest mean of the windows over it
    plain = OnlineRecognizer(fast, test[0].skeleton, window=window, hop=hop, smooth=smooth, switch=0.0)
    plain.extend(pos)
    plain.finish()
    ref = _sliding_reference(fast, pos, test[0].skeleton, window, hop, smooth)
    assert plain.frame_labels() == ref["frame_labels"] != label_stream(fast, pos, test[0].skeleton, window=window, hop=hop,
                                                                      smooth=smooth)["frame_labels"]


def test_window_profile_weighs_a_windows_frames_and_refuses_an_unknown_weight():
    from haul.stream import WEIGHTS, window_profile

    assert WEIGHTS == ("flat", "tail", "triangle")
    np.testing.assert_array_equal(window_profile("flat", 4), [1, 1, 1, 1])
    np.testing.assert_array_equal(window_profile("tail", 4), [1, 2, 3, 4])
    np.testing.assert_array_equal(window_profile("triangle", 5), [1, 2, 3, 2, 1])
    assert window_profile("tail", 0).shape == (0,)
    with pytest.raises(ConfigError, match="config key 'stream.weight': must be one of flat, tail, triangle, got 'end'"):
        window_profile("end", 3)


@pytest.mark.parametrize("weight", ["flat", "tail", "triangle"])
def test_frame_scores_weigh_each_windows_frames_by_stream_weight(trained, weight):
    """frame_scores against a loop over the windows and their frames, on a stream at another rate
    than the model's (windows resampled), with an untracked gap and an unaligned last window."""
    from haul.data.resample import resample_even
    from haul.stream import UNTRACKED, OnlineRecognizer, window_profile

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    pos = np.concatenate([r.positions for r in test]).astype(np.float64)
    pos = resample_even(np.arange(len(pos), dtype=np.float64), pos, 0.5)[:-7]  # 60 fps
    pos = _with_gaps(pos, [(300, 420, 0.0)])
    online = OnlineRecognizer(fast, test[0].skeleton, window=30, hop=5, smooth=2, fps=60.0, switch=0.0, weight=weight)
    online.extend(pos)
    online.finish()
    T, C = len(pos), len(fast.classes)
    acc, wsum = np.zeros((T, C)), np.zeros(T)
    windows = online.windows
    assert windows[-1]["end"] == T and (T - online.window) % online.hop != 0  # the unaligned last window
    assert any(w["label"] == UNTRACKED for w in windows)
    for w, sc in zip(windows, online.scores):
        if sc is not None:
            p = window_profile(weight, w["end"] - w["start"])
            acc[w["start"]:w["end"]] += p[:, None] * sc
            wsum[w["start"]:w["end"]] += p
    got = online.frame_scores()
    tracked = ~np.isnan(pos).any(axis=(1, 2)) & (np.abs(pos).sum(axis=(1, 2)) > 0)
    covered = (wsum > 0) & tracked
    np.testing.assert_array_equal(~np.isnan(got[:, 0]), covered)
    np.testing.assert_allclose(got[covered], acc[covered] / wsum[covered, None], rtol=1e-9, atol=1e-12)
    labels = online.frame_labels()
    assert [fast.classes[i] for i in got[covered].argmax(1)] == [l for l, c in zip(labels, covered) if c]
    if weight != "flat":  # the weight changes the scores of the frames that several windows cover
        flat = OnlineRecognizer(fast, test[0].skeleton, window=30, hop=5, smooth=2, fps=60.0, switch=0.0)
        flat.extend(pos)
        flat.finish()
        assert not np.allclose(flat.frame_scores()[covered], got[covered], atol=1e-6)
        kw = dict(window=30, hop=5, smooth=2, fps=60.0, switch=0.0)
        out = label_stream(fast, pos, test[0].skeleton, weight=weight, **kw)["frame_labels"]
        assert out == labels != label_stream(fast, pos, test[0].skeleton, **kw)["frame_labels"]
    with pytest.raises(ConfigError, match="stream.weight"):
        OnlineRecognizer(fast, test[0].skeleton, window=30, hop=5, weight="Tail")


@pytest.mark.parametrize("live_window", [20, None])
def test_lagged_label_is_the_best_class_of_the_live_windows_over_the_frame_that_have_ended(trained, live_window):
    from haul.stream import UNTRACKED, OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    pos = _with_gaps(np.concatenate([r.positions for r in test[:4]]).astype(np.float64), [(150, 200, 0.0)])
    online = OnlineRecognizer(fast, test[0].skeleton, window=30, hop=5, live_window=live_window, live_hop=1)
    lags = (0, 6, 15, 40)  # frames at 30 fps (the model's rate)
    got = {lag: [] for lag in lags}
    assert online.lagged_label(0.0) is None
    for t in range(len(pos)):
        online.push(pos[t])
        for lag in lags:
            got[lag].append(online.lagged_label(lag / 30.0))
    live = online.live_windows
    scores = [online.live_window_scores(k) for k in range(len(live))]
    untracked = ~np.isfinite(pos).all(axis=(1, 2)) | (np.abs(pos).sum(axis=(1, 2)) == 0)
    for lag in lags:
        ref = []
        for t in range(len(pos)):  # at frame t, the frame t - lag from the live windows ended by then
            f = t - lag
            over = [k for k, w in enumerate(live) if w["end"] <= t + 1 and w["start"] <= f < w["end"]]
            tracked = [scores[k] for k in over if scores[k] is not None]
            ref.append(None if f < 0 or (not over and not untracked[f]) else UNTRACKED if untracked[f] or not tracked
                       else fast.classes[int(np.argmax(np.sum(tracked, 0)))])
        assert got[lag] == ref, lag
    if live_window is not None:  # lag 0, hop 1: the live window ending at a tracked frame names it
        ending = {w["end"] - 1: w["label"] for w in live}
        same = [(got[0][t], ending[t]) for t in range(len(pos)) if t in ending and not untracked[t]]
        assert len(same) > len(pos) / 2 and all(a == b for a, b in same)
    right = {lag: np.mean([l == truth for l, truth in zip(got[lag], [r.label for r in test[:4] for _ in range(r.n_frames)])
                           if l not in (None, UNTRACKED)]) for lag in lags}
    assert right[15] >= right[0] - 0.05  # a lag of half a second does not make it worse
    for lag in lags:  # asked afterwards, with the frame count of then: the same labels; label_stream's per frame
        assert [online.lagged_label(lag / 30.0, now=t + 1) for t in range(len(pos))] == got[lag]
        if lag:
            out = label_stream(fast, pos, test[0].skeleton, window=30, hop=5, live_window=live_window, live_hop=1,
                               live_lag=lag / 30.0)
            assert out["lagged_labels"] == got[lag][lag:] + [None] * lag
            # the recognizer keeps them as the frames come: with live_memory, no window's scores are asked late
            kept = OnlineRecognizer(fast, test[0].skeleton, window=30, hop=5, live_window=live_window, live_hop=1,
                                    live_lag=lag / 30.0, **({"live_memory": 50} if lag < 40 else {}))
            kept.extend(pos[:200])
            assert kept.lagged_labels() == got[lag][lag:200] + [None] * lag
            kept.extend(pos[200:])
            assert kept.lagged_labels() == out["lagged_labels"]
        else:
            assert "lagged_labels" not in label_stream(fast, pos, test[0].skeleton, window=30, hop=5)
            with pytest.raises(ValueError, match="lagged_labels.. needs an OnlineRecognizer with live_lag > 0"):
                online.lagged_labels()
    with pytest.raises(ConfigError, match="stream.live_lag.: must be a number of seconds >= 0"):
        online.lagged_label(-0.1)
    short = OnlineRecognizer(fast, test[0].skeleton, window=30, hop=5, live_window=live_window, live_hop=1, live_memory=50)
    hop = 1 if live_window else 5
    most = 48 * hop  # the longest lag whose live windows are all kept, the last unaligned one too
    assert short.lag_frames(0.5) == 15 and short.lag_frames(most / 30.0) == most
    with pytest.raises(ConfigError, match="stream.live_lag"):
        short.lag_frames((most + 1) / 30.0)
    for frames in (pos, pos[:-3]):  # aligned or not: finish() adds an unaligned last window
        a = OnlineRecognizer(fast, test[0].skeleton, window=30, hop=5, live_window=live_window, live_hop=1, live_memory=50)
        b = OnlineRecognizer(fast, test[0].skeleton, window=30, hop=5, live_window=live_window, live_hop=1, live_memory=None)
        seq_a, seq_b = [], []
        for fr in frames:
            a.push(fr)
            b.push(fr)
            seq_a.append(a.lagged_label(most / 30.0))
            seq_b.append(b.lagged_label(most / 30.0))
        a.finish()
        b.finish()
        assert seq_a == seq_b and a.lagged_label(most / 30.0) == b.lagged_label(most / 30.0)
    with pytest.raises(ConfigError, match=r"stream.live_lag.: 10.0 s is 300 frames; the scores of the last 50 live windows"):
        short.lag_frames(10.0)


def test_online_recognizer_rejects_frames_of_another_shape(trained):
    from haul.stream import OnlineRecognizer

    rec, test = trained
    online = OnlineRecognizer(FastRecognizer.from_recognizer(rec), test[0].skeleton, window=10, hop=5)
    online.push(test[0].positions[0])
    with pytest.raises(ValueError, match="frame 1 has shape .*is \\(20, 3\\)"):
        online.push(test[0].positions[0][:-1])
    with pytest.raises(ConfigError, match="stream.hop"):
        OnlineRecognizer(online.fast, test[0].skeleton, window=10, hop=0)
    online.finish()
    with pytest.raises(RuntimeError, match="after finish"):
        online.push(test[0].positions[1])


def _y_up(pos):
    """Frames in haul's z-up frame as a Kinect gives them (camera space, y up): the inverse of
    ``kinect_to_canonical``."""
    from haul.data.sources.kinect import kinect_to_canonical

    raw = np.stack([pos[..., 0], pos[..., 2], -pos[..., 1]], -1)
    np.testing.assert_allclose(kinect_to_canonical(raw), pos, atol=1e-6)
    return raw


def test_stdin_frames_are_parsed_or_refused_with_the_line():
    from haul.errors import DataFormatError
    from haul.tasks.stream import stdin_frames

    good = ["# x y z per joint\n", "1 2 3 4 5 6\n", "\n", "0.5, -1, 2e-3, 4,5,6\n", "nan 0 0 0 0 0\n"]
    frames = list(stdin_frames(good, 2, up="z"))
    assert len(frames) == 3 and frames[0].shape == (2, 3)
    np.testing.assert_array_equal(frames[1], [[0.5, -1, 2e-3], [4, 5, 6]])
    assert np.isnan(frames[2][0, 0])  # an untracked frame is kept, for the recognizer to skip
    # the default: a Kinect's camera space, y up, turned into haul's z-up frame as the sources do
    up = list(stdin_frames(good, 2))
    np.testing.assert_array_equal(up[1], [[0.5, -2e-3, -1], [4, -6, 5]])
    np.testing.assert_array_equal(_y_up(up[1]), frames[1])
    for line, what in (("1 2 3 4 5", "5 numbers; expected 6"), ("1 2 3 4 5 x", "'x' is not a number"),
                       ("1 2 3 4 5 inf", "infinite or beyond 10 m"),
                       ("1 2 3 4 5 1_0", "'1_0' is not a number"), ("1 2 3 4 5 \u0663", "is not a number"), ("1 2 3 4 5 -1e3", "infinite or beyond 10 m")):
        with pytest.raises(DataFormatError, match=f"<stdin>:3: .*{what}"):
            list(stdin_frames(["1 2 3 4 5 6", "# c", line], 2))
    with pytest.raises(ConfigError, match="stream.up"):
        list(stdin_frames(good, 2, up="x"))


def test_stdin_frames_skip_bad_lines_when_told_and_a_skipped_line_changes_nothing():
    from haul.errors import DataFormatError
    from haul.tasks.stream import stdin_frames

    seen = []
    lines = ["0.0 1 2 3\n", "0.1 1 2\n", "0.05 1 2 3\n", "0.2 1 2 x\n", "0.1 4 5 6\n", "0.3 9 9 inf\n", "0.4 7 8 9\n"]
    got = list(stdin_frames(lines, 1, up="z", timestamps=True, on_bad=seen.append))
    # the line of 0.05 s is after the last good line's time (0 s): the bad line of 0.1 s before it does not count
    assert [t for t, _ in got] == [0.0, 0.05, 0.1, 0.4]
    np.testing.assert_array_equal(got[2][1], [[4, 5, 6]])
    assert [(e.line, type(e)) for e in seen] == [(2, DataFormatError), (4, DataFormatError), (6, DataFormatError)]

    def stop(exc):
        raise RuntimeError(exc.line)

    with pytest.raises(RuntimeError, match="2"):
        list(stdin_frames(lines, 1, up="z", timestamps=True, on_bad=stop))


def test_stdin_frames_follow_on_after_the_sensors_clock_restarts():
    from haul.tasks.stream import stdin_frames

    lines = ["10.0 1 2 3\n", "10.1 1 2 3\n", "10.05 1 2 3\n", "0.5 1 2 3\n", "0.6 1 2 3\n", "0.4 1 2 3\n", "0.7 1 2 3\n"]
    bad, seen = [], []
    got = list(stdin_frames(lines, 1, up="z", timestamps=True, on_bad=bad.append, restart=1.0,
                            on_restart=lambda *a: seen.append(a)))
    # 10.05 is a step back of less than a second: a bad line; 0.5 is the clock restarting, one step (0.1 s) after 10.1
    np.testing.assert_allclose([t for t, _ in got], [10.0, 10.1, 10.2, 10.3, 10.4])
    assert [e.line for e in bad] == [3, 6] and seen == [(4, 10.1, 0.5)]
    # without restart, every line of the restarted clock is bad
    bad.clear()
    assert [t for t, _ in stdin_frames(lines, 1, up="z", timestamps=True, on_bad=bad.append)] == [10.0, 10.1]
    assert [e.line for e in bad] == [3, 4, 5, 6, 7]
    # a time far ahead is followed on too, with max_pause
    ahead = ["1.0 1 2 3\n", "1.1 1 2 3\n", "5000 1 2 3\n", "5000.2 1 2 3\n", "1.3 1 2 3\n"]
    seen.clear()
    got = list(stdin_frames(ahead, 1, up="z", timestamps=True, restart=1.0, max_pause=600, on_restart=lambda *a: seen.append(a)))
    np.testing.assert_allclose([t for t, _ in got], [1.0, 1.1, 1.2, 1.4, 1.6])  # one step (the last, 0.2 s) on
    np.testing.assert_allclose(seen, [(3, 1.1, 5000.0), (5, 1.4, 1.3 + 1.2 - 5000)])  # times on the clock until then
    # with bodies: each body's times follow on too
    two = ["5.0 1 1 2 3\n", "5.0 2 1 2 3\n", "5.1 1 1 2 3\n", "5.1 2 1 2 3\n", "0.0 1 1 2 3\n", "0.0 2 1 2 3\n", "0.1 2 1 2 3\n"]
    got = list(stdin_frames(two, 1, up="z", timestamps=True, bodies=True, restart=1.0))
    np.testing.assert_allclose([t for t, _, _ in got], [5.0, 5.0, 5.1, 5.1, 5.2, 5.2, 5.3])
    assert [b for _, b, _ in got] == ["1", "2", "1", "2", "1", "2", "2"]


def test_clock_follower_follows_a_restart_and_a_jump_on_and_a_placed_time_changes_nothing():
    from haul.stream import ClockFollower

    c = ClockFollower(restart=1.0, max_pause=600.0)
    got = []
    for t in (10.0, 10.1, 0.0, 0.1, 9000.0, 9000.1):
        placed, jumped = c.place(t)
        assert c.place(t) == (placed, jumped)  # placing twice changes nothing
        c.commit(t, placed, jumped)
        got.append(placed)
    np.testing.assert_allclose(got, [10.0, 10.1, 10.2, 10.3, 10.4, 10.5])
    np.testing.assert_allclose(c.jumps, [(10.1, 0.0), (10.3, 9000.0 + 10.2)])  # the jump's time on the clock until then
    assert c.place(10.45 - c.shift) == (pytest.approx(10.45), False)  # a small step back: not a jump (refused later)
    loose = ClockFollower(restart=None, max_pause=None)
    assert loose.place(5.0) == (5.0, False)
    loose.commit(5.0, 5.0, False)
    assert loose.place(-100.0) == (-100.0, False) and loose.place(1e6) == (1e6, False)
    for key, kw in (("stream.clock_restart", {"restart": 0}), ("stream.max_pause", {"max_pause": -1})):
        with pytest.raises(ConfigError, match=key):
            ClockFollower(**kw)


def test_the_library_follows_a_restart_or_a_jump_of_the_sensors_clock_on_as_the_app_does(trained):
    from haul.stream import MultiBodyRecognizer, OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    pos = np.concatenate([r.positions for r in test[:3]]).astype(np.float64)
    n = len(pos)
    even = np.arange(n) * 0.03125  # a 32 fps sensor: times exact in binary, so that following on is exact too
    jumped = even.copy()
    jumped[100:] += 86400.0 - even[100]  # a corrupted clock a day ahead from frame 100
    jumped[200:] += 5.0 - jumped[200]  # then unplugged: the clock starts again at 5 s
    kw = dict(window=30, hop=5, live_lag=0.5)
    ref = OnlineRecognizer(fast, test[0].skeleton, **kw)
    online = OnlineRecognizer(fast, test[0].skeleton, **kw)
    for f, t, u in zip(pos, even, jumped):
        ref.push(f, t)
        online.push(f, u)
    ref.finish()
    online.finish()
    # followed on one step after the last time: the same frames, windows and labels as the clock that never jumped
    assert online.n_frames == ref.n_frames == int((n - 1) * 0.03125 * 30) + 1 and online.frame_labels() == ref.frame_labels()
    assert [w["label"] for w in online.live_windows] == [w["label"] for w in ref.live_windows]
    assert online.lagged_labels() == ref.lagged_labels()
    np.testing.assert_array_equal(online.frame_times(), ref.frame_times())
    # each jump: the last time before it, and its own time on the clock until then (the first jump's shift added)
    assert online.clock_jumps == [(even[99], 86400.0), (even[199], 5.0 + even[100] - 86400.0)] and ref.clock_jumps == []
    g = ref.frame_times()  # and on the sensor's own clock: as it gave them, from each jump on
    np.testing.assert_allclose(online.frame_times(sensor=True), np.where(
        g < even[100], g, np.where(g < even[200], g - even[100] + 86400.0, g - even[200] + 5.0)), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ref.frame_times(sensor=True), g)
    # as label_stream: the labels of the app's file path
    out = label_stream(fast, pos, test[0].skeleton, times=jumped, **kw)
    assert out["frame_labels"] == ref.frame_labels()
    # without following: a time going back is refused, and one far ahead is a pause
    strict = OnlineRecognizer(fast, test[0].skeleton, window=30, hop=5, clock_restart=None, max_pause=None)
    for f, u in zip(pos[:101], list(even[:100]) + [even[99] + 100.0]):
        strict.push(f, u)
    assert strict.n_frames > 100 * 30 and strict.clock_jumps == []  # 100 s of untracked frames
    with pytest.raises(ValueError, match="is not after the previous frame's"):
        strict.push(pos[101], 5.0)
    # two people: the clock is one for both, followed on for both at once
    multi = MultiBodyRecognizer(fast, test[0].skeleton, window=30, hop=5, expire=None)
    for f, u in zip(pos, jumped):
        multi.push(7, f, u)
        multi.push(8, f, u)
    multi.finish()
    assert list(multi.bodies) == ["7", "8"] and multi.follower.jumps == online.follower.jumps
    assert multi.bodies["7"].frame_labels() == ref.frame_labels() == multi.bodies["8"].frame_labels()
    # a body not seen for longer than max_pause has left (with expire None): seen again, it is a new body
    late = MultiBodyRecognizer(fast, test[0].skeleton, window=30, hop=5, expire=None, max_pause=60.0)
    for k in range(60):
        late.push(1, pos[k], k / 30)
        late.push(2, pos[k], k / 30)
    for k in range(60, 2000, 3):  # body 2 alone for a minute and more (no jump of the clock: a step of 0.1 s)
        late.push(2, pos[k % n], k / 30)
    late.push(1, pos[0], 2000 / 30)
    late.finish()
    assert list(late.bodies) == ["1", "2", "1#2"] and late.bodies["1"].n_frames == 60 and late.follower.jumps == []


def test_bad_lines_of_a_live_session_are_skipped_or_end_it_as_configured(trained, tmp_path, monkeypatch, capsys):
    from haul.model_io import save_model

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    good = [" ".join(f"{v:.5f}" for v in f.reshape(-1)) + "\n" for f in test[0].positions[:80]]
    args = ["task=stream", f"model={tmp_path / 'model.pt'}", "input=-", "stream.up=z"]
    fast = FastRecognizer.from_recognizer(rec)

    def session(name, lines, *more):
        p = _stdin_run(args + list(more) + [f"hydra.run.dir={tmp_path / name}"], "".join(lines), tmp_path, monkeypatch,
                       capsys)
        assert p.returncode == 0, p.stderr
        m = json.loads((tmp_path / name / "metrics.json").read_text())
        return p, m, [r.split(",")[1] for r in (tmp_path / name / "frame_labels.csv").read_text().splitlines()[1:]]

    def labels(n):
        return label_stream(fast, test[0].positions[:n], test[0].skeleton, window=30, hop=5)["frame_labels"]

    # skip (the default): 12 bad lines, the first ten shown, every one counted, the frames all labelled
    noisy = good[:40] + ["1 2 3\n"] * 12 + good[40:]
    p, m, got = session("skip", noisy)
    shown = [ln for ln in p.stderr.splitlines() if "the line is skipped" in ln]
    assert len(shown) == 10 and "further bad lines are counted" in shown[-1] and "<stdin>:41:" in shown[0]
    assert (m["bad_lines"], m["frames"], m["ended_by"]) == (12, 80, "end of input") and got == labels(80)
    assert m["live_input"] == "live_input.txt" and (tmp_path / "skip" / "live_input.txt").read_text().endswith("".join(noisy))
    assert m["live_input_syncs"] >= 1  # at its end at least
    # stop: the session ends at the first bad line, the frames before it kept and labelled as a whole run
    p, m, got = session("stop", noisy, "stream.bad_lines=stop")
    assert m["frames"] == 40 and got == labels(40) and m["ended_by"].startswith("bad input: a bad line, the last <stdin>:41:")
    # stream.max_bad_lines in a row end it as stop does (a bridge gone wrong); fewer in a row do not
    p, m, got = session("row", noisy, "stream.max_bad_lines=12")
    assert m["frames"] == 40 and m["ended_by"].startswith("bad input: 12 bad lines in a row, the last <stdin>:52:")
    p, m, got = session("apart", good[:40] + ["1 2 3\n"] * 11 + good[40:50] + ["x\n"] * 11 + good[50:],
                        "stream.max_bad_lines=12", "stream.journal=false")
    assert (m["frames"], m["bad_lines"], m["live_input"] if "live_input" in m else None) == (80, 22, None)
    assert not (tmp_path / "apart" / "live_input.txt").exists()
    # with times: a sensor whose clock restarts goes on (stream.clock_restart), or its lines are bad lines (null)
    timed = [f"{k / 30:.4f} {ln}" for k, ln in enumerate(good[:50])] + [f"{k / 30:.4f} {ln}" for k, ln in enumerate(good[50:])]
    _, once, never = session("continued", [f"{k / 30:.4f} {ln}" for k, ln in enumerate(good)], "stream.timestamps=true")
    p, m, got = session("restart", timed, "stream.timestamps=true")
    assert m["clock_jumps"] == [51] and m["bad_lines"] == 0 and m["frames"] == once["frames"] and once["clock_jumps"] == []
    assert "<stdin>:51: the time went back from 1.6333 s to 0 s: taken as the sensor's clock restarting" in p.stderr
    # on the continued clock, as if it had never restarted: the same frames, times and labels; sensor_time: its own clock
    rows, cont = ([r.split(",") for r in (tmp_path / d / "frame_labels.csv").read_text().splitlines()] for d in ("restart", "continued"))
    assert rows[0] == cont[0] == ["frame", "time", "sensor_time", "label"] and len(rows) == len(cont)
    assert [r[:2] + r[3:] for r in rows] == [r[:2] + r[3:] for r in cont] and all(r[1] == r[2] for r in cont[1:])
    np.testing.assert_allclose([float(r[2]) for r in rows[1:]], [k / 30 if k < 50 else (k - 50) / 30 for k in range(len(rows) - 1)],
                               atol=2e-3)
    p, m, got = session("norestart", timed, "stream.timestamps=true", "stream.clock_restart=null")
    assert (m["clock_jumps"], m["bad_lines"]) == ([], 30) and m["ended_by"].startswith("bad input")
    # one time far ahead (a corrupted digit): two jumps, followed on, not a day of untracked frames to fill
    glitch = timed[:50] + [f"86400.0 {good[50]}"] + [f"{(k + 51) / 30:.4f} {ln}" for k, ln in enumerate(good[51:])]
    p, m, got = session("glitch", glitch, "stream.timestamps=true")
    assert m["clock_jumps"] == [51, 52] and m["frames"] == once["frames"] and got == never
    assert "<stdin>:51: the time jumped ahead from 1.6333 s to 86400 s: taken as the clock jumping" in p.stderr
    p, m, got = session("pause", timed[:50] + [f"{k / 30 + 30:.4f} {ln}" for k, ln in enumerate(good[50:])],
                        "stream.timestamps=true")  # half a minute without a line: a pause, filled with untracked frames
    assert m["clock_jumps"] == [] and m["untracked_frames"] > 25 * 30 and m["frames"] > once["frames"] + 25 * 30
    for key, value in (("stream.bad_lines", "ignore"), ("stream.max_bad_lines", "0"), ("stream.clock_restart", "0"),
                       ("stream.max_pause", "-1"), ("stream.journal_sync", "0")):
        p = _stdin_run(args + [f"{key}={value}", f"hydra.run.dir={tmp_path / 'refused'}"], "".join(good), tmp_path,
                       monkeypatch, capsys)
        assert p.returncode == 2 and key in p.stderr and not (tmp_path / "refused").exists()


def test_a_failed_session_is_kept_and_an_interrupted_recovery_drops_only_itself(trained, tmp_path, monkeypatch, capsys):
    import signal

    from haul.io import JOURNAL
    from haul.model_io import save_model
    from haul.stream import OnlineRecognizer

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    good = "".join(" ".join(f"{v:.5f}" for v in f.reshape(-1)) + "\n" for f in test[0].positions[:50])
    args = ["task=stream", f"model={tmp_path / 'model.pt'}", "input=-", "stream.up=z"]
    push = OnlineRecognizer.push

    def failing(self, *a, **k):  # a crash inside haul at the 31st frame
        if self.n_frames == 30:
            raise RuntimeError("a bug")
        return push(self, *a, **k)

    monkeypatch.setattr(OnlineRecognizer, "push", failing)
    with pytest.raises(RuntimeError, match="a bug"):
        _stdin_run(args + [f"hydra.run.dir={tmp_path / 'run'}"], good, tmp_path, monkeypatch, capsys)
    assert "the session's 30 frames read are kept: python -m haul task=stream stream.recover=" in capsys.readouterr().err
    kept = list((tmp_path / ".run.haul").glob(f"run-*/{JOURNAL}"))
    assert len(kept) == 1 and kept[0].read_text().endswith("".join(good.splitlines(True)[:30]))

    def interrupted(self, *a, **k):  # Ctrl-C while the kept session is labelled again
        if self.n_frames == 10:
            os.kill(os.getpid(), signal.SIGINT)
        return push(self, *a, **k)

    monkeypatch.setattr(OnlineRecognizer, "push", interrupted)
    recover = ["task=stream", f"stream.recover={tmp_path / 'run'}"]
    p = _stdin_run(recover + [f"hydra.run.dir={tmp_path / 'rec'}"], "", tmp_path, monkeypatch, capsys)
    assert p.returncode == 130 and "nothing of this run was kept" in p.stderr and kept[0].is_file()
    assert not os.path.lexists(tmp_path / "rec")
    monkeypatch.setattr(OnlineRecognizer, "push", push)
    p = _stdin_run(recover + [f"hydra.run.dir={tmp_path / 'rec'}"], "", tmp_path, monkeypatch, capsys)
    assert p.returncode == 0, p.stderr
    assert json.loads((tmp_path / "rec" / "metrics.json").read_text())["frames"] == 30 and not kept[0].exists()


def test_the_journal_is_synced_by_a_thread_of_its_own_every_so_often_and_at_its_end(tmp_path, monkeypatch):
    import threading
    import time

    from haul.tasks import live_journal
    from haul.tasks.live_journal import Journal

    synced, fsync = [], os.fsync

    def recording(fd):
        synced.append((fd, threading.current_thread().name))
        return fsync(fd)

    monkeypatch.setattr(live_journal.os, "fsync", recording)
    lines = [f"{k} 1 2 3\n" for k in range(40)]
    j = Journal(lines, tmp_path / "x.journal", "# h\n", print, sync=0.02)
    for k, _ in enumerate(j):
        j.commit()
        time.sleep(0.005)
    time.sleep(0.1)  # the last lines synced too
    assert j.syncs >= 3 and any(name == "haul-journal-sync" for _, name in synced) and j._synced == j._written
    n = len(synced)
    time.sleep(0.1)  # nothing new written: nothing synced
    assert len(synced) == n
    assert j.finish() == tmp_path / "live_input.txt" and not any(t.name == "haul-journal-sync" for t in threading.enumerate())
    assert (tmp_path / "live_input.txt").read_text() == "# h\n" + "".join(lines)
    synced.clear()
    quiet = Journal(lines, tmp_path / "y.journal", "# h\n", print)  # sync None: never
    for _ in quiet:
        quiet.commit()
    quiet.finish()
    assert synced == [] and quiet.syncs == 0


def test_a_journal_that_cannot_be_written_warns_once_and_the_session_goes_on(trained, tmp_path, monkeypatch, capsys):
    import errno

    from haul.model_io import save_model
    from haul.tasks import live_journal

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    good = "".join(" ".join(f"{v:.5f}" for v in f.reshape(-1)) + "\n" for f in test[0].positions[:60])
    write, calls = os.write, []

    def full(fd, data):  # the disk fills up at the 20th frame
        calls.append(fd)
        if len(calls) >= 20:
            raise OSError(errno.ENOSPC, "No space left on device")
        return write(fd, data)

    monkeypatch.setattr(live_journal.os, "write", full)
    p = _stdin_run(["task=stream", f"model={tmp_path / 'model.pt'}", "input=-", "stream.up=z",
                    f"hydra.run.dir={tmp_path / 'run'}"], good, tmp_path, monkeypatch, capsys)
    assert p.returncode == 0, p.stderr
    warned = [ln for ln in p.stderr.splitlines() if "cannot write the session's input" in ln]
    assert len(warned) == 1 and "No space left on device" in warned[0] and "a crash now loses it" in warned[0]
    assert len(calls) == 20  # not tried again
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["frames"] == 60 and m["live_input"] is None and "No space left" in m["live_input_error"]
    assert m["live_input_syncs"] == 0  # stopped before a second had passed
    assert not (tmp_path / "run" / "live_input.txt").exists() and not list(tmp_path.glob(".run.haul/run-*/*.journal"))


def _png_size(path):
    """(width, height) of a PNG file, from its header."""
    head = Path(path).read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def _with_gaps(pos, gaps):
    """A copy of ``pos`` with the frames of ``gaps`` ([(start, stop, value)]) untracked."""
    out = np.array(pos, np.float64)
    for a, b, v in gaps:
        out[a:b] = v
    return out


def test_online_recognizer_labels_untracked_frames_and_fills_short_gaps(trained):
    from haul.data.gaps import fill_gaps, frame_validity
    from haul.stream import UNTRACKED, OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    pos = np.concatenate([r.positions for r in test])
    W, H, sk = 30, 5, test[0].skeleton
    # a short gap of zeros (filled), a NaN frame (filled) and a long gap of zeros (the person left)
    lost = _with_gaps(pos, [(100, 104, 0.0), (150, 151, np.nan), (200, 200 + 2 * W, 0.0)])
    valid = frame_validity(lost)
    assert (~valid).sum() == 4 + 1 + 2 * W
    got = OnlineRecognizer(fast, sk, window=W, hop=H).extend(lost)
    partly = 0
    for w in got:
        a, b = w["start"], w["end"]
        assert w["tracked"] == int(valid[a:b].sum())
        seg, _ = fill_gaps(lost[a:b], valid[a:b], 10)  # what the window is labelled from
        if len(seg) < W / 2:
            assert w["label"] == UNTRACKED and w["scores"] is None
            continue
        assert np.isfinite(w["scores"]).all()
        np.testing.assert_allclose(w["scores"], fast.score_positions(seg, sk), rtol=1e-5, atol=1e-5)
        partly += not valid[a:b].all()
    assert partly >= 10  # windows with a gap, labelled from their filled frames
    inside = [w for w in got if w["start"] >= 200 and w["end"] <= 200 + 2 * W]
    assert inside and all(w["label"] == UNTRACKED and w["tracked"] == 0 for w in inside)
    # with smoothing: nothing before the first gap changes, and the scores from before the long
    # gap do not smooth the windows after it
    ref = OnlineRecognizer(fast, sk, window=W, hop=H, smooth=3).extend(pos)
    online = OnlineRecognizer(fast, sk, window=W, hop=H, smooth=3)
    got3 = online.extend(lost)
    before = [i for i, w in enumerate(got3) if w["end"] <= 100]
    assert before and [got3[i]["label"] for i in before] == [ref[i]["label"] for i in before]
    first = next(i for i, w in enumerate(got3) if w["start"] >= 200 and w["scores"] is not None)
    assert got3[first - 1]["scores"] is None
    np.testing.assert_allclose(got3[first]["scores"], got[first]["scores"], rtol=1e-6)  # its own window alone
    labels = online.frame_labels()
    assert [labels[t] for t in (100, 103, 150, 200, 200 + 2 * W - 1)] == [UNTRACKED] * 5
    assert UNTRACKED not in (labels[99], labels[104], labels[200 + 2 * W])
    with pytest.raises(ConfigError, match="stream.min_tracked"):
        OnlineRecognizer(fast, sk, window=W, hop=H, min_tracked=0)


def test_online_recognizer_resamples_a_faster_stream_to_the_models_rate(trained):
    from haul.data.resample import resample_even
    from haul.stream import OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    assert fast.fps == 30.0  # the synthetic recordings' rate
    pos = np.concatenate([r.positions for r in test]).astype(np.float64)
    fast2 = resample_even(np.arange(len(pos), dtype=np.float64), pos, 0.5)  # the same motion at 60 fps
    W, H = 30, 5
    ref = OnlineRecognizer(fast, test[0].skeleton, window=W, hop=H).extend(pos)
    # window and hop count the model's frames: at 60 fps they are 2 W - 1 and 2 H of the stream's
    # frames, the span of the W frames of a 30 fps window; resampled, they are those frames
    online = OnlineRecognizer(fast, test[0].skeleton, window=W, hop=H, fps=60.0)
    assert online.rate == 0.5 and (online.window, online.hop) == (2 * W - 1, 2 * H)
    got = online.extend(fast2)
    assert [w["label"] for w in got] == [w["label"] for w in ref]
    np.testing.assert_allclose(np.array([w["scores"] for w in got]), np.array([w["scores"] for w in ref]),
                               rtol=1e-5, atol=1e-5)
    naive = OnlineRecognizer(fast, test[0].skeleton, window=2 * W - 1, hop=2 * H).extend(fast2)  # rate not given
    assert not np.allclose(np.array([w["scores"] for w in naive]), np.array([w["scores"] for w in ref]), atol=1e-3)
    same = OnlineRecognizer(fast, test[0].skeleton, window=W, hop=H, fps=30.0)
    assert same.rate == 1.0 and (same.window, same.hop) == (W, H)
    slow = OnlineRecognizer(fast, test[0].skeleton, window=W, hop=H, fps=15.0)  # 2 s at 15 fps: 15 frames
    assert (slow.window, slow.hop) == (round((W - 1) / 2) + 1, round(H / 2))
    with pytest.raises(ConfigError, match="stream.fps"):
        OnlineRecognizer(fast, test[0].skeleton, window=W, hop=H, fps=0.0)
    fast.fps = None  # a model file from before the rate was kept: no resampling
    assert OnlineRecognizer(fast, test[0].skeleton, window=W, hop=H, fps=60.0).rate == 1.0


def test_model_file_keeps_the_training_frame_rate(trained, tmp_path):
    from haul.model_io import save_model
    from haul.tasks.stream import load_fast

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    fast, skeleton = load_fast(tmp_path / "model.pt", get_registries())
    assert fast.fps == 30.0 and skeleton == test[0].skeleton
    plain = FastRecognizer.from_recognizer(rec).to_plain()
    del plain["fps"]  # as in a file written before
    assert FastRecognizer.from_plain(plain, get_registries()).fps is None


def _stdin_run(args, data, tmp_path, monkeypatch, capsys):
    """``haul ARGS`` in this process with ``data`` (str, or bytes) on standard input: what
    ``subprocess.run(..., input=data, capture_output=True)`` gives (``returncode``, ``stdout``,
    ``stderr``; stderr as bytes for bytes in).  The console itself (a real pipe) is the first run
    of the test below."""
    from types import SimpleNamespace

    from tests.test_validate import call_app

    capsys.readouterr()
    code = call_app(args, tmp_path, monkeypatch, stdin=data.encode() if isinstance(data, str) else data)
    out = capsys.readouterr()
    return SimpleNamespace(returncode=code, stdout=out.out, stderr=out.err if isinstance(data, str) else out.err.encode())


def test_status_format_draws_each_bodys_label_on_screen_and_for_how_long_in_one_line(trained, tmp_path, monkeypatch,
                                                                                     capsys):
    """``stream.format=status``: one line, drawn again in place when it changes, of each body's
    label on screen and how long it has been on screen; a file input refuses it in one line."""
    import io

    from haul.model_io import save_model
    from haul.skeleton.models import MODELS
    from haul.tasks.stream import StatusLine

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    a = np.concatenate([r.positions for r in test[:3]]).astype(np.float64)
    b = np.concatenate([r.positions for r in test[3:5]]).astype(np.float64)
    text = "".join(f"{who} " + " ".join(f"{v:.5f}" for v in f.reshape(-1)) + "\n"
                   for k in range(max(len(a), len(b))) for who, p in ((1, a), (2, b)) if k < len(p) for f in [_y_up(p[k])])
    run = tmp_path / "run"
    p = _stdin_run(["task=stream", f"model={tmp_path / 'model.pt'}", "input=-", "stream.bodies=true", "stream.format=status",
                    f"hydra.run.dir={run}"], text, tmp_path, monkeypatch, capsys)
    assert p.returncode == 0, p.stderr
    out = p.stdout.split("results in")[0] if "results in" in p.stdout else p.stdout
    drawn = [d.rstrip() for d in out.split("\r") if d.strip()]
    assert out.count("\n") >= 1 and out.rstrip("\n").count("\n") <= 1 and len(drawn) > 10  # one line, drawn again
    assert len(set(drawn)) == len(drawn)  # only when it changes
    live = json.loads((run / "stream.json").read_text())["live_windows"]

    def now(body):  # the last label of the body and the span since the first live window of its last run
        mine = [w for w in live if w["body"] == body]
        k = len(mine) - 1
        while k and mine[k - 1]["label"] == mine[-1]["label"]:
            k -= 1
        return f"{body}: {mine[-1]['label']} {(mine[-1]['end'] - mine[k]['end']) / 30.0:.1f} s"

    assert drawn[-1].split("\n")[0] == f"{now('1')} | {now('2')}"
    screen = io.StringIO()
    line = StatusLine(screen, fps=10.0)
    line.update(None, "squat", 20)
    line.draw()
    line.update(None, "squat", 25)
    line.draw()
    line.update(None, "kick_front", 26)
    line.draw()
    line.close()  # a warning's line comes next, and the status goes on below it
    line.update(None, "kick_front", 36)
    line.draw()
    line.close()
    line.close()
    assert screen.getvalue() == "\rsquat 0.0 s\rsquat 0.5 s\rkick_front 0.0 s\n\rkick_front 1.0 s\n"
    screen = io.StringIO()  # two bodies; one leaves (stream.body_timeout): off the line
    line = StatusLine(screen, fps=10.0)
    line.update("1", "squat", 20)
    line.update("2", "kick_front", 20)
    line.draw()
    line.update("1", "squat", 30, left=True)
    line.update("2", "kick_front", 30)
    line.draw()
    line.close()
    assert screen.getvalue() == "\r1: squat 0.0 s | 2: kick_front 0.0 s\r2: kick_front 1.0 s" + " " * 17 + "\n"
    inp = tmp_path / "squat__4__1.csv"
    joints = MODELS[test[0].skeleton].joints
    np.savetxt(inp, a.reshape(len(a), -1), delimiter=",", comments="", fmt="%.5f",
               header=",".join(f"{j}_{x}" for j in joints for x in "xyz"))
    bad = _stdin_run(["task=stream", "+dataset=csv", f"model={tmp_path / 'model.pt'}", f"input={inp}",
                      "stream.format=status", f"hydra.run.dir={tmp_path / 'bad'}"], "", tmp_path, monkeypatch, capsys)
    assert bad.returncode == 2 and "status is the line of a live session" in bad.stderr


def test_stream_task_labels_frames_from_standard_input(trained, tmp_path, monkeypatch, capsys):
    import subprocess
    import sys

    def run_in(argv, input, **_):  # the later runs in this process (a subprocess each took 5 s)
        return _stdin_run(argv[3:], input, tmp_path, monkeypatch, capsys)

    from haul.model_io import save_model

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    pos = np.concatenate([r.positions for r in test[:4]])
    text = "".join(" ".join(f"{v:.5f}" for v in f.reshape(-1)) + "\n" for f in _y_up(pos))  # as a Kinect gives them
    run = tmp_path / "run"
    args = [sys.executable, "-m", "haul", "task=stream", f"model={tmp_path / 'model.pt'}", "input=-",
            "stream.window=30", "stream.hop=10", f"hydra.run.dir={run}"]
    p = subprocess.run(args, input=text, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    shown = [ln.split() for ln in p.stdout.splitlines() if ln and ln[0].isdigit()]
    ref = label_stream(FastRecognizer.from_recognizer(rec), pos, test[0].skeleton, window=30, hop=10)
    # printed: the live windows (stream.live_window 20, live_hop 1, at the model's 30 fps), one per frame from the 20th
    assert [(w["start"], w["end"]) for w in ref["live_windows"]] == [(k, k + 20) for k in range(len(pos) - 19)]
    assert [(int(a), int(b), c) for a, b, c, _ in shown] == [(w["start"], w["end"], w["label"]) for w in ref["live_windows"]]
    lines = (run / "frame_labels.csv").read_text().splitlines()
    assert lines[1:] == [f"{i},{l}" for i, l in enumerate(ref["frame_labels"])]  # of the 30-frame windows
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["frames"] == len(pos) and metrics["fps"] == 30.0 and metrics["untracked_frames"] == 0
    assert metrics["windows"] == len(ref["windows"]) and metrics["live_windows"] == len(ref["live_windows"])
    assert [w["label"] for w in json.loads((run / "stream.json").read_text())["live_windows"]] == \
        [w["label"] for w in ref["live_windows"]]
    # stream.live_window=null: the frame labels' windows are printed
    nrun = tmp_path / "nrun"
    p = run_in(args[:-1] + ["stream.live_window=null", f"hydra.run.dir={nrun}"], input=text)
    assert p.returncode == 0, p.stderr
    assert [tuple(ln.split()[:3]) for ln in p.stdout.splitlines() if ln and ln[0].isdigit()] == \
        [(str(w["start"]), str(w["end"]), w["label"]) for w in ref["windows"]]
    assert (nrun / "frame_labels.csv").read_text() == (run / "frame_labels.csv").read_text()
    # frames already in haul's frame, with stream.up=z: the same labels
    zrun = tmp_path / "zrun"
    ztext = "".join(" ".join(f"{v:.5f}" for v in f.reshape(-1)) + "\n" for f in pos)
    p = run_in(args[:-1] + ["stream.up=z", f"hydra.run.dir={zrun}"], input=ztext, cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert (zrun / "frame_labels.csv").read_text() == (run / "frame_labels.csv").read_text()
    # the same motion from an Azure Kinect: 32 joints, millimetres, y down, a confidence per joint
    cam = _relayout(_y_up(pos), "azure_kinect32")
    azure = np.stack([-cam[..., 0], -cam[..., 1], cam[..., 2]], -1)
    arun = tmp_path / "arun"
    p = run_in(args[:-1] + ["stream.skeleton=azure_kinect32", "stream.up=-y", "stream.units=mm",
                                    "stream.columns=4", f"hydra.run.dir={arun}"],
                       input="".join(_lines(azure, np.full(azure.shape[:2], 2.0), scale=1000.0)), cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert (arun / "frame_labels.csv").read_text() == (run / "frame_labels.csv").read_text()
    # with a time on each line, on the model's grid: the same labels, with the times
    trun = tmp_path / "trun"
    ttext = "".join(f"{2 + k / 30:.6f} {ln}" for k, ln in enumerate(text.splitlines(keepends=True)))
    p = run_in(args[:-1] + ["stream.timestamps=true", f"hydra.run.dir={trun}"], input=ttext, cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    timed = [ln.split() for ln in p.stdout.splitlines() if ln and ln[0].isdigit()]
    assert [(int(a), int(b), c) for a, b, c, *_ in timed] == [(w["start"], w["end"], w["label"]) for w in ref["live_windows"]]
    assert [float(t) for t in timed[1][4:]] == [round(2 + 1 / 30, 3), round(2 + 20 / 30, 3)]  # its first and last frame
    trows = (trun / "frame_labels.csv").read_text().splitlines()
    assert trows[0] == "frame,time,sensor_time,label" and [r.split(",")[3] for r in trows[1:]] == ref["frame_labels"]
    assert json.loads((trun / "metrics.json").read_text())["input_fps"] == pytest.approx(30.0, rel=1e-4)
    # two people, their lines interleaved by time, each with its body id: each labelled as if alone
    other = np.concatenate([r.positions for r in test[4:7]])
    kv2 = "72057594037931101"
    olines = [f"{3 + k / 30:.6f} {kv2} " + " ".join(f"{v:.5f}" for v in f.reshape(-1)) for k, f in enumerate(_y_up(other))]
    both = sorted([ln.replace(" ", " 5 ", 1) for ln in ttext.splitlines()] + olines, key=lambda ln: float(ln.split()[0]))
    brun = tmp_path / "brun"
    p = run_in(args[:-1] + ["stream.timestamps=true", "stream.bodies=true", f"hydra.run.dir={brun}"],
                       input="\n".join(both) + "\n", cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    shown = [ln.split() for ln in p.stdout.splitlines() if ln and ln[0].isdigit()]
    oref = label_stream(FastRecognizer.from_recognizer(rec), other, test[0].skeleton, window=30, hop=10,
                        times=3 + np.arange(len(other)) / 30)
    for body, r in (("5", ref), (kv2, oref)):
        assert [(int(a), int(b), c) for bd, a, b, c, *_ in shown if bd == body] == \
            [(w["start"], w["end"], w["label"]) for w in r["live_windows"]]
    brows = (brun / "frame_labels.csv").read_text().splitlines()
    assert brows[0] == "body,frame,time,sensor_time,label"
    assert [r.split(",", 1)[1] for r in brows[1:] if r.startswith("5,")] == trows[1:]
    assert [r.split(",")[4] for r in brows[1:] if r.startswith(kv2 + ",")] == oref["frame_labels"]
    bm = json.loads((brun / "metrics.json").read_text())["bodies"]
    assert list(bm) == ["5", kv2] and bm[kv2]["frames"] == len(other) and bm[kv2]["first_time"] == 3.0
    # the same windows as JSON objects, with their scores, for a program reading the pipe
    p = run_in(args[:-1] + ["stream.timestamps=true", "stream.bodies=true", "stream.format=jsonl", "stream.live_lag=0.5",
                                    f"hydra.run.dir={tmp_path / 'jrun'}"],
                       input="\n".join(both) + "\n", cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    objs = [json.loads(ln) for ln in p.stdout.splitlines() if ln.startswith("{")]
    assert [(o["body"], o["start"], o["end"], o["label"], f"{o['t_start']:.3f}", f"{o['t_end']:.3f}") for o in objs] == \
        [(bd, int(a), int(b), c, t0, t1) for bd, a, b, c, _, t0, t1 in shown]
    assert all(max(o["scores"], key=o["scores"].get) == o["label"] and set(o["scores"]) == set(rec.classes_)
               for o in objs)
    # stream.live_lag: each window also names the frame 0.5 s (15 frames) before its last, as label_stream does
    for body, frames, t0 in (("5", pos, 2.0), (kv2, other, 3.0)):
        lag_ref = label_stream(FastRecognizer.from_recognizer(rec), frames, test[0].skeleton, window=30, hop=10,
                               times=t0 + np.arange(len(frames)) / 30, live_lag=0.5)["lagged_labels"]
        mine = [o for o in objs if o["body"] == body]
        assert [o["lagged_frame"] for o in mine] == [o["end"] - 16 if o["end"] >= 16 else None for o in mine]
        assert [o["lagged_label"] for o in mine] == [lag_ref[o["end"] - 16] for o in mine]
        rows = [r.split(",") for r in (tmp_path / "jrun" / "live_labels.csv").read_text().splitlines()]
        assert rows[0] == ["body", "frame", "time", "sensor_time", "live_label", "lagged_label"]
        assert [r[5] or None for r in rows[1:] if r[0] == body] == lag_ref
    assert _png_size(tmp_path / "jrun" / "timeline.png")[1] == 100 + 80 * 6  # per body: frame labels, live, lagged
    p = run_in(args[:-1] + ["stream.live_lag=0.5", f"hydra.run.dir={tmp_path / 'lrun'}"], input=text)
    assert p.returncode == 0, p.stderr
    lag_ref = label_stream(FastRecognizer.from_recognizer(rec), pos, test[0].skeleton, window=30, hop=10,
                           live_lag=0.5)["lagged_labels"]
    printed = [ln.split() for ln in p.stdout.splitlines() if ln and ln[0].isdigit()]
    assert [ln[4:] for ln in printed] == [[str(w["end"] - 16), lag_ref[w["end"] - 16]] for w in ref["live_windows"]]
    assert [ln[:3] for ln in printed] == [[str(w["start"]), str(w["end"]), w["label"]] for w in ref["live_windows"]]
    rows = [r.split(",") for r in (tmp_path / "lrun" / "live_labels.csv").read_text().splitlines()]
    assert rows[0] == ["frame", "live_label", "lagged_label"] and len(rows) == len(pos) + 1
    assert [r[1] or None for r in rows[1:]] == live_labels(ref["live_windows"], len(pos))
    assert [r[2] or None for r in rows[1:]] == lag_ref
    assert _png_size(tmp_path / "lrun" / "timeline.png")[1] == 100 + 80 * 3  # no truth on standard input
    p = run_in(args[:-1] + ["stream.live_lag=-1", f"hydra.run.dir={tmp_path / 'lbad'}"], input=text)
    err = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(err) == 1 and "stream.live_lag" in err[0] and "got -1" in err[0], p.stderr
    # a bad line after the frames: skipped with a warning naming it, and counted
    bad = tmp_path / "bad"
    p = run_in(args[:-1] + [f"hydra.run.dir={bad}"], input=text.encode() + b"1 2 3\xff\n", cwd=tmp_path,
                       capture_output=True, timeout=600, env={**os.environ, "LC_ALL": "C.UTF-8"})  # not UTF-8
    assert p.returncode == 0, p.stderr
    assert f"<stdin>:{len(pos) + 1}: 3 numbers; expected 60 (x y z of 20 joints); the line is skipped" in p.stderr.decode()
    m = json.loads((bad / "metrics.json").read_text())
    assert (m["bad_lines"], m["frames"], m["ended_by"]) == (1, len(pos), "end of input")
    assert m["first_bad_line"].startswith(f"<stdin>:{len(pos) + 1}: 3 numbers")
    # with stream.bad_lines=error: exit status 2, one line naming it, no run folder published, the frames kept
    bad = tmp_path / "bad_error"
    p = run_in(args[:-1] + ["stream.bad_lines=error", f"hydra.run.dir={bad}"], input=text.encode() + b"1 2 3\xff\n",
               cwd=tmp_path, capture_output=True, timeout=600)
    assert p.returncode == 2, p.stderr
    err = p.stderr.decode().strip().splitlines()[-1]
    assert err.startswith(f"haul: error: <stdin>:{len(pos) + 1}: 3 numbers; expected 60") and \
        f"the session's {len(pos)} frames read are kept: python -m haul task=stream stream.recover={bad}" in err
    assert not os.path.lexists(bad)
    p = run_in(args[:4] + [f"stream.recover={bad}", f"hydra.run.dir={tmp_path / 'bad_recovered'}"], input="")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "bad_recovered" / "frame_labels.csv").read_text() == (run / "frame_labels.csv").read_text()
    assert not (tmp_path / ".bad_error.haul").exists()  # recovered: the kept session is gone, and its folder
    # a bad first frame is an error whatever stream.bad_lines says (the options do not fit the lines), and keeps nothing
    p = run_in(args[:-1] + [f"hydra.run.dir={bad}"], input="1 2 3\n" + text, cwd=tmp_path, capture_output=True)
    assert p.returncode == 2 and "<stdin>:1: 3 numbers; expected 60" in p.stderr and "kept" not in p.stderr
    assert not (tmp_path / ".bad_error.haul").exists()
    p = run_in(args[:-1] + ["stream.skeleton=kinect21", f"hydra.run.dir={bad}"], input=text, cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and "stream.skeleton" in p.stderr and "kinect21" in p.stderr
    p = run_in(args[:-1] + ["stream.format=xml", f"hydra.run.dir={bad}"], input=text, cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and "stream.format" in p.stderr and "jsonl" in p.stderr


def test_train_windows_are_the_training_samples_parts_encoded_by_the_fitted_encoder(trained):
    import torch

    from haul.data.synthetic import SyntheticSource
    from haul.recognition import encode

    recs = SyntheticSource(progress=False, n_subjects=4, n_reps=3, classes=CLASSES).load()
    train = [r for r in recs if r.subject in ("1", "2", "3")]
    cfg = OmegaConf.create(dict(CFG, mode={"name": "individual", "train_windows": [20, 30], "window_stride": 7}))
    rec = Recognizer(cfg, get_registries())
    samples = rec.samples(rec.preprocess(train), [r.label for r in train], [r.subject for r in train])
    reps = rec.represent(samples, keep=True, fit_on=range(len(samples)))
    wins = rec.window_samples(samples)
    cut = [(i, L, s0) for i, s in enumerate(samples) for L in (20, 30) for s0 in range(0, s.xi.shape[0] - L, 7)]
    assert len(wins) == len(cut) > 3 * len(samples)
    for w, (i, L, s0) in zip(wins, cut):
        assert torch.equal(w.xi, samples[i].xi[s0:s0 + L]) and (w.label, w.subject) == (samples[i].label, samples[i].subject)
        assert torch.allclose(w.times, torch.linspace(0, 1, L))
    labels, groups = [s.label for s in samples], [s.subject for s in samples]
    rec.fit(reps, labels, groups, samples)
    assert rec.n_window_samples_ == len(wins)
    # the classifier is the one fitted on the samples and their windows, encoded by the fitted universal encoder
    by_hand = get_registries().classifiers.create(cfg.classifier, "classifier", random_state=0)
    by_hand.fit(np.concatenate([reps, encode(rec.encoder_, wins)]), labels + [w.label for w in wins],
                groups=groups + [w.subject for w in wins])
    test = rec.samples(rec.preprocess(trained[1]), [r.label for r in trained[1]], [r.subject for r in trained[1]])
    X = rec.represent(test)
    np.testing.assert_allclose(rec.classifier.decision_function(X), by_hand.decision_function(X))
    plain = Recognizer(OmegaConf.create(CFG), get_registries())
    plain.encoder_ = rec.encoder_
    assert not np.allclose(plain.fit(reps, labels, groups, samples).classifier.decision_function(X),
                           by_hand.decision_function(X))
    with pytest.raises(ConfigError, match="mode.train_windows"):
        rec.fit(reps, labels, groups)  # the windows need the samples
    batch = Recognizer(OmegaConf.create(dict(CFG, mode={"name": "batch", "train_windows": [20]})), get_registries())
    with pytest.raises(ConfigError, match="individual mode only"):
        batch.window_samples(samples)


def test_train_transitions_are_windows_across_changes_of_action_labelled_by_the_action_they_end_in():
    import torch

    from haul.data.synthetic import SyntheticSource

    recs = SyntheticSource(progress=False, n_subjects=3, n_reps=2, classes=CLASSES).load()
    mode = {"name": "individual", "train_transitions": [20, 12], "transition_min": 0.25, "transition_stride": 3}
    rec = Recognizer(OmegaConf.create(dict(CFG, mode=mode)), get_registries())
    samples = rec.samples(rec.preprocess(recs), [r.label for r in recs], [r.subject for r in recs])
    wins = rec.transition_samples(samples)
    assert len(wins) > len(samples)
    seen_pairs = set()
    for w in wins:
        a, b = (samples[i] for i in w.members)  # the two samples it is cut across, in order
        assert a.subject == b.subject == w.subject and a.label != b.label and w.label == b.label
        L = w.xi.shape[0]
        assert L in (20, 12) and torch.allclose(w.times, torch.linspace(0, 1, L))
        both = torch.cat([a.xi, b.xi])
        # where it lies: its last n_new frames are b's first ones, at least a quarter and not all of it
        hits = [n for n in range(1, L) if a.xi.shape[0] + n - L >= 0 and torch.equal(w.xi, both[a.xi.shape[0] + n - L:][:L])]
        assert len(hits) == 1 and 0.25 * L <= hits[0] < L and (hits[0] - int(np.ceil(0.25 * L))) % 3 == 0
        seen_pairs.add(tuple(w.members))
    # each subject's samples follow one another once, in a random order: every sample starts at most one pair
    firsts = [p[0] for p in seen_pairs]
    assert len(firsts) == len(set(firsts))
    # the same seed gives the same windows; another seed another order
    again = Recognizer(OmegaConf.create(dict(CFG, mode=mode)), get_registries()).transition_samples(samples)
    assert [w.members for w in again] == [w.members for w in wins]
    other = Recognizer(OmegaConf.create(dict(CFG, mode=mode, seed=7)), get_registries()).transition_samples(samples)
    assert {tuple(w.members) for w in other} != seen_pairs
    assert Recognizer(OmegaConf.create(CFG), get_registries()).transition_samples(samples) == []
    for bad, key in (({"transition_min": 1.0}, "mode.transition_min"), ({"transition_stride": 0}, "mode.transition_stride"),
                     ({"train_transitions": [1]}, "mode.train_transitions"), ({"name": "batch"}, "mode.train_transitions")):
        with pytest.raises(ConfigError, match=key):
            Recognizer(OmegaConf.create(dict(CFG, mode=dict(mode, **bad))), get_registries()).transition_samples(samples)


def test_ctrl_c_ends_a_live_stream_and_keeps_the_frames_read_so_far(trained, tmp_path):
    """A live session is stopped by Ctrl-C: the frames read are labelled and written as a whole run."""
    import signal
    import subprocess
    import sys

    from haul.model_io import save_model

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    pos = np.concatenate([r.positions for r in test[:2]])
    run = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "haul", "task=stream", f"model={tmp_path / 'model.pt'}", "input=-",
                          "stream.up=z", f"hydra.run.dir={run}"], cwd=tmp_path, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        p.stdin.write("".join(" ".join(f"{v:.5f}" for v in f.reshape(-1)) + "\n" for f in pos))
        p.stdin.flush()  # and left open: a sensor that has gone quiet
        shown = 0
        while shown < len(pos) - 19:  # every frame read: its live window printed
            line = p.stdout.readline()
            assert line, p.stderr.read()
            shown += line[0].isdigit()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=300)
    finally:
        p.kill()
    assert p.returncode == 0, err
    assert "stopped by SIGINT" in out and "Traceback" not in err
    ref = label_stream(FastRecognizer.from_recognizer(rec), pos, test[0].skeleton, window=30, hop=5)
    assert (run / "frame_labels.csv").read_text().splitlines()[1:] == [f"{i},{l}" for i, l in enumerate(ref["frame_labels"])]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["ended_by"] == "SIGINT" and metrics["frames"] == len(pos) and metrics["windows"] == len(ref["windows"])


@pytest.mark.slow  # eight app processes, about 40 s: in CI's slow run (test_run_folder.py kills runs in the default one)
def test_a_live_session_killed_by_sigkill_is_recovered_label_for_label_and_the_earlier_run_is_untouched(trained,
                                                                                                      tmp_path):
    """SIGKILL (a crash) leaves the run before it whole and the session's input on disk: a later
    run into the folder keeps it, ``stream.recover`` refuses it while the session still runs and
    then labels it into a run of its own, the windows the session printed label for label."""
    import signal
    import subprocess
    import sys

    from haul.model_io import save_model

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    lines = [" ".join(f"{v:.5f}" for v in f.reshape(-1)) + "\n" for r in test[:3] for f in r.positions]
    lines.insert(50, "# a comment\n")
    lines.insert(80, "not a frame\n")  # skipped, and skipped again when recovered
    run = tmp_path / "run"
    haul = [sys.executable, "-m", "haul", "task=stream"]
    cmd = haul + [f"model={tmp_path / 'model.pt'}", "input=-", "stream.up=z", "stream.live_switch=0.1"]

    def app(args, **kw):
        return subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=300, **kw)

    first = app(cmd + [f"hydra.run.dir={run}"], input="".join(lines[:40]))
    assert first.returncode == 0, first.stderr
    before = {f.name: f.read_bytes() for f in run.iterdir() if f.is_file()}
    p = subprocess.Popen(cmd + [f"hydra.run.dir={run}"], cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    n = len(lines) // 2
    frames = sum(not ln.startswith(("#", "not")) for ln in lines[:n])
    try:
        p.stdin.write("".join(lines[:n]))
        p.stdin.flush()
        printed = []
        while len(printed) < frames - 19:  # every frame sent: its live window printed
            line = p.stdout.readline()
            assert line, p.stderr.read()
            if line[:1].isdigit():
                printed.append(line.split()[:3])  # start end label (not the ms)
        early = app(haul + [f"stream.recover={run}", f"hydra.run.dir={tmp_path / 'early'}"])
        assert early.returncode == 2 and f"run folder {run} is in use by another haul run (pid {p.pid})" in early.stderr
        # a snapshot of the running session: what it has labelled so far, the session untouched
        look = app(haul + [f"stream.recover={run}", "stream.snapshot=true", f"hydra.run.dir={tmp_path / 'look'}"])
        assert look.returncode == 0, look.stderr
        seen = json.loads((tmp_path / "look" / "metrics.json").read_text())
        assert seen["frames"] == frames and seen["ended_by"].startswith("a snapshot")
        assert [[str(w["start"]), str(w["end"]), w["label"]]
                for w in json.loads((tmp_path / "look" / "stream.json").read_text())["live_windows"]] == printed
        mine = app(haul + [f"stream.recover={run}", "stream.snapshot=true", f"hydra.run.dir={run}"])
        assert mine.returncode == 2 and "in use by another haul run" in mine.stderr
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=60)
    finally:
        p.kill()
    assert p.returncode == -signal.SIGKILL
    assert {f.name: f.read_bytes() for f in run.iterdir() if f.is_file()} == before  # the earlier run, whole
    assert not (tmp_path / "early").exists()
    later = app(cmd + [f"hydra.run.dir={run}"], input="".join(lines[:30]))  # a later run into the folder keeps it
    assert later.returncode == 0, later.stderr
    got = app(haul + [f"stream.recover={run}", f"hydra.run.dir={tmp_path / 'recovered'}"])
    assert got.returncode == 0, got.stderr
    out = tmp_path / "recovered"
    live = json.loads((out / "stream.json").read_text())["live_windows"]
    assert [[str(w["start"]), str(w["end"]), w["label"]] for w in live] == printed
    m = json.loads((out / "metrics.json").read_text())
    assert m["frames"] == frames and m["bad_lines"] == 1 and m["recovered_from"].startswith(str(tmp_path / ".run.haul"))
    assert "recovered" in m["ended_by"] and (out / "live_input.txt").read_text().endswith("".join(lines[:n]))
    # what it recovered, replayed as a session's input, gives the same frame labels
    with (out / "live_input.txt").open() as f:
        again = subprocess.run(cmd + [f"hydra.run.dir={tmp_path / 'replayed'}"], stdin=f, cwd=tmp_path,
                               capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "replayed" / "frame_labels.csv").read_text() == (out / "frame_labels.csv").read_text()
    # recovered once: the kept session is gone, the later run stays, and there is nothing more to recover
    assert json.loads((run / "metrics.json").read_text())["frames"] == 30
    assert [v.name for v in (tmp_path / ".run.haul").glob("run-*")] == [os.readlink(run).split("/")[-1]]
    none = app(haul + [f"stream.recover={run}", f"hydra.run.dir={tmp_path / 'none'}"])
    assert none.returncode == 2 and "holds no live session to recover" in none.stderr


def test_a_kept_sessions_config_gets_every_stream_key_and_an_unknown_one_is_refused(tmp_path):
    from haul.io import JOURNAL
    from haul.schema import StreamConfig
    from haul.tasks.live_journal import session_config

    version = tmp_path / ".run.haul" / "run-1"
    (version / ".hydra").mkdir(parents=True)
    (version / JOURNAL).write_text("")
    (version / ".hydra" / "config.yaml").write_text("task: {name: stream}\ninput: '-'\nmodel: m.pt\n"
                                                    "stream: {window: 20, up: z}\n")
    (version / ".hydra" / "hydra.yaml").write_text(f"hydra: {{runtime: {{cwd: {tmp_path}}}}}\n")
    cfg, cwd = session_config(version)
    assert cwd == tmp_path and (cfg.stream.window, cfg.stream.up) == (20, "z")
    assert (cfg.stream.max_pause, cfg.stream.clock_restart) == (StreamConfig.max_pause, StreamConfig.clock_restart)
    (version / ".hydra" / "config.yaml").write_text("task: {name: stream}\ninput: '-'\nstream: {gone: 1}\n")
    with pytest.raises(ConfigError, match="stream.recover.*its stream options cannot be read"):
        session_config(version)


@pytest.mark.slow  # six app processes, about 20 s: in CI's slow run (recovery in-process runs by default)
def test_a_live_session_recovered_into_its_own_folder_and_without_a_journal_nothing_is_kept(trained, tmp_path):
    import signal
    import subprocess
    import sys

    from haul.model_io import save_model

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    lines = "".join(" ".join(f"{v:.5f}" for v in f.reshape(-1)) + "\n" for f in test[0].positions[:60])
    cmd = [sys.executable, "-m", "haul", "task=stream", f"model={tmp_path / 'model.pt'}", "input=-", "stream.up=z"]
    for journal, run in (("true", tmp_path / "run"), ("false", tmp_path / "nojournal")):
        p = subprocess.Popen(cmd + [f"stream.journal={journal}", f"hydra.run.dir={run}"], cwd=tmp_path,
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            p.stdin.write(lines)
            p.stdin.flush()
            shown = 0
            while shown < 60 - 19:
                line = p.stdout.readline()
                assert line, p.stderr.read()
                shown += line[:1].isdigit()
            p.send_signal(signal.SIGKILL)
            p.wait(timeout=60)
        finally:
            p.kill()
    # a snapshot goes into a folder of its own; then a kept session stays kept
    own = subprocess.run([sys.executable, "-m", "haul", "task=stream", f"stream.recover={tmp_path / 'run'}",
                          "stream.snapshot=true", f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert own.returncode == 2 and "stream.snapshot" in own.stderr and not os.path.lexists(tmp_path / "run")
    # the session's own folder: hydra.run.dir=RUN names the folder the session never published
    got = subprocess.run([sys.executable, "-m", "haul", "task=stream", f"stream.recover={tmp_path / 'run'}",
                          f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert got.returncode == 0, got.stderr
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["frames"] == 60
    assert [v.name for v in (tmp_path / ".run.haul").glob("run-*")] == [os.readlink(tmp_path / "run").split("/")[-1]]
    none = subprocess.run([sys.executable, "-m", "haul", "task=stream", f"stream.recover={tmp_path / 'nojournal'}"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert none.returncode == 2 and "holds no live session to recover" in none.stderr
    # a folder above the run folders: the error names those that hold one
    from haul.io import JOURNAL, RunOutputs

    for name in ("b", "a"):
        kept = RunOutputs(tmp_path / "day" / name)
        kept.path(JOURNAL).write_text("1 2 3\n")
        kept.abort()
    RunOutputs(tmp_path / "day" / "c").abort()  # nothing kept there
    up = subprocess.run([sys.executable, "-m", "haul", "task=stream", f"stream.recover={tmp_path / 'day'}"],
                        cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert up.returncode == 2 and up.stderr.strip().endswith(
        f"run folders under it that do: {tmp_path / 'day' / 'a'}, {tmp_path / 'day' / 'b'}"), up.stderr


def test_sigterm_stops_a_live_stream_after_the_frame_being_pushed_or_at_once_while_it_waits(trained, tmp_path,
                                                                                          monkeypatch, capsys):
    import signal

    from haul.model_io import save_model
    from haul.stream import OnlineRecognizer
    from tests.test_validate import call_app

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    pos = test[0].positions
    text = ["".join(" ".join(f"{v:.5f}" for v in f.reshape(-1))) + "\n" for f in pos]
    fast = FastRecognizer.from_recognizer(rec)

    def sensor(n):  # the first n lines, then SIGTERM while the next is awaited (it never comes)
        yield from text[:n]
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("the signal did not stop the stream while it waited")

    def labels(run):
        return [r.split(",")[1] for r in (run / "frame_labels.csv").read_text().splitlines()[1:]]

    handler = signal.getsignal(signal.SIGTERM)
    args = ["task=stream", f"model={tmp_path / 'model.pt'}", "input=-", "stream.up=z"]
    monkeypatch.setattr("sys.stdin", sensor(40))
    assert call_app(args + [f"hydra.run.dir={tmp_path / 'a'}"], tmp_path, monkeypatch) == 0, capsys.readouterr().err
    assert labels(tmp_path / "a") == label_stream(fast, pos[:40], test[0].skeleton, window=30, hop=5)["frame_labels"]
    assert json.loads((tmp_path / "a" / "metrics.json").read_text())["ended_by"] == "SIGTERM"
    # a signal while a frame is pushed: that frame is labelled, and no more is read
    push = OnlineRecognizer.push

    def push_then_signal(self, frame, t=None):
        out = push(self, frame, t)
        if self.n_frames == 33:
            os.kill(os.getpid(), signal.SIGTERM)
        return out

    ref = label_stream(fast, pos[:33], test[0].skeleton, window=30, hop=5)["frame_labels"]
    monkeypatch.setattr(OnlineRecognizer, "push", push_then_signal)
    monkeypatch.setattr("sys.stdin", iter(text))
    assert call_app(args + [f"hydra.run.dir={tmp_path / 'b'}"], tmp_path, monkeypatch) == 0
    monkeypatch.setattr(OnlineRecognizer, "push", push)
    assert labels(tmp_path / "b") == ref
    # stopped before the first frame: nothing to label, exit 2 and no run folder
    monkeypatch.setattr("sys.stdin", sensor(0))
    capsys.readouterr()
    assert call_app(args + [f"hydra.run.dir={tmp_path / 'c'}"], tmp_path, monkeypatch) == 2
    assert "standard input held no frame before SIGTERM" in capsys.readouterr().err and not (tmp_path / "c").exists()
    assert signal.getsignal(signal.SIGTERM) is handler or signal.getsignal(signal.SIGTERM).__name__ == "_terminate"


def test_a_body_not_seen_for_body_timeout_seconds_has_left_and_its_id_again_is_a_new_body(trained):
    from haul.stream import MultiBodyRecognizer, OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    sk = test[0].skeleton
    a = np.concatenate([r.positions for r in test[:6]]).astype(np.float64)  # in front of the sensor throughout
    b = np.concatenate([r.positions for r in test[6:9]]).astype(np.float64)
    ta = np.arange(len(a)) / 30.0
    first, back = b[:72], b[72:]  # "b" walks away after 72 frames (its windows end at 70: one more at its end) and comes back 6 s later, same id
    tb = np.concatenate([np.arange(72) / 30.0, 71 / 30.0 + 6.0 + np.arange(len(back)) / 30.0])
    assert tb[-1] < ta[-1]
    events = sorted([(t, 0, i) for i, t in enumerate(ta)] + [(t, 1, i) for i, t in enumerate(tb)])
    multi = MultiBodyRecognizer(fast, sk, window=30, hop=5, expire=5.0)
    when = {}
    for t, who, i in events:
        for w in multi.push("ab"[who], (a, b)[who][i], t):
            when.setdefault(w["body"], []).append(t)
    multi.finish()
    assert list(multi.bodies) == ["a", "b", "b#2"]
    # b's last window came as soon as it had been away 5 s, not at the end of the stream
    last_b = [w for w in multi.windows if w["body"] == "b"][-1]
    assert last_b["end"] == 72 and 71 / 30.0 + 5.0 < when["b"][-1] <= 71 / 30.0 + 5.0 + 1 / 30.0 + 1e-9
    for key, frames, times in (("b", first, tb[:72]), ("b#2", back, tb[72:])):
        alone = OnlineRecognizer(fast, sk, window=30, hop=5)
        for f, t in zip(frames, times):
            alone.push(f, t)
        alone.finish()
        assert [(w["start"], w["end"], w["label"]) for w in alone.windows] == \
            [(w["start"], w["end"], w["label"]) for w in multi.windows if w["body"] == key]
    # never expiring, "b" is one body with a 6 s hole
    keep = MultiBodyRecognizer(fast, sk, window=30, hop=5, expire=None)
    for t, who, i in events:
        keep.push("ab"[who], (a, b)[who][i], t)
    keep.finish()
    assert list(keep.bodies) == ["a", "b"] and keep.bodies["b"].frame_labels().count("untracked") >= 6 * 30 - 10
    with pytest.raises(ConfigError, match="stream.body_timeout"):
        MultiBodyRecognizer(fast, sk, window=30, hop=5, expire=0)


def test_stdin_frames_with_body_ids_keep_each_id_exact_and_each_bodys_times_increasing():
    from haul.errors import DataFormatError
    from haul.tasks.stream import stdin_frames

    kv2 = "72057594037931101"  # a Kinect v2 tracking id: beyond a float's 2**53, kept digit for digit
    lines = [f"0.0 {kv2} 1 2 3 4 5 6", "0.0 007 1 2 3 4 5 7", "0.033 7 1 2 3 4 5 8", f"0.033 {kv2} 1 2 3 4 5 9"]
    got = list(stdin_frames(lines, 2, up="z", timestamps=True, bodies=True))
    assert [(t, b) for t, b, _ in got] == [(0.0, kv2), (0.0, "7"), (0.033, "7"), (0.033, kv2)]
    assert [f[1, 2] for *_, f in got] == [6, 7, 8, 9]
    plain = list(stdin_frames([ln.split(" ", 1)[1] for ln in lines], 2, up="z", bodies=True))  # without times
    assert [b for b, _ in plain] == [kv2, "7", "7", kv2] and np.array_equal(plain[2][1], got[2][2])
    for bad, what in (("0.033 7 1 2 3 4 5 9", "body 7's previous frame's \\(0.033 s\\)"),
                      ("0.02 9 1 2 3 4 5 9", "not after the previous frame's \\(0.033 s\\)"),
                      ("0.05 -1 1 2 3 4 5 9", "body id '-1' is not a non-negative integer"),
                      ("0.05 1.5 1 2 3 4 5 9", "body id '1.5'"), ("0.05 1" + "0" * 20 + " 1 2 3 4 5 9", "at most 20 digits"),
                      ("0.05 1 2 3 4 5 9", "7 numbers; expected 8 \\(the time, then the body id, then x y z of 2 joints")):
        with pytest.raises(DataFormatError, match=f"<stdin>:5: .*{what}"):
            list(stdin_frames(lines + [bad], 2, up="z", timestamps=True, bodies=True))


def test_every_body_is_labelled_apart_as_if_it_were_alone(trained):
    """Two people in front of one sensor, their lines interleaved as a body tracker writes them:
    each body's windows and scores are those of its frames streamed alone, with times and without;
    a body that leaves and comes back has the hole of its own clock."""
    from haul.stream import MultiBodyRecognizer, OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    sk = test[0].skeleton
    a = np.concatenate([r.positions for r in test[:4]]).astype(np.float64)
    b = np.concatenate([r.positions for r in test[4:9]]).astype(np.float64)
    kw = dict(window=30, hop=5, smooth=2)
    # body "b" enters 1 s after "a", is not seen from frame 60 to 99 of its own, and stays longer
    ta = 10.0 + np.arange(len(a)) / 30.0
    kb = np.flatnonzero((np.arange(len(b)) < 60) | (np.arange(len(b)) >= 100))
    tb = 11.0 + kb / 30.0
    events = sorted([(t, 0, i) for i, t in enumerate(ta)] + [(t, 1, i) for i, t in zip(kb, tb)])
    for timed in (False, True):
        multi = MultiBodyRecognizer(fast, sk, **kw)
        done = []
        for t, who, i in events:
            done += multi.push("ab"[who], (a, b)[who][i], t if timed else None)
        done += multi.finish()
        assert list(multi.bodies) == ["a", "b"] and [{k: v for k, v in w.items() if k != "scores"} for w in done] == multi.windows
        for key in "ab":  # what push gives has the scores of each window, as OnlineRecognizer.push
            mine = [w["scores"] for w in done if w["body"] == key]
            assert [s is None for s in mine] == [s is None for s in multi.bodies[key].scores]
            assert all(s is None or np.array_equal(s, r) for s, r in zip(mine, multi.bodies[key].scores))
        for key, frames, times in (("a", a, ta), ("b", b[kb], tb)):
            alone = OnlineRecognizer(fast, sk, **kw)
            for f, t in zip(frames, times):
                alone.push(f, t if timed else None)
            alone.finish()
            got = multi.bodies[key]
            assert [(w["start"], w["end"], w["label"], w["tracked"]) for w in alone.windows] == \
                [(w["start"], w["end"], w["label"], w["tracked"]) for w in multi.windows if w["body"] == key]
            assert [s is None for s in alone.scores] == [s is None for s in got.scores]
            np.testing.assert_array_equal([s for s in alone.scores if s is not None],
                                          [s for s in got.scores if s is not None])
            assert alone.frame_labels() == got.frame_labels()
        hole = "untracked" in multi.bodies["b"].frame_labels()
        assert hole == timed  # only its clock knows that it was away
    with pytest.raises(ConfigError, match="stream.hop"):
        MultiBodyRecognizer(fast, sk, window=30, hop=0)
    with pytest.raises(RuntimeError, match="after finish"):
        multi.push("a", a[0], 99.0)


def test_records_at_another_rate_are_labelled_at_the_models(trained):
    rec, test = trained
    up = [r.at_fps(60.0) for r in test]  # the same motions at 60 fps
    assert all(u.fps == 60.0 and abs(u.n_frames - (2 * r.n_frames - 1)) <= 1 for u, r in zip(up, test))
    assert test[0].at_fps(30.0) is test[0] and test[0].at_fps(None) is test[0]
    back = [u.at_fps(30.0) for u in up]
    for b, r in zip(back, test):
        assert b.fps == 30.0 and b.meta["resampled_from_fps"] == 60.0
        np.testing.assert_allclose(b.positions, r.positions[: b.n_frames], atol=1e-5)
    seen = []
    preprocess = rec.preprocess
    rec.preprocess = lambda records: seen.extend(records) or preprocess(records)
    try:
        labels = rec.predict_records(up)
    finally:
        del rec.preprocess
    assert [s.fps for s in seen] == [30.0] * len(up) and [s.n_frames for s in seen] == [b.n_frames for b in back]
    assert labels == rec.predict_records(test)
    fast = FastRecognizer.from_recognizer(rec)
    assert fast.predict_records(up) == fast.predict_records(back)


def test_timeline_draws_untracked_frames_grey_not_in_a_class_colour(tmp_path):
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    from haul.stream import UNTRACKED

    labels = [CLASSES[0]] * 10 + [UNTRACKED] * 90
    img = mpimg.imread(timeline_png(tmp_path / "u.png", labels, CLASSES))[..., :3]
    first = np.array(plt.get_cmap("tab20")(0.0)[:3])
    n_first = int((np.abs(img - first).max(-1) < 0.02).sum())
    n_grey = int((np.abs(img - 0.85).max(-1) < 0.02).sum())
    assert n_grey > 5 * n_first > 0  # the untracked 90 % of the band is grey, the class's 10 % in its colour


def test_timeline_puts_each_body_on_its_own_row_from_its_first_time(tmp_path):
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    # body "a" from 0 s to 10 s in the first class, body "b" from 5 s to 10 s in the last
    rows = {"body a": [CLASSES[0]] * 300, "body b": [CLASSES[-1]] * 150}
    img = mpimg.imread(timeline_png(tmp_path / "b.png", rows, CLASSES, fps=30.0, starts={"body b": 5.0}))[..., :3]
    first = np.array(plt.get_cmap("tab20")(0.0)[:3])
    last = np.array(plt.get_cmap("tab20")(1.0)[:3])
    ya, xa = np.nonzero(np.abs(img - first).max(-1) < 0.02)
    yb, xb = np.nonzero(np.abs(img - last).max(-1) < 0.02)
    band_a, band_b = np.abs(ya - np.median(ya)) < 5, np.abs(yb - np.median(yb)) < 5  # each band's middle, not the legend
    assert ya[band_a].max() < yb[band_b].min()  # two rows, "a" above "b"
    left, right = np.percentile(xa[band_a], [1, 99])
    # "b" starts half way along "a"'s 10 s and ends with it
    assert abs(np.percentile(xb[band_b], 1) - (left + right) / 2) < 0.03 * (right - left)
    assert abs(np.percentile(xb[band_b], 99) - right) < 0.03 * (right - left)
    with pytest.raises(ValueError, match="at least one row"):
        timeline_png(tmp_path / "e.png", {}, CLASSES)


def _relayout(pos, layout):
    """``pos`` (T, 20, 3) of the Kinect v1 layout (``kinect20``) laid out as the Kinect v2
    (``kinect25``) or the Azure Kinect (``azure_kinect32``) gives the same person: the joints
    both have at the same places, the others made up near them (the features do not use them)."""
    from haul.skeleton.models import MODELS

    k20, model = MODELS["kinect20"], MODELS[layout]
    j = {n: pos[:, k20.index(n)] for n in k20.joints}
    j.update(spine_base=j["hip_center"], spine_mid=j["spine"], spine_shoulder=j["shoulder_center"],
             pelvis=j["hip_center"], spine_navel=j["spine"],
             spine_chest=(j["spine"] + j["shoulder_center"]) / 2)
    j["neck"] = j["shoulder_center"] if layout == "azure_kinect32" else (j["shoulder_center"] + j["head"]) / 2
    for side in ("left", "right"):
        hand, wrist = j[f"hand_{side}"], j[f"wrist_{side}"]
        j[f"hand_tip_{side}"] = 1.5 * hand - 0.5 * wrist
        j[f"thumb_{side}"] = (hand + wrist) / 2
        j[f"clavicle_{side}"] = (j["shoulder_center"] + j[f"shoulder_{side}"]) / 2
        j[f"eye_{side}"] = j[f"ear_{side}"] = j["head"] + 0.05
    j["nose"] = j["head"] + 0.03
    return np.stack([j[n] for n in model.joints], 1)


def _lines(frames, state=None, scale=1.0):
    """Text lines of frames (T, J, 3), with a tracking state column (T, J) when given."""
    out = []
    for t, f in enumerate(frames):
        cols = [f * scale] if state is None else [f * scale, state[t][:, None]]
        out.append(" ".join(f"{v:.6f}" for v in np.concatenate(cols, 1).reshape(-1)) + "\n")
    return out


def test_stdin_frames_of_kinect_v2_and_azure_kinect_come_out_in_haul_frame_and_metres():
    from haul.errors import DataFormatError
    from haul.skeleton.models import MODELS
    from haul.skeleton.shared import shared_sources
    from haul.tasks.stream import stdin_frames

    rng = np.random.default_rng(0)
    cam = rng.normal(0, 0.3, (5, 20, 3)) + [0, 0, 2.5]  # a Kinect's camera space: y up, metres
    ref = np.stack(list(stdin_frames(_lines(cam), 20)))
    # the Azure Kinect: millimetres, y down (x right, z forward): a half turn about z of the same
    # space (a rotation: a mirror would not give the same frames)
    azure = np.stack([-cam[..., 0], -cam[..., 1], cam[..., 2]], -1)
    got = np.stack(list(stdin_frames(_lines(azure, scale=1000.0), 20, up="-y", units="mm")))
    np.testing.assert_allclose(got, ref, atol=1e-6)
    with pytest.raises(DataFormatError, match="beyond 10 m.*in m "):
        list(stdin_frames(_lines(azure, scale=1000.0), 20, up="-y"))  # millimetres read as metres
    # a tracking state per joint: a used joint below min_state loses the frame, an unused one does not
    k25 = MODELS["kinect25"]
    pos = _relayout(cam, "kinect25")
    state = np.full((5, 25), 2.0)
    state[1, k25.index("wrist_left")] = 0  # not tracked: used by the features
    state[2, k25.index("elbow_right")] = 1  # inferred: kept
    state[3, k25.index("hand_tip_left")] = 0  # not tracked, but not used
    lines = _lines(pos, state)
    lines[4] = lines[4].replace(lines[4].split()[k25.index("thumb_right") * 4], "nan", 1)  # nan in an unused joint
    frames = list(stdin_frames(lines, 25, columns=4, required=shared_sources(k25)))
    assert [bool(np.isnan(f).all()) for f in frames] == [False, True, False, False, False]
    thumb = k25.index("thumb_right")  # kept as it came: OnlineRecognizer does not use it
    assert np.isnan(frames[4][thumb]).any() and np.isfinite(np.delete(frames[4], thumb, 0)).all()
    np.testing.assert_allclose(frames[3], np.stack(list(stdin_frames(_lines(pos), 25)))[3], atol=1e-6)
    # every joint required when not said: the unused hand tip loses frame 3 too
    assert np.isnan(list(stdin_frames(lines[:4], 25, columns=4))[3]).all()
    with pytest.raises(DataFormatError, match="<stdin>:1: 75 numbers; expected 100 \\(x y z state of 25 joints\\)"):
        list(stdin_frames(_lines(pos[:1]), 25, columns=4))
    bad = lines[0].split()
    bad[3] = "nan"
    with pytest.raises(DataFormatError, match="tracking state is not a finite number"):
        list(stdin_frames([" ".join(bad)], 25, columns=4))
    # a time first on each line, increasing
    timed = [f"{0.5 + k / 30:.6f} {ln}" for k, ln in enumerate(_lines(cam))]
    got = list(stdin_frames(timed, 20, timestamps=True))
    np.testing.assert_allclose([t for t, _ in got], 0.5 + np.arange(5) / 30, atol=1e-6)
    np.testing.assert_allclose(np.stack([f for _, f in got]), ref, atol=1e-6)
    for bad, what in ((timed[2].replace(timed[2].split()[0], timed[1].split()[0], 1), "time '0.533333' is not after"),
                      ("nan" + timed[2][8:], "time 'nan' is not a finite number"), (timed[2].split(" ", 1)[1], "60 numbers; expected 61")):
        with pytest.raises(DataFormatError, match=f"<stdin>:3: {what}"):
            list(stdin_frames(timed[:2] + [bad], 20, timestamps=True))
    for key, kw in (("stream.units", {"units": "cm"}), ("stream.columns", {"columns": 5}), ("stream.up", {"up": "-z"})):
        with pytest.raises(ConfigError, match=key):
            list(stdin_frames(lines, 25, **kw))


@pytest.mark.parametrize("layout", ["kinect25", "azure_kinect32"])
def test_a_kinect_v2_or_azure_kinect_stream_gets_the_labels_of_the_same_kinect_v1_frames(trained, layout):
    """A model trained on Kinect v1 recordings labels the same motion streamed by a newer sensor
    through the shared skeleton: the joints they share are all it uses."""
    from haul.stream import OnlineRecognizer

    rec, test = trained
    assert test[0].skeleton == "kinect20"
    fast = FastRecognizer.from_recognizer(rec)
    pos = np.concatenate([r.positions for r in test[:4]])
    pos[40:45] = 0.0  # the person lost for five frames
    ref = OnlineRecognizer(fast, "kinect20", window=30, hop=10).extend(pos)
    # joints the shared skeleton does not use: nan in some frames, not zero in the lost ones
    from haul.skeleton.models import MODELS
    from haul.skeleton.shared import shared_sources

    newer = _relayout(pos, layout)
    unused = np.setdiff1d(np.arange(newer.shape[1]), shared_sources(MODELS[layout]))
    newer[10:20, unused[0]] = np.nan
    newer[40:45, unused] = 0.3
    online = OnlineRecognizer(fast, layout, window=30, hop=10)
    got = online.extend(newer)
    assert [w["label"] for w in got] == [w["label"] for w in ref]
    np.testing.assert_allclose([w["scores"] for w in got], [w["scores"] for w in ref], rtol=1e-4, atol=1e-4)
    assert len({w["label"] for w in ref}) > 1
    assert [bool(b) for b in online._tracked] == [not 40 <= t < 45 for t in range(len(pos))]


def test_frame_clock_takes_a_frame_a_clock_rounding_early_as_its_grid_frame():
    """Times to the microsecond, rounded up, from a first time that was rounded too (a body first
    seen mid-stream): the frame a fraction of a microsecond before its grid time is that grid
    frame, not one the clock waits for; more than :data:`haul.stream.TIME_TOLERANCE` early, it is not."""
    import math

    from haul.stream import TIME_TOLERANCE, FrameClock

    clock = FrameClock(30.0)
    frames = np.random.default_rng(0).normal(size=(400, 20, 3))
    times = [math.ceil((25 + k) / 30.0 * 1e6 - 1e-3) / 1e6 for k in range(400)]
    got = np.concatenate([clock.push(t, f) for t, f in zip(times, frames)])
    assert len(got) == 400 and clock.n == 400  # every frame on its grid time, the last one too
    np.testing.assert_allclose(got, frames, atol=1e-3)  # each itself, to its rounding's interpolation
    late = FrameClock(30.0)
    late.push(0.0, frames[0])
    assert len(late.push(1 / 30.0 - 2 * TIME_TOLERANCE, frames[1])) == 0 and late.n == 1


def test_frame_clock_puts_timestamped_frames_on_the_models_grid():
    from haul.stream import FrameClock

    clock = FrameClock(30.0, max_gap=10)
    f = lambda v: np.full((2, 3), float(v))  # noqa: E731
    assert clock.push(0.0, f(1)).tolist() == [f(1).tolist()]
    assert clock.push(1 / 60, f(2)).shape == (0, 2, 3)  # faster than the grid: no grid time passed
    assert clock.push(2 / 60, f(3))[:, 0, 0].tolist() == [3.0]  # exactly on the grid: the frame itself
    np.testing.assert_allclose(clock.push(0.1, f(6))[:, 0, 0], [4.5, 6.0])  # a dropped frame: interpolated
    hole = clock.push(1.0, f(9))  # 0.9 s without a frame: more than max_gap + 1 grid steps
    assert hole.shape == (27, 2, 3) and np.isnan(hole[:-1]).all() and hole[-1].tolist() == f(9).tolist()
    assert not np.isnan(clock.push(1.0 + 1 / 30, f(10))).any()
    assert np.isnan(clock.push(1.1, np.zeros((2, 3)))).all()  # an untracked frame: no interpolation to it
    np.testing.assert_allclose(clock.time([0, 30]), [0.0, 1.0])
    rng = np.random.default_rng(0)  # a received frame on the grid is itself, bit for bit, not a ratio of itself
    a, b = rng.normal(size=(2, 20, 3))
    exact = FrameClock(30.0)
    exact.push(0.0, a)
    assert np.array_equal(exact.push(0.1, b)[-1], b) and not np.array_equal((b - a) / 0.1 * 0.1 + a, b)
    with pytest.raises(ValueError, match="not after the previous"):
        clock.push(1.1, f(11))
    with pytest.raises(ValueError, match="finite"):
        clock.push(float("nan"), f(11))


def test_timestamped_frames_are_labelled_on_the_models_clock(trained):
    """Times that are the model's grid give the windows of the plain stream; a 60 fps stream with
    its times gives them too; dropped frames are interpolated over by their times, as lost frames
    are; pushed without times, the same frames give other scores."""
    from haul.data.resample import resample_even
    from haul.stream import OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    sk = test[0].skeleton
    pos = np.concatenate([r.positions for r in test[:5]]).astype(np.float64)
    T = len(pos)
    ref = OnlineRecognizer(fast, sk, window=30, hop=5).extend(pos)

    def timed(frames, times, **kw):
        online = OnlineRecognizer(fast, sk, window=30, hop=5, **kw)
        for f, t in zip(frames, times):
            online.push(f, t)
        return online

    def same(a, b, tol):
        """``a`` an OnlineRecognizer, ``b`` the windows of :meth:`OnlineRecognizer.extend`."""
        assert [(w["start"], w["end"], w["label"]) for w in a.windows] == [(w["start"], w["end"], w["label"]) for w in b]
        np.testing.assert_allclose(a.scores, [w["scores"] for w in b], rtol=tol, atol=tol)

    on_grid = timed(pos, 5.0 + np.arange(T) / 30.0)
    same(on_grid, ref, 0.0)
    whole = label_stream(fast, pos, sk, window=30, hop=5, times=5.0 + np.arange(T) / 30.0)  # the same, in one call
    on_grid.finish()
    assert whole["frame_labels"] == on_grid.frame_labels() and np.array_equal(whole["times"], on_grid.frame_times())
    np.testing.assert_allclose(on_grid.frame_times()[[0, -1]], [5.0, 5.0 + (T - 1) / 30.0])
    p60 = resample_even(np.arange(T) / 30.0, pos, 1 / 60.0)
    same(timed(p60, np.arange(len(p60)) / 60.0), ref, 0.0)
    # 15 % of the frames dropped, one at a time and none first or last in a window (there the lost
    # frame is cut off the window, not interpolated): interpolated by time, as lost frames are by index
    rng = np.random.default_rng(1)
    drop = (rng.random(T) < 0.15) & np.isin(np.arange(T) % 5, [1, 2, 3])
    drop[1:] &= ~drop[:-1]
    keep = ~drop
    lost = pos.copy()
    lost[drop] = np.nan
    got = timed(pos[keep], np.flatnonzero(keep) / 30.0)
    assert got.n_frames == T and "untracked" not in got.frame_labels()[:got.windows[-1]["end"]]
    same(got, OnlineRecognizer(fast, sk, window=30, hop=5).extend(lost), 1e-4)
    naive = OnlineRecognizer(fast, sk, window=30, hop=5).extend(pos[keep])  # the drops unknown
    assert len(naive) < len(ref)
    # a hole of 2 s: untracked windows, then the stream again
    hole = np.flatnonzero((np.arange(T) < 100) | (np.arange(T) >= 160))
    online = timed(pos[hole], hole / 30.0)
    assert online.n_frames == T  # the hole counted on the model's clock, as untracked frames
    # a window is untracked when fewer than half its frames are on one side of the hole
    want = [max(min(w["end"], 100) - w["start"], w["end"] - max(w["start"], 160)) < 15 for w in online.windows]
    assert [w["label"] == "untracked" for w in online.windows] == want and sum(want) >= 8
    assert online.scores[0] is not None and np.allclose(online.scores[0], ref[0]["scores"])
    with pytest.raises(ValueError, match="without a time"):
        online.push(pos[0])
    with pytest.raises(ConfigError, match="stream.fps"):
        OnlineRecognizer(fast, sk, window=30, hop=5, fps=60.0).push(pos[0], 0.0)


@pytest.mark.parametrize("up,units", [("y", "m"), ("-y", "m"), ("z", "m"), ("y", "mm")])
def test_emit_writes_frames_as_stdin_frames_reads_them(up, units):
    from haul.emit import frame_lines
    from haul.tasks.stream import stdin_frames

    rng = np.random.default_rng(0)
    pos = rng.uniform(-2, 2, size=(6, 20, 3))
    pos[3] = np.nan  # an untracked frame stays one
    back = np.stack(list(stdin_frames(list(frame_lines(pos, up, units)), 20, up=up, units=units)))
    np.testing.assert_allclose(back, pos, atol=1e-5)
    assert np.isnan(back[3]).all()


@pytest.mark.slow  # haul.emit piped into the app, about 12 s: in CI's slow run
def test_emit_plays_recordings_into_a_live_session_with_their_truth(trained, tmp_path):
    """``python -m haul.emit | python -m haul task=stream input=-``: the frames the live session
    gets are the recordings' frames (the labels of label_stream on them), the truth theirs."""
    import subprocess
    import sys

    from haul.emit import recordings
    from haul.model_io import save_model

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    emit = subprocess.Popen([sys.executable, "-m", "haul.emit", "--subjects", "5", "--seed", "3",
                             "--truth", str(tmp_path / "truth.csv")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=tmp_path)
    live = subprocess.run([sys.executable, "-m", "haul", "task=stream", f"model={tmp_path / 'model.pt'}", "input=-",
                           f"hydra.run.dir={tmp_path / 'run'}"], stdin=emit.stdout, capture_output=True, text=True,
                          cwd=tmp_path, timeout=600)
    emit.stdout.close()
    assert emit.wait(timeout=60) == 0 and live.returncode == 0, live.stderr
    played = recordings(subjects=["5"], seed=3)
    assert len({r.label for r in played}) > 3 and [r.subject for r in played] == ["5"] * len(played)
    pos = np.concatenate([r.positions for r in played]).astype(np.float64)
    ref = label_stream(FastRecognizer.from_recognizer(rec), pos, played[0].skeleton, window=30, hop=5)
    rows = (tmp_path / "run" / "frame_labels.csv").read_text().splitlines()
    assert rows[1:] == [f"{i},{l}" for i, l in enumerate(ref["frame_labels"])]
    truth = (tmp_path / "truth.csv").read_text().splitlines()
    assert truth[0] == "frame,label" and truth[1:] == [f"{i},{r.label}" for i, r in
                                                       enumerate(r for r in played for _ in range(r.n_frames))]
    assert "emit: error" not in emit.stderr.read().decode()


@pytest.mark.slow  # haul.emit piped into the app, about 13 s: in CI's slow run
def test_emit_plays_people_seen_at_once_into_a_multi_body_session(trained, tmp_path):
    """``--bodies 2 --timestamps``: two people in every sensor frame; each body's labels are those
    of its own recordings alone, and the truth has a row for every frame of each body."""
    import subprocess
    import sys

    from haul.emit import recordings
    from haul.model_io import save_model

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    emit = subprocess.Popen([sys.executable, "-m", "haul.emit", "--subjects", "6", "--bodies", "2", "--timestamps",
                             "--truth", str(tmp_path / "truth.csv")], stdout=subprocess.PIPE, cwd=tmp_path)
    live = subprocess.run([sys.executable, "-m", "haul", "task=stream", f"model={tmp_path / 'model.pt'}", "input=-",
                           "stream.bodies=true", "stream.timestamps=true", f"hydra.run.dir={tmp_path / 'run'}"],
                          stdin=emit.stdout, capture_output=True, text=True, cwd=tmp_path, timeout=600)
    emit.stdout.close()
    assert emit.wait(timeout=60) == 0 and live.returncode == 0, live.stderr
    played = recordings(subjects=["6"])
    fast = FastRecognizer.from_recognizer(rec)
    want, truth = ["body,frame,time,sensor_time,label"], ["body,frame,label"]
    for b in (1, 2):
        mine = played[b - 1::2]
        pos = np.concatenate([r.positions for r in mine]).astype(np.float64)
        ref = label_stream(fast, pos, mine[0].skeleton, window=30, hop=5)
        want += [f"{b},{i},{i / fast.fps:.4f},{i / fast.fps:.4f},{l}" for i, l in enumerate(ref["frame_labels"])]
        truth += [f"{b},{i},{r.label}" for i, r in enumerate(r for r in mine for _ in range(r.n_frames))]
    assert (tmp_path / "run" / "frame_labels.csv").read_text().splitlines() == want
    assert (tmp_path / "truth.csv").read_text().splitlines() == truth


def test_emit_refuses_bad_input_with_one_line_and_ends_quietly_when_the_reader_stops(tmp_path, capsys):
    import subprocess
    import sys
    import time

    from haul.emit import main as emit_main

    bad = tmp_path / "a01_s01_e01_skeleton3D.txt"
    bad.write_text("1 2 3 1\n" * 19)  # not a whole frame of 20 joints
    # in this process: main() is what python -m haul.emit exits with (its __main__: sys.exit(main()))
    for args, what in ((["--source", "msr_action3d", str(tmp_path / "none.txt")], "none.txt: no such file"),
                       (["--source", "msr_action3d"], "needs the files"), (["--subjects", "99"], "no subject"),
                       (["--fps", "0"], "--fps"), (["--bodies", "-1"], "--bodies"),
                       (["--source", "msr_action3d", str(bad)], str(bad))):
        assert emit_main(args) == 2, args
        out, err = capsys.readouterr()
        assert out == "" and what in err and len(err.splitlines()) == 1 and err.startswith("haul.emit: error: "), err
    r = subprocess.run([sys.executable, "-m", "haul.emit", "--fps", "0"], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)  # and through the module's entry point
    assert r.returncode == 2 and r.stdout == "" and len(r.stderr.splitlines()) == 1 and "--fps" in r.stderr, r.stderr
    # a reader that stops: as from a sensor, 10 frames at 30 fps take at least 0.3 s; then a closed pipe ends it
    t0 = time.monotonic()
    r = subprocess.run(f"'{sys.executable}' -m haul.emit --realtime --fps 30 | head -n 10", shell=True,
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert len(r.stdout.splitlines()) == 10 and "Traceback" not in r.stderr, r.stderr
    assert time.monotonic() - t0 >= 9 / 30


@pytest.mark.slow  # three benchmark scripts, about 50 s: in CI's slow run, out of the README's test command
def test_live_benchmarks_run_and_measure(trained, tmp_path, capsys):
    """``benchmarks/bench_live_latency.py``, ``bench_stream_memory.py`` and ``bench_lagged_label.py``
    on a few frames: their lines carry measured numbers (the figures themselves are the README's,
    from full runs)."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    from haul.model_io import save_model

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    r = subprocess.run([sys.executable, str(bench / "bench_live_latency.py"), "--model", str(tmp_path / "model.pt"),
                        "--frames", "90", "--repeats", "1"], capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    paced = re.search(r"90 frames, (\d+) live windows: .* median ([\d.]+) ms, 95th percentile ([\d.]+) ms, largest ([\d.]+)",
                      r.stdout)
    assert paced and int(paced[1]) == 90 - 19 and 0 < float(paced[2]) <= float(paced[3]) <= float(paced[4]), r.stdout
    assert re.search(r"flood, journal on: 90 frames labelled in [\d.]+ s \(median of 1\), \d+ frames per second", r.stdout), r.stdout
    assert re.search(r"journal on / off: paced median latency [\d.]+, flood rate [\d.]+", r.stdout), r.stdout
    r = subprocess.run([sys.executable, str(bench / "bench_stream_memory.py"), "--frames", "400"], capture_output=True,
                       text=True, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    held = re.search(r"memory held: (-?\d+) bytes per frame pushed", r.stdout)
    assert held and 0 < int(held[1]) < 2000, r.stdout
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_lagged_label", bench / "bench_lagged_label.py")
    lagged = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lagged)  # in this process: the model is loaded as the app loads it
    capsys.readouterr()
    import torch

    threads = torch.get_num_threads()
    try:  # the benchmark sets one thread: this process's other tests keep theirs
        assert lagged.main(["--model", str(tmp_path / "model.pt"), "--frames", "120", "--lag", "0.5"]) == 0
    finally:
        torch.set_num_threads(threads)
    out = capsys.readouterr().out
    cost = re.search(r"120 frames at 30 fps, 3 classes, (\d+) live windows: push median ([\d.]+) ms, "
                     r"lagged_label\(0.5\) median ([\d.]+) ms; lagged_label / push ([\d.]+)", out)
    assert cost and int(cost[1]) == 120 - 19 and float(cost[2]) > 0 and float(cost[3]) > 0, out
