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
