"""task=stream: window-by-window labelling of a long recording with the fisher fast path."""
import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from haul.errors import ConfigError
from haul.fast import FastRecognizer
from haul.recognition import Recognizer
from haul.registry import get_registries
from haul.stream import frame_accuracy, label_stream, timeline_png, window_starts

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
    inp = tmp_path / "long__4__1.csv"
    np.savetxt(inp, pos.reshape(len(pos), -1), delimiter=",", header=header, comments="", fmt="%.5f")
    run = tmp_path / "run"
    haul("task=stream", "+dataset=csv", f"model={tmp_path / 'model.pt'}", f"input={inp}", "stream.window=30",
         "stream.hop=10", f"hydra.run.dir={run}", cwd=tmp_path)
    lines = (run / "frame_labels.csv").read_text().splitlines()
    assert lines[0] == "frame,label" and len(lines) == len(pos) + 1
    m = json.loads((run / "metrics.json").read_text())
    assert m["frames"] == len(pos) and m["ms_per_window_median"] > 0
    assert (run / "timeline.png").stat().st_size > 1000


def _sliding_reference(fast, pos, skeleton, window, hop, smooth):
    """Windows and per-frame labels of a recording the direct way: every window of
    window_starts scored on its own, the scores of the last ``smooth`` windows averaged, every
    frame given the highest sum over the windows that cover it."""
    T = len(pos)
    starts = window_starts(T, window, hop)
    raw = np.array([fast.score_positions(pos[s:s + window], skeleton) for s in starts], np.float64)
    S = np.stack([raw[max(0, i - smooth + 1):i + 1].mean(0) for i in range(len(raw))])
    acc = np.zeros((T, S.shape[1]))
    for s, sc in zip(starts, S):
        acc[s:s + window] += sc
    windows = [{"start": s, "end": min(s + window, T), "label": fast.classes[int(np.argmax(sc))]} for s, sc in zip(starts, S)]
    return {"windows": windows, "frame_labels": [fast.classes[i] for i in acc.argmax(1)]}


@pytest.mark.parametrize("window,hop,smooth", [(40, 10, 1), (30, 7, 3), (25, 5, 2)])
def test_online_recognizer_gives_the_windows_and_frame_labels_of_sliding_windows(trained, window, hop, smooth):
    from haul.stream import OnlineRecognizer

    rec, test = trained
    fast = FastRecognizer.from_recognizer(rec)
    pos = np.concatenate([r.positions for r in test])
    for T in (len(pos), window + 3 * hop, window + 3 * hop + 1, window - 4):  # unaligned, aligned, short
        ref = _sliding_reference(fast, pos[:T], test[0].skeleton, window, hop, smooth)
        online = OnlineRecognizer(fast, test[0].skeleton, window=window, hop=hop, smooth=smooth)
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


def test_online_recognizer_rejects_frames_of_another_shape(trained):
    from haul.stream import OnlineRecognizer

    rec, test = trained
    online = OnlineRecognizer(FastRecognizer.from_recognizer(rec), test[0].skeleton, window=10, hop=5)
    online.push(test[0].positions[0])
    with pytest.raises(ValueError, match="frame 1 has shape"):
        online.push(test[0].positions[0][:-1])
    with pytest.raises(ConfigError, match="stream.hop"):
        OnlineRecognizer(online.fast, test[0].skeleton, window=10, hop=0)
    online.finish()
    with pytest.raises(RuntimeError, match="after finish"):
        online.push(test[0].positions[1])


def test_stdin_frames_are_parsed_or_refused_with_the_line():
    from haul.errors import DataFormatError
    from haul.tasks.stream import stdin_frames

    good = ["# x y z per joint\n", "1 2 3 4 5 6\n", "\n", "0.5, -1, 2e-3, 4,5,6\n"]
    frames = list(stdin_frames(good, 2))
    assert len(frames) == 2 and frames[0].shape == (2, 3)
    np.testing.assert_array_equal(frames[1], [[0.5, -1, 2e-3], [4, 5, 6]])
    for line, what in (("1 2 3 4 5", "5 numbers; expected 6"), ("1 2 3 4 5 x", "'x' is not a number"),
                       ("1 2 3 4 5 nan", "not finite")):
        with pytest.raises(DataFormatError, match=f"<stdin>:3: .*{what}"):
            list(stdin_frames(["1 2 3 4 5 6", "# c", line], 2))


def test_stream_task_labels_frames_from_standard_input(trained, tmp_path):
    import subprocess
    import sys

    from haul.model_io import save_model

    rec, test = trained
    save_model(tmp_path / "model.pt", rec.payload(), skeleton=test[0].skeleton)
    pos = np.concatenate([r.positions for r in test[:4]])
    text = "".join(" ".join(f"{v:.5f}" for v in f.reshape(-1)) + "\n" for f in pos)
    run = tmp_path / "run"
    args = [sys.executable, "-m", "haul", "task=stream", f"model={tmp_path / 'model.pt'}", "input=-",
            "stream.window=30", "stream.hop=10", f"hydra.run.dir={run}"]
    p = subprocess.run(args, input=text, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    shown = [ln.split() for ln in p.stdout.splitlines() if ln and ln[0].isdigit()]
    ref = label_stream(FastRecognizer.from_recognizer(rec), pos, test[0].skeleton, window=30, hop=10)
    assert [(int(a), int(b), c) for a, b, c, _ in shown] == [(w["start"], w["end"], w["label"]) for w in ref["windows"]]
    lines = (run / "frame_labels.csv").read_text().splitlines()
    assert lines[1:] == [f"{i},{l}" for i, l in enumerate(ref["frame_labels"])]
    assert json.loads((run / "metrics.json").read_text())["frames"] == len(pos)
    # a bad line: exit status 2, one line naming it, and no run folder published
    bad = tmp_path / "bad"
    p = subprocess.run(args[:-1] + [f"hydra.run.dir={bad}"], input=text + "1 2 3\n", cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2
    assert f"<stdin>:{len(pos) + 1}: 3 numbers; expected 60" in p.stderr
    assert not (bad / "frame_labels.csv").exists()
    p = subprocess.run(args[:-1] + ["stream.skeleton=kinect21", f"hydra.run.dir={bad}"], input=text, cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and "stream.skeleton" in p.stderr and "kinect21" in p.stderr
