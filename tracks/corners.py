"""Corners of a lap from a speed profile along it: braking point, turn-in, apex, and the sections between.

A corner is a minimum of the reference speed (a racing line's) that stands out from its
surroundings by a prominence; its braking point is the fastest station since the previous
corner's apex (where braking for this one begins), its turn-in the first station after the
braking point where the path's curvature reaches a share of the apex's. The lap is cut into
sections, one per corner, from each corner's braking point to the next one's: what a driver does
in a section (brake, turn in, clip the apex, power out) is judged against that corner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks

TURN_IN_SHARE = 0.4  # turn-in: the path's curvature reaches this share of the apex's


@dataclass(frozen=True)
class Corners:
    """The corners of a lap, in lap order (arrays over corners, stations in metres along the lap).

    Attributes:
      brake_s_m: where braking for the corner begins (the start of its section).
      turn_in_s_m: where the path starts to turn.
      apex_s_m: the slowest station.
      apex_speed_mps: the reference speed at the apex.
      direction: +1 for a left-hand corner, -1 for a right-hander.
      length_m: the lap's length.
    """

    brake_s_m: np.ndarray
    turn_in_s_m: np.ndarray
    apex_s_m: np.ndarray
    apex_speed_mps: np.ndarray
    direction: np.ndarray
    length_m: float

    @property
    def count(self) -> int:
        return int(self.apex_s_m.size)

    def section(self, s_m: np.ndarray) -> np.ndarray:
        """The section (corner index) each station lies in; a station before the first braking
        point belongs to the last corner's section (the lap is closed)."""
        s = np.mod(np.asarray(s_m, dtype=float), self.length_m)
        return (np.searchsorted(self.brake_s_m, s, side="right") - 1) % self.count

    def ahead_m(self, s_m: np.ndarray, marks_m: np.ndarray) -> np.ndarray:
        """Distance along the lap from each station to the given per-corner marks of its own
        section (negative once a mark is behind)."""
        k = self.section(s_m)
        s = np.mod(np.asarray(s_m, dtype=float), self.length_m)
        mark = np.mod(marks_m[k] - self.brake_s_m[k], self.length_m)
        return mark - np.mod(s - self.brake_s_m[k], self.length_m)


def find_corners(s_m: np.ndarray, speed_mps: np.ndarray, kappa_radpm: np.ndarray,
                 length_m: float, prominence_mps: float = 2.0) -> Corners:
    """Corners of a closed lap sampled at stations ``s_m`` (ascending, in [0, length)), from
    its reference speed and its path's curvature at those stations."""
    s_m, v, kappa = (np.asarray(a, dtype=float) for a in (s_m, speed_mps, kappa_radpm))
    n = v.size
    # three laps end to end: a corner across the start line is found whole
    apexes, _ = find_peaks(-np.tile(v, 3), prominence=prominence_mps)
    apexes = np.unique(apexes[(apexes >= n) & (apexes < 2 * n)] - n)
    if apexes.size == 0:
        raise ValueError("no corners: the reference speed has no minimum of "
                         f"{prominence_mps:g} m/s prominence")
    brake, turn_in = [], []
    for i, a in enumerate(apexes):
        prev = apexes[i - 1] if i > 0 else apexes[-1] - n
        span = np.arange(prev + 1, a + 1)  # stations since the previous apex, possibly wrapped
        # the last of the fastest (a car held at its top speed brakes where the holding ends)
        b = span[::-1][np.argmax(v[span[::-1] % n])]
        ahead = np.arange(b, a + 1)
        k_abs = np.abs(kappa[ahead % n])
        reached = np.flatnonzero(k_abs >= TURN_IN_SHARE * abs(kappa[a]))
        turn_in.append(ahead[reached[0]] % n if reached.size else a)
        brake.append(b % n)
    brake = np.array(brake)
    order = np.argsort(s_m[brake])
    take = lambda idx: np.asarray(idx)[order]  # noqa: E731
    return Corners(brake_s_m=s_m[take(brake)], turn_in_s_m=s_m[take(turn_in)],
                   apex_s_m=s_m[take(apexes)], apex_speed_mps=v[take(apexes)],
                   direction=np.sign(kappa[take(apexes)]).astype(int), length_m=float(length_m))


def line_corners(line, length_m: float) -> Corners:
    """The corners of a racing line (any object with the arrays ``s_m``, ``vx_mps`` and
    ``kappa_radpm`` along the lap): the ones its students, teachers and reports all go by."""
    return find_corners(line.s_m, line.vx_mps, line.kappa_radpm, length_m)
