"""Batched cars: a batch of one is one car, cars in a batch do not interact, divergence, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from sim.cars import Cars, Controls
from sim.world import build_world
from tracks.catalog import load_track
from tracks.heightfield import FlatGround
from tracks.proving import straight_loop
from vehicles.params import load_vehicle


@pytest.fixture(scope="module")
def world():
    return build_world(load_track("thunderhill_west"), load_vehicle())


def _drive(cars: Cars, controls: Controls, periods: int) -> np.ndarray:
    cars.reset(speed_mps=15.0)
    cars.set_controls(controls)
    rows = []
    for _ in range(periods):
        cars.step()
        rows.append(cars._qpos.copy())
    return np.stack(rows)


def test_one_car_equals_its_row_in_a_batch(world) -> None:
    one = _drive(Cars(world, 1), Controls(np.array([0.05]), np.array([0.4]), np.zeros(1)), 100)
    many = _drive(Cars(world, 3, nthread=2),
                  Controls(np.array([0.1, 0.05, -0.03]), np.array([1.0, 0.4, 0.0]),
                           np.array([0.0, 0.0, 0.6])), 100)
    np.testing.assert_array_equal(one[:, 0], many[:, 1])
    assert not np.allclose(many[:, 0], many[:, 1])


def test_same_inputs_same_trajectory(world) -> None:
    c = Controls(np.array([0.02, -0.02]), np.array([0.5, 0.5]), np.zeros(2))
    a = _drive(Cars(world, 2), c, 50)
    b = _drive(Cars(world, 2), c, 50)
    np.testing.assert_array_equal(a, b)


def test_divergence_ends_only_that_car() -> None:
    world = build_world(straight_loop(), load_vehicle(), heightfield=FlatGround())
    cars = Cars(world, 2)
    cars.reset(speed_mps=10.0)
    cars.set_controls(Controls.zeros(2))
    cars._qvel[1, 0] = np.nan  # a blown-up state in car 1
    cars.step()
    assert cars.valid.tolist() == [True, False]
    cars.step(50)
    s = cars.state()
    assert np.all(np.isfinite(s.x)) and s.speed[0] > 5.0


def test_controls_are_checked(world) -> None:
    cars = Cars(world, 2)
    with pytest.raises(ValueError):
        cars.set_controls(Controls(np.zeros(3), np.zeros(3), np.zeros(3)))
    with pytest.raises(ValueError):
        cars.set_controls(Controls(np.array([0.0, np.nan]), np.zeros(2), np.zeros(2)))


def test_grass_has_less_grip_than_the_track(world) -> None:
    # two cars braking hard from 15 m/s on the start straight: one on the asphalt, one on the
    # grass 14 m left of the centre line (the surface map gives grass half the friction)
    cars = Cars(world, 2)
    qpos = np.stack([world.pose_qpos(100.0, 0.0), world.pose_qpos(100.0, 14.0)])
    cars.reset(qpos=qpos, speed_mps=15.0)
    start = cars.state()
    cars.set_controls(Controls(np.zeros(2), np.zeros(2), np.ones(2)))
    for _ in range(150):
        cars.step()
    end = cars.state()
    assert np.all(end.speed < 0.1)
    dist = np.hypot(end.x - start.x, end.y - start.y)
    # 15^2 / (2 mu g): about 10 m on the track, about twice that on the grass
    assert 8.0 < dist[0] < 14.0
    assert dist[1] > 1.6 * dist[0]


def test_state_has_one_row_per_car(world) -> None:
    cars = Cars(world, 3)
    state = cars.state()
    state.validate()
    state.kappa = state.kappa[:2]
    with pytest.raises(ValueError, match="kappa"):
        state.validate()


def test_a_second_vehicle_is_a_parameter_file_that_drives(tmp_path) -> None:
    import re

    from vehicles.params import bundled_vehicles_dir, load_vehicle

    text = (bundled_vehicles_dir() / "lc500.toml").read_text()
    text = text.replace('name = "lc500"', 'name = "lc500_heavy"')
    text = re.sub(r"mass_kg = \{ value = [0-9.]+", "mass_kg = { value = 2600.0", text)
    text = re.sub(r"yaw_inertia_kgm2 = \{ value = [0-9.]+", "yaw_inertia_kgm2 = { value = 4400.0", text)
    path = tmp_path / "heavy.toml"
    path.write_text(text)
    speeds = {}
    for params in (load_vehicle("lc500"), load_vehicle(path)):
        w = build_world(straight_loop(), params, heightfield=FlatGround())
        cars = Cars(w, 1)
        cars.set_controls(Controls(np.zeros(1), np.ones(1), np.zeros(1)))
        cars.step(int(3.0 / w.config.timestep_s))
        speeds[params.name] = cars.state().speed[0]
        assert w.model.body_mass.sum() == pytest.approx(params.chassis.mass_kg)
    assert 0.7 * speeds["lc500"] < speeds["lc500_heavy"] < 0.95 * speeds["lc500"]
