"""The expert NMPC: compiled once and cached, it plans in real time and drives the racing line
on the simulator's car: a flying lap of Thunderhill West within 3% of the optimiser's, on the
track, read from the lap's MCAP log."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.expert import ExpertDriver, ExpertSettings, cache_dir
from tracks.racing_line import read_raceline_csv, shipped_path
from sim.run import drive
from sim.world import build_world
from tracks.catalog import load_track
from vehicles.params import load_vehicle

pytestmark = pytest.mark.slow  # the expert NMPC's own solver: compiled, then driven for whole laps


@pytest.fixture(scope="module")
def setup():
    # the session's compiled-solver cache (tests/conftest.py), not the user's
    track, params = load_track("thunderhill_west"), load_vehicle()
    line = read_raceline_csv(shipped_path("thunderhill_west", "lc500"))
    return track, params, line


def test_compiled_solver_is_cached(setup, tmp_path, monkeypatch) -> None:
    track, params, line = setup
    # a cache of its own: the session's may already hold other settings' solvers (the
    # students' 10 Hz planner), whatever order the tests run in
    monkeypatch.setenv("TRACKCOACH_CACHE", str(tmp_path / "cache"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    # a short horizon: the same formulation, cache and compiler, compiled in a quarter of the
    # default solver's time (which the session's cache compiles once for the other tests);
    # built by two processes at once on the empty cache, as a study's workers start
    build = ("from drivers.expert import ExpertDriver, ExpertSettings\n"
             "from tracks.catalog import load_track\n"
             "from tracks.racing_line import read_raceline_csv, shipped_path\n"
             "from vehicles.params import load_vehicle\n"
             "ExpertDriver(load_track('thunderhill_west'), read_raceline_csv(shipped_path("
             "'thunderhill_west', 'lc500')), load_vehicle(), ExpertSettings(horizon_steps=3))\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    both = [subprocess.Popen([sys.executable, "-c", build], cwd=work, env=env,
                             stderr=subprocess.PIPE, text=True) for _ in range(2)]
    for p in both:
        assert p.wait(timeout=600) == 0, p.stderr.read()[-2000:]
    # two solvers: a plan carried on from the last, and one from scratch (its own barrier), each
    # compiled once: the process that came second waited for the first's and loaded it
    assert len(list(cache_dir().glob("expert_nmpc_*.casadi"))) == 2
    assert len(list((cache_dir() / "jit").glob("*/*.so"))) == 2  # the libraries they link to
    short = ExpertSettings(horizon_steps=3)
    start = time.perf_counter()
    ExpertDriver(track, line, params, short)
    assert time.perf_counter() - start < 5.0  # loaded, not compiled again
    assert list(work.iterdir()) == []  # nothing of the compiler's in the user's folder


def test_a_compiler_that_refuses_the_processor_flags_builds_portably(setup, tmp_path,
                                                                      monkeypatch) -> None:
    import drivers.expert as expert

    track, params, line = setup
    monkeypatch.setenv("TRACKCOACH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(expert, "JIT_FLAGS", ("-fno-such-option-for-trackcoach",))
    # gcc refuses an option it does not know: both solvers built with the portable flags
    ExpertDriver(track, line, params, ExpertSettings(horizon_steps=3))
    assert len(list(cache_dir().glob("expert_nmpc_*.casadi"))) == 2


def test_drive_with_the_expert_attaches_its_line(setup, tmp_path) -> None:
    import subprocess
    import sys

    from sim.logs.reader import read_log

    out = tmp_path / "expert.mcap"
    run = subprocess.run([sys.executable, "-m", "study.cli", "drive", "--driver", "expert",
                          "--duration", "8", "--out", str(out)], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    assert "fallbacks" in run.stdout
    log = read_log(out)
    assert log.metadata["driver"] == "expert"
    assert log.attachments["raceline.csv"].startswith(b"# track: thunderhill_west")


def test_expert_holds_the_line_from_a_standing_start(setup) -> None:
    track, params, line = setup
    expert = ExpertDriver(track, line, params)
    result = drive(build_world(track, params), expert, 30.0)
    s = result.samples
    assert result.valid[0] and expert.stats.fallbacks == 0
    assert s["wheels_off"].max() < 2
    rolling = s["t"][:, 0] > 5.0
    err = np.abs(s["n"][rolling, 0] - np.interp(s["s"][rolling, 0], line.s_m, line.n_m))
    assert np.median(err) < 0.5
    assert s["s"][-1, 0] > 700.0  # well on its way round the lap
    ms = np.array(expert.stats.solve_ms)
    assert np.all(np.isfinite(ms)) and len(ms) > 200


def test_a_car_off_the_track_is_driven_back_not_planned(setup) -> None:
    # well beyond the edge the plan cannot start; the expert steers back instead of solving
    from sim.cars import Cars
    from sim.laps import LapTimer
    from sim.driver import Observation

    track, params, line = setup
    world = build_world(track, params)
    wl, _ = track.widths(np.array([300.0]))
    cars = Cars(world, 1)
    cars.reset(world.pose_qpos(300.0, float(wl[0]) + 4.0), speed_mps=15.0)
    state = cars.state()
    pos, _ = LapTimer(track, 1).update(state.t, np.column_stack([state.x, state.y]),
                                       state.patch_xy, state.valid)
    expert = ExpertDriver(track, line, params)
    controls = expert.act(Observation(state, pos))
    assert expert.stats.recoveries == 1 and not expert.stats.solve_ms
    assert controls.steer_rad[0] < 0.0  # back to the right, toward the track
    assert controls.throttle[0] == 0.0 and controls.brake[0] > 0.0  # slowing first


def test_lost_means_turned_from_the_line_not_from_the_track(setup) -> None:
    # where the line crosses the track's direction most, a car on it turned 0.85 rad from the
    # track's direction (less from the line's) plans; one turned 0.9 rad from the line's, back
    # toward the track's, is recovered
    from sim.cars import Cars
    from sim.laps import LapTimer
    from sim.driver import Observation

    track, params, line = setup
    world = build_world(track, params)
    expert = ExpertDriver(track, line, params)
    xi_line = expert._xi_line[:-1]
    i = int(np.argmax(np.abs(xi_line)))
    lost = []
    side = np.sign(xi_line[i])
    for yaw in (0.85 * side, xi_line[i] - 0.9 * side):
        cars = Cars(world, 1)
        cars.reset(world.pose_qpos(line.s_m[i], line.n_m[i], yaw), speed_mps=20.0)
        state = cars.state()
        pos, _ = LapTimer(track, 1).update(state.t, np.column_stack([state.x, state.y]),
                                           state.patch_xy, state.valid)
        lost.append(expert._lost(Observation(state, pos)))
    assert abs(xi_line[i]) > 0.2
    assert lost == [False, True]


def test_a_flying_lap_is_within_three_percent_of_the_line(setup, tmp_path) -> None:
    # from the line's own state (speed, gear) where it runs straight before the start line, a
    # run-up to the line and one flying lap, logged and read back
    from sim.cars import Cars
    from sim.logs.reader import read_log
    from vehicles.powertrain import Powertrain, PowertrainState

    track, params, line = setup
    run_up = (line.s_m > 0.92 * track.length_m) & (line.s_m < track.length_m - 100.0)
    i = int(np.flatnonzero(run_up)[np.argmin(np.abs(line.r_radps[run_up])
                                              + np.abs(line.vy_mps[run_up]))])
    world = build_world(track, params)
    cars = Cars(world, 1)
    yaw = float(np.angle(np.exp(1j * (line.psi_rad[i] - track.heading(line.s_m[i:i + 1])[0])))
                - np.arctan2(line.vy_mps[i], line.vx_mps[i]))
    cars.reset(world.pose_qpos(float(line.s_m[i]), float(line.n_m[i]), yaw),
               speed_mps=float(line.vx_mps[i]))
    _, gear, _ = Powertrain(params).full_pedal(line.vx_mps[i])
    cars.pt_state = PowertrainState(gear=np.array([int(gear)]), shift_timer_s=np.zeros(1))
    out = tmp_path / "flying_lap.mcap"
    expert = ExpertDriver(track, line, params)
    drive(world, expert, 1.3 * line.lap_time_s, cars=cars, log_paths=[out], laps=1)
    log = read_log(out)
    laps, state = log.topics["/lap"], log.topics["/vehicle/state"]
    # the timer's first lap holds the run-up; the flying lap runs from the first crossing of the
    # start line to the second, timed from the logged stations as the timer times a lap
    assert list(laps["lap"]) == [0]
    length = track.length_m
    distance = np.concatenate([[0.0], np.cumsum((np.diff(state["s"]) + length / 2) % length
                                                - length / 2)]) + state["s"][0] - length
    start_s, end_s = np.interp([0.0, length], distance, state["t"])
    assert distance[-1] >= length and distance[0] < 0.0
    assert abs((end_s - start_s) / line.lap_time_s - 1.0) < 0.03
    assert state["wheels_off"].max() < 2 and laps["out_of_bounds_fraction"][0] == 0.0
    assert expert.stats.fallbacks == 0 and expert.stats.recoveries == 0
