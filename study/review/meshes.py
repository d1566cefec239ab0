"""The viewer's geometry as triangle meshes: the car's visual shell from its MJCF, the terrain, the road, polyline segments and the speed colour ramp.

Meshed here in numpy (a mesh library cost the viewer's open time most of a second to import):
the car from the MuJoCo model's own visual geoms (boxes, ellipsoids, cylinders), so that the
replayed car is the simulated one; the terrain from the height field's own construction on a
coarser grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from tracks.heightfield import HeightfieldConfig, build_heightfield
from vehicles.mjcf import CORNERS, add_vehicle
from vehicles.params import VehicleParams

if TYPE_CHECKING:
    from study.review.replay import Session


@dataclass(frozen=True)
class CarPart:
    """One visual primitive of the car as a mesh.

    Attributes:
      wheel: index of the wheel (FL FR RL RR) whose frame holds it, or None for the body.
      vertices: [v, 3] in that frame.
      faces: [f, 3].
      rgb: colour, 0 to 255.
    """

    wheel: int | None
    vertices: np.ndarray
    faces: np.ndarray
    rgb: tuple[int, int, int]


def car_parts(params: VehicleParams) -> tuple[list[CarPart], np.ndarray]:
    """The car's visual geoms (MJCF group 1) as meshes, and [4, 3] wheel centres in the chassis
    frame (the centre of gravity, which the logged pose places)."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    layout = add_vehicle(spec, params)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    chassis = model.body(layout.element("chassis")).id
    wheel_ids = [model.body(layout.element("wheel", c)).id for c in CORNERS]
    origin, rotation = data.xpos[chassis], data.xmat[chassis].reshape(3, 3)
    centres = np.array([rotation.T @ (data.xpos[w] - origin) for w in wheel_ids])
    parts = []
    for g in range(model.ngeom):
        if model.geom_group[g] != 1:
            continue
        body = int(model.geom_bodyid[g])
        if body == chassis:
            wheel = None
        elif body in wheel_ids:
            wheel = wheel_ids.index(body)
        else:
            continue
        mesh = _primitive(int(model.geom_type[g]), model.geom_size[g])
        if mesh is None:
            continue
        vertices, faces = mesh
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        vertices = vertices @ rot.reshape(3, 3).T + model.geom_pos[g]
        rgb = tuple(int(round(255 * c)) for c in model.geom_rgba[g][:3])
        parts.append(CarPart(wheel, vertices.astype(np.float32), faces.astype(np.uint32), rgb))
    return parts, centres


