"""Windows cut from a logged session, read back from the session's own MCAP log: frames, map,
skill and labels against the log's own samples; shards written atomically and read back."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tracks.racing_line import read_raceline_csv, shipped_path
from drivers.scripted import PathFollower
from sim.logs.reader import read_log
from sim.logs.schema import TOPIC_INSTRUCTION
from sim.run import drive
from sim.world import build_world
from coach.datasets import ShardError, list_shards, read_shard, write_shard
from coach.features import (FUTURE_S, HISTORY_FEATURES, HISTORY_S, MAP_AHEAD_M, MAP_BEHIND_M,
                            MAP_POINTS, RATE_HZ)
from coach.windows import cut_windows
from tracks.catalog import load_track
from vehicles.params import load_vehicle


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    track, params = load_track("thunderhill_west"), load_vehicle()
    line = read_raceline_csv(shipped_path(track.name, params.name))
    path = tmp_path_factory.mktemp("windows") / "follower.mcap"
    follower = PathFollower(track, speed_mps=22.0, lateral_g=0.5, offset_m=1.0,
                            wheelbase_m=params.chassis.wheelbase_m)
    drive(build_world(track, params), follower, 30.0, log_paths=[path])
    return track, line, read_log(path)


def test_windows_span_the_session_in_the_cars_frame(session) -> None:
    track, line, log = session
    w = cut_windows(log, track, line, stride_s=1.0)
    st = log.topics["/vehicle/state"]
    expected = int(np.floor((st["t"][-1] - st["t"][0] - HISTORY_S + 1 / RATE_HZ - FUTURE_S)
                            / 1.0 + 1e-9)) + 1
    assert w.count == expected
    assert w.history.shape[1:] == (int(HISTORY_S * RATE_HZ), len(HISTORY_FEATURES))
    # at t0 the car is at its own origin, pointing along x
    np.testing.assert_allclose(w.history[:, -1, :4], np.tile([0, 0, 1, 0], (w.count, 1)),
                               atol=1e-9)
    # the future runs ahead of the car: after 1 s it is about a second's travel forward
    k = int(RATE_HZ) - 1
    i = np.searchsorted(st["t"], w.t0_s[-1])
    assert w.future[-1, k, 0] == pytest.approx(st["vx"][i], rel=0.1)
    assert abs(w.future[-1, k, 1]) < 0.2 * w.future[-1, k, 0]
    # the distance between consecutive history samples is the speed over the sample time
    step = np.linalg.norm(np.diff(w.history[-1, :, :2], axis=0), axis=1)
    np.testing.assert_allclose(step, w.history[-1, 1:, 4] / RATE_HZ, rtol=0.1, atol=0.05)


def test_the_history_holds_the_cars_errors_against_the_racing_line(session) -> None:
    """The follower drives 1 m left of the centre line at 22 m/s: its offset from the racing
    line is 1 m less the line's offset there, its speed over the line's 22 m/s less the
    line's, sample by sample."""
    track, line, log = session
    w = cut_windows(log, track, line, stride_s=2.0)
    st = log.topics["/vehicle/state"]
    j_off, j_speed = HISTORY_FEATURES.index("offset_from_line_m"), \
        HISTORY_FEATURES.index("speed_over_line_mps")
    for i in range(w.count):
        k = np.searchsorted(st["t"], w.t0_s[i])
        s = float(st["s"][k])
        n_line = np.interp(s, line.s_m, line.n_m, period=track.length_m)
        v_line = np.interp(s, line.s_m, line.vx_mps, period=track.length_m)
        assert w.history[i, -1, j_off] == pytest.approx(st["n"][k] - n_line, abs=0.05)
        assert w.history[i, -1, j_speed] == pytest.approx(st["vx"][k] - v_line, abs=0.3)


def test_the_local_map_is_the_road_around_the_car(session) -> None:
    track, line, log = session
    w = cut_windows(log, track, line)
    at_car = int(round(MAP_BEHIND_M / (MAP_BEHIND_M + MAP_AHEAD_M) * (MAP_POINTS - 1)))
    left, centre, right, racing = (w.map[:, j, at_car] for j in range(4))
    # the follower drives 1 m left of the centre line: the centre is about 1 m to its right,
    # the left edge to its left and the right edge to its right, all about beside the car
    np.testing.assert_allclose(centre[:, 1], -1.0, atol=0.35)
    assert np.all(left[:, 1] > 1.0) and np.all(right[:, 1] < -1.0)
    assert np.all(np.abs(centre[:, 0]) < 3.0)
    assert w.map_mask.all()


