"""Human-proxy students: profiles checked, a seeded population, the same student driving the same
way twice, instructions changing its own state the way they say, and its practice curve."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from coach.instructions import Instruction
from drivers.human import ATTENTION_DELAY_S, CHANGE_AHEAD_S, HumanDriver
from drivers.profiles import (PROFILES, PROFILES_FILE, DriverProfile, ProfileError,
                              load_profiles, profile, sample_population)
from drivers.learning import DIM, LATERAL, MEANING, Heard, Perception, learn
from drivers.learning import hear as heed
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


def test_the_profiles_file_gives_every_field_its_reasoning_and_a_bad_one_is_named(
        tmp_path) -> None:
    import tomllib

    doc = tomllib.loads(PROFILES_FILE.read_text())
    for name, table in doc["profiles"].items():
        for key, entry in table.items():
            assert entry["note"].strip(), f"{name}.{key} has no source or reasoning"
    assert set(PROFILES) == {"novice", "intermediate", "advanced"}
    good = tmp_path / "mine.toml"
    good.write_text('name = "mine"\nbase = "novice"\nreaction_s = 0.3\n')
    mine = profile(str(good))
    assert mine.name == "mine" and mine.reaction_s == 0.3
    assert mine.grip_fraction == PROFILES["novice"].grip_fraction
    for text, message in [('base = "novice"\nreaktion_s = 0.3\n', "reaktion_s: unknown field"),
                          ('base = "novice"\nreaction_s = 3.0\n',
                           "reaction_s = 3 is outside [0.05, 0.6]"),
                          ("reaction_s = 0.3\n", "missing field"),
                          ('base = "pro"\n', "base: unknown profile"),
                          ("reaction_s = [\n", "not valid TOML")]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ProfileError, match=re.escape(message)) as error:
            profile(str(bad))
        assert str(bad) in str(error.value) and "\n" not in str(error.value)
    broken = tmp_path / "profiles.toml"
    broken.write_text(PROFILES_FILE.read_text().replace("track_use = { value = 0.9,",
                                                        "track_use = { value = 1.9,"))
    with pytest.raises(ProfileError, match=r"profiles.novice.track_use = 1.9 is outside"):
        load_profiles(broken)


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


def _told_novice(setup) -> HumanDriver:
    """A novice that acts on every word it hears, by the belief update the word warrants."""
    track, params, line = setup
    p = dataclasses.replace(profile("novice"), compliance=1.0, instruction_gain=1.0)
    return HumanDriver(track, line, params, [p], seed=0)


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
def test_a_student_sets_off_from_rest_nearly_as_briskly_as_the_car_can(setup) -> None:
    # its first plans are from scratch (nothing to carry on): begun with the low barrier of the
    # plans carried on (drivers.expert.ExpertSettings.barrier_init), they came out poor and the
    # car was at 4.3 m/s two seconds after setting off, against 8.9 to 9.7 m/s with FATROP's
    # default (the car floored: 14.1 m/s)
    from drivers.scripted import PedalSchedule

    track, params, _ = setup
    student, _ = _run(setup, 2.0)
    floored = drive(build_world(track, params), PedalSchedule(lambda t: 1.0 + 0.0 * t),
                    2.0).samples
    # the student's speed plan from rest gathers speed as the car does at full pedal; the
    # starter drives below 4 m/s and the motor program's lags and noise take their share
    assert student["speed"][-1, 0] > 0.5 * floored["speed"][-1, 0]


@pytest.mark.slow
def test_stay_left_moves_its_line_left_and_brake_makes_it_brake_earlier(setup) -> None:
    track, params, line = setup
    quiet, _ = _run(setup, 30.0)
    # spoken on the straight past the last corner's exit, acted on (0.6 s later) before the
    # first corner's braking point (s 157 m): about where it is on the road into the first
    # corner. (Spoken at 8.0 s, since bd65e50 it is acted on at s 157.5 m, in the braking zone,
    # where a student drives the corner as it began it: a student now gathers speed from rest
    # as its car does at full pedal)
    left, student = _run(setup, 30.0, {7.5: "stay_left"})
    assert student.acted and student.acted[0][2] == "stay_left"
    told = student.knowledge[0].explicit
    assert np.flatnonzero(told[:, DIM["entry_n_m"]]).tolist() == [0]
    t = quiet["t"][:, 0]
    after = (t > 9.0) & (t < 12.0)  # its braking zone and turn-in, s about 160 to 240 m
    shift = np.mean(left["n"][after, 0] - quiet["n"][after, 0])
    # left is positive; at most the step told (0.24 m), eased in and into its apex position
    assert shift > 0.12
    # told brake, it moves its braking point earlier by its uncertainty about it (times its
    # trust, 1 here): a student unsure of it by 8 m
    unsure, braked = (_run(setup, 30.0, script, brake_point_sd_m=8.0)[0]
                      for script in ({}, {6.0: "brake"}))

    def first_braking(samples):
        on = np.flatnonzero((samples["brake"][:, 0] > 0.05) & (samples["t"][:, 0] > 6.0))
        return float(samples["s"][on[0], 0]) if on.size else np.inf

    assert first_braking(braked) < first_braking(unsure) - 2.0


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
    ("--profile", "nowhere.toml", "nowhere.toml: file not found"),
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


def test_a_novice_starts_with_the_habits_driving_instruction_describes(setup) -> None:
    """Early braking and early turn-in everywhere (not zero-mean noise), a share of the road it
    keeps away from, and now and then a corner it means to enter too fast."""
    track, params, line = setup
    students = HumanDriver(track, line, params, [profile("novice")] * 8, seed=0)
    technique = np.array([k.technique for k in students.knowledge])
    assert (technique[..., DIM["brake_late_m"]] <= 0.0).all()
    assert (technique[..., DIM["turn_early_m"]] >= 0.0).all()
    assert technique[..., DIM["brake_late_m"]].mean() < -3.0
    fast = technique[..., DIM["grip"]] > profile("novice").grip_fraction + 1e-9
    assert 0 < fast.sum() < 0.3 * fast.size


def test_a_lap_is_learnt_from_what_the_student_perceived_and_not_from_the_line(setup) -> None:
    """After a lap a student's knowledge is ``drivers.learning.learn`` of what it perceived (its
    own lap time, offs and what it tried); the same student on a racing line moved sideways
    (its hidden optimum elsewhere) learns exactly the same from the same perceptions."""
    track, params, line = setup
    moved = dataclasses.replace(line, n_m=np.asarray(line.n_m) + 0.4)
    a = HumanDriver(track, line, params, [profile("novice")], seed=1)
    b = HumanDriver(track, moved, params, [profile("novice")], seed=1)
    for student in (a, b):
        student._lap_time[0] = 10.0
        student._lap_off[0, 2] = 30
        student._lap_off_side[0, 2] = -1.0
        student._lap_off_exit[0, 2] = True
        student._lap_edge[0, 4, LATERAL.index("apex_n_m")] = 1.0
    before = a.knowledge[0]
    rng = np.random.default_rng(0)
    rng.bit_generator.state = a._lap_rng[0].bit_generator.state
    seen = Perception(lap_time_s=101.0, trial=a._tried[0].copy(),
                      off_side=a._lap_off_side[0].copy(), passed=np.ones(a.corners.count, bool),
                      off_exit=a._lap_off_exit[0].copy(), edge_side=a._lap_edge[0].copy())
    expected = learn(before, seen, a.params[0], rng)
    a._learn(0, 1, 101.0)
    b._learn(0, 1, 101.0)
    np.testing.assert_array_equal(a.knowledge[0].technique, expected.technique)
    np.testing.assert_array_equal(a.knowledge[0].sd, expected.sd)
    for field in ("technique", "sd", "explicit"):
        np.testing.assert_array_equal(getattr(a.knowledge[0], field),
                                      getattr(b.knowledge[0], field))
    assert a.knowledge[0].baseline_s == b.knowledge[0].baseline_s == 101.0
    # what it drives next is its knowledge plus its next trial
    np.testing.assert_allclose(a.memory.brake_late_m[0], a.knowledge[0].technique[:, 0]
                               + a._tried[0][:, 0])


def test_a_wheel_over_an_edge_is_seen_where_it_was_unless_the_car_was_sliding(setup) -> None:
    """A wheel going over the right edge before the student's own turn-in of a corner, from a
    car on the road and not sliding, is the right edge at that corner's entry; the same with the
    car sliding is nothing seen, and so is a car rejoining from the grass; after the lap its
    entry moves left (away from the edge it saw), and the next lap starts with nothing seen."""
    student = _told_novice(setup)
    c, k = student.corners, 3
    s = np.array([float(c.brake_s_m[k]) + 1.0])
    sec = c.section(s)
    assert sec[0] == k
    entry = LATERAL.index("entry_n_m")

    def see(s_m, n_m, wheels_off, vy_mps):
        student._see_edges(s_m, sec, np.array([n_m]), np.array([wheels_off]), np.array([30.0]),
                           np.array([vy_mps]))

    see(s, -4.0, 1, 8.0)
    assert not student._lap_edge.any()  # sliding (sideslip 0.26 rad): out of its hands
    see(s, -4.0, 0, 1.0)
    see(s, -4.0, 1, 1.0)
    assert student._lap_edge[0, k, entry] == -1.0 and np.count_nonzero(student._lap_edge) == 1
    # the first in a part counts
    see(s, 0.0, 0, 0.0)
    see(s + 2.0, 4.0, 2, 0.0)
    assert student._lap_edge[0, k, entry] == -1.0
    before = student.knowledge[0].technique[k, DIM["entry_n_m"]]
    student._lap_time[0] = 10.0
    student._learn(0, 1, 101.0)
    assert student.knowledge[0].technique[k, DIM["entry_n_m"]] > before
    assert not student._lap_edge.any()
    # back from the grass: four wheels off, then one, crossing the edge on its way back
    see(s, -9.0, 4, 0.0)
    see(s, -4.0, 1, 0.0)
    assert not student._lap_edge.any()


def test_an_instruction_moves_what_its_word_names_where_it_was_heard(setup) -> None:
    """Before a corner's apex a word is about that corner, past it about the next (accelerate:
    about getting out of this one; stay_left and stay_right: about where it is on the road in
    this one, at its entry, apex or exit); the named dimension moves by the student's
    uncertainty times its trust, and nothing else it knows moves."""
    first = _told_novice(setup)
    c = first.corners
    k = 3
    before_apex = float(c.brake_s_m[k]) + 1.0
    past_apex = float(c.apex_s_m[k]) + 5.0
    turned = 0.5 * (float(c.turn_in_s_m[k] - first.memory.turn_early_m[0, k]) + c.apex_s_m[k])
    assert before_apex < turned < c.apex_s_m[k]
    for category, s_m, corner, part in [
            ("brake", before_apex, k, None), ("brake", past_apex, k + 1, None),
            ("accelerate", past_apex, k, None), ("turn", before_apex, k, None),
            ("stay_left", before_apex, k, "entry_n_m"), ("stay_left", turned, k, "apex_n_m"),
            ("stay_right", past_apex, k, "exit_n_m")]:
        student = _told_novice(setup)
        known = student.knowledge[0]
        student._act_on(0, category, s_m, 1.0)
        after = student.knowledge[0]
        name, sign = MEANING[category]
        name = part or name
        d = DIM[name]
        change = after.technique - known.technique
        expected = heed(known, Heard(corner, category, part=part), student.params[0])
        assert change[corner, d] == pytest.approx(
            expected.technique[corner, d] - known.technique[corner, d])
        assert np.sign(change[corner, d]) == sign
        change[corner, d] = 0.0
        assert not change.any(), category
        assert after.sd[corner, d] < known.sd[corner, d]
        assert student._heard_at[0] == -np.inf  # its attention was paid when it heard it
        driven = getattr(student.memory, name)[0, corner]
        if name != "grip":
            assert driven == pytest.approx(after.technique[corner, d] + student._tried[0][corner, d])


def test_accelerate_heard_on_the_brake_is_brake_later_for_the_corner_it_brakes_for(setup
                                                                                    ) -> None:
    """"Accelerate" heard with its foot on the brake moves its braking point later for the
    corner it is braking for (on the approach: the next one); heard off the brake, it is the
    throttle point of the corner it is leaving."""
    student = _told_novice(setup)
    c = student.corners
    k = 3
    approach = float(c.brake_s_m[k + 1]) - 20.0  # on the straight before corner k + 1
    late, throttle = DIM["brake_late_m"], DIM["throttle_late_m"]
    known = student.knowledge[0]
    student._act_on(0, "accelerate", approach + 10.0, 1.0, heard_s_m=approach, braking=True)
    change = student.knowledge[0].technique - known.technique
    assert change[k + 1, late] > 0.0
    change[k + 1, late] = 0.0
    assert not change.any()
    student = _told_novice(setup)
    student._act_on(0, "accelerate", approach + 10.0, 1.0, heard_s_m=approach, braking=False)
    change = student.knowledge[0].technique - known.technique
    assert change[k, throttle] < 0.0
    change[k, throttle] = 0.0
    assert not change.any()


def test_the_ablations_students_know_the_signs_and_a_coach_tells_them_nothing(setup) -> None:
    """Handed a judgement (``know``), an ablation student moves as a sign known for certain
    warrants (``told_update(1)``), at no cost of attention and whatever its trust; what a coach
    then says costs it attention and changes nothing it knows. A student that is not the
    ablation's refuses to be handed anything."""
    from coach.instructions import Instruction

    track, params, line = setup
    p = dataclasses.replace(profile("novice"), compliance=0.6, instruction_gain=1.0)
    student = HumanDriver(track, line, params, [p], seed=0, knows_signs=True)
    c = student.corners
    k = 3
    s_m = float(c.brake_s_m[k]) + 1.0
    known = student.knowledge[0]
    student._act_on(0, "stay_left", s_m, 1.0, known=True)
    after = student.knowledge[0]
    d = DIM["entry_n_m"]  # heard before its turn-in: where it is on the road into the corner
    expected = heed(known, Heard(k, "stay_left", part="entry_n_m"), student.params[0], trust=1.0)
    np.testing.assert_allclose(after.technique, expected.technique)
    assert after.technique[k, d] - known.technique[k, d] == pytest.approx(
        np.sqrt(2 / np.pi) * known.sd[k, d])
    assert student._heard_at[0] == -np.inf and not student.acted
    student.hear([Instruction(t_s=2.0, car=0, category="stay_right", source="oracle")])
    assert student._heard_at[0] == 2.0
    assert not student._pending
    np.testing.assert_array_equal(student.knowledge[0].technique, after.technique)
    with pytest.raises(ValueError, match="knows_signs"):
        HumanDriver(track, line, params, [p], seed=0).know([])


