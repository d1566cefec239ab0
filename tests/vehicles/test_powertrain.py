"""The gearbox's sport schedule: shifts up at full pedal, holds on a lift, steps down under
braking to the gear the corner's exit needs."""

from __future__ import annotations

import numpy as np
import pytest

from vehicles.params import load_vehicle
from vehicles.powertrain import GEAR_HOLD_S, KICKDOWN_RPM_FRACTION, Powertrain, PowertrainState

DT_S = 0.002


@pytest.fixture(scope="module")
def lc500():
    p = load_vehicle()
    return p, Powertrain(p)


def _rpm(p, gear, speed_mps):
    gb = p.gearbox
    return speed_mps / p.tyres.radius_rear_m * gb.ratios[gear - 1] * gb.final_drive * 30 / np.pi


def _gears(p, pt, gear, speed_of_t, throttle, brake, duration_s):
    """The gear over time with the rear wheels rolling at ``speed_of_t`` (no slip)."""
    state = PowertrainState(gear=np.array([gear]), shift_timer_s=np.array([-GEAR_HOLD_S]))
    gears = []
    for t in np.arange(0.0, duration_s, DT_S):
        speed = speed_of_t(t)
        omega = np.full((1, 2), speed / p.tyres.radius_rear_m)
        state, _ = pt.step(state, np.array([throttle]), omega, np.array([speed]), DT_S,
                           brake=np.array([brake]))
        gears.append(int(state.gear[0]))
    return np.array(gears)


def test_full_pedal_shifts_up_at_the_upshift_speed(lc500) -> None:
    p, pt = lc500
    gears = _gears(p, pt, 2, lambda t: 20.0 + 5.0 * t, 1.0, 0.0, 3.0)
    first_up = int(np.argmax(gears > 2))
    speed = 20.0 + 5.0 * first_up * DT_S
    assert gears[-1] > 2
    assert _rpm(p, 2, speed) == pytest.approx(p.gearbox.upshift_rpm, rel=0.01)


def test_a_lift_keeps_the_gear(lc500) -> None:
    # 6,600 rpm in third: part throttle shifts up, a lift or the brake must not
    p, pt = lc500
    speed = 36.5
    assert _rpm(p, 3, speed) > 6600
    assert np.all(_gears(p, pt, 3, lambda t: speed, 0.0, 0.0, 2.0) == 3)
    assert np.all(_gears(p, pt, 3, lambda t: speed, 0.0, 0.5, 2.0) == 3)
    assert _gears(p, pt, 3, lambda t: speed, 0.3, 0.0, 2.0)[-1] == 4


def test_braking_steps_down_to_the_exit_gear(lc500) -> None:
    # from 45 m/s in fifth at 10 m/s^2 to 15 m/s: each lower gear as soon as it keeps the engine
    # below the kickdown band, so the box is in the gear full pedal would pick at the exit
    p, pt = lc500
    gears = _gears(p, pt, 5, lambda t: max(45.0 - 10.0 * t, 15.0), 0.0, 0.6, 3.5)
    band_rpm = KICKDOWN_RPM_FRACTION * p.gearbox.upshift_rpm
    exit_gear = min(g for g in range(1, 11) if _rpm(p, g, 15.0) < band_rpm)
    assert gears[-1] == exit_gear
    assert np.all(np.diff(gears) <= 0)


def test_full_pedal_curve_holds_the_schedules_gear(lc500) -> None:
    # accelerating at full pedal the box holds, at each speed, the gear full_pedal names
    p, pt = lc500
    speed_of_t = lambda t: 10.0 + 6.0 * t  # noqa: E731
    gears = _gears(p, pt, 1, speed_of_t, 1.0, 0.0, 8.0)
    speeds = speed_of_t(np.arange(gears.size) * DT_S)
    _, curve_gear, rotating = pt.full_pedal(speeds)
    assert np.mean(gears == curve_gear) > 0.98  # apart from a shift's few steps
    assert np.all(np.diff(rotating[speeds > 20.0]) <= 1e-9)  # higher gears spin less inertia
