"""The expert NMPC: compiled once and cached, it plans in real time and holds the racing line.

(The flying-lap figures of the expert are still open work; these tests guard what stands.)
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from drivers.expert import ExpertDriver, cache_dir
from drivers.raceline import read_raceline_csv, shipped_path
from sim.run import drive
from sim.world import build_world
from tracks.catalog import load_track
from vehicles.params import load_vehicle


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("TRACKCOACH_CACHE", str(tmp_path_factory.mktemp("cache")))
    track, params = load_track("thunderhill_west"), load_vehicle()
    line = read_raceline_csv(shipped_path("thunderhill_west", "lc500"))
    yield track, params, line
    mp.undo()


def test_compiled_solver_is_cached(setup) -> None:
    track, params, line = setup
    ExpertDriver(track, line, params)
    assert len(list(cache_dir().glob("expert_nmpc_*.casadi"))) == 1
    start = time.perf_counter()
    ExpertDriver(track, line, params)
    assert time.perf_counter() - start < 5.0  # loaded, not compiled again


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
