"""haul as a library: the estimators follow scikit-learn's conventions and default to the app's config."""
import inspect

import numpy as np
import pytest
import torch

import haul
from haul.data.synthetic import generate

ACTS = ["squat", "wave_right", "sit_down"]


@pytest.fixture(scope="module")
def app_cfg():
    from hydra import compose, initialize_config_module

    from haul.schema import register_configs

    register_configs()
    with initialize_config_module(config_module="haul.config", version_base=None):
        return compose(config_name="config", overrides=["+dataset=synthetic"])


@pytest.fixture(scope="module")
def data():
    torch.set_num_threads(1)
    recs = [generate(a, s, t) for a in ACTS for s in (1, 2, 3) for t in (1, 2)]
    return [r.positions for r in recs], np.array([r.label for r in recs]), np.array([r.subject for r in recs])


def _defaults(cls):
    return {k: p.default for k, p in inspect.signature(cls.__init__).parameters.items()
            if p.default is not inspect.Parameter.empty}


def _plain(node):
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=True)


def test_component_defaults_equal_the_app_config(app_cfg):
    from omegaconf import OmegaConf

    from haul.classifiers.linear import LinearSVMClassifier
    from haul.classifiers.svm import SVMClassifier
    from haul.encoders.gmm import GMMEncoder
    from haul.estimators._config import option_defaults

    assert (app_cfg.encoder.name, app_cfg.classifier.name) == ("fisher", "linear_svm")
    for cls, group, name in ((GMMEncoder, "encoder", "gmm"), (SVMClassifier, "classifier", "svm"),
                             (LinearSVMClassifier, "classifier", "linear_svm")):
        node = OmegaConf.create(option_defaults(group, name))
        d = _defaults(cls)
        for k, v in _plain(node).items():
            if k != "name" and k in d:
                got = list(d[k]) if isinstance(d[k], tuple) else d[k]
                assert got == v, f"{cls.__name__}({k}={d[k]!r}) but the app's {name}.{k} is {v!r}"


def test_estimator_defaults_equal_the_app_config(app_cfg):
    from haul.imitation import TrajectoryLearner as PerClass

    rec = haul.ActionRecognizer()
    cfg = rec.config()
    for g in ("skeleton", "features", "aligner", "encoder", "classifier", "mode"):
        app = _plain(app_cfg[g])
        assert _plain(cfg[g]) == {**app, **({} if g != "mode" else {"groups_per_subject": 2})}, g
    assert _plain(haul.ActionRecognizer.from_config(app_cfg).config()) == _plain(cfg)
    t, d = app_cfg.trajectory, _defaults(haul.TrajectoryLearner)
    assert {k: d[k] for k in ("K", "covariance", "reg_covar", "tol", "max_iter", "init")} == \
        {k: t[k] for k in ("K", "covariance", "reg_covar", "tol", "max_iter", "init")}
    assert d["length"] == app_cfg.aligner.length and d["random_state"] == app_cfg.seed
    assert haul.TrajectoryLearner.from_config(app_cfg).get_params() == haul.TrajectoryLearner().get_params()
    per_class = PerClass()
    assert (per_class.K, per_class.length, per_class.gmm_options["reg_covar"]) == (t.K, app_cfg.aligner.length, t.reg_covar)
    assert haul.RobotRetargeter().robot == app_cfg.robot.name


def test_svm_rejects_unknown_keys():
    from haul.classifiers.svm import SVMClassifier

    with pytest.raises(TypeError, match="unknown options"):
        SVMClassifier(C=1.0, bogus=2)
    assert SVMClassifier(name="svm").C == 1000.0


def test_sklearn_conventions():
    from sklearn.base import clone

    rec = haul.ActionRecognizer(K=3, options={"classifier": {"C": 10.0}})
    c = clone(rec)
    assert c.get_params() == rec.get_params() and c is not rec
    assert c.set_params(K=4, mode="batch") is c and c.K == 4 and c.config().mode.name == "batch"
    with pytest.raises(ValueError, match="unknown config groups"):
        haul.ActionRecognizer(options={"encodr": {}}).config()
    assert clone(haul.TrajectoryLearner(K=3)).K == 3
    assert clone(haul.RobotRetargeter(options={"ik": {"iterations": 5}})).options == {"ik": {"iterations": 5}}


