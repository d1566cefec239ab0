"""Proving-ground layouts for vehicle tests: a long straight loop and a constant-radius skidpad.

They are flat (driven on ``FlatGround``) and built in code, so no survey data are needed.
"""

from __future__ import annotations

import numpy as np

from tracks.geometry import Track

SOURCE = "trackcoach proving ground (generated)"


def straight_loop(straight_m: float = 5000.0, turn_radius_m: float = 400.0,
                  width_m: float = 30.0) -> Track:
    """Two parallel straights joined by half circles; the start line begins the first straight."""
    n_straight = int(straight_m / 5.0)
    n_turn = int(np.pi * turn_radius_m / 5.0)
    xs = np.linspace(0.0, straight_m, n_straight, endpoint=False)
    a = np.linspace(-np.pi / 2, np.pi / 2, n_turn, endpoint=False)
    x = np.concatenate([xs, straight_m + turn_radius_m * np.cos(a), straight_m - xs,
                        -turn_radius_m * np.cos(a)])
    y = np.concatenate([np.zeros(n_straight), turn_radius_m * (1 + np.sin(a)),
                        np.full(n_straight, 2 * turn_radius_m), turn_radius_m * (1 - np.sin(a))])
    half = np.full(x.size, width_m / 2)
    return Track.from_points("straight_loop", SOURCE, x, y, half, half)


def skidpad(radius_m: float = 60.0, width_m: float = 12.0) -> Track:
    """A circle of ``radius_m`` (centre line) driven anticlockwise, centred on the origin."""
    n = int(2 * np.pi * radius_m / 1.0)
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False) - np.pi / 2
    half = np.full(n, width_m / 2)
    return Track.from_points(f"skidpad_{radius_m:g}m", SOURCE, radius_m * np.cos(a),
                             radius_m * np.sin(a), half, half)
