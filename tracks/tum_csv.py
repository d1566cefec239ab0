"""The TUM racetrack-database CSV (``# x_m,y_m,w_tr_right_m,w_tr_left_m[,z_m]``): read, check, write.

Rows are numbered as lines of the file (the header is row 1), so an error points at the line a
person would open. Reading rejects what would poison every later stage: missing columns, values
that are not finite numbers, non-positive widths, an open loop, a centre line that crosses itself
and edges that cross each other.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from tracks.errors import TrackFileError
from tracks.files import atomic_write_text
from tracks.geometry import DEFAULT_MU_OFFTRACK, DEFAULT_MU_TRACK, Track

REQUIRED_COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
OPTIONAL_COLUMNS = ("z_m",)
# Map-derived centre lines (OpenStreetMap) wiggle at the spacing of their nodes (about 5 m); a
# low-pass at this wavelength removes the curvature spikes an optimiser would chase and leaves
# corners (tens of metres long) in place.
DEFAULT_SMOOTHING_WAVELENGTH_M = 20.0
# A gap from the last row back to the first wider than this many typical spacings is an open loop.
OPEN_LOOP_FACTOR = 4.0


def _parse(path: Path, text: str | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
    if text is None:
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise TrackFileError(path, "file not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise TrackFileError(path, f"cannot read: {exc}") from None
    lines = text.splitlines()
    header_row = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if header_row is None:
        raise TrackFileError(path, "empty file")
    header = lines[header_row].strip()
    if not header.startswith("#"):
        raise TrackFileError(path, "missing header line '# x_m,y_m,w_tr_right_m,w_tr_left_m'",
                             row=header_row + 1)
    names = [c.strip() for c in header.lstrip("#").split(",")]
    for col in REQUIRED_COLUMNS:
        if col not in names:
            raise TrackFileError(path, "missing column", row=header_row + 1, field=col)
    wanted = [c for c in REQUIRED_COLUMNS + OPTIONAL_COLUMNS if c in names]
    index = {c: names.index(c) for c in wanted}
    values: list[list[float]] = []
    rows: list[int] = []
    for i in range(header_row + 1, len(lines)):
        line = lines[i].strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != len(names):
            raise TrackFileError(path, f"{len(cells)} fields, header has {len(names)}", row=i + 1)
        row_vals = []
        for col in wanted:
            cell = cells[index[col]]
            try:
                v = float(cell)
            except ValueError:
                raise TrackFileError(path, f"not a number: {cell!r}", row=i + 1, field=col) from None
            if not np.isfinite(v):
                raise TrackFileError(path, f"not finite: {cell!r}", row=i + 1, field=col)
            if col.startswith("w_tr") and v <= 0.0:
                raise TrackFileError(path, f"width must be positive, got {v:g}", row=i + 1,
                                     field=col)
            row_vals.append(v)
        values.append(row_vals)
        rows.append(i + 1)
    if len(values) < 8:
        raise TrackFileError(path, f"only {len(values)} data rows; a closed track needs at least 8")
    arr = np.asarray(values)
    return {c: arr[:, k] for k, c in enumerate(wanted)}, np.asarray(rows)


def _segments(points: np.ndarray) -> np.ndarray:
    return shapely.linestrings(np.stack([points, np.roll(points, -1, axis=0)], axis=1))


def _first_crossing(a: np.ndarray, b: np.ndarray | None = None) -> tuple[int, int] | None:
    """First pair (i, j) of crossing segments of closed polyline ``a`` (with ``b`` if given)."""
    seg_a = _segments(a)
    seg_b = seg_a if b is None else _segments(b)
    tree = shapely.STRtree(seg_b)
    i, j = tree.query(seg_a, predicate="intersects")
    if b is None:
        n = a.shape[0]
        gap = np.abs(i - j)
        keep = (gap > 1) & (gap < n - 1)  # neighbours share an end point
        i, j = i[keep], j[keep]
    if i.size == 0:
        return None
    k = int(np.argmin(np.minimum(i, j)))
    return int(i[k]), int(j[k])


def check_geometry(path: Path, x: np.ndarray, y: np.ndarray, w_right: np.ndarray,
                   w_left: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Closed-loop and crossing checks on raw rows; returns the mask of rows to keep."""
    pts = np.stack([x, y], axis=1)
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    spacing = float(np.median(step))
    zero = np.flatnonzero(step < 1e-6 * max(spacing, 1e-9))
    if zero.size:
        raise TrackFileError(path, "repeats the previous row's point", row=int(rows[zero[0] + 1]))
    keep = np.ones(x.size, dtype=bool)
    gap = float(np.linalg.norm(pts[-1] - pts[0]))
    if gap < 0.05 * spacing:
        keep[-1] = False  # the loop was closed explicitly by repeating the first point
        pts = pts[keep]
        rows = rows[keep]
        w_right, w_left = w_right[keep], w_left[keep]
    elif gap > OPEN_LOOP_FACTOR * spacing:
        raise TrackFileError(path, f"open loop: last row is {gap:.1f} m from the first, rows are "
                             f"{spacing:.1f} m apart", row=int(rows[-1]))
    hit = _first_crossing(pts)
    if hit is not None:
        raise TrackFileError(path, f"centre line crosses itself (segment at row {rows[hit[1]]})",
                             row=int(rows[hit[0]]))
    tangent = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    left = pts + w_left[:, None] * normal
    right = pts - w_right[:, None] * normal
    for a, b, what in ((left, right, "left edge crosses the right edge"),
                       (left, None, "left edge crosses itself"),
                       (right, None, "right edge crosses itself")):
        hit = _first_crossing(a, b)
        if hit is not None:
            raise TrackFileError(path, f"{what} (segments at rows {rows[hit[0]]} and "
                                 f"{rows[hit[1]]})", row=int(rows[hit[0]]))
    # an edge wider than the corner's radius on the inside runs backwards without crossing
    nxt = np.roll(tangent, -1, axis=0)
    turn = tangent[:, 0] * nxt[:, 1] - tangent[:, 1] * nxt[:, 0]
    chord = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    kappa = np.interp(np.arange(len(pts)), np.arange(len(pts)) + 0.5, turn / chord, period=len(pts))
    inside = np.where(kappa > 0, w_left, w_right) * np.abs(kappa)
    folded = np.flatnonzero(inside >= 1.0)
    if folded.size:
        k = int(folded[0])
        raise TrackFileError(path, f"edge folds over: width {max(w_left[k], w_right[k]):.1f} m "
                             f"exceeds the corner radius {1.0 / abs(kappa[k]):.1f} m",
                             row=int(rows[k]))
    return keep