def test_skill_is_the_windows_own_driving(session) -> None:
    track, line, log = session
    w = cut_windows(log, track, line)
    st = log.topics["/vehicle/state"]
    length = track.length_m
    for j in (0, w.count // 2, w.count - 1):
        t0 = w.t0_s[j]
        inside = (st["t"] >= t0 - HISTORY_S + 1 / RATE_HZ - 1e-9) & (st["t"] <= t0 + FUTURE_S + 1e-9)
        n_line = np.interp(st["s"][inside], line.s_m, line.n_m, period=length)
        v_line = np.interp(st["s"][inside], line.s_m, line.vx_mps, period=length)
        assert w.skill[j, 1] == pytest.approx(np.mean(np.abs(st["n"][inside] - n_line)), rel=0.05)
        assert w.skill[j, 2] == pytest.approx(np.mean(st["vx"][inside] / v_line), rel=0.03)
        assert w.skill[j, 3] == pytest.approx(np.mean(st["wheels_off"][inside] >= 2), abs=0.05)
    assert np.all(w.skill[:, 0] >= 0.0)
    # its habits: the oracle's immediate scores (gamma 0) replayed on the log, averaged over
    # each window's decisions
    from coach.ceiling import replay_oracle
    from coach.features import SKILL_FEATURES

    again = replay_oracle(log.path, line, length)
    habits = [SKILL_FEATURES.index(f"habit_{c}_score") for c in
              ("brake", "accelerate", "stay_left", "stay_right", "turn")]
    for j in (0, w.count // 2, w.count - 1):
        t0 = w.t0_s[j]
        inside = (again.decision_t_s >= t0 - HISTORY_S + 1 / RATE_HZ - 1e-9) & \
            (again.decision_t_s <= t0 + FUTURE_S + 1e-9)
        np.testing.assert_allclose(w.skill[j, habits], again.scores[inside].mean(axis=0),
                                   atol=1e-9)
    # the follower keeps 1 m left of the centre line, not on the racing line: it has lateral
    # habits
    assert w.skill[:, habits[2]].max() + w.skill[:, habits[3]].max() > 0.1


def test_labels_are_the_instructions_in_the_future_horizon(session) -> None:
    track, line, log = session
    w = cut_windows(log, track, line)
    assert not w.labelled.any() and not w.labels.any()  # an uncoached session: unlabelled
    spoken = {"t": np.array([12.0, 12.5, 20.0]),
              "category": np.array(["brake", "turn", "stay_left"], dtype=object)}
    coached = dataclasses.replace(log, topics={**log.topics, TOPIC_INSTRUCTION: spoken},
                                  metadata={**log.metadata, "coach": "oracle"})
    w = cut_windows(coached, track, line)
    assert w.labelled.all()
    for j, t0 in enumerate(w.t0_s):
        expect = {c for t, c in zip(spoken["t"], spoken["category"]) if t0 < t <= t0 + FUTURE_S}
        got = {c for c, on in zip(("brake", "accelerate", "stay_left", "stay_right", "turn"),
                                  w.labels[j]) if on}
        assert got == expect


def test_the_applicable_label_is_what_the_teacher_scored_in_its_horizon(session) -> None:
    """A category applies to a window where the teacher's score of it reached
    ``APPLICABLE_SCORE`` at a decision within ``applicable_s`` after the anchor, spoken or not;
    the soft target is its highest score there over the reference, at most 1."""
    from coach.targets import APPLICABLE_SCORE, target_arrays

    track, line, log = session
    w = cut_windows(log, track, line)
    assert not w.scored.any() and not w.applicable.any()  # no scores logged: no label
    times = np.arange(5.0, 25.0, 0.1)
    scores = np.zeros((times.size, 5))
    scores[(times > 12.0) & (times < 12.35), 0] = 2.0 * APPLICABLE_SCORE   # brake, clearly
    scores[(times > 18.0) & (times < 18.55), 3] = 0.6 * APPLICABLE_SCORE   # stay_right, not
    judged = {"t": times, "scores": scores, "bar": np.ones(times.size),
              "spoke": np.array([None] * times.size, dtype=object)}
    scored = dataclasses.replace(log, topics={**log.topics, "/coach/scores": judged})
    for horizon in (0.5, 2.0):
        w = cut_windows(scored, track, line, applicable_s=horizon)
        assert w.scored.all() and not w.labelled.any()
        for j, t0 in enumerate(w.t0_s):
            inside = (times > t0) & (times <= t0 + horizon + 1e-9)
            peak = scores[inside].max(axis=0) if inside.any() else np.zeros(5)
            np.testing.assert_allclose(w.scores[j], peak)
            np.testing.assert_array_equal(w.applicable[j], peak >= APPLICABLE_SCORE)
        assert w.applicable[:, 0].any() and not w.applicable[:, 3].any()
        soft, has = target_arrays(w, "applicable", soft=True)
        assert has.all() and soft.max() == 1.0
        assert soft[:, 3].max() == pytest.approx(0.6)


def test_shards_round_trip_atomically_and_bad_ones_are_named(session, tmp_path) -> None:
    track, line, log = session
    w = cut_windows(log, track, line)
    path = write_shard(w, tmp_path, 3)
    assert list_shards(tmp_path) == [path] and [p.name for p in tmp_path.iterdir()] == [path.name]
    back = read_shard(path)
    for f in dataclasses.fields(w):
        np.testing.assert_array_equal(getattr(back, f.name), getattr(w, f.name))
    cut = tmp_path / "shard-00004.npz"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ShardError, match="shard-00004.npz"):
        read_shard(cut)
    with pytest.raises(ShardError, match="no such shard"):
        read_shard(tmp_path / "shard-00009.npz")


def test_an_old_json_log_cuts_the_windows_of_its_protobuf_twin(session, tmp_path) -> None:
    """Sessions are logged with protobuf's high-rate topics; a log of before, all JSON, cuts
    the same windows, value for value."""
    from sim.logs.convert import convert_log

    track, line, log = session
    assert log.encodings["/vehicle/state"] == "protobuf"
    old = tmp_path / "old.mcap"
    convert_log(log.path, old, "json")
    as_json = read_log(old)
    assert set(as_json.encodings.values()) == {"json"}
    new, before = cut_windows(log, track, line), cut_windows(as_json, track, line)
    assert len(new.t0_s) > 10
    for item in dataclasses.fields(new):
        a, b = getattr(new, item.name), getattr(before, item.name)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=item.name)
