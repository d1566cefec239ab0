"""The racing-line file of DESIGN.md: the shipped line reads, writes and reads back the same; a file without its columns is refused by name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tracks.racing_line import (COLUMNS, RacelineError, read_meta, read_raceline_csv, shipped_path,
                                write_raceline_csv)


def test_the_shipped_line_round_trips(tmp_path: Path) -> None:
    line = read_raceline_csv(shipped_path("thunderhill_west", "lc500"))
    path = tmp_path / "line.csv"
    write_raceline_csv(line, path, {"track": "thunderhill_west", "key": "k"})
    text = path.read_text().splitlines()
    assert "# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2" in text[3]
    assert read_meta(path) == {"track": "thunderhill_west", "key": "k",
                               "lap_time_s": f"{line.lap_time_s:.4f}"}
    back = read_raceline_csv(path)
    assert back.lap_time_s == pytest.approx(line.lap_time_s, abs=1e-4)
    for name in COLUMNS:
        np.testing.assert_allclose(getattr(back, name), getattr(line, name), atol=1e-6)


def test_bad_raceline_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("# s_m; x_m\n1; 2\n")
    with pytest.raises(RacelineError, match="bad.csv: header"):
        read_raceline_csv(bad)
    bad.write_text("# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2\n" + "1; 2; x\n")
    with pytest.raises(RacelineError, match="bad.csv: row 2: not a number"):
        read_raceline_csv(bad)