def test_recognizer_in_cross_val_score_grouped_by_subject(data):
    from sklearn.model_selection import GroupKFold, cross_val_score

    X, y, subjects = data
    rec = haul.ActionRecognizer(features="limb_diff", K=3)
    scores = cross_val_score(rec, X, y, groups=subjects, cv=GroupKFold(n_splits=3))
    assert scores.shape == (3,) and scores.mean() >= 0.8, scores
    fitted = rec.fit(X, y, groups=subjects)
    assert fitted is rec and list(rec.classes_) == sorted(ACTS)
    assert rec.score(X[:6], y[:6]) == 1.0


def test_trajectory_learner_and_retargeter(data):
    X, y, _ = data
    squats = [x for x, a in zip(X, y) if a == "squat"]
    m = haul.TrajectoryLearner(K=3, length=50).fit(squats[:4])
    assert m.partial_fit(squats[4]) is m and m.n_demos_ == 5
    g = m.generate()
    assert g["joints"].shape == (50, 16, 3) and np.isfinite(g["joints"]).all()
    assert np.isfinite(m.score(squats[5:]))
    # partial_fit from scratch works demo by demo
    s = haul.TrajectoryLearner(K=2, length=30)
    for x in squats[:3]:
        s.partial_fit(x)
    assert s.n_demos_ == 3 and s.generate()["joints"].shape == (30, 16, 3)
    r = haul.RobotRetargeter()
    q = r.retarget(g["joints"])
    assert q.shape == (50, len(r.joint_names_)) and np.isfinite(q).all()
    assert r.report_["error_after_mean"] < 0.05


def test_every_stream_keyword_of_the_library_has_the_apps_default():
    """ActionRecognizer.online, label_stream and OnlineRecognizer take the options of
    haul.stream.OnlineRecognizer under the names and defaults of cfg.stream (StreamConfig)."""
    import dataclasses

    from haul.schema import StreamConfig
    from haul.stream import OnlineRecognizer, label_stream

    app = {f.name: getattr(StreamConfig, f.name) for f in dataclasses.fields(StreamConfig)}
    online = set(_defaults(OnlineRecognizer)) - {"fps"}  # fps: None in the library, the input's rate in the app
    assert online <= set(app), online - set(app)
    for fn in (OnlineRecognizer.__init__, label_stream, haul.ActionRecognizer.online):
        params = inspect.signature(fn).parameters
        missing = online - set(params)
        assert not missing or fn is label_stream and missing == {"live_memory"}, (fn.__qualname__, missing)
        for k, p in params.items():  # skeleton: the model's training one in the app, the library's None
            if k in app and k not in ("fps", "skeleton") and p.default is not inspect.Parameter.empty:
                assert p.default == app[k], f"{fn.__qualname__}({k}={p.default!r}) but stream.{k} is {app[k]!r}"


def test_recognizer_online_labels_a_live_stream_as_task_stream_does(data):
    from haul.stream import label_stream

    X, y, subjects = data
    rec = haul.ActionRecognizer(K=3).fit(X, y, groups=subjects)  # encoder=fisher classifier=linear_svm, the defaults
    pos = np.concatenate(X[:5])
    online = rec.online(window=20, hop=5)
    live = online.extend(pos)
    last = online.finish()
    got = live + ([last] if last else [])
    ref = label_stream(online.fast, pos, rec.skeleton, window=20, hop=5)
    assert [(w["start"], w["end"], w["label"]) for w in got] == [(w["start"], w["end"], w["label"]) for w in ref["windows"]]
    assert online.frame_labels() == ref["frame_labels"]
    # arrays are taken at 30 fps (as_records): a 60 fps stream is resampled to it
    assert online.fast.fps == 30.0 and online.rate == 1.0 and rec.online(fps=60.0).rate == 0.5
    # two people: each body's windows are its stream's alone
    multi = rec.online(window=20, hop=5, bodies=True)
    other = np.concatenate(X[5:8])
    for k in range(max(len(pos), len(other))):
        for body, frames in ((3, pos), (8, other)):
            if k < len(frames):
                multi.push(body, frames[k])
    multi.finish()
    assert [(w["start"], w["end"], w["label"]) for w in multi.windows if w["body"] == "3"] == \
        [(w["start"], w["end"], w["label"]) for w in ref["windows"]]
    assert multi.bodies["3"].frame_labels() == ref["frame_labels"] and multi.bodies["8"].n_frames == len(other)
    with pytest.raises(Exception, match="fast path"):
        haul.ActionRecognizer(encoder="gmm", classifier="svm", K=2).fit(X[:12], y[:12]).online()
