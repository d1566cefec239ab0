"""The racing line as a record and as the file of DESIGN.md: ``RacingLine``, its semicolon-separated CSV, reading and writing.

The record lives with the track, below everything that uses a line (the solver that makes one in
``drivers.raceline``, the drivers and teachers that follow or judge one, the viewer that draws
one), so that reading a line imports no optimiser and every layer can name its type.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracks.files import atomic_write_text

HEADER = "# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2; n_m; t_s; delta_rad; vy_mps; r_radps"
COLUMNS = [c.strip() for c in HEADER[2:].split(";")]

class RacelineError(ValueError):
    """A racing line that cannot be solved or read; ``str()`` names the track or file."""


@dataclass(frozen=True)
class RacingLine:
    """A closed minimum-time lap.

    Attributes:
      s_m: station along the centre line from the start/finish line.
      x_m, y_m: world position of the line.
      psi_rad: heading of the car's velocity on the line.
      kappa_radpm: curvature of the line.
      vx_mps: forward speed.
      ax_mps2: longitudinal acceleration.
      n_m: lateral offset from the centre line, positive left.
      t_s: time since the start/finish line.
      delta_rad: road-wheel angle of the solution.
      vy_mps: lateral velocity.
      r_radps: yaw rate.
      lap_time_s: time of the lap.
    """

    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    psi_rad: np.ndarray
    kappa_radpm: np.ndarray
    vx_mps: np.ndarray
    ax_mps2: np.ndarray
    n_m: np.ndarray
    t_s: np.ndarray
    delta_rad: np.ndarray
    vy_mps: np.ndarray
    r_radps: np.ndarray
    lap_time_s: float

    def columns(self) -> np.ndarray:
        return np.column_stack([getattr(self, c) for c in COLUMNS])


def write_raceline_csv(line: RacingLine, path: str | Path, meta: dict[str, str] | None = None) -> None:
    """Write the line as the DESIGN.md racing-line CSV (atomic), with ``#``-comment metadata."""
    lines = [f"# {k}: {v}" for k, v in (meta or {}).items()]
    lines.append(f"# lap_time_s: {line.lap_time_s:.4f}")
    lines.append(HEADER)
    lines += ["; ".join(f"{v:.6f}" for v in row) for row in line.columns()]
    atomic_write_text(Path(path), "\n".join(lines) + "\n")


def read_raceline_csv(path: str | Path, text: str | None = None) -> RacingLine:
    """Read a racing-line CSV written by ``write_raceline_csv`` (or any file with its columns).
    With ``text``, that is the file's content and ``path`` only names it in errors."""
    path = Path(path)
    if text is None:
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise RacelineError(f"{path}: cannot read racing line "
                                f"({exc.__class__.__name__})") from None
    header = None
    lap_time = None
    rows = []
    for number, raw in enumerate(text.splitlines(), start=1):
        if raw.startswith("# lap_time_s:"):
            lap_time = float(raw.split(":", 1)[1])
        elif raw.startswith("# s_m"):
            header = [c.strip() for c in raw[2:].split(";")]
        elif raw.strip() and not raw.startswith("#"):
            try:
                rows.append([float(c) for c in raw.split(";")])
            except ValueError:
                raise RacelineError(f"{path}: row {number}: not a number") from None
    if header is None or header[:7] != COLUMNS[:7]:
        raise RacelineError(f"{path}: header: expected '{HEADER[:62]}...'")
    data = np.array(rows)
    if data.ndim != 2 or data.shape[1] != len(header) or len(data) < 10:
        raise RacelineError(f"{path}: rows: need at least 10 rows of {len(header)} fields")
    cols = {name: data[:, i] for i, name in enumerate(header)}
    for name in COLUMNS:
        cols.setdefault(name, np.zeros(len(data)))
    if lap_time is None:
        dt = np.diff(np.append(cols["t_s"], np.nan))
        lap_time = float(cols["t_s"][-1] + np.nanmean(dt))
    return RacingLine(lap_time_s=lap_time, **{c: cols[c] for c in COLUMNS})


def shipped_path(track_name: str, vehicle_name: str) -> Path:
    """Where the shipped racing line of a track and vehicle lives in ``assets/racelines``."""
    from importlib import resources

    return Path(str(resources.files("assets"))) / "racelines" / f"{track_name}_{vehicle_name}.csv"


def read_meta(path: str | Path) -> dict[str, str]:
    """The ``# key: value`` lines at the top of a racing-line CSV."""
    meta = {}
    for raw in Path(path).read_text(encoding="utf-8").splitlines():
        if not raw.startswith("# ") or raw.startswith("# s_m"):
            break
        key, _, value = raw[2:].partition(":")
        meta[key.strip()] = value.strip()
    return meta
