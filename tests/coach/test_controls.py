"""The control teachers: the mirror judges every error reversed, the oracle at an accuracy keeps that share of its categories, the placebo at random times speaks at the oracle's rate whatever the student does."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from coach.coaching import CoachError, teacher_for
from coach.controls import AccurateOracle, MirrorTeacher, RandomPlacebo
from coach.instructions import CATEGORIES, INDEX, Instruction
from coach.oracle import APPROACH_S, JUDGE_S, TURN_IN_WINDOW_S, OracleSettings, OracleTeacher
from tracks.racing_line import read_raceline_csv, shipped_path

DT = 0.02


@pytest.fixture(scope="module")
def line():
    return read_raceline_csv(shipped_path("thunderhill_west", "lc500"))


def _length(line) -> float:
    return float(line.s_m[-1] + (line.s_m[1] - line.s_m[0]))


def _stretch(line, s0, d_n, d_v, x_turn):
    """A judged stretch [samples, fields, cars] of students at stations ``s0`` [cars] on the
    line's speed plus ``d_v``, offset ``d_n`` from it, turning ``x_turn`` (a share) more than
    it, with the pedals the line uses."""
    length = _length(line)
    samples = []
    s = s0.copy()
    for _ in range(int(JUDGE_S / DT) + 1):
        at = lambda values: np.interp(s, line.s_m, values, period=length)  # noqa: E731
        v = np.maximum(at(line.vx_mps) + d_v, 1.0)
        n = at(line.n_m) + d_n
        r = v * at(line.r_radps / line.vx_mps) * (1.0 + x_turn)
        accel = at(line.ax_mps2)
        samples.append(np.vstack([s, n, v, r, np.where(accel > 0.5, 1.0, 0.2),
                                  np.where(accel < -3.0, 0.6, 0.0)]))
        # the same stations whatever the errors (the stretches compared are of one place)
        s = np.mod(s + at(line.vx_mps) * DT, length)
    return np.stack(samples)


def test_the_mirror_judges_each_error_as_the_oracle_judges_its_reverse(line) -> None:
    rng = np.random.default_rng(3)
    cars = 400
    s0 = rng.uniform(0.0, _length(line), cars)
    d_n, d_v, x = rng.normal(0, 1.5, cars), rng.normal(0, 3.0, cars), rng.normal(0, 0.3, cars)
    oracle = OracleTeacher(line, _length(line), cars)
    mirror = MirrorTeacher(line, _length(line), cars)
    reversed_stretch = _stretch(line, s0, -d_n, -d_v, -x)
    reversed_scores = oracle.scores(reversed_stretch)
    stretch = _stretch(line, s0, d_n, d_v, x)
    mirrored = mirror.scores(stretch)
    # the context of a judgement (the approach to a braking point, the turn-in window) is
    # measured in time at the car's own speed, so it is the same for both only where the two
    # speeds put the car on the same side of each window's edge
    c, s_end = oracle.corners, stretch[-1, 0]
    k = c.section(s_end)
    to_brake = np.mod(c.brake_s_m[(k + 1) % c.count] - s_end, _length(line))
    to_turn_in = c.ahead_m(s_end, c.turn_in_s_m)
    v, v_reversed = stretch[-1, 2], reversed_stretch[-1, 2]
    same = (to_brake <= v * APPROACH_S) == (to_brake <= v_reversed * APPROACH_S)
    before, after = TURN_IN_WINDOW_S
    same &= ((to_turn_in <= v * before) == (to_turn_in <= v_reversed * before)) & \
        ((to_turn_in >= -v * after) == (to_turn_in >= -v_reversed * after))
    assert same.sum() > 0.8 * cars
    np.testing.assert_allclose(mirrored[:, same], reversed_scores[:, same], atol=1e-9)
    assert (mirrored.max(axis=0) > 0.2).mean() > 0.5  # it does speak: the errors are large
    # and it is not the oracle: the oracle tells these students the opposite
    straight = oracle.scores(_stretch(line, s0, d_n, d_v, x))
    left, right = INDEX["stay_left"], INDEX["stay_right"]
    told_left = mirrored[left] > 0.5
    assert told_left.sum() > 20 and np.all(straight[left][told_left] == 0.0)
    assert np.all(straight[right][told_left] > 0.0)


def test_a_student_right_of_the_line_is_told_by_the_mirror_to_stay_right(line) -> None:
    length = _length(line)
    mirror = MirrorTeacher(line, length, 1)
    s = np.zeros(1)
    for step in range(int(120.0 / DT)):
        v = np.interp(s, line.s_m, line.vx_mps, period=length)
        n = np.interp(s, line.s_m, line.n_m, period=length) - 2.0
        r = v * np.interp(s, line.s_m, line.r_radps / line.vx_mps, period=length)
        mirror.observe(step * DT, s, n, v, r, np.ones(1), np.zeros(1))
        s = np.mod(s + v * DT, length)
    said = [i.category for i in mirror.spoken]
    assert len(said) >= 15 and said.count("stay_right") > 0.8 * len(said)
    assert "stay_left" not in said and {i.source for i in mirror.spoken} == {"mirror"}


class _Always:
    """An oracle stand-in: ``category`` to every car at every sample."""

    def __init__(self, category, cars):
        self.category, self.cars, self.t = category, cars, 0.0

    def watch(self, obs, throttle, brake):
        self.t += 0.1
        return [Instruction(self.t, car, self.category, "oracle") for car in range(self.cars)]


@pytest.mark.parametrize("accuracy", [1.0, 0.75, 0.5, 0.0])
def test_the_oracle_at_an_accuracy_keeps_that_share_and_replaces_the_rest_evenly(
        line, accuracy) -> None:
    teacher = AccurateOracle(line, _length(line), 2, accuracy, seed=5)
    teacher.oracle = _Always("turn", 2)
    said = [ins for _ in range(2000) for ins in teacher.watch(None, None, None)]
    assert [i.t_s for i in said] == pytest.approx([0.1 * (k // 2 + 1) for k in range(4000)])
    kept = np.mean([i.category == "turn" for i in said])
    assert abs(kept - accuracy) < 4 * math.sqrt(accuracy * (1 - accuracy) / 4000) + 1e-9
    others = [sum(i.category == c for i in said) for c in CATEGORIES if c != "turn"]
    expected = (1 - accuracy) * 4000 / 4
    assert all(abs(k - expected) < 4 * math.sqrt(expected + 1) for k in others)
    assert {i.source for i in said} == {"oracle"}


def _obs(t, cars, wheels_off=None, vx=25.0, vy=None, yaw_rate=None):
    return SimpleNamespace(state=SimpleNamespace(t=np.full(cars, t), vx=np.full(cars, vx),
                                                 vy=np.zeros(cars) if vy is None else vy,
                                                 yaw_rate=np.zeros(cars) if yaw_rate is None
                                                 else yaw_rate),
                           position=SimpleNamespace(wheels_off=np.zeros(cars, int)
                                                    if wheels_off is None else wheels_off))


def test_the_placebo_at_random_times_speaks_at_the_oracles_rate_and_says_anything() -> None:
    settings = OracleSettings()
    cars, seconds = 4, 4000.0
    teacher = RandomPlacebo(cars, seed=(1, 23), car_ids=[10, 11, 12, 13])
    for step in range(int(seconds / DT)):
        teacher.watch(_obs(step * DT, cars), None, None)
    for car in range(cars):
        t = np.array([i.t_s for i in teacher.spoken if i.car == car])
        gaps = np.diff(t)
        assert gaps.min() >= settings.min_gap_s - 1e-9
        # the mean gap: the oracle's interval, within the sampling error of ~1000 gaps (the
        # decisions at 10 Hz add at most a tick)
        assert abs(gaps.mean() - settings.interval_s) < 0.25
    counts = np.array([sum(i.category == c for i in teacher.spoken) for c in CATEGORIES])
    n = counts.sum()
    assert np.all(np.abs(counts - n / 5) < 4 * math.sqrt(n * 0.16))
    assert {i.source for i in teacher.spoken} == {"random"}


def test_the_placebo_at_random_times_is_the_same_for_a_student_in_any_batch() -> None:
    alone = RandomPlacebo(1, seed=(1, 23), car_ids=[12])
    batch = RandomPlacebo(3, seed=(1, 23), car_ids=[11, 12, 13])
    for step in range(int(300.0 / DT)):
        alone.watch(_obs(step * DT, 1), None, None)
        batch.watch(_obs(step * DT, 3), None, None)
    mine = [(i.t_s, i.category) for i in batch.spoken if i.car == 1]
    assert len(mine) > 30 and mine == [(i.t_s, i.category) for i in alone.spoken]


def test_the_placebo_at_random_times_says_nothing_to_a_car_off_the_road() -> None:
    teacher = RandomPlacebo(2, seed=0)
    for step in range(int(200.0 / DT)):
        teacher.watch(_obs(step * DT, 2, wheels_off=np.array([0, 3])), None, None)
    assert {i.car for i in teacher.spoken} == {0}


def test_the_placebo_at_random_times_says_nothing_to_a_car_that_slides() -> None:
    # car 1 slides at 0.2 rad (5 m/s sideways at 25 m/s), car 0 at 0.1 rad: the one still grips
    teacher = RandomPlacebo(2, seed=0)
    for step in range(int(200.0 / DT)):
        teacher.watch(_obs(step * DT, 2, vy=np.array([2.5, 5.0])), None, None)
    assert {i.car for i in teacher.spoken} == {0}


def test_the_placebo_at_random_times_says_nothing_to_a_car_at_its_limit() -> None:
    # at 25 m/s, car 1 turns at 0.37 rad/s (9.25 m/s^2 sideways, 0.94 g), car 0 at 0.3 (0.76 g)
    teacher = RandomPlacebo(2, seed=0)
    for step in range(int(200.0 / DT)):
        teacher.watch(_obs(step * DT, 2, yaw_rate=np.array([0.3, 0.37])), None, None)
    assert {i.car for i in teacher.spoken} == {0}


def test_a_control_teacher_is_named_and_a_bad_accuracy_refused(line) -> None:
    track = SimpleNamespace(length_m=_length(line))
    assert isinstance(teacher_for("mirror", track, line, 2), MirrorTeacher)
    assert isinstance(teacher_for("random", track, line, 2), RandomPlacebo)
    assert type(teacher_for("oracle", track, line, 2)) is OracleTeacher
    assert isinstance(teacher_for("oracle", track, line, 2, accuracy=0.5), AccurateOracle)
    with pytest.raises(CoachError, match=r"accuracy = 1.5 is outside \[0, 1\]"):
        teacher_for("oracle", track, line, 2, accuracy=1.5)
    with pytest.raises(CoachError, match="only the oracle speaks at an accuracy"):
        teacher_for("mirror", track, line, 2, accuracy=0.5)
    with pytest.raises(CoachError, match="unknown coach 'mirrors'.*mirror, random"):
        teacher_for("mirrors", track, line, 2)