def test_turn_is_turn_in_here_earlier_or_later_by_where_it_was_heard(setup) -> None:
    """Heard before its own turn-in point a student turns in earlier, heard past it later."""
    track, params, line = setup
    p = dataclasses.replace(profile("novice"), compliance=1.0)
    for k in range(4):
        student = HumanDriver(track, line, params, [p], seed=0)
        c = student.corners
        own = float(c.turn_in_s_m[k] - student.memory.turn_early_m[0, k])
        if not c.brake_s_m[k] + 3.0 < own < c.apex_s_m[k] - 3.0:
            continue
        before = student.knowledge[0].technique[k, DIM["turn_early_m"]]
        student._act_on(0, "turn", own + 2.0, 1.0, heard_s_m=own - 2.0)
        assert student.knowledge[0].technique[k, DIM["turn_early_m"]] > before
        student = HumanDriver(track, line, params, [p], seed=0)
        student._act_on(0, "turn", own + 2.5, 1.0, heard_s_m=own + 2.0)
        assert student.knowledge[0].technique[k, DIM["turn_early_m"]] < before
        break
    else:
        pytest.fail("no corner whose own turn-in lies well inside its braking zone")


def test_a_student_far_off_its_own_line_takes_nothing_from_stay_left(setup) -> None:
    """Sliding or off the road, where it is says nothing about where its line should be."""
    track, params, line = setup
    p = dataclasses.replace(profile("novice"), compliance=1.0)
    student = HumanDriver(track, line, params, [p], seed=0)
    s_m = 700.0
    on_line = float(student._intended[0, int(s_m / student._ds)])
    known = student.knowledge[0].technique.copy()
    student._act_on(0, "stay_left", s_m, 10.0, n_m=on_line + 3.0)
    np.testing.assert_array_equal(student.knowledge[0].technique, known)
    student._act_on(0, "stay_left", s_m, 12.0, n_m=on_line)
    lateral = [DIM[x] for x in LATERAL]
    assert (student.knowledge[0].technique[:, lateral] > known[:, lateral]).any()


