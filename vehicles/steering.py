"""Steering: the road-wheel command through the rate limit, and Ackermann angles per front wheel."""

from __future__ import annotations

import numpy as np

from vehicles.params import Steering


def rate_limited(steering: Steering, current_rad, command_rad, dt_s: float) -> np.ndarray:
    """Road-wheel angle after one step towards ``command_rad`` at the steering's rate limit."""
    target = np.clip(command_rad, -steering.max_angle_rad, steering.max_angle_rad)
    step = steering.rate_limit_radps * dt_s
    return current_rad + np.clip(target - current_rad, -step, step)


def wheel_angles(steering: Steering, angle_rad, wheelbase_m: float, track_m: float) -> np.ndarray:
    """Left and right road-wheel angles [..., 2] for a mean angle, by the Ackermann fraction.

    Full Ackermann turns both wheels about one point on the rear axle's line; the fraction blends
    between parallel steer (0) and that (1).
    """
    angle = np.asarray(angle_rad, dtype=float)
    tan = np.tan(angle)
    safe = np.where(np.abs(tan) < 1e-9, 1e-9, tan)
    radius = wheelbase_m / safe  # signed turn radius of the axle's centre
    left = np.arctan(wheelbase_m / (radius - track_m / 2))
    right = np.arctan(wheelbase_m / (radius + track_m / 2))
    small = np.abs(tan) < 1e-9
    left = np.where(small, angle, left)
    right = np.where(small, angle, right)
    a = steering.ackermann
    return np.stack([angle + a * (left - angle), angle + a * (right - angle)], axis=-1)
