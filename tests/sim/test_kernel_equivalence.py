"""The compiled kernel (sim.kernel) against the numpy reference functions of vehicles/ and tracks/.

``reference_forces`` is the vehicle maths written with the documented numpy functions (tyre_step,
SuspensionModel.force, Powertrain.step, brake_torque, aero_forces, rate_limited, wheel_angles,
Heightfield.surface_at) over [cars, wheels] arrays: what sim.cars did before the kernel. The
kernel must give the same forces for any state (to rounding: libm and numpy's SIMD functions may
differ in the last bit) and the same trajectories over the first two seconds.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim import kernel
from sim.cars import Cars, Controls, _cross
from sim.kernel import CONTACT_RAMP_M, SURFACE_BLEND_M, TRACTION_SLIP_BAND
from sim.world import build_world
from tracks.catalog import load_track
from tracks.heightfield import FlatGround, Heightfield
from tracks.proving import straight_loop
from vehicles.aero import aero_forces
from vehicles.brakes import brake_torque
from vehicles.params import load_vehicle
from vehicles.powertrain import PowertrainState
from vehicles.steering import rate_limited, wheel_angles
from vehicles.tyre import tyre_step

STAGE_VEL = mujoco.mjtStage.mjSTAGE_VEL


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def reference_forces(cars: Cars) -> None:
    """One physics step of vehicle maths in numpy, written where the kernel writes it."""
    self = cars
    n, dt = self.n, self.dt_s
    p = self.world.params
    rot, pos, _, v_body, _ = self._chassis_frame()
    vx = v_body[:, 0]

    centre = self._xpos[:, self.wheels]
    upright = self._xmat[:, self.uprights].reshape(n, 4, 3, 3)
    axle = upright[..., :, 1]
    ground_z, normal, edge = self.world.heightfield.surface_at(centre[..., 0], centre[..., 1])
    height = (centre[..., 2] - ground_z) * normal[..., 2]
    patch = centre - normal * height[..., None]
    e_x = _unit(_cross(axle, normal))
    e_y = _cross(normal, e_x)
    cv = self._cvel[:, self.uprights]
    com = self._com[:, self.chassis][:, None, :]
    v_patch = cv[..., 3:] + _cross(cv[..., :3], patch - com)
    vx_t = np.einsum("nwk,nwk->nw", v_patch, e_x)
    vy_t = np.einsum("nwk,nwk->nw", v_patch, e_y)

    travel = self._qpos[:, self.slide_qpos]
    travel_v = self._qvel[:, self.slide_dof]
    spring = self.suspension.force(travel, travel_v)
    touching = np.clip((self.radius_m + CONTACT_RAMP_M - height) / CONTACT_RAMP_M, 0.0, 1.0)
    fz = np.maximum(spring + self.unsprung_weight_n * normal[..., 2], 0.0) * touching

    track = self.world.track
    mu_surface = track.mu_track + (track.mu_offtrack - track.mu_track) * np.clip(
        edge / SURFACE_BLEND_M + 0.5, 0.0, 1.0)
    omega = self._qvel[:, self.spin_dof]
    radius = np.minimum(height, self.radius_m)
    out = tyre_step(self.tyre, fz, vx_t, vy_t, omega, radius, mu_surface, self.defl_x,
                    self.defl_y, dt, self._damping_limit)
    self.defl_x, self.defl_y = out.deflection_x_m, out.deflection_y_m
    self.kappa, self.alpha, self.fx, self.fy, self.fz = out.kappa, out.alpha, out.fx_n, out.fy_n, fz
    self.patch = patch
    force = out.fx_n[..., None] * e_x + out.fy_n[..., None] * e_y
    self._xfrc[:, self.wheels, :3] = force
    self._xfrc[:, self.wheels, 3:] = _cross(patch - self._xipos[:, self.wheels], force)

    drag, lift_f, lift_r = aero_forces(p.aero, vx)
    up = rot[:, :, 2]
    axle_world = np.einsum("nij,aj->nai", rot, self._axle_points)
    lift = np.stack([lift_f, lift_r], axis=-1)[..., None] * up[:, None, :]
    arm = axle_world + pos[:, None, :] - self._xipos[:, self.chassis][:, None, :]
    self._xfrc[:, self.chassis, :3] = rot[:, :, 0] * drag[:, None] + lift.sum(axis=1)
    self._xfrc[:, self.chassis, 3:] = _cross(arm, lift).sum(axis=1)

    c = self.controls
    self.steer_rad = rate_limited(p.steering, self.steer_rad, c.steer_rad, dt)
    self._ctrl[:, self.steer_act] = wheel_angles(p.steering, self.steer_rad,
                                                 p.chassis.wheelbase_m, p.chassis.track_front_m)
    rear_slip = self.kappa[:, 2:].max(axis=1)
    traction = np.clip(1.0 - (rear_slip - p.brakes.abs_slip) / TRACTION_SLIP_BAND, 0.0, 1.0)
    pt_state, drive = self.powertrain.step(self.pt_state, c.throttle, omega[:, 2:], vx, dt,
                                           torque_scale=traction, brake=c.brake)
    self.pt_state = pt_state
    self.engine_rpm = drive.engine_rpm
    self._qfrc[:, self.spin_dof[2:]] = drive.wheel_torque_nm
    self._qfrc[:, self.slide_dof] = -spring
    self._armature[:, self.spin_dof[2:]] = self.base_armature + \
        self.powertrain.reflected_inertia_kgm2(pt_state.gear, drive.coupled)[:, None]
    self._frictionloss[:, self.spin_dof] = brake_torque(p.brakes, c.brake, self.kappa, vx)


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="module")
def thunderhill(vehicle):
    return build_world(load_track("thunderhill_west"), vehicle)


@pytest.fixture(scope="module")
def flat(vehicle):
    return build_world(straight_loop(), vehicle, heightfield=FlatGround())


# ---------------------------------------------------------------------------------------------
# the surface under a wheel

def _surface(ground, x, y):
    heights, edges = kernel.ground_arrays(ground)
    args = kernel.ground_fields(ground).values()
    return np.array([kernel.surface_at(heights, edges, *args, xi, yi) for xi, yi in zip(x, y)]).T


def test_surface_matches_heightfield(thunderhill) -> None:
    field = thunderhill.heightfield
    x_min, x_max, y_min, y_max = field.extent_m
    rng = np.random.default_rng(1)
    # inside, beyond the border (clamped), and on grid nodes (the triangles' shared edges)
    x = np.concatenate([rng.uniform(x_min - 20, x_max + 20, 400),
                        field.x0_m + field.cell_m * rng.integers(0, 50, 50)])
    y = np.concatenate([rng.uniform(y_min - 20, y_max + 20, 400),
                        field.y0_m + field.cell_m * rng.integers(0, 50, 50)])
    z, normal, edge = field.surface_at(x, y)
    got = _surface(field, x, y)
    np.testing.assert_allclose(got[0], z, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got[1:4].T, normal, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got[4], edge, rtol=1e-12, atol=1e-12)


def test_surface_without_edge_field_and_flat_ground() -> None:
    rng = np.random.default_rng(2)
    field = Heightfield(heights_m=rng.normal(size=(6, 5)), x0_m=-1.0, y0_m=2.0, cell_m=0.5)
    x, y = rng.uniform(-2, 2, 100), rng.uniform(1, 6, 100)
    z, normal, edge = field.surface_at(x, y)
    got = _surface(field, x, y)
    np.testing.assert_allclose(got[0], z, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got[1:4].T, normal, rtol=1e-12, atol=1e-15)
    assert np.all(got[4] == np.inf) and np.all(edge == np.inf)
    z, normal, edge = FlatGround().surface_at(x, y)
    got = _surface(FlatGround(), x, y)
    np.testing.assert_array_equal(got[0], z)
    np.testing.assert_array_equal(got[1:4].T, normal)
    np.testing.assert_array_equal(got[4], edge)


# ---------------------------------------------------------------------------------------------
# the per-wheel and per-car building blocks, over grids denser than a car's states reach

def test_tyre_matches_reference(flat) -> None:
    cars = Cars(flat, 1)
    k = cars._constants[0]
    rng = np.random.default_rng(4)
    m = 4000
    fz = rng.choice([0.0, 200.0, 4000.0, 9000.0, 30000.0], m) * rng.uniform(0.5, 1.5, m)
    vx = rng.choice([0.0, 1e-7, 0.3, 2.9, 3.1, 20.0, 80.0, -1.0, -15.0], m) \
        * rng.uniform(0.5, 1.5, m)
    vy = rng.normal(scale=rng.choice([0.0, 0.1, 2.0], m))
    omega = vx / 0.36 * rng.choice([1.0, 0.9, 1.2, 0.0, 3.0], m) + rng.normal(scale=0.5, size=m)
    radius = rng.uniform(0.3, 0.37, m)
    mu = rng.choice([1.0, 0.6, 0.83], m)
    dx, dy = rng.uniform(-0.6, 0.6, m), rng.uniform(-0.6, 0.6, m)
    limit = rng.choice(cars._damping_limit, m)
    want = tyre_step(cars.tyre, fz, vx, vy, omega, radius, mu, dx, dy, cars.dt_s, limit)
    got = np.array([kernel.tyre_step(k, *a) for a in zip(fz, vx, vy, omega, radius, mu, dx, dy,
                                                          limit)]).T
    for value, name in zip(got, ("fx_n", "fy_n", "kappa", "alpha", "deflection_x_m",
                                 "deflection_y_m")):
        np.testing.assert_allclose(value, getattr(want, name), rtol=1e-9, atol=1e-9, err_msg=name)


def test_powertrain_matches_reference(flat) -> None:
    cars = Cars(flat, 1)
    k, pt = cars._constants[0], cars.powertrain
    rng = np.random.default_rng(5)
    m = 4000
    gear = rng.integers(1, pt.n_gears + 1, m)
    # ready to shift (past the least time in gear), holding, just shifted
    timer = rng.choice([-0.8, -0.8, -0.3, 0.0, 0.001, 0.002, 0.1], m)
    throttle = rng.choice([-0.1, 0.0, 0.2, 0.7, 1.0, 1.3], m)
    # wheel speeds from standstill past the rev limiter in every gear, and backwards
    omega = rng.uniform(-20.0, 260.0, (m, 2)) * rng.choice([1.0, 0.1, 0.01], (m, 1))
    omega[:, 1] = omega[:, 0] + rng.normal(scale=rng.choice([0.0, 0.5, 20.0], m))
    speed = omega.mean(axis=1) * 0.363 + rng.normal(scale=rng.choice([0.0, 1.0], m))
    speed[rng.random(m) < 0.1] = 75.5  # at the top-speed limiter
    scale = rng.choice([1.0, 0.0, 0.4], m)
    brake = rng.choice([0.0, 0.0, 0.03, 0.3, 1.0], m)
    state, out = pt.step(PowertrainState(gear=gear, shift_timer_s=timer), throttle, omega, speed,
                         cars.dt_s, torque_scale=scale, brake=brake)
    got = np.array([kernel.powertrain_step(k, *cars._kernel_inputs[1:4], *a) for a in zip(
        gear, timer, throttle, omega[:, 0], omega[:, 1], speed, scale, brake)]).T
    assert np.any(state.gear > gear) and np.any(state.gear < gear) and np.any(speed < -0.5)
    assert np.any((state.gear < gear) & (brake > 0.05) & (timer > -0.8))  # braking, no hold
    np.testing.assert_array_equal(got[0], state.gear)
    np.testing.assert_allclose(got[1], state.shift_timer_s, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got[2:4].T, out.wheel_torque_nm, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(got[4], out.engine_rpm, rtol=1e-12)
    np.testing.assert_array_equal(got[5], out.coupled)


def test_steering_matches_reference(flat) -> None:
    cars = Cars(flat, 1)
    k, p = cars._constants[0], flat.params
    angle = np.concatenate([np.linspace(-0.7, 0.7, 301), [0.0, -0.0, 1e-10, -1e-10, 1e-8]])
    want = wheel_angles(p.steering, angle, p.chassis.wheelbase_m, p.chassis.track_front_m)
    got = np.array([kernel.wheel_angles(k, a) for a in angle])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


# ---------------------------------------------------------------------------------------------
# one step's forces from random states

def _random_state(cars: Cars, rng: np.random.Generator) -> None:
    """Cars scattered over the first kilometre, in every regime the maths has a branch for."""
    n, world = cars.n, cars.world
    qpos = np.stack([world.pose_qpos(rng.uniform(0.0, 1000.0), rng.uniform(-9.0, 9.0),
                                     rng.uniform(-0.3, 0.3)) for _ in range(n)])
    speed = rng.choice([0.0, 0.05, 1.0, 2.5, 8.0, 20.0, 45.0, 70.0, -3.0], n)
    cars.reset(qpos=qpos, speed_mps=speed)  # rolling forward, wheels turning to match
    q, v = cars._qpos, cars._qvel
    q[:, 2] += rng.choice([0.0, 0.0, -0.02, 0.004, 0.3], n)  # pressed, on the ramp, airborne
    for i in range(n):  # a little roll and pitch
        axis = np.array([rng.normal(), rng.normal(), 0.0])
        dq = np.empty(4)
        mujoco.mju_axisAngle2Quat(dq, axis / np.linalg.norm(axis), rng.normal(scale=0.015))
        mujoco.mju_mulQuat(q[i, 3:7], q[i, 3:7].copy(), dq)
    travel = rng.normal(scale=0.01, size=(n, 4))
    travel[rng.random((n, 4)) < 0.15] = rng.choice([-0.1, 0.095])  # on the bump stops
    q[:, cars.slide_qpos] = travel
    v[:, :3] += rng.normal(scale=[1.0, 1.0, 0.2], size=(n, 3))  # sliding sideways
    v[:, 3:6] = rng.normal(scale=[0.3, 0.2, 0.4], size=(n, 3))
    v[:, cars.slide_dof] = rng.normal(scale=0.3, size=(n, 4))
    # spinning up, locking, reversing
    v[:, cars.spin_dof] *= rng.choice([1.0, 1.0, 0.8, 1.3, 0.0, -1.0], (n, 4))
    v[:, cars.spin_dof] += rng.normal(scale=2.0, size=(n, 4))
    cars.batch.forward(stage=STAGE_VEL)
    c = cars._car
    c["steer_rad"] = rng.uniform(-0.6, 0.6, n)
    c["defl_x_m"] = rng.uniform(-0.5, 0.5, (n, 4))  # beyond the sliding limit too
    c["defl_y_m"] = rng.uniform(-0.5, 0.5, (n, 4))
    c["gear"] = rng.integers(1, cars.powertrain.n_gears + 1, n)
    c["shift_timer_s"] = rng.choice([0.0, 0.0, 0.001, 0.1], n)
    cars.set_controls(Controls(steer_rad=rng.uniform(-1.0, 1.0, n),
                               throttle=rng.choice([-0.2, 0.0, 0.3, 1.0, 1.2], n),
                               brake=rng.choice([0.0, 0.0, 0.4, 1.0, 1.5], n)))


def _outputs(cars: Cars) -> dict[str, np.ndarray]:
    out = {"xfrc": cars._xfrc.copy(), "qfrc": cars._qfrc.copy(), "ctrl": cars._ctrl.copy(),
           "armature": cars._armature.copy(), "frictionloss": cars._frictionloss.copy()}
    out.update({name: cars._car[name].copy() for name in kernel.CAR_DTYPE.names})
    return out


@pytest.mark.parametrize("ground", ["thunderhill", "flat"])
def test_forces_match_reference_for_random_states(ground, request) -> None:
    world = request.getfixturevalue(ground)
    cars = Cars(world, 24)
    rng = np.random.default_rng(3)
    for _ in range(4):
        _random_state(cars, rng)
        saved = cars.batch.state.copy(), cars._car.copy(), cars._armature.copy(), \
            cars._frictionloss.copy()
        reference_forces(cars)
        want = _outputs(cars)
        cars.batch.state[:], cars._car[:], cars._armature[:], cars._frictionloss[:] = saved
        cars._apply_forces()
        got = _outputs(cars)
        np.testing.assert_array_equal(got["gear"], want["gear"])
        for name, value in want.items():
            scale = max(1.0, float(np.abs(value).max()))
            np.testing.assert_allclose(got[name], value, rtol=1e-9, atol=1e-11 * scale,
                                       err_msg=name)
        # every regime was met: airborne and loaded wheels, ABS release, shifts, reverse
        assert np.any(want["fz_n"] == 0.0) and np.any(want["fz_n"] > 0.0)


# ---------------------------------------------------------------------------------------------
# trajectories over two seconds

def _trajectory(world, n, controls_at, forces, speed_mps=0.0, seconds=2.0) -> np.ndarray:
    cars = Cars(world, n)
    cars.reset(speed_mps=speed_mps)
    rows = []
    for k in range(int(round(seconds / cars.dt_s)) // 10):
        cars.set_controls(controls_at(k * 10 * cars.dt_s))
        for _ in range(10):
            forces(cars)
            cars.batch.step(stage=STAGE_VEL)
        rows.append(np.concatenate([cars._qpos, cars._qvel], axis=1))
    assert cars.valid.all()
    return np.stack(rows)


def _one(value: float) -> np.ndarray:
    return np.array([value])


def _mixed(t: float) -> Controls:
    # the first car's part throttle holds first gear; the third car brakes hard from 1 s
    # (at 0.3 the first car met a switch on a bump at 1.1 s: its front-left wheel's spin rates
    # jumped 6e-5 apart in one step from states 1e-8 apart, which no rounding agreement survives)
    late = t >= 1.0
    return Controls(np.array([0.05, -0.03, 0.1]), np.array([0.4, 1.0, 0.0 if late else 0.5]),
                    np.array([0.0, 0.0, 1.0 if late else 0.0]))


SCENARIOS = {
    "flat_full_throttle": ("flat", 1, lambda t: Controls(_one(0.0), _one(1.0), _one(0.0)), 0.0),
    "thunderhill_three_cars": ("thunderhill", 3, _mixed, np.array([10.0, 0.0, 20.0])),
    "thunderhill_brake_at_rest": ("thunderhill", 1, lambda t: Controls(_one(0.0), _one(0.0),
                                                                       _one(0.3)), 0.0),
}


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_trajectories_match_reference(scenario, request) -> None:
    ground, n, controls_at, speed = SCENARIOS[scenario]
    world = request.getfixturevalue(ground)
    want = _trajectory(world, n, controls_at, reference_forces, speed)
    got = _trajectory(world, n, controls_at, Cars._apply_forces, speed)
    # last-bit differences grow (ABS and traction control switch on them): at 2 s the state
    # agrees to 1e-6 relative / 1e-7 absolute. The third car's ABS stop ends in first gear,
    # where the engine's inertia at the rear wheels (about 300 kg of equivalent mass) makes
    # each ABS cycle amplify them more: near-zero velocities differ by up to 4e-8 at 2 s.
    np.testing.assert_allclose(got[-1], want[-1], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)


def test_step_is_the_kernel_each_physics_step(flat) -> None:
    """Cars.step (the hot loop) and one _apply_forces per physics step agree bit for bit."""
    a, b = Cars(flat, 2), Cars(flat, 2)
    controls = Controls(np.array([0.02, -0.05]), np.array([0.8, 0.2]), np.array([0.0, 0.1]))
    for cars in (a, b):
        cars.reset(speed_mps=np.array([5.0, 12.0]))
        cars.set_controls(controls)
    a.step(40)
    for _ in range(40):
        b._apply_forces()
        b.batch.step(stage=STAGE_VEL)
    np.testing.assert_array_equal(a.batch.state, b.batch.state)
    np.testing.assert_array_equal(a._car, b._car)
