"""Quasi-steady-state lap simulation: a point mass within a g-g-v envelope along a given path.

The independent check of the optimiser (and its cold start): at each station the speed is capped by
the lateral grip the path's curvature asks for; a forward pass accelerates within the grip left
over and the drive envelope, a backward pass brakes within the grip left over; the lap's speed is
the lower of the two. The envelope is an ellipse in (ax, ay) whose sizes depend on speed through
aero lift and drag and the powertrain's drive envelope, and on the road: its vertical curvature
loads or unloads the tyres at speed, its grade helps or hinders.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.ocp_vehicle import OcpVehicle
from vehicles.mjcf import GRAVITY_MPS2

PASSES = 3  # around the loop, so the periodic lap settles


@dataclass(frozen=True)
class QssLap:
    """Speed profile of a quasi-steady-state lap.

    Attributes:
      s_m: stations (uniform, closed lap; the last station joins the first).
      speed_mps: speed at each station.
      ax_mps2: longitudinal acceleration between a station and the next.
      lap_time_s: time of the lap.
    """

    s_m: np.ndarray
    speed_mps: np.ndarray
    ax_mps2: np.ndarray
    lap_time_s: float


def _grip(v: OcpVehicle, speed_mps, mu: float, bend=0.0):
    """Peak acceleration the tyres give at ``speed_mps`` (lift unloads them, and so does a road
    bending down by ``bend`` 1/m)."""
    lift = (v.lift_front_npm2s2 + v.lift_rear_npm2s2) * speed_mps ** 2
    normal = v.mass_kg * (GRAVITY_MPS2 + bend * speed_mps ** 2)
    return mu * np.maximum(normal - lift, 0.0) / v.mass_kg


def tyre_room_mps2(v: OcpVehicle, speed_mps, curvature_radpm, mu, mu_y, bend):
    """Longitudinal acceleration the tyres' friction ellipse leaves at ``speed_mps`` on a path of
    ``curvature_radpm`` (its lateral acceleration paid first)."""
    ay_need = speed_mps ** 2 * curvature_radpm
    ay_max = _grip(v, speed_mps, mu_y, bend)
    room = np.sqrt(np.clip(1.0 - (ay_need / np.maximum(ay_max, 1e-9)) ** 2, 0.0, 1.0))
    return room * _grip(v, speed_mps, mu, bend)


def _drag(v: OcpVehicle, speed_mps):
    return (v.drag_npm2s2 * speed_mps ** 2 + v.rolling_n) / v.mass_kg


def full_pedal_mps2(v: OcpVehicle, speed_mps, curvature_radpm, mu_scale: float | np.ndarray,
                    grade=0.0, bend=0.0):
    """Forward acceleration at full pedal at ``speed_mps`` on a path of ``|curvature_radpm|``
    (arrays broadcast): the rear tyres' drive within what cornering leaves of their grip, or the
    powertrain's envelope where that is less, less drag, rolling resistance and the grade."""
    t = v.tyre
    mu_y, mu_x = t.mu_y * mu_scale, t.mu_x * mu_scale
    traction = tyre_room_mps2(v, speed_mps, curvature_radpm, mu_x, mu_y, bend) * \
        (v.cg_to_front_m / v.wheelbase_m)
    engine = np.minimum(v.drive_envelope(speed_mps), v.drive_force_n) / v.mass_kg
    return np.minimum(traction, engine) - _drag(v, speed_mps) - GRAVITY_MPS2 * grade


def qss_lap(v: OcpVehicle, ds_m: float, curvature_radpm: np.ndarray, mu_scale: float = 1.0,
            road: np.ndarray | None = None) -> QssLap:
    """Lap over ``curvature_radpm`` sampled every ``ds_m`` along a closed path, on the road
    profile ``road`` ([stations, 2] grade and vertical curvature; flat if None)."""
    t = v.tyre
    k = np.abs(np.asarray(curvature_radpm, dtype=float))
    n = k.size
    road = np.zeros((n, 2)) if road is None else np.asarray(road, dtype=float)
    grade, bend = road[:, 0], road[:, 1]
    mu_y, mu_x = t.mu_y * mu_scale, t.mu_x * mu_scale
    # the lateral cap: v^2 k = grip_y(v), solved by fixed point (lift makes grip fall with v)
    v_cap = np.full(n, v.top_speed_mps)
    for _ in range(30):
        ay = _grip(v, v_cap, mu_y, bend)
        v_cap = np.minimum(np.sqrt(ay / np.maximum(k, 1e-9)), v.top_speed_mps)

    def ax_room(speed, i, mu):
        return tyre_room_mps2(v, speed, k[i], mu, mu_y, bend[i])

    speed = v_cap.copy()
    for _ in range(PASSES):
        for i in range(n):  # forward: accelerate from i to i + 1
            j = (i + 1) % n
            s0 = speed[i]
            ax = full_pedal_mps2(v, s0, k[i], mu_scale, grade[i], bend[i])
            speed[j] = min(speed[j], np.sqrt(max(s0 ** 2 + 2 * ax * ds_m, 0.0)))
        for i in range(n - 1, -1, -1):  # backward: brake from i + 1 down to i
            j = (i + 1) % n
            s1 = speed[j]
            brake = min(ax_room(s1, j, mu_x), v.brake_force_n / v.mass_kg) + _drag(v, s1) \
                + GRAVITY_MPS2 * grade[j]
            speed[i] = min(speed[i], np.sqrt(s1 ** 2 + 2 * brake * ds_m))
    nxt = np.roll(speed, -1)
    ax = (nxt ** 2 - speed ** 2) / (2 * ds_m)
    lap_time = float(np.sum(2 * ds_m / (speed + nxt)))
    return QssLap(s_m=np.arange(n) * ds_m, speed_mps=speed, ax_mps2=ax, lap_time_s=lap_time)
