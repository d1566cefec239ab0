"""Vehicle validation: every scenario drives the full model, and each check reads the scenario's log.

The bands are the published LC500 figures set by the issue, not the model's own output.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.logs.reader import read_log
from study.tools.validate import (SCENARIOS, measure_accel, measure_braking, measure_lap,
                                  measure_rest, measure_skidpad, measure_step_steer,
                                  measure_top_speed)
from vehicles.params import load_vehicle

pytestmark = pytest.mark.slow  # every scenario driven on the full model (20 s)

G = 9.81


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("validate")
    params = load_vehicle("lc500")
    for scenario in SCENARIOS.values():
        scenario.run(params, out / f"{scenario.name}.mcap")
    return out


def _log(logs: Path, name: str):
    log = read_log(logs / f"{name}.mcap")
    assert not log.truncated
    assert log.metadata["vehicle"] == "lc500"
    assert "track.csv" in log.attachments
    return log


def _value(figures, name):
    return next(f.value for f in figures if f.name.startswith(name))


def test_accel_0_100_and_0_60(logs: Path) -> None:
    figs = measure_accel(_log(logs, "accel"))
    assert 4.4 <= _value(figs, "0 to 100 km/h") <= 5.0  # published 4.7 s
    assert 4.2 <= _value(figs, "0 to 60 mph") <= 4.7  # published 4.4 s


def test_top_speed_levels_off_at_the_limiter(logs: Path) -> None:
    log = _log(logs, "top_speed")
    figs = measure_top_speed(log)
    assert 260.0 <= _value(figs, "top speed") <= 275.0
    v = log.topics["/vehicle/state"]["speed"] * 3.6
    # levelled off: the last 10 s at the top hold within 2 km/h, and never beyond the limiter
    top = v >= v.max() - 2.0
    assert np.count_nonzero(top) >= 500
    assert v.max() <= 275.0


def test_skidpad_steady_lateral_acceleration(logs: Path) -> None:
    log = _log(logs, "skidpad")
    assert 0.90 <= measure_skidpad(log)[0].value <= 1.05
    st = log.topics["/vehicle/state"]
    # the measured acceleration agrees with v^2 / R where the car is on the circle
    on = np.abs(st["n"]) < 1.0
    fast = on & (st["speed"] > 15.0)
    ratio = np.mean(np.abs(st["ay"][fast])) / np.mean(st["speed"][fast] ** 2 / (60.0 + st["n"][fast]))
    assert ratio == pytest.approx(1.0, abs=0.05)


def test_braking_100_to_0_straight(logs: Path) -> None:
    log = _log(logs, "braking")
    figs = measure_braking(log)
    assert 32.0 <= _value(figs, "100 to 0 km/h") <= 38.0
    assert _value(figs, "yaw change") < 2.0
    # anti-lock: no wheel locks (slip ratio stays short of -1) while braking from speed
    st = log.topics["/vehicle/state"]
    fast = st["speed"] > 5.0
    assert st["kappa"][fast].min() > -0.5


def test_step_steer_settles_and_understeers(logs: Path) -> None:
    log = _log(logs, "step_steer")
    figs = measure_step_steer(log, load_vehicle().chassis.wheelbase_m)
    assert _value(figs, "yaw-rate overshoots") <= 1
    gradient = _value(figs, "understeer gradient")
    assert 0.0 < gradient <= 3.0  # positive and small, deg/g
    st = log.topics["/vehicle/state"]
    assert abs(st["speed"][-1] - 80 / 3.6) < 2.0


def test_rest_on_thunderhill(logs: Path) -> None:
    log = _log(logs, "rest")
    assert log.metadata["track"] == "thunderhill_west"
    figs = measure_rest(log, load_vehicle().chassis.mass_kg)
    assert _value(figs, "movement") < 1.0  # cm in 10 s
    assert _value(figs, "wheel loads") < 1.0  # % of the weight
    st = log.topics["/vehicle/state"]
    assert np.all(st["wheel_load"][-1] > 3000.0)  # all four wheels carry load
    # the car rests at its centre-of-gravity height over the terrain
    from tracks.catalog import load_track
    from tracks.heightfield import build_heightfield

    ground = build_heightfield(load_track("thunderhill_west")).height_at(st["x"][-1], st["y"][-1])
    assert st["z"][-1] - ground == pytest.approx(load_vehicle().chassis.cg_height_m, abs=0.01)


def test_lap_of_thunderhill_completes(logs: Path) -> None:
    log = _log(logs, "lap")
    laps = log.topics["/lap"]
    assert laps["lap"][0] == 0
    assert laps["valid"][0]
    assert 60.0 < laps["lap_time"][0] < 400.0
    # a moderate follower of the centre line stays inside the edges
    assert laps["out_of_bounds_fraction"][0] < 0.01
    st = log.topics["/vehicle/state"]
    assert set(np.unique(st["wheels_off"])) <= {0, 1, 2, 3, 4}
    assert st["s"].max() > 2600.0 and st["lap"].max() == 1
    assert measure_lap(log)[0].passed
    # the 3D panel's inputs: a transform per state sample and a scene
    assert len(log.topics["/tf"]["log_time_ns"]) == len(st["t"])
    assert log.messages("/scene")
