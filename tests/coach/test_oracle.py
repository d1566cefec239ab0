"""The oracle teacher on synthetic students along Thunderhill's racing line: it says what the
student does wrong, where it does it, at a human rate, and gamma moves it from the moment to the
habit."""

from __future__ import annotations

import numpy as np
import pytest

from coach.instructions import CATEGORIES
from coach.oracle import JUDGE_S, OracleSettings, OracleTeacher
from tracks.racing_line import read_raceline_csv, shipped_path

DT = 0.02


@pytest.fixture(scope="module")
def line():
    return read_raceline_csv(shipped_path("thunderhill_west", "lc500"))


def _drive(line, seconds, offset=lambda s, t: 0.0 * s, faster=lambda s, t: 0.0 * s,
           cars=1, settings=OracleSettings(), braking=lambda accel: accel < -3.0,
           sideslip_rad=None, lateral_mps2=None):
    """A synthetic student per car: the racing line's path and speed, plus an offset (m, left
    positive) and a speed error (m/s) as functions of station and time, on the brake where
    ``braking`` of the line's acceleration says (where the line brakes hard), sliding at
    ``sideslip_rad`` (per car; None: no lateral speed given), turning at the yaw rate that
    makes ``lateral_mps2`` (per car; None: the line's path at its own speed); returns the
    teacher."""
    length = float(line.s_m[-1] + (line.s_m[1] - line.s_m[0]))
    teacher = OracleTeacher(line, length, cars, settings)
    teacher.trace = []  # (t, stations) of the drive, for where an instruction was spoken
    s = np.zeros(cars)
    for step in range(int(seconds / DT)):
        t = step * DT
        v_line = np.interp(s, line.s_m, line.vx_mps, period=length)
        v = np.maximum(v_line + faster(s, t), 3.0)
        n = np.interp(s, line.s_m, line.n_m, period=length) + offset(s, t)
        r = v * np.interp(s, line.s_m, line.r_radps / line.vx_mps, period=length)
        if lateral_mps2 is not None:
            r = lateral_mps2 / v
        accel = np.interp(s, line.s_m, line.ax_mps2, period=length)
        throttle = np.where(accel > 0.5, 1.0, 0.2)
        brake = np.where(braking(accel), 0.6, 0.0)
        vy = None if sideslip_rad is None else v * np.tan(sideslip_rad)
        teacher.observe(t, s, n, v, r, throttle, brake, vy)
        teacher.trace.append((t, s.copy()))
        s = np.mod(s + v * DT, length)
    return teacher


def _categories(teacher, car=0):
    return [i.category for i in teacher.spoken if i.car == car]


def test_a_student_right_of_the_line_is_told_to_stay_left(line) -> None:
    teacher = _drive(line, 200.0, offset=lambda s, t: -2.0 + 0.0 * s)
    said = _categories(teacher)
    assert said.count("stay_left") > 0.8 * len(said) and "stay_right" not in said


@pytest.mark.slow
def test_a_student_too_fast_into_one_corner_is_told_to_brake_there(line) -> None:
    length = float(line.s_m[-1] + (line.s_m[1] - line.s_m[0]))
    teacher = OracleTeacher(line, length, 1)
    k = int(np.argmin(teacher.corners.apex_speed_mps))  # the slowest corner
    brake_s, apex_s = teacher.corners.brake_s_m[k], teacher.corners.apex_s_m[k]

    # from the line's braking point it brakes at 0.3 g where the line brakes at up to 0.8 g
    # (faster than the line into the corner, and within its grip until it nears the apex: no
    # teacher speaks to a car at its limit)
    v_brake = float(np.interp(brake_s, line.s_m, line.vx_mps, period=length))

    def faster(s, t):
        past = np.mod(s - brake_s, length)
        into = past <= np.mod(apex_s - brake_s, length)
        v_line = np.interp(s, line.s_m, line.vx_mps, period=length)
        mine = np.sqrt(np.maximum(v_brake ** 2 - 2.0 * 3.0 * past, 0.0))
        return np.where(into, np.maximum(mine - v_line, 0.0), 0.0)

    teacher = _drive(line, 300.0, faster=faster)
    brakes = [i for i in teacher.spoken if i.category == "brake"]
    assert len(brakes) >= 2  # once a lap at least
    t_trace = np.array([t for t, _ in teacher.trace])
    s_trace = np.array([s[0] for _, s in teacher.trace])
    for ins in brakes:  # where the error is, or on the approach to it
        at = s_trace[np.searchsorted(t_trace, ins.t_s)]
        into = np.mod(at - brake_s, length)
        assert into <= np.mod(apex_s - brake_s, length) or into >= length - 60.0