def test_a_speed_pass_is_the_station_by_station_recursion() -> None:
    """``reachable`` (a min-plus scan) is ``w[i] = min(w[i], w[i - 1] + step[i])`` from the
    value before the first, station by station."""
    from drivers.speed_passes import reachable

    rng = np.random.default_rng(1)
    w = rng.uniform(100.0, 3600.0, (3, 400))
    step = rng.uniform(0.0, 40.0, (3, 400)) * (rng.uniform(size=(3, 400)) > 0.3)
    start = rng.uniform(0.0, 3600.0, 3)
    expected = w.copy()
    prev = start.copy()
    for i in range(w.shape[1]):
        expected[:, i] = np.minimum(expected[:, i], prev + step[:, i])
        prev = expected[:, i]
    np.testing.assert_allclose(reachable(w, step, start), expected, rtol=1e-12, atol=1e-9)


@pytest.mark.slow
def test_a_lap_timer_display_shows_the_student_its_sector_times(setup) -> None:
    """With ``sector_times`` the student times each equal sector of the lap by its own clock
    (they add up to the time since the line) and learns from them at the lap's end."""
    track, params, line = setup
    world = build_world(track, params)
    student = HumanDriver(track, line, params, [profile("intermediate")], seed=0,
                          control_dt_s=world.config.control_dt_s, sector_times=3)
    # each corner is in the sector of its braking point, in order round the lap
    assert set(student._sector_of) <= {0, 1, 2} and np.all(np.diff(student._sector_of) >= 0)
    result = drive(world, student, 25.0)
    t = result.samples["t"][-1, 0]
    shown = student._lap_sector_s[0].copy()
    assert shown.sum() == pytest.approx(t, abs=2 * world.config.control_dt_s)
    reached = result.samples["s"][-1, 0]
    assert np.all(shown[int(reached // (track.length_m / 3)) + 1:] == 0.0)  # not there yet
    student._learn(0, 1, 101.0)  # a lap's end: the display's times become what it expects
    np.testing.assert_array_equal(student.knowledge[0].sector_baseline_s, shown)
    with pytest.raises(ValueError, match="sector_times"):
        HumanDriver(track, line, params, [profile("intermediate")], sector_times=-1)


def test_how_far_a_wheel_went_over_is_the_room_it_keeps_from_that_edge_there(setup) -> None:
    """A wheel over the right edge in a corner, the car gripping, is seen with how far it went
    over (the car's offset beyond the edge less half its track, the furthest while it stays
    over); after the lap the student's line keeps that much further from the right edge
    through the corner, whatever its lateral positions ask, and nowhere else further from it
    than the ease in and out about the corner's ends; the left edge is as it was."""
    track, params, line = setup
    student = _told_novice(setup)
    c, k = student.corners, 3
    s = np.array([float(c.brake_s_m[k]) + 1.0])
    sec = c.section(s)
    wr = float(track.widths(s)[1][0])
    half = max(params.chassis.track_front_m, params.chassis.track_rear_m) / 2

    def see(n_m, wheels_off, vy_mps=0.0):
        student._see_edges(s, sec, np.array([n_m]), np.array([wheels_off]), np.array([30.0]),
                           np.array([vy_mps]))

    see(-(wr - half) - 0.1, 1)
    see(-(wr - half) - 0.3, 2)
    see(-(wr - half) - 0.9, 3, vy_mps=8.0)  # sliding: out of its hands
    see(-(wr - half) - 0.2, 1)
    assert student._lap_over[0, k] == pytest.approx([0.0, 0.3])
    assert np.count_nonzero(student._lap_over) == 1
    lo0, hi0 = student._limits(np.array([0]))
    m = student.memory
    m.apex_n_m[0, k] = m.entry_n_m[0, k] = m.exit_n_m[0, k] = -5.0  # as far right as it may
    student._plan(np.array([0]))
    before = student._intended[0].copy()
    student._lap_time[0] = 10.0
    student._learn(0, 1, 101.0)
    assert not student._lap_over.any()
    assert student.knowledge[0].edge_room_m[k] == pytest.approx([0.0, 0.3])
    lo1, hi1 = student._limits(np.array([0]))
    inside = (student._section == k) & (np.mod(student._s - c.brake_s_m[k], track.length_m)
                                        > 40.0) & (np.mod(c.brake_s_m[(k + 1) % c.count] -
                                                          student._s, track.length_m) > 40.0)
    assert np.allclose((lo1 - lo0)[0, inside], 0.3)
    assert np.all((lo1 - lo0)[0] >= -1e-12) and np.all((lo1 - lo0)[0] <= 0.3 + 1e-12)
    assert np.array_equal(hi1, hi0)
    m.apex_n_m[0, k] = m.entry_n_m[0, k] = m.exit_n_m[0, k] = -5.0
    student._plan(np.array([0]))
    assert np.all(student._intended[0] >= lo1[0] - 1e-9)
    assert np.any(student._intended[0] > before + 0.2)  # it keeps away where it was at the edge


def test_its_line_sits_at_its_own_entry_apex_and_exit_positions(setup) -> None:
    """Its lateral positions of a corner place its line: the entry position from the braking
    point to the turn-in, the apex position at the apex, the exit position at the exit; each
    away from the edge the racing line uses there (a novice's "too little of the road")."""
    track, params, line = setup
    student = HumanDriver(track, line, params, [profile("novice")], seed=0)
    c = student.corners
    gaps = np.mod(np.roll(c.brake_s_m, -1) - c.apex_s_m, track.length_m)
    k = int(np.argmax(gaps))  # the corner with the longest straight after it
    inward = float(c.direction[k])  # toward the inside (left for a left-hander)
    m = student.memory
    for a in (m.entry_n_m, m.apex_n_m, m.exit_n_m):
        a[0] = 0.0
    student._plan(np.array([0]))
    base = student._intended[0].copy()
    m.entry_n_m[0, k], m.apex_n_m[0, k], m.exit_n_m[0, k] = 0.3 * inward, -0.3 * inward, \
        0.3 * inward
    student._plan(np.array([0]))
    moved = student._intended[0] - base
    own_turn_in = c.turn_in_s_m[k] - m.turn_early_m[0, k]
    at = lambda s: moved[int(np.mod(s, track.length_m) / student._ds)]  # noqa: E731
    exit_s = c.apex_s_m[k] + min(0.5 * gaps[k], 60.0)
    assert at(0.5 * (c.brake_s_m[k] + own_turn_in)) == pytest.approx(0.3 * inward, abs=0.03)
    assert at(c.apex_s_m[k]) == pytest.approx(-0.3 * inward, abs=0.03)
    assert at(exit_s) == pytest.approx(0.3 * inward, abs=0.03)
    # and nothing moves in the other corners' sections, away from the lane changes
    other = (k + 3) % c.count
    assert at(c.apex_s_m[other]) == 0.0


def test_a_word_heard_holds_its_view_for_the_bottleneck_then_it_catches_up(setup) -> None:
    """While a word it heard holds the central stage (``ATTENTION_DELAY_S`` from its onset) the
    student's view of the car is what it was as the word came, then it is its reaction time
    old again; a word it does not act on costs the same."""
    _, student = _run(setup, 1.0)
    student.p["compliance"][0] = 0.0
    dt = student.dt
    t = float(student._seen[-1].state.t[0])
    delay = int(student._delay[0]) * dt
    assert student._sees(0, t)[1] == pytest.approx(delay)
    student.hear([Instruction(t_s=t - 0.1, car=0, category="brake", source="oracle")])
    assert not student._pending  # it does not comply, and it still listened
    seen, lag = student._sees(0, t)
    assert lag == pytest.approx(delay + 0.1)
    assert float(seen.position.s[0]) == float(student._seen[-1 - int(round(lag / dt))]
                                              .position.s[0])
    student._heard_at[0] = t - ATTENTION_DELAY_S
    assert student._sees(0, t)[1] == pytest.approx(delay)


def test_braking_late_it_comes_to_the_turn_in_faster_but_corners_no_faster_than_it_dares(
        setup) -> None:
    """A student whose braking point is late (the same student, the same technique, but 6 m
    late at every corner) aims faster than its own curve in the straight part of a braking
    zone, never where the line corners: there it means no more than the grip it dares."""
    track, params, line = setup
    p = profile("novice")
    student = HumanDriver(track, line, params, [p, p], seed=0, student_ids=[0, 0])
    late = student.knowledge[1].technique.copy()
    late[:, DIM["brake_late_m"]] = 6.0
    own = student.knowledge[0].technique.copy()
    own[:, DIM["brake_late_m"]] = 0.0
    for car, technique in ((0, own), (1, late)):
        student.knowledge[car] = dataclasses.replace(student.knowledge[car], technique=technique)
        student._tried[car] = 0.0
        student._drive_as_known(car)
    student._plan_all()
    v_own, v_late = student._v_target
    corners = student._cornering
    assert np.all(v_late[corners] <= v_own[corners] + 1e-9)
    c = student.corners
    k = c.count - 1  # Thunderhill's last corner brakes in a straight line
    to_turn_in = np.mod(c.turn_in_s_m[k] - c.brake_s_m[k], track.length_m)
    straight = (student._braking_for == k) & ~corners & \
        (np.mod(student._s - c.brake_s_m[k], track.length_m) < to_turn_in)
    assert straight.sum() >= 10
    assert np.max(v_late[straight] - v_own[straight]) > 0.5


def test_a_change_eases_in_over_its_way_no_faster_than_its_line_then_allows(setup) -> None:
    """Told to move its line just past a corner's apex, the student's line is its old one
    where it is and its new one the way it covers in ``CHANGE_AHEAD_S`` ahead; in between its
    speed target is no faster than the grip it dares holds on the line it drives there."""
    student = _told_novice(setup)
    c = student.corners
    k = int(np.argmax(c.apex_speed_mps))  # the fastest corner: where a bend costs the most
    s_m = float(c.apex_s_m[k]) + 2.0
    old_n, old_v = student._intended[0].copy(), student._v_target[0].copy()
    # the inward word: its exit, where the corner still bends
    student._act_on(0, "stay_left" if c.direction[k] > 0 else "stay_right", s_m, 1.0)
    n, v = student._intended[0], student._v_target[0]
    i = int(round(s_m / student._ds))
    # its speed where it is: the backward pass from the slower way ahead reaches back about a
    # millimetre per second (1.4 here: in the bend its tyres leave it little to brake with)
    assert n[i] == pytest.approx(old_n[i], abs=1e-6) and v[i] == pytest.approx(old_v[i], abs=5e-3)
    reach = int(np.ceil(CHANGE_AHEAD_S * old_v[i] / student._ds))
    way = np.arange(i, i + reach) % n.size
    assert np.abs(n[way] - old_n[way]).max() > 0.05  # it moves its line there
    grip = student.memory.grip[0, student._section]
    curvature = student._path_curvature(n[None])[0]
    dares = np.sqrt(grip * student._lateral_line / np.maximum(np.abs(curvature), 1e-4))
    cornering = student._cornering[way]
    assert np.all(v[way][cornering] <= np.maximum(dares[way][cornering], old_v[way][cornering])
                  + 1e-6)


def test_braking_for_the_corner_a_word_is_about_it_changes_that_corner_the_next_time(
        setup) -> None:
    """Told stay_left in the braking zone of the corner ahead (its foot on the brake or
    already off it), the student knows the new entry at once but drives this pass as it began
    it up to the apex (its line and speed there are the old ones), and the new one from the
    line onwards, the next time round."""
    track = setup[0]
    student = _told_novice(setup)
    c = student.corners
    k = 3
    s_m = float(c.brake_s_m[k]) + 10.0
    old_n, old_v = student._intended[0].copy(), student._v_target[0].copy()
    student._act_on(0, "stay_left", s_m, 1.0)
    assert student.knowledge[0].explicit[k, DIM["entry_n_m"]] > 0.0
    n, v = student._intended[0], student._v_target[0]
    ahead = np.mod(student._s - s_m, track.length_m)
    to_apex = np.mod(c.apex_s_m[k] - s_m, track.length_m)
    held = ahead <= to_apex
    np.testing.assert_array_equal(n[held], old_n[held])
    np.testing.assert_array_equal(v[held], old_v[held])
    # the next pass of the corner's entry (behind the car: the lap after) is the new one
    entry = (np.mod(student._s - c.brake_s_m[k], track.length_m) < 5.0)
    assert np.all(n[entry] > old_n[entry])
    # on the straight before the braking point, the same word moves that entry just ahead
    again = _told_novice(setup)
    before_m = float(c.brake_s_m[k]) - 70.0  # past corner 2's exit, on the straight
    again._act_on(0, "stay_left", before_m, 1.0)
    assert again.knowledge[0].explicit[k, DIM["entry_n_m"]] > 0.0
    way = np.mod(student._s - before_m, track.length_m)
    soon = (way > 30.0) & (way < 80.0)  # the last of the straight and into the braking zone
    assert np.abs(again._intended[0][soon] - old_n[soon]).max() > 0.02


def test_out_of_a_corner_it_gathers_speed_as_the_car_does_at_its_own_speed(setup) -> None:
    """Its forward pass is full pedal at the speed it is at, station by station, and its
    backward pass its own deceleration within what cornering leaves of its tyres (each fixed
    point against the explicit recursion); so a student slower out of a corner closes on the racing
    line down the straight after (the powertrain pulls harder the slower the car goes), where
    at the line's own acceleration it stayed as much slower all the way."""
    from drivers.qss import full_pedal_mps2, tyre_room_mps2

    track, params, line = setup
    student = HumanDriver(track, line, params, [profile("intermediate")], seed=0)
    cars, m = np.array([0]), student._rows(np.array([0]))
    grip = np.full((1, student._s.size), 0.9)  # slower through every corner than the line
    curvature = np.abs(student._path_curvature(student._intended[[0]]))
    w_cap = student._cap(cars, student._intended[[0]], grip, curvature) ** 2
    waiting = student._past_apex_m[None, :] < m.throttle_late_m[:, student._section]
    explicit = w_cap.copy()
    for _ in range(3):  # round the closed lap
        for i in range(student._s.size):
            a = full_pedal_mps2(student._car, np.sqrt(explicit[:, i]), curvature[:, i],
                                student._mu_scale * grip[:, i], student._grade[i],
                                student._bend[i])
            j = (i + 1) % student._s.size
            explicit[:, j] = np.minimum(explicit[:, j],
                                        explicit[:, i] + 2 * student._ds * np.where(
                                            waiting[:, i], 0.0, a))
    v = np.sqrt(student._gather(w_cap, curvature, grip, waiting))[0]
    np.testing.assert_allclose(v, np.sqrt(explicit[0]), atol=0.1)
    # and it brakes at what it dares where the tyres leave that much, less where it corners
    dares = student.p["brake_decel_mps2"][0]
    tyre, mu = student._car.tyre, student._mu_scale * grip
    back = explicit.copy()
    for _ in range(3):
        for i in range(student._s.size - 1, -1, -1):
            j = (i + 1) % student._s.size
            room = tyre_room_mps2(student._car, np.sqrt(back[:, j]), curvature[:, j],
                                  tyre.mu_x * mu[:, j], tyre.mu_y * mu[:, j], student._bend[j])
            back[:, i] = np.minimum(back[:, i],
                                    back[:, j] + 2 * student._ds * np.minimum(dares, room))
    braked = student._slow_down(cars, np.sqrt(explicit), curvature, grip)[0]
    np.testing.assert_allclose(braked, np.sqrt(back[0]), atol=0.1)
    # the longest straight: from its corner's apex to the next braking point
    c = student.corners
    gaps = np.mod(np.roll(c.brake_s_m, -1) - c.apex_s_m, track.length_m)
    k = int(np.argmax(gaps))
    at = lambda s: int(np.mod(s, track.length_m) / student._ds)  # noqa: E731
    apex, end = at(c.apex_s_m[k]), at(c.brake_s_m[(k + 1) % c.count] - 10.0)
    short_apex = 1.0 - v[apex] / student._v_line[apex]
    short_end = 1.0 - v[end] / student._v_line[end]
    assert short_apex > 0.03
    assert short_end < 0.5 * short_apex


def test_a_bias_toward_an_edge_the_line_touches_costs_it_no_speed_there(setup) -> None:
    """Where the racing line runs at an edge at the apex, a lateral position toward that edge
    has no room to move its line: its line and the speed it plans there stay about as they were.
    Judged station by station, the room shut and opened again within a few metres and bent its
    line by half the racing line's curvature: 0.4 m toward such edges at every corner cost its
    plan 3.0 s a lap, and 25 % of its speed at Thunderhill's corner 8 (apex 57 m)."""
    track, params, line = setup
    student = HumanDriver(track, line, params, [profile("intermediate")], seed=0)
    c, m = student.corners, student.memory
    for name in ("entry_n_m", "apex_n_m", "exit_n_m", "turn_early_m", "brake_late_m",
                 "throttle_late_m"):
        getattr(m, name)[0] = 0.0
    m.grip[0] = 0.94
    student._plan(np.array([0]))
    n0, v0 = student._intended[0].copy(), student._v_target[0].copy()
    apex = np.round(np.mod(c.apex_s_m, track.length_m) / student._ds).astype(int)
    near = np.abs(np.arange(n0.size)[None, :] - apex[:, None]) * student._ds < 20.0
    room_hi = np.where(near, (student._n_hi - n0)[None, :], np.inf).min(axis=1)
    room_lo = np.where(near, (n0 - student._n_lo)[None, :], np.inf).min(axis=1)
    tight = np.minimum(room_hi, room_lo) < 0.15
    assert tight.sum() >= 2  # Thunderhill's line touches an edge at several apexes
    m.apex_n_m[0] = np.where(room_hi < room_lo, 0.4, -0.4)  # toward that edge, at every corner
    student._plan(np.array([0]))
    v1 = student._v_target[0]
    lap_cost_s = float((student._ds / v1).sum() - (student._ds / v0).sum())
    assert lap_cost_s < 0.5
    for rows in near[tight]:
        assert np.abs(student._intended[0][rows] - n0[rows]).max() < 0.3
        assert v1[rows].min() > 0.9 * v0[rows].min()
