"""Minimum-time racing line: the shipped Thunderhill line is a fresh solve's, inside its bounds,
agrees with the quasi-steady-state cross-check, and bad inputs are refused."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers.ocp_vehicle import OcpVehicle
from drivers.qss import qss_lap
from drivers.raceline import RacelineSettings, cache_key, solve_raceline
from tracks.racing_line import (RacelineError, read_meta, read_raceline_csv, shipped_path,
                                write_raceline_csv)
from tracks.catalog import load_track
from tracks.geometry import Track
from vehicles.params import load_vehicle


@pytest.fixture(scope="module")
def fresh():
    track, params = load_track("thunderhill_west"), load_vehicle("lc500")
    line, report = solve_raceline(track, params)
    return track, params, line, report


@pytest.mark.slow
def test_shipped_line_is_a_fresh_solve(fresh) -> None:
    track, params, line, _ = fresh
    path = shipped_path("thunderhill_west", "lc500")
    shipped = read_raceline_csv(path)
    assert read_meta(path)["key"] == cache_key(track, params, RacelineSettings())
    assert shipped.lap_time_s == pytest.approx(line.lap_time_s, abs=0.02)
    np.testing.assert_allclose(shipped.n_m, line.n_m, atol=0.05)
    np.testing.assert_allclose(shipped.vx_mps, line.vx_mps, atol=0.05)


@pytest.mark.slow
def test_line_stays_inside_its_bounds(fresh) -> None:
    track, params, line, report = fresh
    wl, wr = track.widths(line.s_m)
    half = params.chassis.width_m / 2 + RacelineSettings().margin_m
    assert np.all(line.n_m <= wl - half + 1e-6)
    assert np.all(line.n_m >= -(wr - half) - 1e-6)
    assert report.ds_m <= 2.5
    # a racing line uses the width: somewhere within 0.3 m of each bound
    assert np.any(line.n_m > wl - half - 0.3) and np.any(line.n_m < -(wr - half) + 0.3)


@pytest.mark.slow
def test_cross_check_within_3_percent(fresh) -> None:
    _, _, line, report = fresh
    assert abs(report.qss_lap_time_s / line.lap_time_s - 1.0) < 0.03
    # and the optimum beats driving the centre line by the same quasi-steady model
    v = OcpVehicle.from_params(load_vehicle())
    track = load_track("thunderhill_west")
    centre = qss_lap(v, report.ds_m, track.curvature(line.s_m), RacelineSettings().grip_scale,
                     track.road_profile(line.s_m))
    assert line.lap_time_s < centre.lap_time_s


@pytest.mark.slow
def test_line_respects_the_car(fresh) -> None:
    _, params, line, _ = fresh
    assert line.vx_mps.max() <= params.gearbox.top_speed_limit_kph / 3.6
    g = 9.81
    ay = line.vx_mps ** 2 * np.abs(line.kappa_radpm)
    assert ay.max() < 1.3 * params.tyres.mu_y * g
    assert line.ax_mps2.min() > -1.4 * params.tyres.mu_x * g
    assert np.all(np.diff(line.t_s) > 0)
    # the rear axle keeps its margin below the tyre's peak slip
    v = OcpVehicle.from_params(params)
    alpha_rear = -(line.vy_mps - v.cg_to_rear_m * line.r_radps) / line.vx_mps
    limit = RacelineSettings().slip_limit * v.tyre.alpha_peak
    assert np.abs(alpha_rear).max() <= limit * 1.001
    assert np.abs(alpha_rear).max() > 0.9 * limit  # and uses it: a racing line is at the limit


@pytest.mark.slow
def test_csv_round_trip(fresh, tmp_path: Path) -> None:
    *_, line, _ = fresh
    path = tmp_path / "line.csv"
    write_raceline_csv(line, path, {"track": "x"})
    text = path.read_text().splitlines()
    assert "# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2" in text[2]
    back = read_raceline_csv(path)
    assert back.lap_time_s == pytest.approx(line.lap_time_s, abs=1e-3)
    np.testing.assert_allclose(back.x_m, line.x_m, atol=1e-5)


def test_narrow_track_is_refused() -> None:
    a = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    narrow = Track.from_points("narrow", "test", 200 * np.cos(a), 200 * np.sin(a),
                               np.full(400, 0.9), np.full(400, 0.9))
    with pytest.raises(RacelineError, match="narrower than the car"):
        solve_raceline(narrow, load_vehicle())


def test_cli_bad_inputs_leave_no_file(tmp_path: Path) -> None:
    out = tmp_path / "line.csv"
    for args in (["--track", "nowhere"], ["--ds", "0.01"]):
        run = subprocess.run([sys.executable, "-m", "study.cli", "raceline", *args, "--out",
                              str(out)], capture_output=True, text=True, timeout=300)
        assert run.returncode == 2
        assert len(run.stderr.strip().splitlines()) == 1
        assert not out.exists()


@pytest.mark.slow
def test_a_public_track_solves_and_checks() -> None:
    from tests.conftest import tum_csv

    track = load_track(tum_csv("Norisring"))
    params = load_vehicle()
    line, report = solve_raceline(track, params)
    assert abs(report.qss_lap_time_s / line.lap_time_s - 1.0) < 0.03
    wl, wr = track.widths(line.s_m)
    half = params.chassis.width_m / 2 + RacelineSettings().margin_m
    assert np.all(line.n_m <= wl - half + 1e-6) and np.all(line.n_m >= -(wr - half) - 1e-6)
    assert 50.0 < line.lap_time_s < 75.0  # 2.3 km of street circuit


def test_grip_scale_matches_the_simulator_skidpad(tmp_path: Path) -> None:
    # the optimiser's steady skidpad, scaled, is the simulated car's (read from its log)
    from drivers.ocp_vehicle import steady_skidpad_g
    from sim.logs.reader import read_log
    from study.tools.validate import SCENARIOS, measure_skidpad

    params = load_vehicle()
    SCENARIOS["skidpad"].run(params, tmp_path / "skidpad.mcap")
    plant_g = measure_skidpad(read_log(tmp_path / "skidpad.mcap"))[0].value
    v = OcpVehicle.from_params(params)
    model_g = steady_skidpad_g(v, 60.0, RacelineSettings().grip_scale)
    assert model_g == pytest.approx(plant_g, rel=0.03)


def test_every_session_gets_the_shipped_line_while_its_key_is_fresh(monkeypatch) -> None:
    from drivers import raceline

    def no_solve(*args, **kwargs):
        raise AssertionError("the shipped line is fresh: nothing to solve")

    monkeypatch.setattr(raceline, "solve_raceline", no_solve)
    track, params = load_track("thunderhill_west"), load_vehicle("lc500")
    line, path = raceline.resolve_raceline(track, params)
    assert path == shipped_path("thunderhill_west", "lc500")
    assert line.lap_time_s == pytest.approx(read_raceline_csv(path).lap_time_s)


def test_other_settings_solve_once_into_the_cache(monkeypatch, tmp_path: Path) -> None:
    from drivers import raceline

    monkeypatch.setenv("TRACKCOACH_CACHE", str(tmp_path))
    track, params = load_track("thunderhill_west"), load_vehicle("lc500")
    shipped = read_raceline_csv(shipped_path("thunderhill_west", "lc500"))
    solves, said = [], []
    # the solve itself is the slow tier's (test_shipped_line_is_a_fresh_solve); here its
    # result is the shipped line, so only where it goes and when it is called are tested
    monkeypatch.setattr(raceline, "solve_raceline",
                        lambda *a, **k: solves.append(a) or (shipped, None))
    other = RacelineSettings(margin_m=0.4)
    line, path = raceline.resolve_raceline(track, params, other, on_solve=said.append)
    assert path.parent == tmp_path / "racelines" and len(solves) == 1 and said
    assert read_meta(path)["key"] == cache_key(track, params, other) != read_meta(
        shipped_path("thunderhill_west", "lc500"))["key"]
    again, path_again = raceline.resolve_raceline(track, params, other)
    assert path_again == path and len(solves) == 1
    np.testing.assert_allclose(again.vx_mps, line.vx_mps, atol=1e-6)
