"""The curvilinear frame: projection round trips at the seam and in hairpins, local maps."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import TUM_TRACKS, tum_csv
from tracks.catalog import load_track
from tracks.geometry import Track
from tracks.tum_csv import read_tum_csv


def _track(name: str) -> Track:
    return load_track(name) if name == "thunderhill_west" else read_tum_csv(tum_csv(name))


def _grid(track: Track, n_max: float = 10.0):
    """Stations every metre, offsets up to n_max wherever |n| is under 80% of the local radius."""
    s = np.arange(0.0, track.length_m, 1.0)
    n = np.arange(-n_max, n_max + 1e-9, 0.5)
    S, N = np.meshgrid(s, n, indexing="ij")
    ok = np.abs(N * track.curvature(S)) < 0.8
    return S[ok], N[ok]


def _ds(track: Track, a, b):
    return np.abs(track.progress(a, b))


@pytest.mark.parametrize("name", ("thunderhill_west",) + TUM_TRACKS)
def test_round_trip_global_and_warm(name: str) -> None:
    track = _track(name)
    S, N = _grid(track)
    xy = track.to_xy(S, N)

    # warm-started (a moving car): exact everywhere, even next to another part of the lap
    guess = S + np.random.default_rng(0).uniform(-3.0, 3.0, S.size)
    s_w, n_w = track.project(xy, guess)
    assert _ds(track, s_w, S).max() < 0.01
    assert np.abs(n_w - N).max() < 0.01

    # cold query: the nearest foot point; where it differs from the one we started from, the
    # point must really be closer to that other part of the centre line
    s_c, n_c = track.project(xy)
    same = (_ds(track, s_c, S) < 0.01) & (np.abs(n_c - N) < 0.01)
    assert np.all(np.abs(n_c[~same]) < np.abs(N[~same]) - 1e-3)
    assert same.mean() > 0.999
    assert np.linalg.norm(track.to_xy(s_c, n_c) - xy, axis=-1).max() < 0.01


def test_seam_and_tightest_hairpin_of_thunderhill() -> None:
    track = load_track("thunderhill_west")
    # the seam: stations just before and after the start/finish line
    s = np.concatenate([np.linspace(track.length_m - 5.0, track.length_m - 1e-6, 50),
                        np.linspace(0.0, 5.0, 50)])
    for n in (-4.0, 0.0, 4.0):
        s_c, n_c = track.project(track.to_xy(s, np.full_like(s, n)))
        assert _ds(track, s_c, s).max() < 0.01
        assert np.abs(n_c - n).max() < 0.01
        assert np.all((s_c >= 0.0) & (s_c < track.length_m))
    # the tightest hairpin: every admissible offset round-trips, cold and warm
    fine = np.arange(0.0, track.length_m, 0.25)
    apex = fine[np.argmax(np.abs(track.curvature(fine)))]
    radius = 1.0 / abs(track.curvature(apex))
    assert radius < 15.0
    s = apex + np.linspace(-30.0, 30.0, 241)
    for n in np.linspace(-10.0, 10.0, 41):
        ok = np.abs(n * track.curvature(s)) < 0.8
        xy = track.to_xy(s[ok], np.full(ok.sum(), n))
        for guess in (None, s[ok] + 2.0):
            s_c, n_c = track.project(xy, guess)
            assert _ds(track, s_c, s[ok]).max() < 0.01
            assert np.abs(n_c - n).max() < 0.01


def test_warm_projection_does_not_jump_to_a_nearby_part_of_the_lap() -> None:
    track = load_track("thunderhill_west")
    s = np.arange(0.0, track.length_m, 2.0)
    xy = track.position(s)
    # the part of the lap nearest to each station, excluding its own neighbourhood
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    gap = np.abs(track.progress(s[:, None], s[None]))
    d[gap < 300.0] = np.inf
    i, j = np.unravel_index(np.argmin(d), d.shape)
    # a point 70% of the way to the other part: a cold query picks the other part, a car that
    # was at station s[i] stays on its own part
    p = xy[i] + 0.7 * (xy[j] - xy[i])
    s_cold, _ = track.project(p[None])
    s_warm, n_warm = track.project(p[None], np.array([s[i]]))
    assert _ds(track, s_cold, s[j]) < 20.0
    assert _ds(track, s_warm, s[i]) < 20.0
    assert abs(n_warm[0]) == pytest.approx(0.7 * d[i, j], rel=0.2)


def test_local_map_in_the_car_frame() -> None:
    track = load_track("thunderhill_west")
    s = np.array([0.0, 500.0, 1500.0, track.length_m - 1.0])
    xy = track.position(s)
    yaw = track.heading(s)
    racing_n = 2.0 * np.sin(2 * np.pi * track.s_m / track.length_m)
    lm = track.local_map(xy[:, 0], xy[:, 1], yaw, s, behind_m=20.0, ahead_m=80.0, points=51,
                         racing_line_n_m=racing_n)
    lm.validate()
    assert lm.points_m.shape == (4, 4, 51, 2)
    assert lm.names == ("left_edge", "centre_line", "right_edge", "racing_line")
    k0 = int(np.argmin(np.abs(lm.s_offsets_m)))
    centre = lm.points_m[:, 1]
    # the car sits on the centre line facing along it: centre point at the origin, ahead is +x
    assert np.abs(centre[:, k0]).max() < 1e-6
    assert np.all(centre[:, -1, 0] > 0.0) and np.all(centre[:, 0, 0] < 0.0)
    wl, wr = track.widths(s)
    assert np.allclose(lm.points_m[:, 0, k0, 1], wl, atol=1e-6)
    assert np.allclose(lm.points_m[:, 2, k0, 1], -wr, atol=1e-6)
    assert np.allclose(lm.points_m[:, 3, k0, 1], np.interp(s, track.s_m, racing_n), atol=0.01)
    # points are spaced by the distance along the lap
    step = np.linalg.norm(np.diff(centre, axis=1), axis=-1)
    assert np.allclose(step, 2.0, atol=0.05)


def test_curvature_matches_a_circle() -> None:
    a = np.linspace(0.0, 2.0 * np.pi, 400, endpoint=False)
    r = 50.0
    track = Track.from_points("circle", "test", r * np.cos(a), r * np.sin(a), np.full(400, 4.0),
                              np.full(400, 4.0))
    s = np.linspace(0.0, track.length_m, 1000)
    assert track.length_m == pytest.approx(2 * np.pi * r, rel=1e-6)
    assert np.allclose(track.curvature(s), 1.0 / r, rtol=1e-4)
    assert np.allclose(np.linalg.norm(track.position(s), axis=-1), r, atol=1e-4)


def test_road_profile_of_a_sine_hill() -> None:
    # a circle whose road rises and falls once per lap by +-2 m: z = 2 sin(s / r)
    a = np.linspace(0.0, 2.0 * np.pi, 400, endpoint=False)
    r = 100.0
    track = Track.from_points("hill", "test", r * np.cos(a), r * np.sin(a), np.full(400, 5.0),
                              np.full(400, 5.0), z_m=2.0 * np.sin(a))
    s = np.linspace(0.0, track.length_m, 700, endpoint=False)
    grade, bend = track.road_profile(s).T
    k = 2.0 * np.pi / track.length_m  # the polygon's lap is a little shorter than the circle's
    assert np.allclose(grade, 2.0 * k * np.cos(k * s), atol=2e-5)
    assert np.allclose(bend, -2.0 * k ** 2 * np.sin(k * s), atol=2e-6)  # the crest: a quarter on


def test_the_compiled_projection_takes_the_numpy_steps_point_by_point() -> None:
    track = load_track("thunderhill_west")
    rng = np.random.default_rng(4)
    s0 = np.concatenate([rng.uniform(0.0, track.length_m, 3000),
                         rng.uniform(-3.0, 3.0, 200) % track.length_m])  # and about the seam
    n0 = rng.uniform(-15.0, 15.0, s0.size)
    p = track.to_xy(s0, n0) + rng.normal(0.0, 0.3, (s0.size, 2))
    guess = s0 + rng.normal(0.0, 2.0, s0.size)
    for max_step_m, iterations in ((2.5, 8), (1.0, 6), (0.1, 2)):
        s, n = track._newton(p, guess, max_step_m, iterations)
        s_ref, n_ref = track._newton_numpy(p, guess, max_step_m, iterations)
        # to the bit: a car's run must not change with the loop that projects it
        np.testing.assert_array_equal(s, s_ref)
        np.testing.assert_array_equal(n, n_ref)
        assert np.all((s >= 0.0) & (s < track.length_m))
    # any shape of points, as the numpy steps take them
    s, n = track._newton(p[:12].reshape(3, 4, 2), guess[:12].reshape(3, 4), 2.5, 8)
    assert s.shape == n.shape == (3, 4)
    np.testing.assert_array_equal(s.ravel(), track._newton_numpy(p[:12], guess[:12], 2.5, 8)[0])
