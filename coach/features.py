"""The window layout the coach reads (ego history, local map, future, skill) and the maths that builds it.

A window is anchored at a time t0, sampled at ``RATE_HZ``: ``HISTORY_S`` of history up to and
including t0 and ``FUTURE_S`` of future after it, everything in the car's frame at t0 (x forward,
y left). The same functions cut windows from logs offline (``coach.windows``) and build the
online coach's inputs from the car as it drives (``coach.online``), so the model sees one layout.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from coach.instructions import CATEGORIES

if TYPE_CHECKING:
    from tracks.geometry import Track
    from tracks.racing_line import RacingLine

RATE_HZ = 10.0
HISTORY_S = 4.0
FUTURE_S = 4.0
HISTORY_STEPS = int(round(HISTORY_S * RATE_HZ))
FUTURE_STEPS = int(round(FUTURE_S * RATE_HZ))
MAP_POINTS = 32
MAP_BEHIND_M = 20.0
MAP_AHEAD_M = 150.0
# the car's own motion and controls, then its errors against the racing line at its station
# (what a coach watching the line judges; in the map's car-frame points a 0.5 m offset is a
# hundredth of the scale the positions are normalised by)
HISTORY_FEATURES = ("x_m", "y_m", "cos_dpsi", "sin_dpsi", "vx_mps", "vy_mps", "yaw_rate_radps",
                    "steer_rad", "throttle", "brake", "offset_from_line_m", "speed_over_line_mps")
POLYLINES = ("left_edge", "centre_line", "right_edge", "racing_line")
# a map point: its position in the car's frame and the racing line's speed at its station (the
# teacher's speed errors are against that speed, which the line's shape alone does not say)
MAP_FEATURES = ("x_m", "y_m", "line_speed_mps")
# the driving's own measures, then its habitual errors: the oracle's immediate score of each
# category (``coach.oracle``, about 1 for a clear error) averaged over the window, what the
# oracle's running estimate of a student's habits averages over half a minute and what its gamma
# weighs against the moment
SKILL_FEATURES = ("steering_rate_rms_radps", "line_distance_m", "speed_over_line",
                  "out_of_bounds_share", *(f"habit_{c}_score" for c in CATEGORIES))


def layout() -> dict:
    """The layout as a plain record (stored with data sets and checkpoints, compared on load)."""
    return {"rate_hz": RATE_HZ, "history_s": HISTORY_S, "future_s": FUTURE_S,
            "history_features": list(HISTORY_FEATURES), "polylines": list(POLYLINES),
            "map_features": list(MAP_FEATURES),
            "map_points": MAP_POINTS, "map_behind_m": MAP_BEHIND_M, "map_ahead_m": MAP_AHEAD_M,
            "skill_features": list(SKILL_FEATURES)}


def layout_difference(held) -> str | None:
    """Where a stored layout (a data set's or a checkpoint's) differs from this software's:
    ``"KEY is X, this software's is Y"`` for the first field that does, else None."""
    for key, value in layout().items():
        got = held.get(key) if isinstance(held, dict) else None
        if got != value:
            return f"{key} is {got!r}, this software's is {value!r}"
    return None


def to_frame(x, y, x0, y0, yaw0) -> np.ndarray:
    """World points to the car's frame at (x0, y0, yaw0); broadcasting over leading axes."""
    dx, dy = x - x0, y - y0
    c, s = np.cos(yaw0), np.sin(yaw0)
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def line_errors(line: RacingLine, length_m: float, s, n, vx) -> tuple[np.ndarray, np.ndarray]:
    """The car's lateral offset from the racing line (positive left) and its speed over the
    line's, at its stations ``s`` (any shape; ``line`` has ``s_m``, ``n_m``, ``vx_mps``)."""
    s = np.mod(np.asarray(s, dtype=float), length_m)
    return (np.asarray(n, dtype=float) - np.interp(s, line.s_m, line.n_m, period=length_m),
            np.asarray(vx, dtype=float) - np.interp(s, line.s_m, line.vx_mps, period=length_m))


def history_features(x, y, yaw, vx, vy, yaw_rate, steer, throttle, brake, offset_m,
                     speed_over_mps) -> np.ndarray:
    """History [N, H, 12] (``HISTORY_FEATURES``) from samples [N, H] on the 10 Hz grid whose
    last column is t0; ``yaw`` unwrapped along each row; ``offset_m`` and ``speed_over_mps``
    from ``line_errors``."""
    x0, y0, yaw0 = x[:, -1:], y[:, -1:], yaw[:, -1:]
    pos = to_frame(x, y, x0, y0, yaw0)
    dpsi = yaw - yaw0
    return np.concatenate([pos, np.cos(dpsi)[..., None], np.sin(dpsi)[..., None],
                           *(a[..., None] for a in (vx, vy, yaw_rate, steer, throttle, brake,
                                                    offset_m, speed_over_mps))], axis=2)


def local_map(track: Track, line: RacingLine, s0, x0, y0, yaw0) -> tuple[np.ndarray, np.ndarray]:
    """The polylines around stations ``s0`` [N] (``POLYLINES``, [N, 4, P, 3] of
    ``MAP_FEATURES``) in the frames of the cars at (x0, y0, yaw0) [N], and their mask [N, 4, P]
    (all points exist on a closed track); ``line`` is the racing line (``s_m``, ``n_m``,
    ``vx_mps``)."""
    s0, x0, y0, yaw0 = (np.asarray(a, dtype=float).reshape(-1, 1) for a in (s0, x0, y0, yaw0))
    length = track.length_m
    stations = np.mod(s0 + np.linspace(-MAP_BEHIND_M, MAP_AHEAD_M, MAP_POINTS)[None, :], length)
    wl, wr = track.widths(stations)
    n_line = np.interp(stations, line.s_m, line.n_m, period=length)
    speed = np.interp(stations, line.s_m, line.vx_mps, period=length)
    polylines = []
    for n in (wl, np.zeros_like(wl), -wr, n_line):
        xy = track.to_xy(stations, n)
        polylines.append(np.concatenate([to_frame(xy[..., 0], xy[..., 1], x0, y0, yaw0),
                                         speed[..., None]], axis=-1))
    out = np.stack(polylines, axis=1)
    return out, np.ones(out.shape[:3], dtype=bool)
