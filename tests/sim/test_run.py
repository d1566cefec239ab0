"""Driving sessions: logs carry every topic, repeat byte for byte, and a failed run stays partial."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pytest

from drivers.scripted import PathFollower
from sim.driver import Driver
from sim.logs.reader import read_log
from sim.run import drive
from sim.world import build_world
from tracks.catalog import load_track
from vehicles.params import load_vehicle


@pytest.fixture(scope="module")
def world():
    return build_world(load_track("thunderhill_west"), load_vehicle())


def _follower(world):
    return PathFollower(world.track, speed_mps=15.0, lateral_g=0.5)


def test_log_has_the_design_topics_at_50_hz(world, tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    drive(world, _follower(world), 4.0, log_paths=[path], seed=7)
    log = read_log(path)
    assert log.metadata["seed"] == "7" and log.metadata["driver"] == "path_follower"
    # what drove it: the installed versions of the packages the driving depends on
    assert f"mujoco {importlib.metadata.version('mujoco')}" in log.metadata["dependencies"]
    assert f"casadi {importlib.metadata.version('casadi')}" in log.metadata["dependencies"]
    st = log.topics["/vehicle/state"]
    assert np.allclose(np.diff(st["t"]), 0.02)
    assert np.array_equal(st["log_time_ns"], np.round(st["t"] * 1e9).astype(np.int64))
    assert {"/vehicle/state", "/vehicle/controls", "/tf", "/scene"} <= set(log.topics)
    assert st["speed"][-1] > 5.0
    assert np.all(st["wheels_off"] == 0)  # on the centre line from the first sample
    tf = log.topics["/tf"]
    assert np.allclose(tf["translation.x"], st["x"])


def test_same_seed_same_log(world, tmp_path: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    drive(world, _follower(world), 2.0, log_paths=[a], seed=1)
    drive(world, _follower(world), 2.0, log_paths=[b], seed=1)
    assert a.read_bytes() == b.read_bytes()


class _Crash(Driver):
    name = "crash"

    def __init__(self, world) -> None:
        self.inner = _follower(world)

    def act(self, obs):
        if obs.state.t[0] > 1.5:
            raise RuntimeError("driver crashed")
        return self.inner.act(obs)


def test_failed_run_leaves_a_readable_partial(world, tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    with pytest.raises(RuntimeError):
        drive(world, _Crash(world), 5.0, log_paths=[path])
    assert not path.exists()
    log = read_log(Path(str(path) + ".partial"))
    assert log.truncated and log.metadata["track"] == "thunderhill_west"
    assert len(log.topics["/vehicle/state"]["t"]) >= 50  # every flushed second survives


class _Saboteur(Driver):
    """Drives two cars; at 1 s it blows up car 1's state (a stand-in for a numerical blow-up)."""

    name = "saboteur"

    def __init__(self, world, cars) -> None:
        self.inner, self.cars = _follower(world), cars

    def act(self, obs):
        if obs.state.t[0] >= 1.0 and self.cars.valid[1]:
            self.cars._qvel[1, 0] = np.nan
        return self.inner.act(obs)


def test_a_diverged_car_ends_its_log_invalid_and_the_other_drives_on(world, tmp_path) -> None:
    from sim.cars import Cars

    cars = Cars(world, 2)
    paths = [tmp_path / "ok.mcap", tmp_path / "bad.mcap"]
    result = drive(world, _Saboteur(world, cars), 3.0, cars=cars, log_paths=paths)
    assert result.valid.tolist() == [True, False]
    good, bad = read_log(paths[0]), read_log(paths[1])
    t_bad = bad.topics["/vehicle/state"]["t"]
    assert np.all(np.diff(t_bad) > 0)
    assert not bad.topics["/vehicle/state"]["valid"][-1]
    assert np.all(bad.topics["/vehicle/state"]["valid"][:-1])
    assert 1.0 <= t_bad[-1] <= 1.1
    assert bad.topics["/lap"]["valid"].tolist() == [False]
    assert good.topics["/vehicle/state"]["t"][-1] == pytest.approx(3.0, abs=0.03)
    assert np.all(good.topics["/vehicle/state"]["valid"])


KILLED_RUN = """
import os, signal, sys
from drivers.scripted import PathFollower
from sim.driver import Driver
from sim.run import drive
from sim.world import build_world
from tracks.catalog import load_track
from vehicles.params import load_vehicle
world = build_world(load_track("thunderhill_west"), load_vehicle())
inner = PathFollower(world.track, speed_mps=15.0, lateral_g=0.5)
class Killer(Driver):
    name = "killer"
    def act(self, obs):
        if obs.state.t[0] >= 5.0:
            os.kill(os.getpid(), signal.SIGKILL)
        return inner.act(obs)
drive(world, Killer(), 20.0, log_paths=[sys.argv[1]])
"""


@pytest.mark.slow
def test_a_killed_run_keeps_all_but_its_last_second(tmp_path: Path) -> None:
    import subprocess
    import sys

    path = tmp_path / "killed.mcap"
    run = subprocess.run([sys.executable, "-c", KILLED_RUN, str(path)], capture_output=True,
                         timeout=300)
    assert run.returncode != 0 and not path.exists()
    log = read_log(Path(str(path) + ".partial"))
    assert log.truncated and log.metadata["driver"] == "killer"
    t = log.topics["/vehicle/state"]["t"]
    assert t[-1] >= 3.9  # killed at 5 s of simulation
