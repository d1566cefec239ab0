"""Thunderhill Raceway West built from public survey data: Stanford DDL map plus RTK altitude traces.

Plan geometry (centre line and both edges) comes from the Stanford Dynamic Design Lab map, in its
local east/north frame. Elevation comes from RTK-GPS traces (lon, lat, altitude in whole metres)
of a 2016 event: they are converted to a local tangent plane, aligned to the Stanford frame by a
rigid fit (trimmed iterative closest point), projected onto the centre line and smoothed along the
lap, which turns the 1 m altitude quantisation into a smooth profile.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.io
from scipy.spatial import cKDTree

from tracks.errors import TrackFileError
from tracks.geometry import Track, whittaker_periodic

CENTRE_FILE = "stanford_ddl_center_west.csv"
BOUNDS_FILE = "stanford_ddl_bounds_west.mat"
KML_FILES = ("src2016_rtk_center.kml", "src2016_rtk_inside.kml", "src2016_rtk_outside.kml")
SOURCE = ("Centre line and edges: Stanford Dynamic Design Lab map (nkapania/Wolverine); elevation: "
          "Self Racing Cars 2016 RTK-GPS traces (teamsoulless/thunderhill); built by trackcoach")
# Smoothing of the edges' widths and of the altitude profile along the lap. Altitude is quantised
# to 1 m, so its profile is only trustworthy at wavelengths of several tens of metres.
WIDTH_WAVELENGTH_M = 10.0
ELEVATION_WAVELENGTH_M = 100.0
# The clothoid map does not quite close (the last segment ends 0.4 m from the first point): a
# light low-pass spreads that mismatch instead of leaving a curvature spike at the start line.
PLAN_WAVELENGTH_M = 8.0
# RTK points farther than this outside an edge are off the circuit (pit lane, paddock).
ELEVATION_GATE_M = 2.0

# WGS84 ellipsoid
_A_M = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


@dataclass(frozen=True)
class BuildReport:
    """What the build measured about its inputs.

    Attributes:
      fit_rotation_deg: rotation of the rigid fit from the tangent plane to the Stanford frame.
      fit_translation_m: (east, north) translation of the rigid fit.
      fit_rms_m: RMS distance of the kept RTK centre-trace points to the Stanford centre line.
      elevation_points: RTK points used for the elevation profile.
      altitude_datum_m: survey altitude of the start/finish line (track z is relative to it).
    """

    fit_rotation_deg: float
    fit_translation_m: tuple[float, float]
    fit_rms_m: float
    elevation_points: int
    altitude_datum_m: float


def read_stanford_centre(path: Path) -> np.ndarray:
    """Segment start points (east, north) of the Stanford clothoid map, [N, 2]."""
    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            fields = reader.fieldnames or []
            for col in ("EInit", "NInit"):
                if col not in fields:
                    raise TrackFileError(path, "missing column", row=1, field=col)
            pts = []
            for i, row in enumerate(reader, start=2):
                try:
                    pts.append((float(row["EInit"]), float(row["NInit"])))
                except (TypeError, ValueError):
                    raise TrackFileError(path, "not a number", row=i, field="EInit/NInit") from None
    except FileNotFoundError:
        raise TrackFileError(path, "file not found") from None
    arr = np.asarray(pts)
    if arr.shape[0] < 100 or not np.all(np.isfinite(arr)):
        raise TrackFileError(path, "too few or non-finite centre-line points")
    return arr


def read_stanford_bounds(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Inner and outer edge polylines (east, north) of the Stanford map."""
    try:
        mat = scipy.io.loadmat(path)
    except FileNotFoundError:
        raise TrackFileError(path, "file not found") from None
    except (ValueError, OSError) as exc:
        raise TrackFileError(path, f"not a MATLAB file: {exc}") from None
    out = []
    for key in ("in", "out"):
        arr = mat.get(key)
        if arr is None or arr.ndim != 2 or arr.shape[1] != 2:
            raise TrackFileError(path, "missing or not an (n, 2) array", field=key)
        out.append(np.asarray(arr, dtype=float))
    return out[0], out[1]