def test_a_student_braking_early_is_told_to_accelerate_and_not_to_brake(line) -> None:
    """On the brake and slower than the line where the line is not braking hard yet: the
    oracle says accelerate there (for the student, "brake later"); the mirror says brake."""
    from coach.controls import MirrorTeacher
    from coach.instructions import INDEX

    length = float(line.s_m[-1] + (line.s_m[1] - line.s_m[0]))
    oracle = OracleTeacher(line, length, 1)
    mirror = MirrorTeacher(line, length, 1)
    c = oracle.corners
    told = []
    for k in range(c.count):
        brake_s = float(c.brake_s_m[k])
        v_line = float(np.interp(brake_s, line.s_m, line.vx_mps, period=length))
        # the half second up to 10 m before the line's braking point, braking, 4 m/s slower
        s = np.mod(brake_s - 10.0 + np.arange(-int(JUDGE_S / DT), 1) * DT * v_line, length)
        if np.any(np.interp(s, line.s_m, line.ax_mps2, period=length) < -3.0):
            continue  # the line already brakes hard there
        v = np.interp(s, line.s_m, line.vx_mps, period=length) - 4.0
        n = np.interp(s, line.s_m, line.n_m, period=length)
        r = v * np.interp(s, line.s_m, line.r_radps / line.vx_mps, period=length)
        stretch = np.stack([s, n, v, r, np.zeros_like(s), np.full_like(s, 0.5)])[:, None, :]
        scores = oracle.scores(stretch.transpose(2, 0, 1))[:, 0]
        told.append(scores[INDEX["accelerate"]])
        assert scores[INDEX["brake"]] == 0.0
        assert int(np.argmax(mirror.scores(stretch.transpose(2, 0, 1))[:, 0])) == INDEX["brake"]
        # the same, past the line's braking point where it eases off for the apex: a student
        # braking there for its own slower corner is not braking early
        apex_s = float(c.apex_s_m[k])
        s = np.mod(apex_s - 15.0 + np.arange(-int(JUDGE_S / DT), 1) * DT * 15.0, length)
        v = np.interp(s, line.s_m, line.vx_mps, period=length) - 4.0
        stretch = np.stack([s, np.interp(s, line.s_m, line.n_m, period=length), v,
                            v * np.interp(s, line.s_m, line.r_radps / line.vx_mps,
                                          period=length),
                            np.zeros_like(s), np.full_like(s, 0.5)])[:, None, :]
        assert oracle.scores(stretch.transpose(2, 0, 1))[INDEX["accelerate"], 0] == 0.0
    assert len(told) >= 4 and min(told) > 1.0


@pytest.mark.slow
def test_a_student_slow_out_of_the_corners_is_told_to_accelerate(line) -> None:
    length = float(line.s_m[-1] + (line.s_m[1] - line.s_m[0]))
    teacher = OracleTeacher(line, length, 1)
    corners = teacher.corners

    def slower(s, t):
        past_apex = corners.ahead_m(s, corners.apex_s_m) < 0.0
        return np.where(past_apex, -6.0, 0.0)

    said = _categories(_drive(line, 300.0, faster=slower))
    assert said.count("accelerate") > 0.5 * len(said)


def test_a_student_slower_everywhere_is_not_told_to_brake_later(line) -> None:
    """A tenth slower than the line everywhere (less grip than the car's), on the brake wherever
    the line slows, and so still braking where the line eases off for the apex: it brakes for
    its own slower corner there, so it never hears "accelerate" (for it, brake later) between a
    braking point and its apex, and never "brake" (it is not fast)."""
    length = float(line.s_m[-1] + (line.s_m[1] - line.s_m[0]))
    teacher = _drive(line, 200.0, faster=lambda s, t: -0.1 * np.interp(
        s, line.s_m, line.vx_mps, period=length), braking=lambda accel: accel < -0.5)
    c = teacher.corners
    t_trace = np.array([t for t, _ in teacher.trace])
    s_trace = np.array([s[0] for _, s in teacher.trace])
    said = [(i.category, s_trace[np.searchsorted(t_trace, i.t_s)]) for i in teacher.spoken]
    accelerate = [s for category, s in said if category == "accelerate"]
    assert len(accelerate) >= 5  # out of the corners it is still told to get on the power
    assert all(c.ahead_m(np.array([s]), c.apex_s_m)[0] < 0.0 for s in accelerate)
    assert "brake" not in [category for category, _ in said]


