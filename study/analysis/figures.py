"""Figures written as PNG files: the track plan view and the racing line coloured by speed."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: never ask for a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402

from tracks.files import atomic_output  # noqa: E402
from tracks.geometry import Track  # noqa: E402
from tracks.racing_line import RacingLine  # noqa: E402


def plan_view(track: Track, path: str | Path, *, dpi: int = 150) -> Path:
    """Plan view: surface coloured by elevation, the start/finish line and numbered corners."""
    path = Path(path)
    s = np.arange(0.0, track.length_m, 2.0)
    left, right = track.edges(s)
    quads = np.stack([left, np.roll(left, -1, 0), np.roll(right, -1, 0), right], axis=1)
    z = track.elevation(s)
    fig, ax = plt.subplots(figsize=(8, 8), layout="constrained")
    surface = PolyCollection(quads, array=z, cmap="terrain", edgecolors="face", linewidths=0.3)
    ax.add_collection(surface)
    ax.plot(*left.T, color="0.2", lw=0.6)
    ax.plot(*right.T, color="0.2", lw=0.6)
    wl, wr = track.widths(0.0)
    start = np.stack([track.to_xy(0.0, wl + 3.0), track.to_xy(0.0, -wr - 3.0)])
    ax.plot(*start.T, color="red", lw=2.5, label="start/finish")
    psi0 = float(track.heading(0.0))
    p0 = track.position(0.0)
    ax.annotate("", xy=p0 + 40.0 * np.array([np.cos(psi0), np.sin(psi0)]), xytext=p0,
                arrowprops={"arrowstyle": "->", "color": "red"})
    for number, (_, apex, direction) in enumerate(track.corners(), start=1):
        w_l, w_r = track.widths(apex)
        # label on the outside of the corner, clear of the asphalt
        offset = -(w_r + 14.0) if direction > 0 else w_l + 14.0
        ax.text(*track.to_xy(apex, offset), str(number), ha="center", va="center", fontsize=9,
                bbox={"boxstyle": "circle,pad=0.2", "fc": "white", "ec": "0.3"})
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.margins(0.05)
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_title(f"{track.name}: {track.length_m / 1000:.2f} km, direction of travel from the red line")
    fig.colorbar(surface, ax=ax, label="elevation (m)", shrink=0.7)
    ax.legend(loc="lower right")
    return _save(fig, path, dpi)


def _save(fig, path: Path, dpi: int) -> Path:
    try:
        with atomic_output(path) as tmp:  # never a half-written PNG under the final name
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def raceline_view(track: Track, line: RacingLine, path: str | Path, *, dpi: int = 150) -> Path:
    """The track's edges and the racing line coloured by speed (km/h)."""
    path = Path(path)
    s = np.arange(0.0, track.length_m, 2.0)
    left, right = track.edges(s)
    fig, ax = plt.subplots(figsize=(8, 8), layout="constrained")
    for edge in (left, right):
        closed = np.vstack([edge, edge[:1]])
        ax.plot(*closed.T, color="0.3", lw=0.7)
    xy = np.column_stack([line.x_m, line.y_m])
    xy = np.vstack([xy, xy[:1]])
    segments = np.stack([xy[:-1], xy[1:]], axis=1)
    coloured = LineCollection(segments, array=line.vx_mps * 3.6, cmap="turbo", linewidths=2.2)
    ax.add_collection(coloured)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.margins(0.05)
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_title(f"{track.name}: minimum-time line, lap {line.lap_time_s:.2f} s")
    fig.colorbar(coloured, ax=ax, label="speed (km/h)", shrink=0.7)
    return _save(fig, path, dpi)