def read_kml_track(path: Path) -> np.ndarray:
    """(lon_deg, lat_deg, alt_m) of every point of a KML LineString, [N, 3]."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TrackFileError(path, "file not found") from None
    blocks = re.findall(r"<coordinates>(.*?)</coordinates>", text, re.S)
    if not blocks:
        raise TrackFileError(path, "no <coordinates> element", field="coordinates")
    pts = []
    for tok in " ".join(blocks).split():
        try:
            pts.append([float(v) for v in tok.split(",")[:3]])
        except ValueError:
            raise TrackFileError(path, f"bad coordinate {tok!r}", field="coordinates") from None
    arr = np.asarray(pts)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise TrackFileError(path, "coordinates need lon,lat,alt", field="coordinates")
    return arr


def geodetic_to_enu(lon_deg, lat_deg, alt_m, lon0_deg: float, lat0_deg: float,
                    alt0_m: float = 0.0) -> np.ndarray:
    """WGS84 geodetic to a local east/north/up tangent plane at (lon0, lat0, alt0), [N, 3]."""

    def ecef(lon, lat, h):
        lon, lat = np.radians(lon), np.radians(lat)
        n = _A_M / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
        return np.stack([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                         (n * (1.0 - _E2) + h) * np.sin(lat)], axis=-1)

    d = ecef(np.asarray(lon_deg), np.asarray(lat_deg), np.asarray(alt_m)) - ecef(
        np.float64(lon0_deg), np.float64(lat0_deg), np.float64(alt0_m))
    lo, la = np.radians(lon0_deg), np.radians(lat0_deg)
    rot = np.array([[-np.sin(lo), np.cos(lo), 0.0],
                    [-np.sin(la) * np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la)],
                    [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)]])
    return d @ rot.T


def _kabsch_2d(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    am, bm = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - am).T @ (b - bm))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, d]) @ u.T
    return rot, bm - am @ rot.T


def rigid_fit(points: np.ndarray, target: np.ndarray, *, keep_fraction: float = 0.9,
              iterations: int = 100) -> tuple[np.ndarray, np.ndarray, float]:
    """Rotation and translation taking ``points`` onto the curve sampled by ``target`` (2-D).

    Trimmed ICP: a coarse search over rotation seeds it, then each iteration matches every point
    to its nearest target point and refits on the best ``keep_fraction`` of the matches.
    Returns (rotation [2, 2], translation [2], RMS of the kept matches).
    """
    tree = cKDTree(target)
    best = None
    for th in np.radians(np.arange(0.0, 360.0, 5.0)):
        rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        trans = target.mean(axis=0) - points.mean(axis=0) @ rot.T
        score = float(np.median(tree.query(points @ rot.T + trans)[0]))
        if best is None or score < best[0]:
            best = (score, rot, trans)
    _, rot, trans = best
    for _ in range(iterations):
        dist, j = tree.query(points @ rot.T + trans)
        kept = dist <= np.quantile(dist, keep_fraction)
        rot, trans = _kabsch_2d(points[kept], target[j[kept]])
    dist, _ = tree.query(points @ rot.T + trans)
    kept = dist <= np.quantile(dist, keep_fraction)
    return rot, trans, float(np.sqrt(np.mean(dist[kept] ** 2)))


def _profile(track: Track, s: np.ndarray, v: np.ndarray, wavelength_m: float) -> np.ndarray:
    """Smooth profile at the track's stations from scattered samples (s, v)."""
    n = track.s_m.size
    idx = np.floor(np.mod(s, track.length_m) / track.ds_m).astype(int) % n
    count = np.bincount(idx, minlength=n).astype(float)
    total = np.bincount(idx, weights=v, minlength=n)
    mean = np.divide(total, count, out=np.zeros(n), where=count > 0)
    # weights relative to a typical station, so the wavelength keeps its meaning however dense
    # the samples are
    weights = count / np.mean(count[count > 0])
    return whittaker_periodic(mean, track.ds_m, wavelength_m, weights=weights)


def build_thunderhill_west(survey_dir: str | Path, *, ds_m: float = 1.0) -> tuple[Track, BuildReport]:
    """Build Thunderhill West from the survey folder (see its SOURCES.md)."""
    survey_dir = Path(survey_dir)
    if not survey_dir.is_dir():
        raise TrackFileError(survey_dir, "survey folder not found")
    centre = read_stanford_centre(survey_dir / CENTRE_FILE)
    inner, outer = read_stanford_bounds(survey_dir / BOUNDS_FILE)
    traces = [read_kml_track(survey_dir / f) for f in KML_FILES]

    # plan geometry: the Stanford centre line, then widths from the edges projected onto it
    width0 = np.full(centre.shape[0], 4.5)
    plan = Track.from_points("thunderhill_west", SOURCE, centre[:, 0], centre[:, 1], width0,
                             width0, smoothing_wavelength_m=PLAN_WAVELENGTH_M, ds_m=ds_m)
    w = []
    for edge in (inner, outer):
        s_e, n_e = plan.project(edge)
        w.append((float(np.median(n_e)), _profile(plan, s_e, np.abs(n_e), WIDTH_WAVELENGTH_M)))
    (side_a, w_a), (side_b, w_b) = w
    if np.sign(side_a) == np.sign(side_b):
        raise TrackFileError(survey_dir / BOUNDS_FILE, "both edges lie on the same side of the "
                             "centre line", field="in/out")
    w_left, w_right = (w_a, w_b) if side_a > 0 else (w_b, w_a)

    # elevation: RTK traces into the Stanford frame, then a profile along the lap
    all_pts = np.vstack(traces)
    lon0, lat0 = float(np.mean(all_pts[:, 0])), float(np.mean(all_pts[:, 1]))
    enu = [geodetic_to_enu(t[:, 0], t[:, 1], t[:, 2], lon0, lat0) for t in traces]
    rot, trans, rms = rigid_fit(enu[0][:, :2], plan.position(np.arange(0.0, plan.length_m, 0.5)))
    pts = np.vstack(enu)
    xy = pts[:, :2] @ rot.T + trans
    s_p, n_p = plan.project(xy)
    wl_p, wr_p = np.interp(s_p, plan.s_m, w_left), np.interp(s_p, plan.s_m, w_right)
    on = (n_p <= wl_p + ELEVATION_GATE_M) & (n_p >= -wr_p - ELEVATION_GATE_M)
    up = pts[:, 2]  # altitude above the ellipsoid less the tangent plane's drop (< 3 cm here)
    z_abs = _profile(plan, s_p[on], up[on], ELEVATION_WAVELENGTH_M)
    datum = float(z_abs[0])
    track = Track(name="thunderhill_west", source=SOURCE, s_m=plan.s_m, x_m=plan.x_m,
                  y_m=plan.y_m, z_m=z_abs - datum, w_left_m=w_left, w_right_m=w_right,
                  length_m=plan.length_m)
    angle = float(np.degrees(np.arctan2(rot[1, 0], rot[0, 0])))
    report = BuildReport(fit_rotation_deg=angle, fit_translation_m=(float(trans[0]),
                         float(trans[1])), fit_rms_m=rms, elevation_points=int(on.sum()),
                         altitude_datum_m=datum)
    return track, report
