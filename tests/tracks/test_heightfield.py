"""The MuJoCo height field under the track and the surface map."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from tracks.catalog import load_track
from tracks.heightfield import SurfaceMap, build_heightfield


@pytest.fixture(scope="module")
def world():
    track = load_track("thunderhill_west")
    field = build_heightfield(track)
    spec = mujoco.MjSpec()
    field.add_to_spec(spec)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return track, field, model, data


def _ray_height(model, data, x: float, y: float, top: float = 500.0) -> float:
    geom = np.array([-1], dtype=np.int32)
    dist = mujoco.mj_ray(model, data, np.array([x, y, top]), np.array([0.0, 0.0, -1.0]), None, 1,
                         -1, geom)
    assert dist >= 0.0, "ray missed the terrain"
    return top - dist


def test_mujoco_height_under_centre_line_is_track_z(world) -> None:
    track, field, model, data = world
    assert 0.5 <= field.cell_m <= 1.5
    s = np.arange(0.0, track.length_m, 1.0)
    xy = track.position(s)
    h = np.array([_ray_height(model, data, x, y) for x, y in xy])
    assert np.abs(h - track.elevation(s)).max() < 0.05


def test_road_is_level_across_its_width_and_terrain_is_continuous(world) -> None:
    track, field, model, data = world
    s = np.arange(0.0, track.length_m, 5.0)
    wl, wr = track.widths(s)
    for frac in (-0.9, -0.5, 0.5, 0.9):
        n = np.where(frac > 0, frac * wl, frac * wr)
        xy = track.to_xy(s, n)
        h = np.array([_ray_height(model, data, x, y) for x, y in xy])
        assert np.abs(h - track.elevation(s)).max() < 0.05
    # no cliffs anywhere in the grid: slopes stay below 45 degrees
    grad = np.abs(np.diff(field.heights_m, axis=0)).max(), np.abs(np.diff(field.heights_m, axis=1)).max()
    assert max(grad) / field.cell_m < 1.0


def test_height_at_agrees_with_mujoco(world) -> None:
    _, field, model, data = world
    rng = np.random.default_rng(1)
    x0, x1, y0, y1 = field.extent_m
    xs, ys = rng.uniform(x0 + 1, x1 - 1, 300), rng.uniform(y0 + 1, y1 - 1, 300)
    h = np.array([_ray_height(model, data, x, y) for x, y in zip(xs, ys)])
    assert np.abs(h - field.height_at(xs, ys)).max() < 1e-3


def test_surface_map(world) -> None:
    track = world[0]
    surface = SurfaceMap(track)
    s = np.arange(0.0, track.length_m, 3.0)
    wl, wr = track.widths(s)
    inside = track.to_xy(s, 0.8 * wl)
    on, s_found = surface.on_track(inside, s)
    assert on.all()
    assert np.allclose(track.progress(s, s_found), 0.0, atol=0.01)
    outside = track.to_xy(s, -(wr + 1.0))
    assert not surface.on_track(outside, s)[0].any()
    assert np.all(surface.friction(inside) == track.mu_track)
    assert np.all(surface.friction(outside, s) == track.mu_offtrack)
    assert track.mu_offtrack < track.mu_track


def test_the_terrain_runs_on_far_enough_beyond_every_edge_for_a_car_to_stop_on_the_grass(world) -> None:
    # a recovering car crosses the edge at up to about 30 m/s and slows at about 3.6 m/s^2 on
    # the grass (the mechanism study's offs): it needs 125 m before the terrain ends
    track, field, _, _ = world
    needed_m = 30.0 ** 2 / (2 * 3.6)
    x0, x1, y0, y1 = field.extent_m
    s = np.linspace(0.0, track.length_m, 2000, endpoint=False)
    wl, wr = track.widths(s)
    for side, width in ((1.0, wl), (-1.0, wr)):
        xy = track.to_xy(s, side * (width + needed_m))
        assert (xy[:, 0] > x0).all() and (xy[:, 0] < x1).all()
        assert (xy[:, 1] > y0).all() and (xy[:, 1] < y1).all()


def test_a_cached_heightfield_is_the_computed_one_and_a_damaged_entry_is_rebuilt(
        tmp_path, monkeypatch) -> None:
    from tracks import heightfield

    monkeypatch.setenv("TRACKCOACH_CACHE", str(tmp_path))
    track = load_track("thunderhill_west")
    config = heightfield.HeightfieldConfig(margin_m=20.0)  # small: the test is of the cache
    computed = heightfield._compute_heightfield(track, config)
    first = build_heightfield(track, config)
    (entry,) = (tmp_path / "heightfields").iterdir()
    second = build_heightfield(track, config)
    entry.write_bytes(entry.read_bytes()[:100])  # a truncated entry
    third = build_heightfield(track, config)
    for field in (first, second, third):
        assert np.array_equal(field.heights_m, computed.heights_m)
        assert np.array_equal(field.edge_distance_m, computed.edge_distance_m)
        assert (field.x0_m, field.y0_m, field.cell_m, field.base_m) == \
            (computed.x0_m, computed.y0_m, computed.cell_m, computed.base_m)
    assert entry.stat().st_size > 1000  # rewritten whole
    other = build_heightfield(track, heightfield.HeightfieldConfig(margin_m=21.0))
    assert other.heights_m.shape != computed.heights_m.shape
    assert len(list((tmp_path / "heightfields").iterdir())) == 2
