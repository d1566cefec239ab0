"""The expert NMPC: compiled once and cached, it plans in real time and holds the racing line.

(The flying-lap figures of the expert are still open work; these tests guard what stands.)
"""

from __future__ import annotations

import time
import numpy as np
import pytest

from drivers.expert import ExpertDriver, cache_dir
from drivers.raceline import read_raceline_csv, shipped_path
from sim.run import drive
from sim.world import build_world
from tracks.catalog import load_track
from vehicles.params import load_vehicle


@pytest.fixture(scope="module")
def setup():
    # the session's compiled-solver cache (tests/conftest.py), not the user's
    track, params = load_track("thunderhill_west"), load_vehicle()
    line = read_raceline_csv(shipped_path("thunderhill_west", "lc500"))
    return track, params, line


def test_compiled_solver_is_cached(setup) -> None:
    track, params, line = setup
    ExpertDriver(track, line, params)
    assert len(list(cache_dir().glob("expert_nmpc_*.casadi"))) == 1
    start = time.perf_counter()
    ExpertDriver(track, line, params)
    assert time.perf_counter() - start < 5.0  # loaded, not compiled again


def test_drive_with_the_expert_attaches_its_line(setup, tmp_path) -> None:
    import subprocess
    import sys

    from sim.recording import read_log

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
    from sim.run import Observation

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
    assert controls.throttle[0] < 0.5 and controls.brake[0] == 0.0