def _primitive(kind: int, size: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices and faces of a MuJoCo primitive in its own frame (None for other geoms)."""
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        return corners * size[:3], faces
    if kind in (mujoco.mjtGeom.mjGEOM_ELLIPSOID, mujoco.mjtGeom.mjGEOM_SPHERE):
        radii = size[:3] if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID else np.full(3, size[0])
        return _sphere(24, 14, radii)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return _cylinder(28, size[0], size[1])
    return None


def _sphere(around: int, rings: int, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A UV sphere scaled to ``radii``: rings of ``around`` points between the two poles."""
    polar = np.linspace(0.0, np.pi, rings + 1)[1:-1]
    azimuth = np.linspace(0.0, 2 * np.pi, around, endpoint=False)
    p, a = np.meshgrid(polar, azimuth, indexing="ij")
    ring = np.stack([np.sin(p) * np.cos(a), np.sin(p) * np.sin(a), np.cos(p)], -1).reshape(-1, 3)
    vertices = np.concatenate([[[0, 0, 1]], ring, [[0, 0, -1]]]) * radii
    top, bottom = 0, len(vertices) - 1
    j = np.arange(around)
    k = (j + 1) % around
    faces = [np.column_stack([np.full(around, top), 1 + j, 1 + k])]
    for r in range(rings - 2):
        a0, a1 = 1 + r * around, 1 + (r + 1) * around
        faces.append(np.column_stack([a0 + j, a1 + j, a1 + k]))
        faces.append(np.column_stack([a0 + j, a1 + k, a0 + k]))
    last = 1 + (rings - 2) * around
    faces.append(np.column_stack([last + j, np.full(around, bottom), last + k]))
    return vertices, np.concatenate(faces)


def _cylinder(around: int, radius: float, half_height: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder along z."""
    a = np.linspace(0.0, 2 * np.pi, around, endpoint=False)
    circle = np.column_stack([radius * np.cos(a), radius * np.sin(a)])
    vertices = np.concatenate([np.column_stack([circle, np.full(around, half_height)]),
                               np.column_stack([circle, np.full(around, -half_height)]),
                               [[0, 0, half_height], [0, 0, -half_height]]])
    j = np.arange(around)
    k = (j + 1) % around
    top, bottom = 2 * around, 2 * around + 1
    faces = np.concatenate([np.column_stack([j, around + j, around + k]),
                            np.column_stack([j, around + k, k]),
                            np.column_stack([np.full(around, top), j, k]),
                            np.column_stack([np.full(around, bottom), around + k, around + j])])
    return vertices, faces


# the terrain drawn runs this far beyond the track's extent, less than the simulated one (130 m,
# room for a car to stop on the grass): drawn out that far, the road covered 2% of the overview
# in chromium's software renderer (the viewer's test wants over 5%; why, not yet known)
DRAWN_MARGIN_M = 40.0


def terrain_mesh(session: Session, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of the terrain under the track on a ``cell_m`` grid, to
    ``DRAWN_MARGIN_M`` beyond the track."""
    field = build_heightfield(session.track, HeightfieldConfig(cell_m=cell_m,
                                                               margin_m=DRAWN_MARGIN_M))
    rows, cols = field.heights_m.shape
    xs = field.x0_m + field.cell_m * np.arange(cols)
    ys = field.y0_m + field.cell_m * np.arange(rows)
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), field.heights_m.ravel()])
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    a = (i * cols + j).ravel()
    b, c, d = a + 1, a + cols, a + cols + 1
    faces = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return vertices.astype(np.float32), faces.astype(np.uint32)


def road_mesh(session: Session, ds_m: float = 2.0, lift_m: float = 0.12
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The road between its edges as a closed ribbon, and the two edges as [k, 3] polylines."""
    track = session.track
    s = np.arange(0.0, track.length_m, ds_m)
    left, right = track.edges(s)
    z = track.elevation(s) + lift_m
    left3, right3 = np.column_stack([left, z]), np.column_stack([right, z])
    k = len(s)
    vertices = np.concatenate([left3, right3]).astype(np.float32)
    i = np.arange(k)
    j = (i + 1) % k
    faces = np.concatenate([np.column_stack([i, i + k, j]), np.column_stack([j, i + k, j + k])])
    return vertices, faces.astype(np.uint32), left3, right3


def polyline_segments(points: np.ndarray, closed: bool) -> np.ndarray:
    """[k, 2, 3] segments joining a polyline's points (closed: the last back to the first)."""
    ends = np.roll(points, -1, axis=0) if closed else points[1:]
    starts = points if closed else points[:-1]
    return np.stack([starts, ends], axis=1).astype(np.float32)


# slow to fast: blue, cyan, green, yellow, red (a rainbow ramp, as lap-analysis tools colour
# speed)
SPEED_RAMP = np.array([[40, 60, 220], [0, 190, 230], [40, 200, 60], [250, 220, 0], [230, 30, 30]])


def speed_colours(fraction: np.ndarray) -> np.ndarray:
    """[k, 3] uint8 colours of speeds given as fractions (0 slowest, 1 fastest) of a range."""
    stops = np.linspace(0.0, 1.0, len(SPEED_RAMP))
    return np.column_stack([np.interp(fraction, stops, SPEED_RAMP[:, c])
                            for c in range(3)]).astype(np.uint8)
