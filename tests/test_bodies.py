"""Telling the people of one file apart (haul.data.bodies) and the sources' read_bodies."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from haul.data.bodies import track_bodies
from haul.data.sources.kinect import MsrDailySource, kinect_to_canonical
from haul.data.sources.ntu import NtuRgbdSource
from tests.fuzzing import ntu_pose, ntu_text
from tests.test_source_kinect import msr_daily_text, skeleton, write


def _person(T, x0, rng):
    """A person standing at ``x0`` (metres, camera frame) whose joints sway a little, (T, 20, 3)."""
    base = skeleton() + np.array([x0, 0.0, 0.0])
    return base[None] + 0.02 * np.sin(np.arange(T)[:, None, None] / 5.0 + rng.normal(size=(1, 20, 3)))


def test_two_people_in_any_order_keep_their_ids_and_a_new_one_gets_the_next():
    rng = np.random.default_rng(0)
    a, b, c = _person(60, -0.6, rng), _person(60, 0.7, rng), _person(60, 0.7, rng)
    frames, who = [], []
    for t in range(60):
        here = [("a", a[t])] + ([("b", b[t])] if 10 <= t < 30 else []) + ([("c", c[t])] if t >= 45 else [])
        order = rng.permutation(len(here))  # a file without ids lists them in no fixed order
        frames.append(np.array([here[k][1] for k in order]).reshape(-1, 20, 3))
        who.append([here[k][0] for k in order])
    ids = track_bodies(frames, 30.0)
    got = {(t, n): ids[t, k] for t in range(60) for k, n in enumerate(who[t])}
    assert {got[t, "a"] for t in range(60)} == {0} and {got[t, "b"] for t in range(10, 30)} == {1}
    # c stands where b stood, but 15 frames (0.5 s) later: within reach of b's track (0.3 m + 1 m/s x 0.5 s)
    assert {got[t, "c"] for t in range(45, 60)} == {1}
    # ... and a person far from anyone seen is another one
    far = [f.copy() for f in frames]
    for t in range(45, 60):
        k = who[t].index("c")
        far[t][k] += np.array([2.5, 0.0, 0.0])
    ids = track_bodies(far, 30.0)
    assert {ids[t, who[t].index("c")] for t in range(45, 60)} == {2}
    assert (ids[0] == [0, -1]).all() and track_bodies([], 30.0).shape == (0, 0)
    with pytest.raises(ValueError):
        track_bodies([np.zeros((1, 20, 3)), np.zeros((1, 19, 3))], 30.0)


def test_msr_daily_read_bodies_gives_each_person_of_a_file_from_the_frame_first_seen(tmp_path):
    rng = np.random.default_rng(1)
    T = 80
    a, b = _person(T, -0.6, rng), _person(T, 0.7, rng)
    frames = []
    for t in range(T):
        here = [a[t]] + ([b[t]] if 20 <= t < 70 and not 40 <= t < 55 else [])  # b: lost 15 frames (> max_gap 10)
        frames.append(here if t % 2 else here[::-1])
    path = write(tmp_path / "a12_s02_e01_skeleton.txt", msr_daily_text(frames))
    src = MsrDailySource(tmp_path, progress=False)
    one, two = src.read_bodies(path)
    assert (one.meta["body"], one.meta["first_frame"], one.n_frames) == ("1", 0, T)
    assert (two.meta["body"], two.meta["first_frame"], two.n_frames) == ("2", 20, 50)
    assert one.label == two.label == "lie_down_on_sofa" and one.subject == "2" and two.meta["bodies"] == 2
    np.testing.assert_allclose(one.positions, kinect_to_canonical(a), atol=1e-5)
    np.testing.assert_allclose(two.positions[:20], kinect_to_canonical(b[20:40]), atol=1e-5)
    assert not two.positions[20:35].any() and two.meta["untracked_frames"] == 15  # left without a skeleton
    np.testing.assert_allclose(two.positions[35:], kinect_to_canonical(b[55:70]), atol=1e-5)
    # read_file still follows one person through the file
    (rec,) = src.read_file(path)
    np.testing.assert_allclose(rec.positions, kinect_to_canonical(a), atol=1e-5)
    # a person seen in fewer than min_frames frames is dropped, and the others keep their numbers
    short = [[a[t]] + ([b[t]] if t < 5 else []) for t in range(T)]
    (only,) = src.read_bodies(write(tmp_path / "s" / "a12_s02_e02_skeleton.txt", msr_daily_text(short)))
    assert only.meta["body"] == "1" and src.dropped[-1].endswith("(body 2)")


def test_ntu_read_bodies_gives_every_tracking_id(tmp_path):
    states = np.full(25, 2)
    frames = [[("11", ntu_pose(t, wave=0.0), states)] + ([("22", ntu_pose(t, offset=(-0.8, 0, 3.4)), states)] if t >= 8 else [])
              for t in range(30)]
    path = write(tmp_path / "S002C001P007R001A055.skeleton", ntu_text(frames))
    src = NtuRgbdSource(tmp_path, progress=False, min_frames=3)
    one, two = src.read_bodies(path)
    assert [(r.meta["body"], r.meta["body_id"], r.meta["first_frame"], r.n_frames) for r in (one, two)] == \
        [("1", "11", 0, 30), ("2", "22", 8, 22)]
    assert one.label == two.label == "A055" and two.meta["mutual"] and two.meta["bodies"] == ["11", "22"]
    assert src.read_file(path)[0].meta["body_id"] == "22"  # read_file keeps the one who moves most


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 4), T=st.integers(1, 40))
def test_well_apart_people_are_told_apart_whatever_the_order_and_the_frames_they_miss(seed, n, T):
    """People standing 1 m or more apart, each missing from some frames, listed in any order:
    every skeleton gets its own person's track, the tracks numbered by first appearance."""
    rng = np.random.default_rng(seed)
    people = [_person(T, 1.2 * i, rng) for i in range(n)]
    seen = rng.random((T, n)) < 0.7
    frames, who = [], []
    for t in range(T):
        here = [int(i) for i in rng.permutation(np.flatnonzero(seen[t]))]
        frames.append(np.array([people[i][t] for i in here]).reshape(-1, 20, 3))
        who.append(here)
    ids = track_bodies(frames, 30.0)
    order = list(dict.fromkeys(i for here in who for i in here))  # people by first appearance
    for t, here in enumerate(who):
        assert [ids[t, k] for k in range(len(here))] == [order.index(i) for i in here]
        assert (ids[t, len(here):] == -1).all()


@pytest.mark.shared
def test_the_real_msr_daily_files_hold_one_person_each_as_read_file_reads_them(shared_data):
    """On the two real MSR Daily Activity 3D files (one skeleton a frame), ``read_bodies`` gives
    one person: the record ``read_file`` gives, from frame 0."""
    src = MsrDailySource(shared_data / "msr-daily", progress=False)
    for path in src.list_files():
        (rec,) = src.read_file(path)
        (body,) = src.read_bodies(path)
        assert (body.meta["body"], body.meta["first_frame"], body.meta["bodies"]) == ("1", 0, 1)
        np.testing.assert_array_equal(body.positions, rec.positions)
        assert (body.label, body.subject, body.take) == (rec.label, rec.subject, rec.take)
