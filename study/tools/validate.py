"""Vehicle validation: scenarios on the full MuJoCo model, each logged, measured from its log.

Every scenario drives the car with a scripted driver, writes ``<name>.mcap``, and its figure is
computed from that log alone (``measure_*`` functions take a ``RunLog``), so a figure can be
rechecked from the file. Bands are the published figures of the issue that set them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from drivers.scripted import BrakeFromSpeed, PathFollower, PedalSchedule, StepSteer
from sim.logs.reader import RunLog, read_log
from sim.run import drive
from sim.world import build_world
from tracks.catalog import load_track
from tracks.heightfield import FlatGround
from tracks.proving import skidpad, straight_loop
from vehicles.params import VehicleParams

G_MPS2 = 9.81
KPH = 1.0 / 3.6
MPH = 0.44704
SETTLE_S = 1.0  # standing time before a run starts, brakes on, for the suspension to settle
STEP_SPEED_MPS = 80.0 * KPH
STEP_STEER_RAD = 0.012  # about 0.2 g at 80 km/h: the linear range
STEP_AT_S = 8.0
SKIDPAD_RADIUS_M = 60.0
SKIDPAD_LANE_M = 2.0  # the car counts as on the circle within this of its centre line
REST_WINDOW_S = 10.0


@dataclass(frozen=True)
class Figure:
    """One validated figure.

    Attributes:
      scenario: scenario (and log) name.
      name: what is measured.
      unit: unit of value and band.
      low, high: the band the value must fall in.
      value: the measured value.
    """

    scenario: str
    name: str
    unit: str
    low: float
    high: float
    value: float

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.value) and self.low <= self.value <= self.high)


def _state(log: RunLog) -> dict[str, np.ndarray]:
    return log.topics["/vehicle/state"]


def _controls(log: RunLog) -> dict[str, np.ndarray]:
    return log.topics["/vehicle/controls"]


def _crossing_time(t, v, level) -> float:
    """First time ``v`` reaches ``level``, interpolated between samples (nan if never)."""
    idx = np.flatnonzero(v >= level)
    if idx.size == 0 or idx[0] == 0:
        return float("nan")
    i = idx[0]
    return float(t[i - 1] + (level - v[i - 1]) / (v[i] - v[i - 1]) * (t[i] - t[i - 1]))


def _rolling_mean(x: np.ndarray, window: int) -> np.ndarray:
    kernel = np.ones(window) / window
    return np.convolve(x, kernel, mode="valid")


# --------------------------------------------------------------------------- measurements
def measure_accel(log: RunLog) -> list[Figure]:
    st, ct = _state(log), _controls(log)
    go = ct["t"][np.flatnonzero(ct["throttle"] > 0.5)[0]]
    t, v = st["t"], st["speed"]
    return [Figure("accel", "0 to 100 km/h", "s", 4.4, 5.0, _crossing_time(t, v, 100 * KPH) - go),
            Figure("accel", "0 to 60 mph", "s", 4.2, 4.7, _crossing_time(t, v, 60 * MPH) - go)]


def measure_top_speed(log: RunLog) -> list[Figure]:
    st = _state(log)
    v_kph = st["speed"] / KPH
    peak = int(np.argmax(v_kph))
    # levelled off: the 5 s before the peak stay within 2 km/h of it
    window = v_kph[max(peak - 250, 0):peak + 1]
    spread = float(window.max() - window.min())
    return [Figure("top_speed", "top speed", "km/h", 260.0, 275.0, float(v_kph.max())),
            Figure("top_speed", "speed spread over the 5 s before the top", "km/h", 0.0, 2.0,
                   spread)]


def measure_skidpad(log: RunLog) -> list[Figure]:
    st = _state(log)
    on = np.abs(st["n"]) <= SKIDPAD_LANE_M
    # steady state: lateral acceleration averaged over 2 s spans wholly on the circle
    window = 100
    ay = _rolling_mean(st["ay"], window) / G_MPS2
    ok = _rolling_mean(on.astype(float), window) >= 1.0
    best = float(np.max(np.abs(ay[ok]))) if np.any(ok) else float("nan")
    return [Figure("skidpad", f"steady lateral acceleration, {SKIDPAD_RADIUS_M:g} m radius", "g",
                   0.90, 1.05, best)]


def measure_braking(log: RunLog) -> list[Figure]:
    st, ct = _state(log), _controls(log)
    t, v = st["t"], st["speed"]
    t_on = ct["t"][np.flatnonzero(ct["brake"] > 0.5)[0]]
    i_on = int(np.searchsorted(t, t_on))
    stopped = np.flatnonzero((t >= t_on) & (v < 0.05))
    i1 = stopped[0] if stopped.size else len(t) - 1
    # distance travelled (path length) from where the speed crossed 100 km/h, just before the
    # brakes went on, interpolated between samples
    xy = np.column_stack([st["x"], st["y"]])
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    i0 = int(np.flatnonzero(v[:i_on + 1] < 100 * KPH)[-1])
    frac = (100 * KPH - v[i0]) / max(v[i0 + 1] - v[i0], 1e-9)
    start = path[i0] + frac * (path[i0 + 1] - path[i0])
    distance = float(path[i1] - start) if stopped.size else float("nan")
    yaw = np.unwrap(st["yaw"][i_on:i1 + 1])
    yaw_change = float(np.degrees(np.max(np.abs(yaw - yaw[0]))))
    return [Figure("braking", "100 to 0 km/h", "m", 32.0, 38.0, distance),
            Figure("braking", "yaw change while braking", "deg", 0.0, 2.0, yaw_change)]


def measure_step_steer(log: RunLog, wheelbase_m: float) -> list[Figure]:
    st, ct = _state(log), _controls(log)
    t = st["t"]
    t_step = ct["t"][np.flatnonzero(np.abs(ct["steer"]) > 0.5 * STEP_STEER_RAD)[0]]
    after = t >= t_step
    r = st["yaw_rate"][after]
    steady = slice(-100, None)  # the last 2 s
    r_ss = float(np.mean(r[steady]))
    # overshoots: excursions beyond 2 % above the steady value, counted once per excursion
    above = r > 1.02 * r_ss
    overshoots = int(np.count_nonzero(np.diff(above.astype(int)) == 1) + int(above[0]))
    v = float(np.mean(st["speed"][after][steady]))
    ay = float(np.mean(st["ay"][after][steady]))
    delta = float(np.mean(ct["steer"][ct["t"] >= t_step][steady]))
    # understeer gradient: road-wheel angle beyond the kinematic (Ackermann) angle, per g
    gradient = np.degrees(delta - wheelbase_m * r_ss / v) / (ay / G_MPS2)
    return [Figure("step_steer", "yaw-rate overshoots", "count", 0, 1, overshoots),
            Figure("step_steer", "understeer gradient (linear range)", "deg/g", 0.0, 3.0,
                   float(gradient))]


def measure_rest(log: RunLog, mass_kg: float) -> list[Figure]:
    st = _state(log)
    t = st["t"]
    window = t >= t[-1] - REST_WINDOW_S
    p = np.column_stack([st["x"], st["y"], st["z"]])[window]
    moved_cm = float(np.max(np.linalg.norm(p - p[0], axis=1)) * 100.0)
    load_sum = st["wheel_load"][window].sum(axis=1)
    error = float(np.max(np.abs(load_sum / (mass_kg * G_MPS2) - 1.0)) * 100.0)
    return [Figure("rest", f"movement over {REST_WINDOW_S:g} s at rest", "cm", 0.0, 1.0, moved_cm),
            Figure("rest", "wheel loads minus weight", "%", 0.0, 1.0, error)]


def measure_lap(log: RunLog) -> list[Figure]:
    laps = log.topics.get("/lap", {})
    st = _state(log)
    lap_time = float(laps["lap_time"][0]) if laps and len(laps["lap_time"]) else float("nan")
    lap0 = st["lap"] == 0
    out = float(np.mean(st["wheels_off"][lap0] >= 2) * 100.0)
    return [Figure("lap", "lap time, path follower", "s", 60.0, 400.0, lap_time),
            Figure("lap", "time out of bounds (2+ wheels off)", "%", 0.0, 5.0, out)]


# --------------------------------------------------------------------------- scenarios
@dataclass(frozen=True)
class Scenario:
    """A validation run: how to drive it and how to measure its log."""

    name: str
    run: Callable[[VehicleParams, Path], None]
    measure: Callable[[RunLog, VehicleParams], list[Figure]]
    driver: str


def _settle_then(throttle_from_s: float):
    return (lambda t: np.where(t >= throttle_from_s, 1.0, 0.0),
            lambda t: np.where(t < throttle_from_s, 0.5, 0.0))


def _run_accel(params: VehicleParams, path: Path) -> None:
    world = build_world(straight_loop(), params, heightfield=FlatGround())
    throttle, brake = _settle_then(SETTLE_S)
    drive(world, PedalSchedule(throttle, brake, name="accel"), SETTLE_S + 12.0, log_paths=[path])


def _run_top_speed(params: VehicleParams, path: Path) -> None:
    track = straight_loop(straight_m=9000.0)
    world = build_world(track, params, heightfield=FlatGround())
    follower = PathFollower(track, speed_mps=100.0, lateral_g=0.8, preview_m=800.0,
                            wheelbase_m=params.chassis.wheelbase_m, name="top_speed")
    drive(world, follower, 75.0, log_paths=[path])


def _run_skidpad(params: VehicleParams, path: Path) -> None:
    track = skidpad(SKIDPAD_RADIUS_M)
    world = build_world(track, params, heightfield=FlatGround())
    follower = PathFollower(track, speed_mps=60.0, lateral_g=3.0, lookahead_s=0.8,
                            ramp_mps2=0.3, start_mps=14.0,
                            wheelbase_m=params.chassis.wheelbase_m, name="skidpad")
    drive(world, follower, 45.0, log_paths=[path])


def _run_braking(params: VehicleParams, path: Path) -> None:
    world = build_world(straight_loop(), params, heightfield=FlatGround())
    drive(world, BrakeFromSpeed(entry_mps=100 * KPH), 20.0, log_paths=[path],
          stop=lambda obs: (obs.state.speed < 0.02) & (obs.state.t > 3.0))


def _run_step_steer(params: VehicleParams, path: Path) -> None:
    world = build_world(straight_loop(), params, heightfield=FlatGround())
    drive(world, StepSteer(STEP_SPEED_MPS, STEP_STEER_RAD, STEP_AT_S), STEP_AT_S + 6.0,
          log_paths=[path])


def _run_rest(params: VehicleParams, path: Path) -> None:
    world = build_world(load_track("thunderhill_west"), params)
    hold = PedalSchedule(lambda t: 0.0 * t, lambda t: 0.3 + 0.0 * t, name="rest")
    drive(world, hold, 2.0 + REST_WINDOW_S, log_paths=[path])


def _run_lap(params: VehicleParams, path: Path) -> None:
    track = load_track("thunderhill_west")
    world = build_world(track, params)
    follower = PathFollower(track, speed_mps=25.0, lateral_g=0.6,
                            wheelbase_m=params.chassis.wheelbase_m, name="path_follower")
    drive(world, follower, 300.0, log_paths=[path], laps=1)


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario("accel", _run_accel, lambda log, p: measure_accel(log), "accel"),
    Scenario("top_speed", _run_top_speed, lambda log, p: measure_top_speed(log), "top_speed"),
    Scenario("skidpad", _run_skidpad, lambda log, p: measure_skidpad(log), "skidpad"),
    Scenario("braking", _run_braking, lambda log, p: measure_braking(log), "brake_from_speed"),
    Scenario("step_steer", _run_step_steer,
             lambda log, p: measure_step_steer(log, p.chassis.wheelbase_m), "step_steer"),
    Scenario("rest", _run_rest, lambda log, p: measure_rest(log, p.chassis.mass_kg), "rest"),
    Scenario("lap", _run_lap, lambda log, p: measure_lap(log), "path_follower"),
)}


class ScenarioLogError(ValueError):
    """A log that cannot be measured as the scenario asked for; ``str()`` names the file."""


def measure_log(name: str, path: Path, params: VehicleParams) -> list[Figure]:
    """Measure an existing scenario log, refusing one that is cut short or of another scenario."""
    scenario = SCENARIOS[name]
    log = read_log(path)
    if log.truncated:
        raise ScenarioLogError(f"{path}: truncated log (a run that did not finish)")
    driver = log.metadata.get("driver")
    if driver != scenario.driver:
        raise ScenarioLogError(f"{path}: metadata: driver {driver!r} is not the {name} "
                               f"scenario's {scenario.driver!r}")
    try:
        return scenario.measure(log, params)
    except (KeyError, IndexError, ValueError) as exc:
        raise ScenarioLogError(f"{path}: not a complete {name} log ({type(exc).__name__}: "
                               f"{exc})") from None


def run_scenario(name: str, params: VehicleParams, out_dir: Path) -> list[Figure]:
    """Drive scenario ``name``, write ``out_dir/<name>.mcap`` and measure it from the file."""
    scenario = SCENARIOS[name]
    path = Path(out_dir) / f"{name}.mcap"
    scenario.run(params, path)
    return measure_log(name, path, params)


def table(figures: list[Figure]) -> str:
    rows = [f"{'scenario':11s} {'figure':44s} {'band':>17s} {'value':>9s}  pass"]
    for f in figures:
        band = f"{f.low:g} to {f.high:g} {f.unit}"
        rows.append(f"{f.scenario:11s} {f.name:44s} {band:>17s} {f.value:9.3f}  "
                    f"{'yes' if f.passed else 'NO'}")
    return "\n".join(rows)
