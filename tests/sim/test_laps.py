"""Lap timing at the start/finish line and wheels off, on a known circle."""

from __future__ import annotations

import numpy as np
import pytest

from sim.laps import LapTimer
from tracks.proving import skidpad


def test_lap_time_on_a_circle_at_constant_speed() -> None:
    track = skidpad(60.0, width_m=12.0)
    timer = LapTimer(track, 2)
    speed = np.array([10.0, 20.0])
    events = []
    for k in range(0, 3000):
        t = k * 0.02
        s = (speed * t) % track.length_m
        xy = track.to_xy(s, np.zeros(2))
        patches = np.repeat(xy[:, None, :], 4, axis=1)
        pos, ev = timer.update(np.full(2, t), xy, patches, np.ones(2, dtype=bool))
        events += ev
        assert np.all(pos.wheels_off == 0)
    last = {e.car: e for e in events}
    for car in (0, 1):
        e = [x for x in events if x.car == car][0]
        assert e.lap == 0 and e.valid
        assert e.lap_time == pytest.approx(track.length_m / speed[car], abs=0.01)
    # 60 s at 10 and 20 m/s on a 377 m lap: 1 and 3 laps
    assert [len([e for e in events if e.car == c]) for c in (0, 1)] == [1, 3]
    assert last[1].lap == 2


def test_no_lap_when_rolling_back_over_the_line() -> None:
    track = skidpad(60.0)
    timer = LapTimer(track, 1)
    events = []
    for s in [0.5, 0.0, -0.5, -1.0, -0.2, 0.3, 1.0]:
        xy = track.to_xy(np.array([s % track.length_m]), np.zeros(1))
        _, ev = timer.update(np.zeros(1), xy, np.repeat(xy[:, None], 4, axis=1), np.ones(1, bool))
        events += ev
    assert events == []


def test_a_line_crossed_again_after_going_back_over_it_is_not_another_lap() -> None:
    track = skidpad(60.0)
    timer = LapTimer(track, 1)
    events = []
    length = track.length_m
    # a lap, then back over the line (a spin), then on over it again, then a second lap
    path = list(np.arange(0.0, length + 5.0, 2.0)) + [length + 2.0, length - 3.0, length - 6.0,
                                                         length - 1.0, length + 4.0]
    path += list(np.arange(length + 6.0, 2 * length + 3.0, 2.0))
    for k, d in enumerate(path):
        xy = track.to_xy(np.array([d % length]), np.zeros(1))
        _, ev = timer.update(np.full(1, 0.1 * k), xy, np.repeat(xy[:, None], 4, axis=1),
                             np.ones(1, bool))
        events += ev
    assert [e.lap for e in events] == [0, 1]
    assert events[1].lap_time > 0.1 * length / 2.0 - 1.0


def test_wheels_off_counts_patches_outside_the_edges() -> None:
    track = skidpad(60.0, width_m=12.0)
    timer = LapTimer(track, 1)
    s = np.array([10.0])
    centre = track.to_xy(s, np.zeros(1))
    offsets = np.array([5.0, 7.0, 8.0, -2.0])  # two beyond the 6 m half width
    patches = track.to_xy(np.repeat(s, 4), offsets)[None]
    pos, _ = timer.update(np.zeros(1), centre, patches, np.ones(1, bool))
    assert pos.wheels_off[0] == 2
