"""Where along the lap each part of a student's technique applies: smooth weights per station of each corner's section, from its braking point to the next one's.

A student's technique is a few numbers per corner (``drivers.learning``); its line and speed
plan (``drivers.human``) blend them in along the lap by these weights, so that nothing it
intends has a kink, which it would then slow for.
"""

from __future__ import annotations

import numpy as np

from tracks.corners import Corners

# a corner's exit position moves into the next corner's entry on the straight before its braking point,
# over this long at the line's speed (at most the whole straight from the apex): at most about
# 2 m/s^2 sideways for a 2.4 m change. Blended over 25 m about the braking point, a novice
# changed lanes in 0.6 s at 40 m/s while braking for Thunderhill's corner 6 and spun, lap after lap
LANE_CHANGE_S = 2.5
TURN_IN_RAMP_OUT_M = 30.0  # a turn-in error fades out over this much past the apex
# the exit: its line moves from its apex position to its exit position over the first half of the
# way from the apex to the next braking point, at most this far (a track-out point)
EXIT_AFTER_APEX_M = 60.0


def ease(x):
    """A raised-cosine ramp: 0 up to x = 0, 1 from x = 1, smooth between (no kink in a line)."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))


def lane_change_weight(corners: Corners, s_m: np.ndarray, section: np.ndarray, length_m: float,
                       v_line_mps: np.ndarray) -> np.ndarray:
    """How far each station's line bias has moved from its own corner's to the next one's:
    none until the lane change begins on the straight, all of it at the next braking point
    (the change takes ``LANE_CHANGE_S`` at the straight's top speed, from the apex at the
    earliest)."""
    c, k, length = corners, section, length_m
    nxt = (k + 1) % c.count
    to_brake = np.mod(c.brake_s_m[nxt] - s_m, length)  # metres to the next braking point
    gap = np.mod(c.brake_s_m[nxt] - c.apex_s_m[k], length)  # the straight from the apex
    # at the straight's top speed, which the line reaches at the braking point
    top = np.interp(c.brake_s_m, s_m, v_line_mps, period=length)
    wanted = LANE_CHANGE_S * top[nxt]
    span = np.maximum(np.minimum(gap, wanted), 1.0)
    return ease(1.0 - to_brake / span)


def lateral_weights(corners: Corners, s_m: np.ndarray, section: np.ndarray, length_m: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """How far each station's lateral offset has moved from the corner's entry position to
    its apex position (0 up to the turn-in, easing to 1 at the apex) and from there to its
    exit position (0 up to the apex, easing to 1 at the exit: half the way to the next
    braking point, at most ``EXIT_AFTER_APEX_M``)."""
    c, k, length = corners, section, length_m
    at = np.mod(s_m - c.brake_s_m[k], length)
    turn_in = np.mod(c.turn_in_s_m[k] - c.brake_s_m[k], length)
    apex = np.maximum(np.mod(c.apex_s_m[k] - c.brake_s_m[k], length), turn_in + 1.0)
    end = np.mod(c.brake_s_m[(k + 1) % c.count] - c.brake_s_m[k], length)
    end = np.where(end <= 0.0, length, end)
    exit_ = np.minimum(0.5 * (end - apex), EXIT_AFTER_APEX_M)
    to_apex = ease((at - turn_in) / (apex - turn_in))
    to_exit = ease((at - apex) / np.maximum(exit_, 1.0))
    return to_apex, to_exit


def turn_in_weight(corners: Corners, s_m: np.ndarray, section: np.ndarray, length_m: float
                   ) -> np.ndarray:
    """How much of a corner's turn-in error applies at each station: none at its braking
    point, rising to all of it at the turn-in, all of it to the apex, none again at the
    next braking point (the line is moved along the lap smoothly: applied over the braking
    zone only, it jumped back at the apex, a kink the student then slowed for, 2 to 4 s a
    lap for a turn-in 10 m early)."""
    c, k, length = corners, section, length_m
    start = c.brake_s_m[k]
    at = np.mod(s_m - start, length)
    turn_in = np.mod(c.turn_in_s_m[k] - start, length)
    apex = np.maximum(np.mod(c.apex_s_m[k] - start, length), turn_in)
    end = np.mod(c.brake_s_m[(k + 1) % c.count] - start, length)
    end = np.where(end <= 0.0, length, end)
    rise = ease(at / np.maximum(turn_in, 1.0))
    fall = 1.0 - ease((at - apex) / np.clip(end - apex, 1.0, TURN_IN_RAMP_OUT_M))
    return np.where(at < apex, rise, fall)
