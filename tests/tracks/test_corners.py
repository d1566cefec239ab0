"""Corners from a speed profile: found where the speed dips, sections that close the lap."""

from __future__ import annotations

import numpy as np
import pytest

from tracks.corners import find_corners


def _lap(length_m: float = 1000.0, ds: float = 2.0):
    s = np.arange(0.0, length_m, ds)
    # two corners: a left-hander with its apex at 300 m (18 m/s), a right-hander across the
    # start line with its apex at 20 m (25 m/s); straights at 40 m/s between
    apexes = [(300.0, 18.0, 0.02), (20.0, 25.0, -0.01)]
    v = np.full(s.size, 40.0)
    kappa = np.zeros(s.size)
    for apex, v_apex, k in apexes:
        d = (s - apex + length_m / 2) % length_m - length_m / 2
        v = np.minimum(v, v_apex + 0.1 * np.abs(d))
        kappa += k * np.exp(-(d / 30.0) ** 2)
    return s, v, kappa, length_m


def test_corners_sit_at_the_speed_minima_with_their_direction() -> None:
    s, v, kappa, length = _lap()
    c = find_corners(s, v, kappa, length)
    assert c.count == 2
    order = np.argsort(c.apex_s_m)
    np.testing.assert_allclose(c.apex_s_m[order], [20.0, 300.0])
    np.testing.assert_allclose(c.apex_speed_mps[order], [25.0, 18.0])
    assert list(c.direction[order]) == [-1, 1]
    # each braking point is the fastest station since the previous apex, before its own apex
    for i in range(c.count):
        to_apex = (c.apex_s_m[i] - c.brake_s_m[i]) % length
        to_turn_in = (c.turn_in_s_m[i] - c.brake_s_m[i]) % length
        assert 0.0 < to_turn_in <= to_apex < length / 2


def test_sections_run_from_one_braking_point_to_the_next_and_close_the_lap() -> None:
    s, v, kappa, length = _lap()
    c = find_corners(s, v, kappa, length)
    sec = c.section(s)
    assert set(sec) == {0, 1}
    # a station just after a braking point is in that corner's section, one just before is not
    for i, b in enumerate(c.brake_s_m):
        assert c.section(np.array([b + 1.0]))[0] == i
        assert c.section(np.array([b - 1.0]))[0] == (i - 1) % c.count
    # distance to the apex from the braking point is positive, and wraps across the start line
    ahead = c.ahead_m(c.brake_s_m + 0.5, c.apex_s_m)
    assert np.all(ahead > 0.0) and np.all(ahead < length / 2)


def test_a_profile_without_a_dip_has_no_corners() -> None:
    s = np.arange(0.0, 500.0, 5.0)
    with pytest.raises(ValueError, match="no corners"):
        find_corners(s, np.full(s.size, 30.0), np.zeros(s.size), 500.0)
