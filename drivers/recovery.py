"""Getting back on the road: the controls of a car that has left the track or spun, until it can drive its plan again (the expert's and every student's).

What drivers are taught to do after an off: slow down, steer back toward the road at a shallow
angle some way ahead, rejoin and drive on. A recovering car aims at a point in the middle half of
the road ahead of its own station, far enough ahead that it crosses back at about
``REJOIN_ANGLE_RAD``; it brakes gently down to ``CRAWL_MPS`` and holds that with light
throttle. A car pointing away from its aim (a spin, or facing the grass) brakes in a straight
line to ``TURN_MPS`` and then turns at full lock toward it; one sliding backwards brakes
fully with the wheel straight until it stops. It has rejoined once it is inside
the road by ``REJOINED_INSIDE_M`` with its heading within ``REJOINED_HEADING_RAD`` of the
road's: then its plan resumes.

Every function works on arrays over cars.
"""

from __future__ import annotations

import numpy as np

from tracks.geometry import Track

CRAWL_MPS = 8.0  # the speed a car comes back at (a crawl on grass, brisk on tarmac)
TURN_MPS = 4.0  # the speed it turns round at when its aim is well to the side or behind
REJOIN_ANGLE_RAD = 0.35  # the angle it crosses back onto the road at, about
AIM_AHEAD_M = (15.0, 80.0)  # how far ahead along the road it aims, at least and at most
AIM_ASIDE = 0.3  # its aim is "to the side" where the forward distance is below this share
REJOINED_INSIDE_M = 1.0  # rejoined: the car's centre at least this far inside both edges
REJOINED_HEADING_RAD = 0.35  # and heading within this of the road's direction
BRAKE_GAIN = 0.06  # brake pedal per m/s above the target
BRAKE_MAX = 0.4  # at most (hard braking on grass locks wheels and spins the car)
THROTTLE_GAIN = 0.05  # throttle per m/s below the target, on top of
THROTTLE_HOLD = 0.12  # what holds a crawl
THROTTLE_MAX = 0.35
# a car sliding backwards (spun, still carrying its speed): both feet in, the wheel straight,
# until it stops. Without it, a student spun at Thunderhill's hairpin rolled backwards on free
# wheels under the crawl's throttle, 66 m across the grass, and fell off the terrain
BACKWARD_MPS = 1.0  # sliding backwards faster than this
SPIN_BRAKE = 1.0


def _wrap(angle: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * np.asarray(angle, dtype=float)))


def heading_error(track: Track, s_m, yaw_rad) -> np.ndarray:
    """The cars' yaw relative to the road's direction at their stations (rad, -pi to pi)."""
    return _wrap(np.asarray(yaw_rad, dtype=float) - track.heading(s_m))


def rejoined(track: Track, s_m, n_m, yaw_rad) -> np.ndarray:
    """Are the cars back on the road, inside its edges and pointing along it?"""
    wl, wr = track.widths(s_m)
    n = np.asarray(n_m, dtype=float)
    inside = (n <= wl - REJOINED_INSIDE_M) & (n >= -wr + REJOINED_INSIDE_M)
    return inside & (np.abs(heading_error(track, s_m, yaw_rad)) <= REJOINED_HEADING_RAD)


def aim(track: Track, s_m, n_m) -> tuple[np.ndarray, np.ndarray]:
    """The point (station, offset) each car aims for: the middle half of the road, far enough
    ahead to come back at about ``REJOIN_ANGLE_RAD``."""
    s, n = np.asarray(s_m, dtype=float), np.asarray(n_m, dtype=float)
    wl, wr = track.widths(s)
    target = np.clip(n, -0.5 * wr, 0.5 * wl)
    ahead = np.clip(np.abs(n - target) / np.tan(REJOIN_ANGLE_RAD), *AIM_AHEAD_M)
    s_goal = s + ahead
    wl_goal, wr_goal = track.widths(s_goal)
    return s_goal, np.clip(n, -0.5 * wr_goal, 0.5 * wl_goal)


def controls(track: Track, s_m, n_m, x_m, y_m, yaw_rad, vx_mps, wheelbase_m: float,
             max_steer_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steer, throttle, brake) of recovering cars: pure pursuit of the aim, full lock where it
    is to the side or behind, a crawl held by the pedals."""
    s_goal, n_goal = aim(track, s_m, n_m)
    goal = track.to_xy(s_goal, n_goal)
    dx, dy = goal[..., 0] - np.asarray(x_m), goal[..., 1] - np.asarray(y_m)
    c, sn = np.cos(yaw_rad), np.sin(yaw_rad)
    lx, ly = c * dx + sn * dy, -sn * dx + c * dy
    dist = np.maximum(np.hypot(lx, ly), 1.0)
    aside = lx < AIM_ASIDE * dist
    pursuit = np.arctan(2.0 * wheelbase_m * ly / dist ** 2)
    target = np.where(aside, TURN_MPS, CRAWL_MPS)
    v = np.asarray(vx_mps, dtype=float)
    fast = v > target + 1.0
    # turning round: brake in a straight line first, then full lock (full lock at speed
    # slides the car further out, or spins it again)
    lock = np.where(fast, 0.0, np.sign(ly) * max_steer_rad)
    steer = np.clip(np.where(aside, lock, pursuit), -max_steer_rad, max_steer_rad)
    brake = np.where(fast, np.clip(BRAKE_GAIN * (v - target), 0.05, BRAKE_MAX), 0.0)
    throttle = np.where(fast, 0.0, np.clip(THROTTLE_HOLD + THROTTLE_GAIN * (target - v), 0.0,
                                           THROTTLE_MAX))
    backward = v < -BACKWARD_MPS
    return (np.where(backward, 0.0, steer), np.where(backward, 0.0, throttle),
            np.where(backward, SPIN_BRAKE, brake))