def read_tum_csv(path: str | Path, *, name: str | None = None, source: str | None = None,
                 smoothing_wavelength_m: float = DEFAULT_SMOOTHING_WAVELENGTH_M, ds_m: float = 1.0,
                 mu_track: float = DEFAULT_MU_TRACK,
                 mu_offtrack: float = DEFAULT_MU_OFFTRACK, text: str | None = None) -> Track:
    """Read and check a TUM CSV track; ``smoothing_wavelength_m=0`` keeps the rows exactly.
    With ``text``, that is the file's content and ``path`` only names it in errors (a log's
    attachment)."""
    path = Path(path)
    cols, rows = _parse(path, text)
    x, y = cols["x_m"], cols["y_m"]
    wr, wl = cols["w_tr_right_m"], cols["w_tr_left_m"]
    keep = check_geometry(path, x, y, wr, wl, rows)
    z = cols.get("z_m")
    return Track.from_points(
        name=name or path.stem, source=source or f"TUM racetrack-database CSV {path.name}",
        x_m=x[keep], y_m=y[keep], w_right_m=wr[keep], w_left_m=wl[keep],
        z_m=None if z is None else z[keep], smoothing_wavelength_m=smoothing_wavelength_m, ds_m=ds_m,
        mu_track=mu_track, mu_offtrack=mu_offtrack)


def tum_csv_text(track: Track, *, with_z: bool = True) -> str:
    """The track's stations as TUM CSV text (what ``write_tum_csv`` writes)."""
    cols = [track.x_m, track.y_m, track.w_right_m, track.w_left_m]
    header = "# x_m,y_m,w_tr_right_m,w_tr_left_m"
    if with_z:
        cols.append(track.z_m)
        header += ",z_m"
    data = np.stack(cols, axis=1)
    body = "\n".join(",".join(f"{v:.4f}" for v in row) for row in data)
    return header + "\n" + body + "\n"


def write_tum_csv(track: Track, path: str | Path, *, with_z: bool = True) -> None:
    """Write the track's stations; atomic, so a reader never sees half a file."""
    atomic_write_text(Path(path), tum_csv_text(track, with_z=with_z))
