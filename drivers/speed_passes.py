"""A student's speed passes along its own line, over a batch of cars: full pedal forward, its brakes within its tyres' room backward.

Each pass is a min-plus scan (one numpy call per round instead of a Python loop over the
stations); where the acceleration depends on the speed, the scan is repeated at the speeds of the
round before until it settles.
"""

from __future__ import annotations

import numpy as np

from drivers.ocp_vehicle import OcpVehicle
from drivers.qss import full_pedal_mps2, tyre_room_mps2

# a student's forward pass: out of a corner it gathers speed as the car does at full pedal at its
# own speed (the powertrain pulls harder the slower the car goes, and cornering less hard leaves
# its tyres more to drive with); its backward pass brakes no harder than cornering leaves them.
# Each is found by this many rounds of a fixed point, each round at the speeds of the round
# before (forward they alternate about the answer, an odd count ending on the slower side;
# backward they rise to it): on Thunderhill, within 0.03 m/s of the station-by-station recursion.
# Gathering at the racing line's own acceleration where it was, a student slower out of a corner
# stayed as much slower down the whole straight after: at 0863fc5 an intermediate (the profile)
# planned 31 m/s where the line reaches 35.4 m/s, 90 m past Thunderhill's corner 8 (apex 57 m)
GATHER_ROUNDS = 11


def reachable(w: np.ndarray, step: np.ndarray, start: np.ndarray) -> np.ndarray:
    """One pass of a speed profile in squared speed, rows over cars: ``w[i] = min(w[i],
    w[i - 1] + step[i])`` in order from ``start`` (the value before the first), as a running
    minimum of ``w - cumsum(step)`` (a min-plus scan, one numpy call instead of a Python loop
    over the stations)."""
    climb = np.cumsum(step, axis=1)
    lowest = np.minimum.accumulate(w - climb, axis=1)
    return climb + np.minimum(lowest, start[:, None])


def gather(car: OcpVehicle, w_cap: np.ndarray, curvature: np.ndarray, mu_scale: np.ndarray,
           grade: np.ndarray, bend: np.ndarray, waiting: np.ndarray, ds_m: float) -> np.ndarray:
    """The forward pass in squared speed [cars, stations] under the caps ``w_cap``: into station
    i the car gathers what full pedal gives over the step from i - 1 at the speed there, on a
    line of ``curvature`` within the friction share ``mu_scale`` of its tyres, on the road's
    ``grade`` and ``bend`` [stations] (nothing while ``waiting``), round the closed lap twice."""
    w = w_cap
    for _ in range(GATHER_ROUNDS):
        accel = full_pedal_mps2(car, np.sqrt(w), curvature, mu_scale, grade, bend)
        rise = np.roll(np.where(waiting, 0.0, 2.0 * ds_m * accel), 1, axis=1)
        w = w_cap
        for _ in range(2):
            w = reachable(w, rise, w[:, -1])
    return w


def slow_down(car: OcpVehicle, v_mps: np.ndarray, curvature: np.ndarray, mu_scale: np.ndarray,
              dares_mps2: np.ndarray, bend: np.ndarray, ds_m: float) -> np.ndarray:
    """Speeds ``v_mps`` [cars, stations] where the car brakes for what is ahead at
    ``dares_mps2`` [cars, 1], no harder than its tyres (at friction share ``mu_scale``) leave it
    on a line of ``curvature``: the backward pass, twice round the closed lap."""
    w_cap = (v_mps * v_mps)[:, ::-1]
    tyre = car.tyre
    mu = mu_scale[:, ::-1]
    k, bend = curvature[:, ::-1], bend[::-1]
    w = w_cap
    for _ in range(GATHER_ROUNDS):
        room = tyre_room_mps2(car, np.sqrt(w), k, tyre.mu_x * mu, tyre.mu_y * mu, bend)
        # into station i (reversed) it sheds what it may over the step from i - 1
        fall = np.roll(2.0 * ds_m * np.minimum(dares_mps2, room), 1, axis=1)
        w = w_cap
        for _ in range(2):
            w = reachable(w, fall, w[:, -1])
    return np.sqrt(w[:, ::-1])
