"""Lap timing at the start/finish line and track limits (s, n, wheels off) for a batch of cars.

Progress is tracked as unwrapped distance along the lap from each car's start, so a car starting
on the line does not score a lap when it first rolls back or forward over it; a lap ends when the
unwrapped distance passes the next multiple of the lap length, timed by interpolation between
samples. Out of bounds is two or more wheels off (DESIGN.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tracks.geometry import Track

OUT_OF_BOUNDS_WHEELS = 2


@dataclass
class LapEvent:
    """A completed lap of one car.

    Attributes:
      car: index of the car in its batch.
      lap: 0-based number of the lap completed.
      lap_time: seconds from the previous crossing (or the start) to this one.
      out_of_bounds_fraction: share of the lap's samples with two or more wheels off.
      valid: False if the car's run diverged during the lap.
      t: simulation time of the crossing.
    """

    car: int
    lap: int
    lap_time: float
    out_of_bounds_fraction: float
    valid: bool
    t: float


@dataclass
class TrackPosition:
    """Where each car is on the track at one sample.

    Attributes:
      s: [cars] distance along the lap from the start/finish line, in [0, length).
      n: [cars] lateral offset from the centre line, positive left.
      lap: [cars] laps completed (the 0-based number of the lap under way).
      wheels_off: [cars] contact patches outside the track edges, 0 to 4.
      distance: [cars] unwrapped distance driven along the lap since the start.
    """

    s: np.ndarray
    n: np.ndarray
    lap: np.ndarray
    wheels_off: np.ndarray
    distance: np.ndarray


@dataclass
class LapTimer:
    """Tracks every car of a batch along a track, sample by sample."""

    track: Track
    n_cars: int
    s_prev: np.ndarray = field(init=False)
    distance: np.ndarray = field(init=False)
    lap: np.ndarray = field(init=False)
    lap_start_t: np.ndarray = field(init=False)
    samples: np.ndarray = field(init=False)
    samples_out: np.ndarray = field(init=False)
    t_prev: np.ndarray = field(init=False)
    furthest: np.ndarray = field(init=False)
    started: bool = field(init=False, default=False)

    def __post_init__(self) -> None:
        n = self.n_cars
        self.s_prev = np.zeros(n)
        self.distance = np.zeros(n)
        self.lap = np.zeros(n, dtype=np.int64)
        self.lap_start_t = np.zeros(n)
        self.samples = np.zeros(n, dtype=np.int64)
        self.samples_out = np.zeros(n, dtype=np.int64)
        self.t_prev = np.zeros(n)
        # the most laps' worth of distance each car has covered: a line crossed again after
        # going back over it is not a lap (a student spun at Thunderhill's last corner, slid
        # backwards over the line and drove on: a lap of 9.8 s)
        self.furthest = np.zeros(n, dtype=np.int64)

    def update(self, t_s: np.ndarray, xy: np.ndarray, patch_xy: np.ndarray,
               valid: np.ndarray) -> tuple[TrackPosition, list[LapEvent]]:
        """Record one sample: car positions [cars, 2] and contact patches [cars, 4, 2]."""
        length = self.track.length_m
        cars = xy.shape[0]
        if not self.started:
            s, n = self.track.project(xy)
            ps, pn = self.track.project(patch_xy.reshape(-1, 2), np.repeat(s, 4))
        else:
            # the cars and their wheels' patches in one projection, each from the car's last
            # station (a step behind: one more Newton step than from this one, half the calls)
            both_s, both_n = self.track.project(
                np.concatenate([xy, patch_xy.reshape(-1, 2)]),
                np.concatenate([self.s_prev, np.repeat(self.s_prev, 4)]))
            s, n, ps, pn = both_s[:cars], both_n[:cars], both_s[cars:], both_n[cars:]
        wl, wr = self.track.widths(ps)
        off = ((pn > wl) | (pn < -wr)).reshape(-1, 4).sum(axis=1)
        if not self.started:
            self.distance = np.where(s > length / 2, s - length, s)
            self.lap_start_t = np.array(t_s, dtype=float).copy()
            self.started = True
            events: list[LapEvent] = []
        else:
            step = (s - self.s_prev + length / 2) % length - length / 2
            before = self.distance
            self.distance = before + step
            events = []
            reached = np.floor(self.distance / length).astype(np.int64)
            crossing = reached > np.maximum(self.furthest, np.floor(before / length))
            crossing &= reached >= 1  # not the start line behind us
            self.furthest = np.maximum(self.furthest, reached)
            for car in np.flatnonzero(crossing):  # a lap ends rarely: once per car per lap
                line = np.floor(self.distance[car] / length) * length
                frac = (line - before[car]) / max(self.distance[car] - before[car], 1e-9)
                t_cross = self.t_prev[car] + frac * (t_s[car] - self.t_prev[car])
                events.append(LapEvent(
                    car=int(car), lap=int(self.lap[car]),
                    lap_time=float(t_cross - self.lap_start_t[car]),
                    out_of_bounds_fraction=float(self.samples_out[car] / max(self.samples[car], 1)),
                    valid=bool(valid[car]), t=float(t_cross)))
                self.lap[car] += 1
                self.lap_start_t[car] = t_cross
                self.samples[car] = 0
                self.samples_out[car] = 0
        self.samples += 1
        self.samples_out += off >= OUT_OF_BOUNDS_WHEELS
        self.s_prev = s
        self.t_prev = np.array(t_s, dtype=float).copy()
        return TrackPosition(s=s, n=n, lap=self.lap.copy(), wheels_off=off,
                             distance=self.distance.copy()), events
