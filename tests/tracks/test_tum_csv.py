"""TUM racetrack-database CSV: the six reference tracks load and round-trip; bad files are refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import TUM_TRACKS, tum_csv
from tracks.catalog import load_track, write_track
from tracks.errors import TrackFileError
from tracks.tum_csv import read_tum_csv, write_tum_csv


@pytest.mark.parametrize("name", TUM_TRACKS)
def test_reference_track_loads_and_round_trips(name: str, tmp_path: Path) -> None:
    track = read_tum_csv(tum_csv(name))
    assert track.name == name
    raw = np.loadtxt(tum_csv(name), delimiter=",", comments="#")
    # the length of the smoothed centre line stays within 0.1% of the raw polygon's
    poly = np.sum(np.hypot(*np.diff(np.vstack([raw[:, :2], raw[:1, :2]]), axis=0).T))
    assert track.length_m == pytest.approx(poly, rel=1e-3)
    assert np.all(track.w_left_m > 0) and np.all(track.w_right_m > 0)

    toml_path = write_track(track, tmp_path)
    again = load_track(toml_path)
    assert again.s_m.size == track.s_m.size
    s = np.linspace(0.0, track.length_m, 5000, endpoint=False)
    gap = np.linalg.norm(again.position(s) - track.position(s), axis=-1)
    assert gap.max() < 0.01
    for a, b in zip(again.widths(s), track.widths(s)):
        assert np.abs(a - b).max() < 0.01
    assert again.length_m == pytest.approx(track.length_m, abs=0.01)


def test_elevation_column_round_trips(tmp_path: Path) -> None:
    track = load_track("thunderhill_west")
    path = tmp_path / "t.csv"
    write_tum_csv(track, path)
    again = read_tum_csv(path, smoothing_wavelength_m=0.0)
    assert np.abs(again.z_m - track.z_m).max() < 0.01


def _circle_rows(n: int = 60, radius: float = 100.0) -> list[list[float]]:
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return [[radius * np.cos(t), radius * np.sin(t), 5.0, 5.0] for t in a]


def _write(tmp_path: Path, rows, header: str = "# x_m,y_m,w_tr_right_m,w_tr_left_m") -> Path:
    path = tmp_path / "bad.csv"
    body = "\n".join(",".join(str(v) for v in r) for r in rows)
    path.write_text(header + "\n" + body + "\n")
    return path


def test_a_good_synthetic_circle_loads(tmp_path: Path) -> None:
    track = read_tum_csv(_write(tmp_path, _circle_rows()))
    assert track.length_m == pytest.approx(2.0 * np.pi * 100.0, rel=2e-3)
    assert np.median(track.curvature(track.s_m)) == pytest.approx(0.01, rel=0.02)


def _bad_cases():
    rows = _circle_rows()
    nan = [r[:] for r in rows]
    nan[7][3] = float("nan")
    neg = [r[:] for r in rows]
    neg[10][2] = -1.0
    zero = [r[:] for r in rows]
    zero[11][3] = 0.0
    text = [[str(v) for v in r] for r in rows]
    text[4][0] = "abc"
    short = [r[:] for r in rows]
    short[3] = short[3][:3]
    open_loop = rows[:40]
    # a figure-eight: the centre line crosses itself
    t = np.linspace(0.0, 2.0 * np.pi, 120, endpoint=False)
    eight = [[200.0 * np.sin(a), 100.0 * np.sin(2 * a), 3.0, 3.0] for a in t]
    # edges wider than the radius of a tight circle fold over
    fat = [[10.0 * np.cos(a), 10.0 * np.sin(a), 12.0, 12.0] for a in t]
    # a stadium whose straights are closer than the two inner widths: the inner edges overlap
    top = [[x, 7.5, 10.0, 10.0] for x in np.arange(-100.0, 100.0, 5.0)]
    bend = [[100.0 + 7.5 * np.sin(a), 7.5 * np.cos(a), 3.0, 3.0] for a in np.linspace(0, np.pi, 8)[1:-1]]
    bottom = [[x, -7.5, 10.0, 10.0] for x in np.arange(100.0, -100.0, -5.0)]
    bend2 = [[-100.0 - 7.5 * np.sin(a), -7.5 * np.cos(a), 3.0, 3.0] for a in np.linspace(0, np.pi, 8)[1:-1]]
    stadium = top + bend + bottom + bend2
    dup = [r[:] for r in rows]
    dup[20] = dup[19][:]
    return [
        ("missing column", rows, "# x_m,y_m,w_tr_right_m", "w_tr_left_m", 1),
        ("no header", rows, "x_m,y_m,w_tr_right_m,w_tr_left_m", "missing header", 1),
        ("nan", nan, None, "not finite", 9),
        ("negative width", neg, None, "width must be positive", 12),
        ("zero width", zero, None, "width must be positive", 13),
        ("not a number", text, None, "not a number", 6),
        ("wrong field count", short, None, "3 fields", 5),
        ("open loop", open_loop, None, "open loop", 41),
        ("self-intersecting", eight, None, "crosses itself", None),
        ("edge folds over", fat, None, "folds over", None),
        ("edges overlap", stadium, None, "edge crosses itself", None),
        ("repeated point", dup, None, "repeats", 22),
    ]


@pytest.mark.parametrize("case", _bad_cases(), ids=lambda c: c[0])
def test_bad_file_is_refused_with_file_row_and_reason(case, tmp_path: Path) -> None:
    _, rows, header, reason, row = case
    path = _write(tmp_path, rows, header) if header else _write(tmp_path, rows)
    with pytest.raises(TrackFileError) as info:
        read_tum_csv(path)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    assert reason in message
    if row is not None:
        assert info.value.row == row
        assert f"row {row}" in message
    else:
        assert info.value.row is not None


def test_missing_and_empty_files(tmp_path: Path) -> None:
    with pytest.raises(TrackFileError, match="file not found"):
        read_tum_csv(tmp_path / "nope.csv")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(TrackFileError, match="empty file"):
        read_tum_csv(empty)
