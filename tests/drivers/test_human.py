"""Human-proxy students: profiles checked, a seeded population, the same student driving the same
way twice, instructions changing its own state the way they say, and its practice curve."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from coach.instructions import Instruction
from drivers.human import (PROFILES, DriverProfile, HumanDriver, ProfileError, profile,
                           sample_population)
from tracks.racing_line import read_raceline_csv, shipped_path
from sim.driver import Driver
from sim.run import drive
from sim.world import build_world
from tracks.catalog import load_track
from vehicles.params import load_vehicle


@pytest.fixture(scope="module")
def setup():
    track, params = load_track("thunderhill_west"), load_vehicle()
    line = read_raceline_csv(shipped_path(track.name, params.name))
    return track, params, line


def test_profiles_out_of_range_or_unknown_are_named() -> None:
    with pytest.raises(ProfileError, match="reaction_s"):
        DriverProfile(name="slowpoke", reaction_s=2.0).validate()
    with pytest.raises(ProfileError, match="grip_ceiling"):
        DriverProfile(grip_fraction=0.9, grip_ceiling=0.8).validate()
    with pytest.raises(ProfileError, match="novice, intermediate, advanced"):
        profile("pro")
    for p in PROFILES.values():
        p.validate()


def test_the_population_is_seeded_and_spans_novice_to_intermediate() -> None:
    a, b = sample_population(20, seed=4), sample_population(20, seed=4)
    assert a == b and a != sample_population(20, seed=5)
    grip = np.array([p.grip_fraction for p in a])
    lo, hi = PROFILES["novice"].grip_fraction, PROFILES["intermediate"].grip_fraction
    assert grip.min() < lo + 0.3 * (hi - lo) and grip.max() > hi - 0.3 * (hi - lo)
    for p in a:
        p.validate()
    # none dares the racing line's grip (a population member beyond it crashed once a lap)
    ceilings = np.array([p.grip_ceiling for p in sample_population(200, seed=1)])
    assert ceilings.max() < 0.99


@pytest.mark.slow
def test_a_student_drives_the_same_alone_as_in_a_batch(setup) -> None:
    track, params, line = setup
    profiles = sample_population(2, seed=6)
    world = build_world(track, params)
    both = HumanDriver(track, line, params, profiles, seed=2,
                       control_dt_s=world.config.control_dt_s)
    alone = HumanDriver(track, line, params, profiles[1:], seed=2,
                        control_dt_s=world.config.control_dt_s, student_ids=[1])
    a = drive(world, both, 6.0, n_cars=2).samples
    b = drive(build_world(track, params), alone, 6.0).samples
    np.testing.assert_array_equal(a["steer_cmd"][:, 1], b["steer_cmd"][:, 0])
    np.testing.assert_array_equal(a["brake"][:, 1], b["brake"][:, 0])
    np.testing.assert_array_equal(a["x"][:, 1], b["x"][:, 0])


class _Speaker(Driver):
    """A student driven with instructions spoken at given times (a scripted teacher)."""

    def __init__(self, student: HumanDriver, script: dict[float, str]) -> None:
        self.student, self.script, self.name = student, dict(script), "human"

    def act(self, obs):
        t = float(obs.state.t[0])
        for at, category in list(self.script.items()):
            if t >= at:
                self.student.hear([Instruction(t, 0, category, "oracle")])
                del self.script[at]
        return self.student.act(obs)


def _run(setup, seconds, script=None, seed=0, **change):
    track, params, line = setup
    world = build_world(track, params)
    p = dataclasses.replace(profile("intermediate"), compliance=1.0, **change)
    student = HumanDriver(track, line, params, [p], seed=seed,
                          control_dt_s=world.config.control_dt_s)
    driver = _Speaker(student, script or {})
    return drive(world, driver, seconds).samples, student


@pytest.mark.slow
def test_the_same_student_and_seed_drive_the_same(setup) -> None:
    a, _ = _run(setup, 8.0, seed=3)
    b, _ = _run(setup, 8.0, seed=3)
    c, _ = _run(setup, 8.0, seed=4)
    np.testing.assert_array_equal(a["steer_cmd"], b["steer_cmd"])
    assert not np.array_equal(a["steer_cmd"], c["steer_cmd"])


@pytest.mark.slow
def test_stay_left_moves_its_line_left_and_brake_makes_it_brake_earlier(setup) -> None:
    track, params, line = setup
    quiet, _ = _run(setup, 30.0)
    # spoken on the straight before the first corner's braking point (s about 160 m)
    left, student = _run(setup, 30.0, {6.0: "stay_left"})
    assert student.acted and student.acted[0][2] == "stay_left"
    t = quiet["t"][:, 0]
    after = (t > 8.0) & (t < 14.0)
    shift = np.mean(left["n"][after, 0] - quiet["n"][after, 0])
    assert shift > 0.2  # left is positive
    braked, _ = _run(setup, 30.0, {6.0: "brake"})

    def first_braking(samples):
        on = np.flatnonzero((samples["brake"][:, 0] > 0.05) & (samples["t"][:, 0] > 6.0))
        return float(samples["s"][on[0], 0]) if on.size else np.inf

    assert first_braking(braked) < first_braking(quiet) - 2.0


def test_the_practice_curve_closes_the_gap_to_the_ceiling(setup) -> None:
    track, params, line = setup
    p = dataclasses.replace(profile("novice"), consistency_sd=0.0)
    student = HumanDriver(track, line, params, [p])
    grip0 = student.memory.grip[0].copy()
    student._lap_off[0, 0] = 10  # the first corner ended off the track
    student._learn(0, 0)
    g = student.memory.grip[0]
    rate = p.learning_rate
    np.testing.assert_allclose(g[1:], grip0[1:] + rate * (p.grip_ceiling - grip0[1:]))
    assert g[0] < grip0[0]  # where it went off it backs off
    assert student.outcomes[0].off_samples[0] == 10


@pytest.mark.slow
@pytest.mark.parametrize("coach, source", [("oracle", "oracle"), ("mirror", "mirror"),
                                           ("random", "random")])
def test_a_coached_drive_logs_the_teachers_instructions(tmp_path, coach, source) -> None:
    import subprocess
    import sys

    from coach.instructions import CATEGORIES
    from sim.logs.reader import read_log

    out = tmp_path / "coached.mcap"
    run = subprocess.run([sys.executable, "-m", "study.cli", "drive", "--driver", "human",
                          "--profile", "novice", "--coach", coach, "--duration", "40",
                          "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    log = read_log(out)
    assert log.metadata["coach"] == coach and log.metadata["driver_profile"] == "novice"
    spoken = log.topics["/coach/instruction"]
    gaps = np.diff(spoken["t"])
    assert len(spoken["t"]) >= 5 and gaps.min() >= 1.5 - 1e-6
    assert set(spoken["category"]) <= set(CATEGORIES) and set(spoken["source"]) == {source}
    assert log.attachments["raceline.csv"].startswith(b"# track: thunderhill_west")


@pytest.mark.parametrize("flag, value, message", [
    ("--profile", "pro", "unknown driver profile"), ("--coach", "shouty", "unknown coach"),
    ("--accuracy", "1.5", "accuracy = 1.5 is outside [0, 1]"),
    pytest.param("--coach", "model:nowhere", "not a coach checkpoint",
                 marks=pytest.mark.slow)])  # torch imported to look: the slow tier's
def test_a_bad_profile_or_coach_is_named_and_writes_nothing(tmp_path, flag, value, message) -> None:
    import subprocess
    import sys

    out = tmp_path / "bad.mcap"
    run = subprocess.run([sys.executable, "-m", "study.cli", "drive", "--driver", "human",
                          flag, value, "--duration", "5", "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode != 0 and message in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_instructions_move_a_student_within_its_own_range(setup) -> None:
    """Told the same thing again and again, a student does not add it up past what it would
    ever do: no grip beyond its ceiling, no line bias beyond 2.5 m, no braking point beyond
    25 m early."""
    track, params, line = setup
    p = dataclasses.replace(profile("novice"), compliance=1.0)
    student = HumanDriver(track, line, params, [p], seed=0)
    k = 3
    s_in = float(student.corners.brake_s_m[k]) + 1.0  # in corner k, before its apex
    for t in range(40):
        for category in ("accelerate", "stay_left", "brake"):
            student._act_on(0, category, s_in, float(t))
    m = student.memory
    assert m.grip[0, k] <= p.grip_ceiling + 1e-9
    assert np.abs(student.shift_m[0]).max() <= 2.5 + 1e-9
    assert m.brake_late_m[0, k] >= -25.0 - 1e-9
    assert m.grip[0, k] >= p.grip_fraction - 0.1 - 1e-9
    others = [j for j in range(student.corners.count) if j != k]
    np.testing.assert_array_equal(m.grip[0, others], p.grip_fraction)  # only corner k learnt


@pytest.mark.parametrize("slower_s, kept", [(0.5, False), (-0.5, True)])
def test_an_instructions_change_is_judged_once_its_corner_is_driven_with_it(
        setup, slower_s, kept) -> None:
    """Told to brake earlier for the corner ahead, a student keeps the change by its retention
    share if that corner then went no slower than the lap before, and drops it if it went
    slower; a lap that ends before the corner is driven judges nothing."""
    track, params, line = setup
    p = dataclasses.replace(profile("novice"), compliance=1.0, consistency_sd=0.0)
    student = HumanDriver(track, line, params, [p], seed=0)
    c = student.corners
    k = 3
    student._track_trials(np.array([k - 1]))
    before = float(student.memory.brake_late_m[0, k])
    student._act_on(0, "brake", float(c.brake_s_m[k]) - 1.0, 0.0)  # past corner k-1's apex
    changed = float(student.memory.brake_late_m[0, k])
    assert changed < before
    student._section_before_s[0] = 10.0
    student._lap_time[0] = 10.0
    student._learn(0, 0)  # corner k not yet driven: nothing judged, the change stands
    rate = p.learning_rate  # (heard in corner k-1, so corner k learns at the plain rate)
    assert student.memory.brake_late_m[0, k] == pytest.approx(changed * (1.0 - rate))
    for sec in (k, k + 1):
        student._track_trials(np.array([sec]))
    student._lap_time[0] = 10.0
    student._lap_time[0, k] = 10.0 + slower_s
    now = float(student.memory.brake_late_m[0, k])
    student._learn(0, 1)
    dropped = (1.0 - p.retention) if kept else 1.0
    expected = (now - dropped * (changed - before)) * (1.0 - rate)
    assert student.memory.brake_late_m[0, k] == pytest.approx(expected)


def test_a_lateral_instruction_is_remembered_where_it_was_heard_and_driven_from_the_car(
        setup) -> None:
    """stay_left heard at one station and acted on 25 m on: the remembered line moves left
    about the station where it was heard (from 60 m before it to 120 m after), this lap only
    from the car on; a student far off its own line remembers nothing of it."""
    track, params, line = setup
    p = dataclasses.replace(profile("novice"), compliance=1.0, instruction_gain=1.0)
    student = HumanDriver(track, line, params, [p], seed=0)
    ds = student._ds
    heard, acted = 700.0, 725.0
    i_acted = int(acted / ds)
    on_line = float(student._intended[0, i_acted])
    before = student._intended[0].copy()
    student._act_on(0, "stay_left", acted, 10.0, heard_s_m=heard, n_m=on_line)
    at = lambda x: int(round(x / ds))  # noqa: E731
    shift = student.shift_m[0]
    assert shift[at(heard)] == pytest.approx(0.6, abs=0.01)  # remembered where it was heard
    assert shift[at(heard - 60.0)] < 0.01 and shift[at(heard + 120.0)] < 0.01
    moved = student._intended[0] - before
    assert abs(moved[at(acted)]) < 0.01 and abs(moved[at(heard)]) < 0.01  # not under the car
    assert moved[at(heard + 60.0)] > 0.5  # ahead of the car, at once
    far = HumanDriver(track, line, params, [p], seed=0)
    far._act_on(0, "stay_left", acted, 10.0, heard_s_m=heard, n_m=on_line + 3.0)
    assert not far.shift_m.any()


def test_turn_moves_the_turn_in_towards_where_it_was_acted_on(setup) -> None:
    """Acting on turn 10 m before its own turn-in, a student turns in up to 3 m earlier;
    acting on it past its own turn-in, it moves nothing."""
    track, params, line = setup
    p = dataclasses.replace(profile("novice"), compliance=1.0, instruction_gain=1.0)
    student = HumanDriver(track, line, params, [p], seed=0)
    c = student.corners
    k = 2
    student.memory.turn_early_m[0, k] = 0.0
    turn_in = float(c.turn_in_s_m[k])
    student._act_on(0, "turn", turn_in - 10.0, 1.0)
    assert student.memory.turn_early_m[0, k] == pytest.approx(3.0)
    student._act_on(0, "turn", turn_in + 5.0, 5.0)  # its turn-in is now 3 m before the line's
    assert student.memory.turn_early_m[0, k] == pytest.approx(3.0)