def test_turn_is_about_the_path_not_the_yaw_rate_of_a_slower_car(line) -> None:
    """At every turn-in, a student 15% slower on the line's own path rotates 15% less but is
    not turning in late: its turn score is nil. One a metre outside the line turning as the line
    did 25 m back is late and scores high; the same a metre inside it keeps away from the edge
    (a lateral matter, not its turn-in) and scores nil; one where the line is but turning as it
    did 25 m back only lags it, and scores nil. One a metre inside the line turning as the line
    will 25 m on turned in early and scores high."""
    from coach.instructions import INDEX

    length = float(line.s_m[-1] + (line.s_m[1] - line.s_m[0]))
    teacher = OracleTeacher(line, length, 2)
    corners = teacher.corners
    curvature = line.r_radps / line.vx_mps
    for turn_in in corners.turn_in_s_m:
        v_line = float(np.interp(turn_in, line.s_m, line.vx_mps, period=length))
        s = np.mod(turn_in + np.arange(-int(JUDGE_S / DT), 1) * DT * v_line, length)
        v = np.interp(s, line.s_m, line.vx_mps, period=length)
        slow_v, late_v = 0.85 * v, v
        kappa_on = np.interp(s, line.s_m, curvature, period=length)
        kappa_late = np.interp(s - 25.0, line.s_m, curvature, period=length)
        stretch = np.stack([np.stack([s, s]), np.stack([np.interp(s, line.s_m, line.n_m,
                                                                  period=length)] * 2),
                            np.stack([slow_v, late_v]),
                            np.stack([slow_v * kappa_on, late_v * kappa_late]),
                            np.full((2, s.size), 0.5), np.zeros((2, s.size))])
        turn = teacher.scores(stretch.transpose(2, 0, 1))[INDEX["turn"]]
        assert turn[0] < 0.1
    late_scores = []
    for turn_in in corners.turn_in_s_m:  # the late one, where the line turns hard
        v_line = float(np.interp(turn_in, line.s_m, line.vx_mps, period=length))
        s = np.mod(turn_in + 8.0 + np.arange(-int(JUDGE_S / DT), 1) * DT * v_line, length)
        v = np.interp(s, line.s_m, line.vx_mps, period=length)
        kappa_late = np.interp(s - 25.0, line.s_m, curvature, period=length)
        n_on = np.interp(s, line.s_m, line.n_m, period=length)
        outward = -np.sign(np.interp(s, line.s_m, curvature, period=length))
        stretch = np.stack([np.stack([s, s, s]),
                            np.stack([n_on + outward, n_on - outward, n_on]),
                            np.stack([v, v, v]), np.stack([v * kappa_late] * 3),
                            np.full((3, s.size), 0.5), np.zeros((3, s.size))])
        teacher3 = OracleTeacher(line, length, 3)
        turn = teacher3.scores(stretch.transpose(2, 0, 1))[INDEX["turn"]]
        late_scores.append(turn[0])
        # (where the line turned more 25 m back than it does here, corners 0 and 7, the one
        # inside it turns more than the line: turned in early, which it may be told)
        kappa_on = np.interp(s, line.s_m, curvature, period=length)
        if np.all(np.abs(kappa_late) <= np.abs(kappa_on)):
            assert turn[1] < 0.1
        assert turn[2] < 0.1
    assert np.median(late_scores) > 1.0
    # turned in early: a metre inside the line, turning as the line will 25 m on, scores high;
    # the same a metre outside it (wide of the line, a lateral matter) and one inside it
    # turning as the line does score nil
    early_scores = []
    for turn_in in corners.turn_in_s_m:
        v_line = float(np.interp(turn_in, line.s_m, line.vx_mps, period=length))
        s = np.mod(turn_in + 1.0 + np.arange(-int(JUDGE_S / DT), 1) * DT * v_line, length)
        v = np.interp(s, line.s_m, line.vx_mps, period=length)
        kappa_early = np.interp(s + 25.0, line.s_m, curvature, period=length)
        kappa_on = np.interp(s, line.s_m, curvature, period=length)
        n_on = np.interp(s, line.s_m, line.n_m, period=length)
        inward = np.sign(kappa_on)
        stretch = np.stack([np.stack([s, s, s]),
                            np.stack([n_on + inward, n_on - inward, n_on + inward]),
                            np.stack([v, v, v]),
                            np.stack([v * kappa_early, v * kappa_early, v * kappa_on]),
                            np.full((3, s.size), 0.5), np.zeros((3, s.size))])
        turn = OracleTeacher(line, length, 3).scores(stretch.transpose(2, 0, 1))[INDEX["turn"]]
        early_scores.append(turn[0])
        # (where the line is still coming out of a bend the other way, corners 7 and 8, or
        # turns less 25 m on, corner 0, the construction is not a clean one)
        clean = np.all(np.abs(kappa_early) >= np.abs(kappa_on)) and \
            np.all(np.sign(kappa_early) == inward) and np.all(inward == inward[-1])
        if clean:
            assert turn[1] < 0.1
        assert turn[2] < 0.1
    assert np.median(early_scores) > 1.0


