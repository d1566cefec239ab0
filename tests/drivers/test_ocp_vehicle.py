"""The optimisation model: the road's grade and crests act on it as physics says."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.ocp_vehicle import OcpVehicle, dynamics
from drivers.qss import qss_lap
from vehicles.mjcf import GRAVITY_MPS2
from vehicles.params import load_vehicle
from vehicles.powertrain import Powertrain


@pytest.fixture(scope="module")
def model():
    v = OcpVehicle.from_params(load_vehicle())
    return v, dynamics(v)


def _eval(f, road, vx=30.0, delta=0.02, drive_kn=2.0):
    x = np.array([vx, 0.0, vx * 0.01, 0.0, 0.0])
    dx, dt, g = f(x, [delta, drive_kn, 0.0], 0.01, road)
    return np.asarray(dx).ravel(), float(dt), np.asarray(g).ravel()


def test_grade_takes_g_times_slope_off_the_acceleration(model) -> None:
    _, f = model
    vx = 30.0
    flat, dt, _ = _eval(f, [0.0, 0.0], vx)
    uphill, _, _ = _eval(f, [0.05, 0.0], vx)
    # dvx/ds = ax dt/ds: the slope costs g * 0.05 of forward acceleration (and a trace more: the
    # load it shifts rearward changes the front tyre's drag component)
    assert (flat[0] - uphill[0]) / dt == pytest.approx(GRAVITY_MPS2 * 0.05, rel=2e-3)


def test_a_crest_unloads_the_tyres(model) -> None:
    v, f = model
    vx = 30.0
    d_flat, dt, flat = _eval(f, [0.0, 0.0], vx)
    d_crest, _, crest = _eval(f, [0.0, -0.002], vx)  # 1.8 m/s^2 of the car's weight gone
    d_dip, _, dip = _eval(f, [0.0, 0.002], vx)
    # at the same slips the tyres' side force follows the load: lateral acceleration
    # (dvy/dt + vx r, with vy = 0) falls by the share of weight the crest takes away
    ay = [d[1] / dt + vx * vx * 0.01 for d in (d_flat, d_crest, d_dip)]
    assert ay[1] < ay[0] < ay[2]
    lift = (v.lift_front_npm2s2 + v.lift_rear_npm2s2) * vx * vx / v.mass_kg
    share = (GRAVITY_MPS2 - 0.002 * vx * vx - lift) / (GRAVITY_MPS2 - lift)
    assert ay[1] / ay[0] == pytest.approx(share, rel=0.05)
    # the same drive force on less load: the driven axle's friction ellipse is fuller
    assert crest[1] > flat[1] > dip[1]


def test_quasi_steady_lap_slows_over_a_crest() -> None:
    v = OcpVehicle.from_params(load_vehicle())
    n, ds = 400, 2.5
    kappa = np.full(n, 1 / 150.0)
    road = np.zeros((n, 2))
    road[200:220, 1] = -0.002
    flat = qss_lap(v, ds, kappa)
    hill = qss_lap(v, ds, kappa, road=road)
    assert hill.speed_mps[210] < flat.speed_mps[210] - 1.0
    assert np.allclose(hill.speed_mps[:150], flat.speed_mps[:150])



def test_drive_envelope_follows_the_powertrain() -> None:
    p = load_vehicle()
    v = OcpVehicle.from_params(p)
    pt = Powertrain(p)
    m = p.chassis.mass_kg
    speed = np.linspace(3.0, v.top_speed_mps, 4000)
    force, gear, rotating = pt.full_pedal(speed)
    at_road = force * m / (m + rotating)
    # the upper envelope is nowhere below what the engaged gear gives (to the fit's sampling of
    # a tooth's tip), and not far above it
    peak = v.drive_envelope(speed, peak=True)
    assert np.all(peak >= at_road * (1 - 1e-3))
    assert np.median(peak / at_road) < 1.12
    # at full pedal from 100 to 216 km/h the lap's envelope takes the time the gears take
    # (with the rotating parts to spin up) plus the drive cut of every upshift on the way
    span = (speed >= 28.0) & (speed <= 60.0)
    dv = speed[1] - speed[0]
    resist = v.drag_npm2s2 * speed ** 2 + v.rolling_n
    geared_s = np.sum(dv * (m + rotating) / (force - resist))
    upshifts = np.count_nonzero(np.diff(gear[span]))
    plant_s = np.sum((dv * (m + rotating) / (force - resist))[span]) + upshifts * \
        p.gearbox.shift_time_s
    model_s = np.sum((dv * m / (v.drive_envelope(speed) - resist))[span])
    assert upshifts == 3 and geared_s > 0
    assert model_s == pytest.approx(plant_s, rel=0.03)
