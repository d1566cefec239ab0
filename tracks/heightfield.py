"""The terrain under a track as a MuJoCo height field, and the surface map (track or grass, friction).

The road surface follows the centre line's elevation straight across its width (no camber data
survives the 1 m altitude quantisation); beyond the edges and a shoulder, the run-off blends into
a smooth terrain made by spreading the track's elevation outward. About 1 m cells: MuJoCo's height
fields are for macro terrain, and contact cost grows with the cells under each wheel.
"""

from __future__ import annotations

import hashlib
import zipfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter

from tracks.files import atomic_output, cache_root
from tracks.geometry import Track


@dataclass(frozen=True)
class HeightfieldConfig:
    """How the terrain grid is laid out around a track.

    Attributes:
      cell_m: grid spacing.
      margin_m: grid extent beyond the outermost edge point.
      shoulder_m: flat run-off beyond each edge at the road's height.
      blend_m: distance over which the run-off blends into the surrounding terrain.
      terrain_smoothing_m: spread (Gaussian sigma) of the elevation field away from the track.
      base_m: thickness of the solid below the lowest point (MuJoCo's base height).
    """

    cell_m: float = 1.0
    # room for a car that leaves the road to stop on the grass: recovering cars crossed the edge
    # at 20 to 25 m/s and slowed at about 3.6 m/s^2 (the mechanism study's logs at 79d56ae), so
    # 30 m/s needs 125 m; at 40 m, four of its sessions slid off the terrain's edge and ended
    margin_m: float = 130.0
    shoulder_m: float = 1.5
    blend_m: float = 20.0
    terrain_smoothing_m: float = 15.0
    base_m: float = 5.0


