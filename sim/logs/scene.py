"""The Foxglove messages of a log's 3D panel: ``/tf`` (world to car) and the ``/scene`` update (track lines, the car).

A log opens in Foxglove or Lichtblick with the car moving in the 3D panel: the scene's car cube is
locked to the ``car`` frame, which ``/tf`` moves at 50 Hz.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.logs.schema import CAR_FRAME, LINE_LOOP, WORLD_FRAME
from sim.logs.writer import check_time_ns

def _foxglove_time(t_ns: int) -> dict[str, int]:
    t = check_time_ns(t_ns)
    return {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def frame_transform(t_ns: int, x: float, y: float, z: float,
                    quat_wxyz: Any) -> dict[str, Any]:
    """A ``foxglove.FrameTransform`` from ``world`` to ``car``; quaternion in (w, x, y, z) order."""
    w, qx, qy, qz = (float(q) for q in np.asarray(quat_wxyz, dtype=float).reshape(4))
    return {
        "timestamp": _foxglove_time(t_ns),
        "parent_frame_id": WORLD_FRAME,
        "child_frame_id": CAR_FRAME,
        "translation": {"x": float(x), "y": float(y), "z": float(z)},
        "rotation": {"x": qx, "y": qy, "z": qz, "w": w},
    }


def frame_transform_columns(t_ns: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
                            quat_wxyz: np.ndarray) -> dict[str, np.ndarray]:
    """``frame_transform`` for many times at once, as columns for ``LogWriter.write_many``."""
    t = np.asarray(t_ns, dtype=np.int64)
    q = np.asarray(quat_wxyz, dtype=float).reshape(t.shape[0], 4)
    n = t.shape[0]
    return {
        "timestamp.sec": t // 1_000_000_000,
        "timestamp.nsec": t % 1_000_000_000,
        "parent_frame_id": np.full(n, WORLD_FRAME, dtype=object),
        "child_frame_id": np.full(n, CAR_FRAME, dtype=object),
        "translation.x": np.asarray(x, dtype=float),
        "translation.y": np.asarray(y, dtype=float),
        "translation.z": np.asarray(z, dtype=float),
        "rotation.x": q[:, 1], "rotation.y": q[:, 2], "rotation.z": q[:, 3],
        "rotation.w": q[:, 0],
    }


@dataclass(frozen=True)
class LineStyle:
    """How one track polyline is drawn in the 3D panel.

    Attributes:
      rgba: colour, each channel 0 to 1.
      thickness_m: line width in world metres (not screen pixels).
    """

    rgba: tuple[float, float, float, float]
    thickness_m: float


TRACK_LINE_STYLES: dict[str, LineStyle] = {
    "left": LineStyle((0.92, 0.92, 0.92, 1.0), 0.25),
    "right": LineStyle((0.92, 0.92, 0.92, 1.0), 0.25),
    "centre": LineStyle((0.5, 0.5, 0.5, 1.0), 0.1),
    "racing_line": LineStyle((1.0, 0.85, 0.0, 1.0), 0.3),
}
CAR_RGBA = (0.8, 0.1, 0.1, 1.0)

_IDENTITY_POSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                  "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _rgba(rgba: tuple[float, float, float, float]) -> dict[str, float]:
    return dict(zip("rgba", (float(c) for c in rgba)))


def _entity(t_ns: int, frame_id: str, entity_id: str, frame_locked: bool,
            **primitives: list) -> dict[str, Any]:
    entity: dict[str, Any] = {
        "timestamp": _foxglove_time(t_ns), "frame_id": frame_id, "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},  # zero: stays until replaced
        "frame_locked": frame_locked, "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        entity[kind] = primitives.get(kind, [])
    return entity


def scene_update(t_ns: int, track_lines: Mapping[str, np.ndarray],
                 car_size_m: tuple[float, float, float], *,
                 car_origin_height_m: float = 0.0) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` with the track (frame ``world``) and the car (frame ``car``).

    Args:
      t_ns: the update's time, ns.
      track_lines: name -> (N, 3) world points of a closed polyline, drawn as a LINE_LOOP;
        names from ``TRACK_LINE_STYLES``: ``left`` and ``right`` edges (white), ``centre``
        (grey), ``racing_line`` (yellow, optional).
      car_size_m: the car's (length, width, height), m, drawn as a cube.
      car_origin_height_m: height of the ``car`` frame's origin above the road, so the cube
        stands on the road rather than being centred on the origin.
    """
    lines = []
    for name, points in track_lines.items():
        style = TRACK_LINE_STYLES.get(name)
        if style is None:
            raise ValueError(f"unknown track line {name!r}; expected one of "
                             f"{', '.join(TRACK_LINE_STYLES)}")
        xyz = np.asarray(points, dtype=float)
        if xyz.ndim != 2 or xyz.shape[1] != 3 or xyz.shape[0] < 2:
            raise ValueError(f"track line {name!r} must be an (N, 3) array with N >= 2, "
                             f"got shape {xyz.shape}")
        if not np.all(np.isfinite(xyz)):
            raise ValueError(f"track line {name!r} has non-finite points")
        lines.append({
            "type": LINE_LOOP, "pose": _IDENTITY_POSE, "thickness": style.thickness_m,
            "scale_invariant": False,
            "points": [{"x": px, "y": py, "z": pz} for px, py, pz in xyz.tolist()],
            "color": _rgba(style.rgba), "colors": [], "indices": [],
        })
    length, width, height = (float(v) for v in car_size_m)
    if not min(length, width, height) > 0:
        raise ValueError(f"car_size_m must be three positive lengths, got {tuple(car_size_m)}")
    cube = {
        "pose": {"position": {"x": 0.0, "y": 0.0, "z": height / 2 - car_origin_height_m},
                 "orientation": _IDENTITY_POSE["orientation"]},
        "size": {"x": length, "y": width, "z": height},
        "color": _rgba(CAR_RGBA),
    }
    return {
        "deletions": [],
        "entities": [
            _entity(t_ns, WORLD_FRAME, "track", False, lines=lines),
            # frame_locked: the cube follows the car frame as /tf moves it
            _entity(t_ns, CAR_FRAME, "car", True, cubes=[cube]),
        ],
    }
