"""Cars around the compiled kernel: live per-car attributes, input checks, one compiled version."""

from __future__ import annotations

import numpy as np
import pytest

from sim import kernel
from sim.cars import Cars, Controls
from sim.world import build_world
from tracks.heightfield import FlatGround
from tracks.proving import straight_loop
from vehicles.params import load_vehicle
from vehicles.powertrain import PowertrainState


@pytest.fixture(scope="module")
def world():
    return build_world(straight_loop(), load_vehicle(), heightfield=FlatGround())


def test_one_compiled_version_for_any_batch_size(world) -> None:
    # a batch of one has C-contiguous rows, a larger one strided: the kernel must not see the
    # difference, or every first use of the other size would compile it again
    read_only = np.zeros(3)
    read_only.flags.writeable = False
    for n, controls in ((1, Controls(np.zeros(1), np.ones(1, dtype=int), np.zeros(1, dtype=int))),
                        (3, Controls(read_only, np.broadcast_to(0.5, (3,)), np.zeros(3)))):
        cars = Cars(world, n)
        cars.set_controls(controls)
        cars.step(2)
    assert len(kernel.apply_forces.signatures) == 1
    assert len(kernel.find_diverged.signatures) == 1


def test_attributes_are_live_views_of_the_kernel_state(world) -> None:
    cars = Cars(world, 2)
    cars.reset(speed_mps=10.0)
    cars.set_controls(Controls(np.array([0.1, -0.1]), np.array([1.0, 0.0]), np.zeros(2)))
    fz = cars.fz
    cars.step(5)
    assert np.all(fz > 0.0) and fz.shape == (2, 4) and cars.patch.shape == (2, 4, 3)
    assert cars.steer_rad[0] > 0.0 > cars.steer_rad[1]
    cars.steer_rad = np.array([0.2, 0.0])  # written where the kernel reads it
    np.testing.assert_array_equal(cars._car["steer_rad"], [0.2, 0.0])
    s = cars.state()
    cars.step(1)
    assert not np.array_equal(s.wheel_load_n, cars.fz)  # state() copies


def test_powertrain_state_is_checked(world) -> None:
    cars = Cars(world, 2)
    cars.pt_state = PowertrainState(gear=np.array([3, 4]), shift_timer_s=np.zeros(2))
    np.testing.assert_array_equal(cars.pt_state.gear, [3, 4])
    with pytest.raises(ValueError):
        cars.pt_state = PowertrainState(gear=np.array([1, 99]), shift_timer_s=np.zeros(2))
    with pytest.raises(ValueError):
        cars.pt_state = PowertrainState(gear=np.array([0, 1]), shift_timer_s=np.zeros(2))


def test_controls_of_the_wrong_size_are_refused_before_the_kernel(world) -> None:
    cars = Cars(world, 2)
    cars.controls = Controls.zeros(3)  # around set_controls' check
    with pytest.raises(ValueError):
        cars.step(1)


def test_a_car_mujoco_resets_counts_as_diverged(world) -> None:
    cars = Cars(world, 2)
    cars.reset(speed_mps=10.0)
    cars._qvel[1, 0] = np.inf  # MuJoCo warns and puts the car back at the model's origin
    cars.step(2)
    assert cars.valid.tolist() == [True, False]
    np.testing.assert_array_equal(cars._qpos[1], world.start_qpos)
    cars.reset()
    cars.step(2)
    assert cars.valid.all()


def test_unknown_ground_is_refused() -> None:
    with pytest.raises(TypeError):
        kernel.ground_arrays(object())


def test_a_car_rolling_backwards_in_gear_is_driven_forward_by_the_throttle(world) -> None:
    # an automatic in drive: the converter at stall stops a car rolling back and pulls it
    # forward (a spun car on the grass must be able to drive back to the road)
    cars = Cars(world, 1)
    cars.reset(speed_mps=-3.0)
    cars.set_controls(Controls(np.zeros(1), np.full(1, 0.35), np.zeros(1)))
    speeds = []
    for _ in range(5):
        cars.step(400)  # one second (2.5 ms steps)
        speeds.append(float(cars.state().vx[0]))
    assert speeds[0] > -1.0 and speeds[-1] > 5.0 and np.all(np.diff(speeds) > 0.0)