@dataclass(frozen=True)
class Heightfield:
    """A regular grid of terrain heights in the world frame.

    Attributes:
      heights_m: [rows, cols] terrain z at the grid nodes; row i lies at y0_m + i * cell_m, column
        j at x0_m + j * cell_m.
      x0_m: x of column 0.
      y0_m: y of row 0.
      cell_m: grid spacing.
      base_m: thickness of the solid below the lowest node.
      edge_distance_m: [rows, cols] distance outside the nearer track edge at the nodes (negative
        on the track), or None; interpolated, it tells a wheel on the grass without a projection.
    """

    heights_m: np.ndarray
    x0_m: float
    y0_m: float
    cell_m: float
    base_m: float = 5.0
    edge_distance_m: np.ndarray | None = None

    def validate(self) -> None:
        if self.heights_m.ndim != 2 or min(self.heights_m.shape) < 2:
            raise ValueError("heightfield needs a 2-D grid of at least 2 x 2 nodes")
        if not np.all(np.isfinite(self.heights_m)):
            raise ValueError("heightfield has non-finite heights")

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        rows, cols = self.heights_m.shape
        return (self.x0_m, self.x0_m + (cols - 1) * self.cell_m,
                self.y0_m, self.y0_m + (rows - 1) * self.cell_m)

    def height_at(self, x_m, y_m) -> np.ndarray:
        """Height under (x, y) on MuJoCo's triangulation of the grid (clamped at the border)."""
        return self._triangle(*self._cell(x_m, y_m))[0]

    def _cell(self, x_m, y_m):
        rows, cols = self.heights_m.shape
        fx = np.clip((np.asarray(x_m, dtype=float) - self.x0_m) / self.cell_m, 0, cols - 1 - 1e-9)
        fy = np.clip((np.asarray(y_m, dtype=float) - self.y0_m) / self.cell_m, 0, rows - 1 - 1e-9)
        j, i = fx.astype(np.intp), fy.astype(np.intp)
        return i, j, fx - j, fy - i

    def _triangle(self, i, j, u, v):
        """(height, dz/dx, dz/dy) on the triangle of cell (i, j) at in-cell coordinates (u, v)."""
        h = self.heights_m
        h00, h10, h01, h11 = h[i, j], h[i, j + 1], h[i + 1, j], h[i + 1, j + 1]
        lower = u >= v  # each cell is two triangles split along its (0,0)-(1,1) diagonal
        z = np.where(lower, h00 + u * (h10 - h00) + v * (h11 - h10),
                     h00 + v * (h01 - h00) + u * (h11 - h01))
        dzdx = np.where(lower, h10 - h00, h11 - h01) / self.cell_m
        dzdy = np.where(lower, h11 - h10, h01 - h00) / self.cell_m
        return z, dzdx, dzdy

    def surface_at(self, x_m, y_m):
        """(height, unit normal [..., 3], edge distance) under (x, y) on MuJoCo's triangulation.

        The edge distance is bilinear in the node values (+inf where the field has none).
        """
        i, j, u, v = self._cell(x_m, y_m)
        z, dzdx, dzdy = self._triangle(i, j, u, v)
        inv = 1.0 / np.sqrt(1.0 + dzdx * dzdx + dzdy * dzdy)
        normal = np.stack([-dzdx * inv, -dzdy * inv, inv], axis=-1)
        if self.edge_distance_m is None:
            return z, normal, np.full(np.shape(z), np.inf)
        e = self.edge_distance_m
        dist = ((1 - u) * (1 - v) * e[i, j] + u * (1 - v) * e[i, j + 1]
                + (1 - u) * v * e[i + 1, j] + u * v * e[i + 1, j + 1])
        return z, normal, dist

    def add_to_spec(self, spec: mujoco.MjSpec, name: str = "terrain") -> mujoco.MjsGeom:
        """Add the height field asset and a static geom for it to a MuJoCo model spec."""
        rows, cols = self.heights_m.shape
        x_min, x_max, y_min, y_max = self.extent_m
        z_min, z_max = float(self.heights_m.min()), float(self.heights_m.max())
        z_span = max(z_max - z_min, 1e-3)
        hfield = spec.add_hfield()
        hfield.name = name
        hfield.nrow = rows
        hfield.ncol = cols
        hfield.size = [0.5 * (x_max - x_min), 0.5 * (y_max - y_min), z_span, self.base_m]
        # MuJoCo wants elevations in [0, 1], scaled by size[2]; row 0 is the lowest y
        hfield.userdata = ((self.heights_m - z_min) / z_span).astype(np.float32).ravel().tolist()
        geom = spec.worldbody.add_geom()
        geom.name = name
        geom.type = mujoco.mjtGeom.mjGEOM_HFIELD
        geom.hfieldname = name
        geom.pos = [0.5 * (x_min + x_max), 0.5 * (y_min + y_max), z_min]
        return geom


def build_heightfield(track: Track, config: HeightfieldConfig = HeightfieldConfig()) -> Heightfield:
    """Terrain grid for ``track``: road at the centre line's height, run-off blended outward.

    Computed once per track and layout and kept in the cache (``heightfields/``): the grid
    130 m beyond the track is some 760,000 nodes, each projected onto the centre line, a few
    core-seconds that every session and test building a world would otherwise pay.
    The key holds the track's values, the layout and the source of this module and of the
    projection, so a changed recipe computes afresh; the entry holds the arrays themselves, the
    same bits as computed.
    """
    path = cache_root() / "heightfields" / f"{track.name}_{_cache_key(track, config)}.npz"
    if path.exists():
        try:
            with np.load(path) as entry:
                field = Heightfield(heights_m=entry["heights_m"], x0_m=float(entry["x0_m"]),
                                    y0_m=float(entry["y0_m"]), cell_m=float(entry["cell_m"]),
                                    base_m=float(entry["base_m"]),
                                    edge_distance_m=entry["edge_distance_m"])
            field.validate()
            return field
        except (OSError, KeyError, ValueError, zipfile.BadZipFile):
            path.unlink(missing_ok=True)  # a damaged entry: compute afresh
    field = _compute_heightfield(track, config)
    with atomic_output(path) as tmp:  # never a half-written entry (tmp keeps the .npz suffix)
        np.savez(tmp, heights_m=field.heights_m, x0_m=field.x0_m, y0_m=field.y0_m,
                 cell_m=field.cell_m, base_m=field.base_m, edge_distance_m=field.edge_distance_m)
    return field


