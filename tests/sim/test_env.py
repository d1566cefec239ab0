"""The one-car dm_env environment: specs, episode flow, and the same trajectory as a batch row."""

from __future__ import annotations

import dm_env
import numpy as np
import pytest

from sim.cars import Cars, Controls
from sim.env import CarEnv
from sim.world import build_world
from tracks.catalog import load_track
from vehicles.params import load_vehicle


@pytest.fixture(scope="module")
def world():
    return build_world(load_track("thunderhill_west"), load_vehicle())


def test_env_follows_dm_env(world) -> None:
    env = CarEnv(world, time_limit_s=1.0)
    ts = env.reset()
    assert ts.first() and set(ts.observation) == set(env.observation_spec())
    assert env.action_spec().shape == (3,)
    steps = 0
    while not ts.last():
        ts = env.step([0.0, 0.5, 0.0])
        steps += 1
    assert steps == 50 and ts.step_type == dm_env.StepType.LAST and ts.discount == 1.0
    assert ts.observation["speed"] > 1.0 and ts.reward > 0.0
    assert env.step([0.0, 0.0, 0.0]).first()  # a finished episode restarts


def test_env_matches_a_batch_row(world) -> None:
    env = CarEnv(world)
    env.reset(speed_mps=12.0)
    for _ in range(60):
        env.step([0.04, 0.3, 0.0])
    cars = Cars(world, 3, nthread=2)
    cars.reset(speed_mps=12.0)
    cars.set_controls(Controls(np.array([0.0, 0.04, -0.1]), np.array([1.0, 0.3, 0.0]),
                               np.array([0.0, 0.0, 1.0])))
    cars.step(60 * world.config.control_period_steps)
    np.testing.assert_array_equal(env.cars._qpos[0], cars._qpos[1])
