"""The stage pipeline: stated inputs/outputs, and the stage cache (hits restore what a stage wrote)."""
import json
from types import SimpleNamespace

import numpy as np
import pytest
from omegaconf import OmegaConf

from haul.io import RunOutputs
from haul.pipeline import TASKS, run_stages, stage_name
from haul.pipeline.cache import cached, digest, load_arrays, pack_sequences, unpack_sequences
from haul.tasks.context import RunContext
from haul.timing import StageTimer


def make_ctx(tmp_path, name, **cfg):
    run = tmp_path / name
    return RunContext(cfg=OmegaConf.create({"cache": True, "cache_dir": str(tmp_path / "cache"), **cfg}),
                      registries=None, run_dir=run, outputs=RunOutputs(run), progress=False, timer=StageTimer())


def test_every_task_lists_stages_whose_inputs_come_earlier():
    for task, stages in TASKS.items():
        provided = set()
        for st in stages:
            assert set(st.REQUIRES) <= provided, (task, stage_name(st))
            provided |= set(st.PROVIDES)
            assert "Inputs" in st.__doc__ and "Outputs" in st.__doc__, stage_name(st)
    assert [stage_name(s) for s in TASKS["run"]] == ["load", "preprocess", "labels", "trajectories", "robot", "report"]


def test_orchestrator_refuses_a_missing_input_and_says_what_is_wanted():
    seen = []
    a = SimpleNamespace(__name__="x.a", REQUIRES=(), PROVIDES=("p",), run=lambda ctx, s: seen.append(set(s.wanted)))
    b = SimpleNamespace(__name__="x.b", REQUIRES=("p",), PROVIDES=(), run=lambda ctx, s: seen.append(set(s.wanted)))
    run_stages(None, (a, b))
    assert seen == [{"p"}, set()]
    with pytest.raises(ValueError, match="stage 'b' requires"):
        run_stages(None, (b, a))


def test_cache_hit_restores_files_metrics_lines_and_arrays(tmp_path, capsys):
    calls = []

    def stage(ctx):
        def compute():
            calls.append(1)
            ctx.outputs.write_json("out/a.json", {"v": 1})
            ctx.metrics["stage"] = {"value": 2.5}
            ctx.echo("stage done")
            return {"x": np.arange(6.0).reshape(2, 3)}, {"names": ["a"]}
        return cached(ctx, "demo", digest("demo", 1), compute)

    first, second = make_ctx(tmp_path, "r1"), make_ctx(tmp_path, "r2")
    a1, m1 = stage(first)
    a2, m2 = stage(second)
    assert calls == [1] and first.metrics["cache"] == {"demo": "miss"} and second.metrics["cache"] == {"demo": "hit"}
    np.testing.assert_array_equal(a1["x"], a2["x"])
    assert m1 == m2 == {"names": ["a"]} and second.metrics["stage"] == {"value": 2.5}
    second.outputs.commit()
    assert json.loads((tmp_path / "r2" / "out" / "a.json").read_text()) == {"v": 1}
    assert capsys.readouterr().out.count("stage done") == 2
    assert "echo" not in second.__dict__  # the context's echo is its method again
    # a damaged entry is recomputed, cache=false computes every time
    entry = next((tmp_path / "cache" / "demo").iterdir())
    (entry / "arrays.npz").write_bytes(b"not an npz")
    stage(make_ctx(tmp_path, "r3"))
    off = make_ctx(tmp_path, "r4", cache=False)
    stage(off)
    assert calls == [1, 1, 1] and off.metrics["cache"] == {"demo": "off"}


def test_cached_arrays_are_plain_npz(tmp_path):
    seqs = [np.ones((3, 2), np.float32), np.zeros((5, 2), np.float32)]
    packed = pack_sequences("s", seqs)
    np.savez(tmp_path / "a.npz", **packed)
    back = unpack_sequences("s", load_arrays(tmp_path / "a.npz"))  # allow_pickle=False
    assert [b.shape for b in back] == [(3, 2), (5, 2)]
    with pytest.raises(TypeError, match="Python objects"):
        from haul.pipeline.cache import save_arrays

        save_arrays(tmp_path / "b.npz", {"o": np.array([{"a": 1}], dtype=object)})
    assert digest("a", {"k": 1}) != digest("a", {"k": 2}) and digest("a", {"k": 1}) == digest("a", {"k": 1})


@pytest.mark.slow
def test_second_run_restores_the_cached_stages(tmp_path):
    from tests.test_app import haul

    small = ["dataset.options.n_subjects=3", "dataset.options.n_reps=2", "dataset.classes=[squat,wave_right,sit_down]",
             "dataset.train_subjects=[1,2]", "dataset.test_subjects=[3]", "trajectory.plot_classes=1", "playback=none"]
    haul(f"hydra.run.dir={tmp_path / 'a'}", *small, cwd=tmp_path)
    p = haul(f"hydra.run.dir={tmp_path / 'b'}", "encoder.K=5", *small, cwd=tmp_path)
    a, b = (json.loads((tmp_path / r / "metrics.json").read_text()) for r in "ab")
    assert set(a["cache"].values()) == {"miss"} and set(b["cache"].values()) == {"hit"}
    assert a["trajectory"]["classes"].keys() == b["trajectory"]["classes"].keys()
    assert a["robot"]["ik_error_after_mean_m"] == b["robot"]["ik_error_after_mean_m"]
    assert "trajectories of 3 classes" in p.stdout and "robot nao" in p.stdout
    for f in ("trajectories/squat.npz", "trajectories.pt", "robot/squat_naoqi.json", "generalisation.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    assert (tmp_path / "outputs" / ".cache" / "trajectories").is_dir()


def test_the_records_digest_tells_records_with_other_times_apart():
    """Tracked frames at their times (UTKinect with resample_fps=null): the same positions at other
    times are other records, whose cached features must not be reused."""
    from haul.data.record import SkeletonRecord
    from haul.pipeline.cache import records_digest

    pos = np.zeros((4, 20, 3), np.float32)
    pos[:, :, 2] = np.arange(4)[:, None]
    kw = dict(skeleton="kinect20", label="a", subject="1", take="1", path="x")
    even = SkeletonRecord(pos, 30.0, **kw)
    sparse = SkeletonRecord(pos, 30.0, times=np.array([0.0, 2, 4, 6]) / 30, **kw)
    other = SkeletonRecord(pos, 30.0, times=np.array([0.0, 1, 4, 6]) / 30, **kw)
    digests = {records_digest([r]) for r in (even, sparse, other)}
    assert len(digests) == 3 and records_digest([sparse]) == records_digest([SkeletonRecord(pos, 30.0, times=sparse.times, **kw)])
