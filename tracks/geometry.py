"""Track geometry: the closed centre line by arc length, edges, the curvilinear frame (s, n), local maps.

A track is held as uniform stations along the centre line (about 1 m apart) and a periodic cubic
spline through them, parameterised by arc length, so position, heading and curvature are smooth
functions of ``s`` and the seam at the start/finish line is invisible to every query.
Sign conventions (DESIGN.md): world frame z up, heading from +x, ``n`` positive to the left.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.interpolate import CubicSpline, splev, splprep
from scipy.ndimage import gaussian_filter1d
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

# Default friction coefficients (scaling of the tyre's nominal grip) for dry asphalt and grass.
DEFAULT_MU_TRACK = 1.0
DEFAULT_MU_OFFTRACK = 0.5
# Gaussian sigma (m) of the road profile's low-pass: about a wheelbase and a half
ROAD_PROFILE_SMOOTHING_M = 4.0
NEWTON_TOLERANCE_M = 1e-7  # a projection's Newton steps end once every step is below this


class PeriodicCubic:
    """A periodic cubic spline on uniform knots ``0, ds, ..., L``; evaluation without a search."""

    def __init__(self, length_m: float, values: np.ndarray) -> None:
        values = np.asarray(values, dtype=float)
        n = values.shape[0]
        self.length_m = float(length_m)
        self.ds_m = self.length_m / n
        knots = np.arange(n + 1) * self.ds_m
        closed = np.concatenate([values, values[:1]], axis=0)
        spline = CubicSpline(knots, closed, bc_type="periodic", axis=0)
        # coefficients c[k, i, ...] of (s - s_i)^(3 - k) on interval i
        self._c = spline.c

    def _local(self, s_m) -> tuple[np.ndarray, np.ndarray]:
        """The four coefficients [4, ...] of each station's interval (one gather, not four: they
        cost as much as the arithmetic) and its offset into it."""
        s = np.mod(np.asarray(s_m, dtype=float), self.length_m)
        i = np.minimum((s / self.ds_m).astype(np.int64), self._c.shape[1] - 1)
        c = self._c[:, i]
        h = s - i * self.ds_m
        if c.ndim - 1 > h.ndim:
            h = h[..., None]
        return c, h

    def __call__(self, s_m: np.ndarray, nu: int = 0) -> np.ndarray:
        (c3, c2, c1, c0), h = self._local(s_m)
        if nu == 0:
            return ((c3 * h + c2) * h + c1) * h + c0
        if nu == 1:
            return (3.0 * c3 * h + 2.0 * c2) * h + c1
        if nu == 2:
            return 6.0 * c3 * h + 2.0 * c2
        raise ValueError(f"derivative order {nu} not supported")

    def with_derivatives(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The value and its first and second derivatives at ``s_m``, from one lookup."""
        (c3, c2, c1, c0), h = self._local(s_m)
        return (((c3 * h + c2) * h + c1) * h + c0, (3.0 * c3 * h + 2.0 * c2) * h + c1,
                6.0 * c3 * h + 2.0 * c2)


@dataclass(frozen=True)
class LocalMap:
    """Polylines around a car, resampled along the track and expressed in the car's frame.

    Attributes:
      points_m: [batch, polylines, points, 2] x forward, y left, metres.
      mask: [batch, polylines, points] True where a point is valid.
      names: polyline names, in the order of the second axis.
      s_offsets_m: [points] distance along the centre line from the car's station.
    """

    points_m: np.ndarray
    mask: np.ndarray
    names: tuple[str, ...]
    s_offsets_m: np.ndarray

    def validate(self) -> None:
        b, p, k, d = self.points_m.shape
        if d != 2 or self.mask.shape != (b, p, k) or len(self.names) != p:
            raise ValueError("LocalMap shapes do not agree")
        if not np.all(np.isfinite(self.points_m[self.mask])):
            raise ValueError("LocalMap has non-finite points")