@pytest.mark.slow
def test_it_speaks_about_every_four_seconds_and_never_twice_within_one_and_a_half(line) -> None:
    rng = np.random.default_rng(3)
    # a wandering student: offset and speed errors that drift on a few seconds' scale
    times = np.arange(0.0, 620.0, 1.0)
    drift_n = np.cumsum(rng.normal(0.0, 0.4, times.size)) * 0.3
    drift_v = np.cumsum(rng.normal(0.0, 0.6, times.size)) * 0.3
    offset = lambda s, t: np.interp(t, times, np.clip(drift_n, -2.5, 2.5)) + 0.0 * s  # noqa: E731
    faster = lambda s, t: np.interp(t, times, np.clip(drift_v, -5, 5)) + 0.0 * s  # noqa: E731
    teacher = _drive(line, 600.0, offset=offset, faster=faster)
    t = np.array([i.t_s for i in teacher.spoken])
    gaps = np.diff(t)
    assert gaps.min() >= 1.5 - 1e-9
    assert 3.0 <= gaps.mean() <= 5.0
    assert all(abs(sum(i.probabilities) - 1.0) < 1e-9 for i in teacher.spoken)


def test_it_judges_every_car_at_every_decision_and_says_what_it_spoke(line) -> None:
    """Its judgements (``/coach/scores``): one per car ten times a second, the scores of the
    category it names the highest, a word only where that score cleared the bar, and the word
    spoken then named."""
    offsets = np.array([-2.0, 1.0, 0.0])
    teacher = _drive(line, 60.0, offset=lambda s, t: offsets + 0.0 * s, cars=3)
    judged = teacher.take_judgements()
    assert teacher.take_judgements() == []  # taken once
    for car in range(3):
        mine = [j for j in judged if j.car == car]
        times = np.array([j.t_s for j in mine])
        assert times.size == pytest.approx(600, abs=2)
        np.testing.assert_allclose(np.diff(times), 0.1, atol=DT / 2)
        spoken = [j for j in mine if j.spoke is not None]
        words = [i for i in teacher.spoken if i.car == car]
        assert [(j.t_s, j.spoke) for j in spoken] == [(i.t_s, i.category) for i in words]
        for j in spoken:
            assert len(j.scores) == len(CATEGORIES) and min(j.scores) >= 0.0
            assert CATEGORIES[int(np.argmax(j.scores))] == j.spoke
            assert max(j.scores) > j.bar
    assert any(j.spoke == "stay_left" for j in judged if j.car == 0)