def _cache_key(track: Track, config: HeightfieldConfig) -> str:
    digest = hashlib.sha256(repr((track.name, track.length_m, config)).encode())
    for values in (track.s_m, track.x_m, track.y_m, track.z_m, track.w_left_m, track.w_right_m):
        digest.update(np.ascontiguousarray(values, dtype=float).tobytes())
    # the recipe: this module and the projection it leans on (read, not imported)
    for module in ("heightfield.py", "geometry.py", "projection.py"):
        digest.update(Path(__file__).with_name(module).read_bytes())
    return digest.hexdigest()[:16]


def _compute_heightfield(track: Track, config: HeightfieldConfig) -> Heightfield:
    left, right = track.edges()
    pts = np.vstack([left, right])
    cell = config.cell_m
    x0 = np.floor((pts[:, 0].min() - config.margin_m) / cell) * cell
    y0 = np.floor((pts[:, 1].min() - config.margin_m) / cell) * cell
    cols = int(np.ceil((pts[:, 0].max() + config.margin_m - x0) / cell)) + 1
    rows = int(np.ceil((pts[:, 1].max() + config.margin_m - y0) / cell)) + 1
    gx, gy = np.meshgrid(x0 + cell * np.arange(cols), y0 + cell * np.arange(rows))
    s, n = track.project(np.stack([gx.ravel(), gy.ravel()], axis=-1))
    z_road = track.elevation(s)
    wl, wr = track.widths(s)
    edge_distance = np.maximum(n - wl, -wr - n)
    outside = np.maximum(edge_distance, 0.0) - config.shoulder_m
    terrain = gaussian_filter(z_road.reshape(rows, cols), config.terrain_smoothing_m / cell,
                              mode="nearest").ravel()
    t = np.clip(outside / config.blend_m, 0.0, 1.0)
    alpha = t * t * (3.0 - 2.0 * t)  # smoothstep: no kink where the run-off meets the terrain
    heights = ((1.0 - alpha) * z_road + alpha * terrain).reshape(rows, cols)
    field = Heightfield(heights_m=heights, x0_m=float(x0), y0_m=float(y0), cell_m=cell,
                        base_m=config.base_m, edge_distance_m=edge_distance.reshape(rows, cols))
    field.validate()
    return field


class SurfaceMap:
    """On track or off track (grass) for any (x, y), and the surface friction there."""

    def __init__(self, track: Track) -> None:
        self.track = track

    def on_track(self, xy, s_guess_m=None) -> tuple[np.ndarray, np.ndarray]:
        """(on_track mask, station s) for points [..., 2]; ``s_guess_m`` warm-starts the search."""
        s, n = self.track.project(xy, s_guess_m)
        wl, wr = self.track.widths(s)
        return (n <= wl) & (n >= -wr), s

    def friction(self, xy, s_guess_m=None) -> np.ndarray:
        on, _ = self.on_track(xy, s_guess_m)
        return np.where(on, self.track.mu_track, self.track.mu_offtrack)


@dataclass(frozen=True)
class FlatGround:
    """A level plane at z = 0, everywhere on the track surface: the proving ground's pad.

    It answers the same surface query as ``Heightfield`` so that a car meets either the same way.

    Attributes:
      size_m: half extent of the plane drawn (the contact plane itself is infinite).
    """

    size_m: float = 5000.0

    def height_at(self, x_m, y_m) -> np.ndarray:
        return np.zeros(np.broadcast(np.asarray(x_m), np.asarray(y_m)).shape)

    def surface_at(self, x_m, y_m):
        z = self.height_at(x_m, y_m)
        normal = np.zeros(z.shape + (3,))
        normal[..., 2] = 1.0
        return z, normal, np.full(z.shape, -np.inf)

    def add_to_spec(self, spec: mujoco.MjSpec, name: str = "terrain") -> mujoco.MjsGeom:
        geom = spec.worldbody.add_geom()
        geom.name = name
        geom.type = mujoco.mjtGeom.mjGEOM_PLANE
        geom.size = [self.size_m, self.size_m, 1.0]
        return geom