@dataclass(frozen=True)
class Track:
    """A closed race track: centre line by arc length, widths, elevation and surface friction.

    Attributes:
      name: short identifier, e.g. ``thunderhill_west``.
      source: attribution line (where the geometry came from, licence).
      s_m: [N] station arc length from the start/finish line, uniform, starting at 0.
      x_m: [N] centre-line east coordinate of each station.
      y_m: [N] centre-line north coordinate of each station.
      z_m: [N] centre-line elevation of each station.
      w_left_m: [N] distance from centre line to the left edge.
      w_right_m: [N] distance from centre line to the right edge.
      length_m: lap length along the centre line.
      mu_track: surface friction coefficient on the track (scales tyre grip).
      mu_offtrack: surface friction coefficient off the track (grass).
    """

    name: str
    source: str
    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    w_left_m: np.ndarray
    w_right_m: np.ndarray
    length_m: float
    mu_track: float = DEFAULT_MU_TRACK
    mu_offtrack: float = DEFAULT_MU_OFFTRACK
    _xy: PeriodicCubic = field(init=False, repr=False, compare=False)
    _z: PeriodicCubic = field(init=False, repr=False, compare=False)
    _w: PeriodicCubic = field(init=False, repr=False, compare=False)
    _road: PeriodicCubic = field(init=False, repr=False, compare=False)
    _tree: cKDTree = field(init=False, repr=False, compare=False)
    _s_dense: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("s_m", "x_m", "y_m", "z_m", "w_left_m", "w_right_m"):
            arr = np.asarray(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        xy = np.stack([self.x_m, self.y_m], axis=-1)
        object.__setattr__(self, "_xy", PeriodicCubic(self.length_m, xy))
        object.__setattr__(self, "_z", PeriodicCubic(self.length_m, self.z_m))
        widths = np.stack([self.w_left_m, self.w_right_m], axis=-1)
        object.__setattr__(self, "_w", PeriodicCubic(self.length_m, widths))
        # the road's grade and bending as a car feels them: its wheelbase and suspension average
        # the surface over a few metres, and the survey's elevations are only smooth to about that
        sigma = ROAD_PROFILE_SMOOTHING_M / self.ds_m
        road = np.stack([self._z(self.s_m, 1), self._z(self.s_m, 2)], axis=-1)
        road = gaussian_filter1d(road, sigma, axis=0, mode="wrap")
        object.__setattr__(self, "_road", PeriodicCubic(self.length_m, road))
        # dense samples for the global projection's first guess
        s_dense = np.arange(0.0, self.length_m, min(0.5, self.ds_m))
        object.__setattr__(self, "_s_dense", s_dense)
        object.__setattr__(self, "_tree", cKDTree(self._xy(s_dense)))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_points(cls, name: str, source: str, x_m, y_m, w_right_m, w_left_m, z_m=None, *,
                    smoothing_wavelength_m: float = 0.0, ds_m: float = 1.0,
                    mu_track: float = DEFAULT_MU_TRACK,
                    mu_offtrack: float = DEFAULT_MU_OFFTRACK) -> Track:
        """Build a track from closed-loop survey points (last point not repeated).

        The points are interpolated by a periodic spline and resampled at uniform arc length.
        ``smoothing_wavelength_m`` > 0 then low-passes x, y, widths and elevation along the lap
        (a periodic Whittaker smoother, half gain at that wavelength), which removes the curvature
        spikes of hand-digitised or map-derived centre lines without moving the corners.
        Widths and elevation are carried over by the arc length at which each input point lands.
        """
        cols = [np.asarray(v, dtype=float) for v in (x_m, y_m, w_left_m, w_right_m)]
        cols.append(np.zeros_like(cols[0]) if z_m is None else np.asarray(z_m, dtype=float))
        s, data, length = _uniform_resample(*cols, ds_m=ds_m)
        if smoothing_wavelength_m > 0.0:
            data = whittaker_periodic(data, length / s.size, smoothing_wavelength_m)
            s, data, length = _uniform_resample(*data.T, ds_m=ds_m)
        x, y, wl, wr, z = data.T
        return cls(name=name, source=source, s_m=s, x_m=x, y_m=y, z_m=z, w_left_m=wl,
                   w_right_m=wr, length_m=length, mu_track=mu_track, mu_offtrack=mu_offtrack)

    # ------------------------------------------------------------------ along-track queries
    @property
    def ds_m(self) -> float:
        return self.length_m / self.s_m.size

    def position(self, s_m) -> np.ndarray:
        """Centre-line (x, y) at ``s_m``; shape [..., 2]."""
        return self._xy(s_m)

    def elevation(self, s_m) -> np.ndarray:
        return self._z(s_m)

    def road_profile(self, s_m) -> np.ndarray:
        """Grade dz/ds and vertical curvature d2z/ds2 (1/m, negative over a crest) at ``s_m``;
        shape [..., 2]. The surface follows the centre line's elevation across its width, so
        these hold at any lateral offset. Low-passed over ``ROAD_PROFILE_SMOOTHING_M``."""
        return self._road(s_m)

    def widths(self, s_m) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) widths at ``s_m``."""
        w = self._w(s_m)
        return w[..., 0], w[..., 1]

    def heading(self, s_m) -> np.ndarray:
        d = self._xy(s_m, 1)
        return np.arctan2(d[..., 1], d[..., 0])

    def curvature(self, s_m) -> np.ndarray:
        """Signed curvature (1/m), positive turning left."""
        _, d1, d2 = self._xy.with_derivatives(s_m)
        cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        return cross / np.hypot(d1[..., 0], d1[..., 1]) ** 3

    def normal(self, s_m) -> np.ndarray:
        """Unit left normal at ``s_m``; shape [..., 2]."""
        d = self._xy(s_m, 1)
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return np.stack([-d[..., 1], d[..., 0]], axis=-1)

    def to_xy(self, s_m, n_m) -> np.ndarray:
        """World (x, y) of the curvilinear point (s, n)."""
        n_m = np.asarray(n_m, dtype=float)
        return self._xy(s_m) + n_m[..., None] * self.normal(s_m)

    def edges(self, s_m=None) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) edge polylines [N, 2] at ``s_m`` (the stations by default)."""
        s = self.s_m if s_m is None else np.asarray(s_m, dtype=float)
        wl, wr = self.widths(s)
        return self.to_xy(s, wl), self.to_xy(s, -wr)

    # ------------------------------------------------------------------ projection
    def _newton(self, p: np.ndarray, s: np.ndarray, max_step_m: float,
                iterations: int) -> tuple[np.ndarray, np.ndarray]:
        """Foot points of ``p`` [..., 2] from ``s`` by Newton's method, in one compiled loop
        (``tracks.projection``: each point the steps of ``_newton_numpy``)."""
        from tracks.projection import newton

        p = np.asarray(p, dtype=float)
        shape = p.shape[:-1]
        flat = p.reshape(-1, 2)
        s_out, n_out = np.empty(flat.shape[0]), np.empty(flat.shape[0])
        newton(np.ascontiguousarray(flat[:, 0]), np.ascontiguousarray(flat[:, 1]),
               np.broadcast_to(np.asarray(s, dtype=float), shape).reshape(-1).copy(),
               self._xy._c, self._xy.ds_m, self.length_m, float(max_step_m), int(iterations),
               NEWTON_TOLERANCE_M, s_out, n_out)
        return s_out.reshape(shape), n_out.reshape(shape)

    def _newton_numpy(self, p: np.ndarray, s: np.ndarray, max_step_m: float,
                      iterations: int) -> tuple[np.ndarray, np.ndarray]:
        """The same Newton steps in numpy, array at a time (the compiled loop's reference)."""
        active = np.ones(np.shape(s), dtype=bool)
        for _ in range(iterations):
            c, d1, d2 = self._xy.with_derivatives(s)
            r = p - c
            g = -np.einsum("...i,...i->...", r, d1)
            h = np.einsum("...i,...i->...", d1, d1) - np.einsum("...i,...i->...", r, d2)
            # beyond the centre of curvature the distance has no local minimum along s; a
            # gradient step toward lower distance still points the right way there
            step = np.clip(np.where(h > 1e-6, -g / np.maximum(h, 1e-6), -g), -max_step_m,
                           max_step_m)
            # each point stops on its own once converged, so its answer does not depend on the
            # other points of the call (a car alone and in a batch project alike)
            s = s + np.where(active, step, 0.0)
            active = active & (np.abs(step) >= NEWTON_TOLERANCE_M)
            if not np.any(active):
                break  # a moving car's guess is a step behind: two iterations, not all
        s = np.mod(s, self.length_m)
        s = np.where(s >= self.length_m, 0.0, s)  # mod of a hair below zero rounds to L
        n = np.einsum("...i,...i->...", p - self._xy(s), self.normal(s))
        return s, n

    def project(self, xy, s_guess_m=None, *, window_m: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) [..., 2] to curvilinear (s, n).

        Without ``s_guess_m`` this is the global (cold) query: the nearest dense centre-line sample
        seeds a Newton refinement, so the answer is the foot point of the nearest part of the lap.
        With ``s_guess_m`` (a moving car's previous station) the search stays within ``window_m``
        of the guess, so a car beside another part of the lap never jumps to it.
        """
        p = np.asarray(xy, dtype=float)
        if s_guess_m is None:
            _, idx = self._tree.query(p)
            s0 = self._s_dense[idx]
            return self._newton(p, s0, max_step_m=1.0, iterations=6)
        s0 = np.asarray(s_guess_m, dtype=float)
        s, n = self._newton(p, s0, max_step_m=window_m / 4.0, iterations=8)
        ds = _wrap_signed(s - s0, self.length_m)
        lost = np.abs(ds) > window_m
        if np.any(lost):
            # the guess was stale (a teleported or reset car): fall back to the cold query
            s, n = np.array(s, copy=True), np.array(n, copy=True)
            s[lost], n[lost] = self.project(p[lost])
        return s, n

    def progress(self, s_from_m, s_to_m) -> np.ndarray:
        """Signed distance along the lap from ``s_from_m`` to ``s_to_m``, across the seam."""
        return _wrap_signed(np.asarray(s_to_m) - np.asarray(s_from_m), self.length_m)

    # ------------------------------------------------------------------ local map
    def local_map(self, x_m, y_m, yaw_rad, s_m, *, behind_m: float = 20.0, ahead_m: float = 100.0,
                  points: int = 31, racing_line_n_m: np.ndarray | None = None) -> LocalMap:
        """Left edge, centre line, right edge (and racing line) around each pose, car frame.

        Poses are arrays of one batch shape [B]; ``s_m`` is each car's station (from
        ``project``). ``racing_line_n_m`` is the racing line's lateral offset at every station.
        """
        x = np.atleast_1d(np.asarray(x_m, dtype=float))
        y = np.atleast_1d(np.asarray(y_m, dtype=float))
        yaw = np.atleast_1d(np.asarray(yaw_rad, dtype=float))
        s0 = np.atleast_1d(np.asarray(s_m, dtype=float))
        offsets = np.linspace(-behind_m, ahead_m, points)
        s = s0[:, None] + offsets[None, :]
        wl, wr = self.widths(s)
        lines = [self.to_xy(s, wl), self._xy(s), self.to_xy(s, -wr)]
        names = ["left_edge", "centre_line", "right_edge"]
        if racing_line_n_m is not None:
            rl = PeriodicCubic(self.length_m, np.asarray(racing_line_n_m, dtype=float))
            lines.append(self.to_xy(s, rl(s)))
            names.append("racing_line")
        world = np.stack(lines, axis=1)  # [B, P, K, 2]
        c, sn = np.cos(yaw)[:, None, None], np.sin(yaw)[:, None, None]
        dx = world[..., 0] - x[:, None, None]
        dy = world[..., 1] - y[:, None, None]
        car = np.stack([c * dx + sn * dy, -sn * dx + c * dy], axis=-1)
        return LocalMap(points_m=car, mask=np.ones(car.shape[:3], dtype=bool), names=tuple(names),
                        s_offsets_m=offsets)

    # ------------------------------------------------------------------ summary figures
    def corners(self, *, min_heading_change_deg: float = 25.0, max_radius_m: float = 250.0,
                smoothing_m: float = 10.0, merge_gap_m: float = 40.0) -> list[tuple[float, float, int]]:
        """Corners as (s_start, s_apex, direction): runs tighter than ``max_radius_m``.

        Consecutive runs bending the same way with less than ``merge_gap_m`` of straighter road
        between them are one corner; a corner must turn the car by ``min_heading_change_deg``.
        """
        s = np.arange(0.0, self.length_m, 1.0)
        k = gaussian_filter1d(self.curvature(s), smoothing_m, mode="wrap")
        bent = np.abs(k) > 1.0 / max_radius_m
        sign = np.sign(k) * bent
        if bent.all() or not bent.any():
            return []
        start = int(np.argmin(bent))  # begin on a straight so no run wraps the seam
        sign = np.roll(sign, -start)
        kk = np.roll(k, -start)
        runs: list[list[int]] = []
        i = 0
        while i < sign.size:
            if sign[i] == 0:
                i += 1
                continue
            j = i
            while j < sign.size and sign[j] == sign[i]:
                j += 1
            runs.append([i, j, int(sign[i])])
            i = j
        merged: list[list[int]] = []
        for r in runs:
            if merged and merged[-1][2] == r[2] and r[0] - merged[-1][1] < merge_gap_m:
                merged[-1][1] = r[1]
            else:
                merged.append(r)
        out = []
        for a, b, d in merged:
            turn = abs(np.sum(kk[a:b]))
            if np.degrees(turn) >= min_heading_change_deg:
                apex = a + int(np.argmax(np.abs(kk[a:b])))
                out.append(((a + start) % s.size * 1.0, (apex + start) % s.size * 1.0, d))
        out.sort(key=lambda c: c[0])
        return out


def whittaker_periodic(values: np.ndarray, ds_m: float, wavelength_m: float,
                       weights: np.ndarray | None = None) -> np.ndarray:
    """Periodic Whittaker smoother (third differences) of uniform samples along axis 0.

    Minimises sum w (f - v)^2 + lam |D^3 f|^2 on the circle; ``lam`` is set so that, with unit
    weights, a wave of ``wavelength_m`` keeps half its amplitude. Zero weights mark samples with
    no data, which the smoother fills in.
    """
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    lam = 1.0 / (2.0 * np.sin(np.pi * ds_m / wavelength_m)) ** 6
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    eye = sparse.identity(n, format="csr")
    shift = sparse.csr_matrix((np.ones(n), (np.arange(n), (np.arange(n) + 1) % n)), shape=(n, n))
    d3 = (shift - eye) @ (shift - eye) @ (shift - eye)
    system = (sparse.diags(w) + lam * (d3.T @ d3)).tocsc()
    rhs = w.reshape((-1,) + (1,) * (values.ndim - 1)) * values
    return np.asarray(spsolve(system, rhs)).reshape(values.shape)


def _uniform_resample(x, y, *carried, ds_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Interpolate a closed polyline periodically and resample it at uniform arc length.

    Returns the station arc lengths, the [N, 2 + len(carried)] resampled columns (x, y, then each
    carried quantity interpolated linearly by the arc length of its input point) and the length.
    """
    m = x.size
    chord = np.hypot(np.diff(x, append=x[0]), np.diff(y, append=y[0]))
    u = np.concatenate([[0.0], np.cumsum(chord)])
    tck, _ = splprep([np.append(x, x[0]), np.append(y, y[0])], u=u, per=1, k=3, s=0, quiet=2)
    u_dense = np.linspace(0.0, u[-1], 20 * m + 1)
    dx, dy = splev(u_dense, tck, der=1)
    speed = np.hypot(dx, dy)
    arc = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u_dense))])
    length = float(arc[-1])
    n_st = max(int(round(length / ds_m)), 8)
    s_st = np.arange(n_st) * (length / n_st)
    xs, ys = splev(np.interp(s_st, arc, u_dense), tck)
    s_in = np.interp(u[:-1], u_dense, arc)
    cols = [np.asarray(xs), np.asarray(ys)]
    for v in carried:
        cols.append(np.interp(s_st, np.concatenate([s_in - length, s_in, s_in + length]),
                              np.concatenate([v, v, v])))
    return s_st, np.stack(cols, axis=1), length


def _wrap_signed(ds: np.ndarray, length: float) -> np.ndarray:
    return (np.asarray(ds) + 0.5 * length) % length - 0.5 * length