@pytest.mark.slow
def test_gamma_moves_it_from_the_moment_to_the_habit(line) -> None:
    # mostly 1.5 m left of the line, but right of it for 3 s in every 12
    def offset(s, t):
        return np.where(np.mod(t, 12.0) < 3.0, -1.2, 1.5) + 0.0 * s

    share = {}
    for gamma in (0.0, 1.0):
        teacher = _drive(line, 400.0, offset=offset, settings=OracleSettings(gamma=gamma))
        moments = [i for i in teacher.spoken if np.mod(i.t_s, 12.0) < 3.0 and i.t_s > 60.0]
        lateral = [i.category for i in moments if i.category in ("stay_left", "stay_right")]
        share[gamma] = lateral.count("stay_right") / max(len(lateral), 1)
    # in the moments the student is right of the line: the moment says "left", the habit "right"
    assert share[0.0] < 0.2 and share[1.0] > 0.6


def test_cars_are_taught_independently(line) -> None:
    offsets = np.array([-2.0, 2.0])
    teacher = _drive(line, 120.0, offset=lambda s, t: offsets + 0.0 * s, cars=2)
    assert set(_categories(teacher, 0)) <= {"stay_left", "brake", "accelerate", "turn"}
    assert "stay_left" in _categories(teacher, 0) and "stay_right" in _categories(teacher, 1)
    assert "stay_left" not in _categories(teacher, 1)


def test_settings_out_of_range_are_named() -> None:
    with pytest.raises(ValueError, match="gamma"):
        OracleSettings(gamma=1.5).validate()
    with pytest.raises(ValueError, match="min_gap_s"):
        OracleSettings(min_gap_s=5.0).validate()
    assert CATEGORIES[0] == "brake"


def test_a_car_off_the_road_or_crawling_hears_nothing(line) -> None:
    # far right of the line (in the gravel) on car 0, right of it on the road on car 1
    far = _drive(line, 60.0, offset=lambda s, t: np.where(np.arange(s.size) == 0, -12.0, -2.0),
                 cars=2)
    assert {i.car for i in far.spoken} == {1}
    slow = _drive(line, 60.0, offset=lambda s, t: -2.0 + 0.0 * s, faster=lambda s, t: -40.0 + 0 * s)
    assert slow.spoken == []  # at 3 m/s, a car recovering from an off


def test_a_car_that_slides_hears_nothing(line) -> None:
    # both right of the line; car 1 slides at 0.2 rad, car 0 at 0.1 (a car at its limit)
    said = _drive(line, 60.0, offset=lambda s, t: -2.0 + 0.0 * s, cars=2,
                  sideslip_rad=np.array([0.1, 0.2]))
    assert {i.car for i in said.spoken} == {0}


def test_a_car_at_its_limit_hears_nothing(line) -> None:
    # both right of the line; car 1 pulls 0.95 g sideways, car 0 0.6 g
    said = _drive(line, 60.0, offset=lambda s, t: -2.0 + 0.0 * s, cars=2,
                  lateral_mps2=np.array([0.6, 0.95]) * 9.81)
    assert {i.car for i in said.spoken} == {0}


def test_off_the_brake_where_the_line_brakes_is_braking_late_only_if_not_slower(line) -> None:
    """Off the brake through a stretch where the line brakes hard: at the line's speed it is
    braking late and hears "brake"; 4 m/s slower it had braked early and slowed already, and
    "brake" (earlier) would be wrong."""
    from coach.instructions import INDEX

    length = float(line.s_m[-1] + (line.s_m[1] - line.s_m[0]))
    oracle = OracleTeacher(line, length, 2)

    def stretch_to(i):
        return np.mod(line.s_m[i] + np.arange(-int(JUDGE_S / DT), 1) * DT * line.vx_mps[i],
                      length)

    # the first station whose half second behind it the line brakes hard all through
    i = next(i for i in range(line.s_m.size)
             if np.all(np.interp(stretch_to(i), line.s_m, line.ax_mps2, period=length) < -3.0))
    s = stretch_to(i)
    v = np.interp(s, line.s_m, line.vx_mps, period=length)
    n = np.interp(s, line.s_m, line.n_m, period=length)
    r = v * np.interp(s, line.s_m, line.r_radps / line.vx_mps, period=length)
    zero = np.zeros_like(s)
    cars = [np.stack([s, n, v + dv, r, zero, zero]) for dv in (0.0, -4.0)]
    scores = oracle.scores(np.stack(cars, axis=-1).transpose(1, 0, 2))
    assert scores[INDEX["brake"], 0] >= 0.5 and scores[INDEX["brake"], 1] == 0.0
