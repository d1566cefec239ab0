"""Thunderhill West: the shipped track against the published figures, and a rebuild from surveys."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tracks import DEFAULT_TRACK
from tracks.catalog import list_tracks, load_track
from tracks.errors import TrackFileError
from tracks.thunderhill import build_thunderhill_west, geodetic_to_enu


@pytest.fixture(scope="module")
def shipped():
    return load_track("thunderhill_west")


def test_is_bundled_and_default() -> None:
    assert DEFAULT_TRACK == "thunderhill_west"
    assert "thunderhill_west" in list_tracks()


def test_published_figures(shipped) -> None:
    # surveyed 2.67 km, about 9 m wide, about 23 m of elevation change (SOURCES.md, lc500.md)
    assert 2600.0 <= shipped.length_m <= 2700.0
    s = np.arange(0.0, shipped.length_m, 1.0)
    wl, wr = shipped.widths(s)
    assert 8.5 <= np.median(wl + wr) <= 9.5
    z = shipped.elevation(s)
    assert 20.0 <= z.max() - z.min() <= 25.0
    steps = np.abs(np.diff(np.append(z, z[0])))
    assert steps.max() <= 0.3


def test_rebuild_matches_shipped(shipped, survey_dir: Path) -> None:
    track, report = build_thunderhill_west(survey_dir)
    assert report.fit_rms_m < 3.0  # the RTK centre trace is a driven line, within metres
    assert abs(report.fit_rotation_deg) < 1.0  # both frames are east/north
    assert 78.0 <= report.altitude_datum_m <= 101.0
    assert track.s_m.size == shipped.s_m.size
    assert np.abs(track.x_m - shipped.x_m).max() < 0.01
    assert np.abs(track.y_m - shipped.y_m).max() < 0.01
    assert np.abs(track.z_m - shipped.z_m).max() < 0.01
    assert np.abs(track.w_left_m - shipped.w_left_m).max() < 0.01
    assert np.abs(track.w_right_m - shipped.w_right_m).max() < 0.01


def test_missing_survey_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(TrackFileError, match="stanford_ddl_center_west.csv: file not found"):
        build_thunderhill_west(tmp_path)


def test_tangent_plane_conversion() -> None:
    # 0.001 deg of latitude at 39.5 N is 111.0 m north; of longitude, 85.9 m east
    enu = geodetic_to_enu(np.array([-122.339, -122.338]), np.array([39.536, 39.536]),
                          np.array([90.0, 90.0]), -122.339, 39.535)
    assert enu[0, 1] == pytest.approx(111.0, abs=0.3)
    assert enu[1, 0] - enu[0, 0] == pytest.approx(85.9, abs=0.3)
    assert enu[0, 2] == pytest.approx(90.0, abs=0.01)
