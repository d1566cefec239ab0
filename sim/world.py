"""The MuJoCo world: a track's height field with the vehicle standing on it at the start line."""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from tracks.geometry import Track
from tracks.heightfield import FlatGround, Heightfield, build_heightfield
from vehicles.mjcf import VehicleLayout, add_vehicle
from vehicles.params import VehicleParams


@dataclass(frozen=True)
class SimConfig:
    """How the world is stepped and sampled.

    Attributes:
      timestep_s: physics step (tyre forces are recomputed every step). The validation figures
        agree to 0.1 % between 2 and 2.5 ms; 2.5 ms keeps 64 cars within the real-time budget.
      control_period_steps: physics steps per driver decision and per logged sample (50 Hz at
        the default 2.5 ms step, the logging rate of DESIGN.md).
      max_speed_mps: above this a car's run is ended as diverged.
      max_tilt_rad: roll or pitch beyond this ends a car's run (it has rolled over).
    """

    timestep_s: float = 0.0025
    control_period_steps: int = 8
    max_speed_mps: float = 120.0
    max_tilt_rad: float = 1.2

    @property
    def control_dt_s(self) -> float:
        return self.timestep_s * self.control_period_steps


@dataclass
class World:
    """A compiled world and what the vehicle maths needs to know about it.

    Attributes:
      model: the compiled MuJoCo model (terrain plus one vehicle).
      spec: the spec it was compiled from.
      track: the track.
      heightfield: the ground the tyres meet: the track's terrain grid, or a flat pad.
      params: the vehicle's parameters.
      layout: where the vehicle's parts sit.
      config: stepping configuration.
      start_qpos: generalised position of the car at rest at the start line.
    """

    model: mujoco.MjModel
    spec: mujoco.MjSpec
    track: Track
    heightfield: Heightfield | FlatGround
    params: VehicleParams
    layout: VehicleLayout
    config: SimConfig
    start_qpos: np.ndarray = field(repr=False)

    def pose_qpos(self, s_m: float = 0.0, n_m: float = 0.0, yaw_offset_rad: float = 0.0) -> np.ndarray:
        """Generalised position with the car at rest over station ``s_m``, offset ``n_m`` left."""
        return _qpos_on_track(self.model, self.track, self.heightfield, self.layout, s_m, n_m,
                              yaw_offset_rad)


def _qpos_on_track(model, track: Track, field: Heightfield | FlatGround, layout: VehicleLayout, s_m, n_m,
                   yaw_offset_rad) -> np.ndarray:
    s = np.array([s_m % track.length_m])
    xy = track.to_xy(s, np.array([n_m]))[0]
    yaw = float(track.heading(s)[0]) + yaw_offset_rad
    forward = np.array([np.cos(yaw), np.sin(yaw)])
    axle = layout.cg_to_front_m + layout.cg_to_rear_m
    z_front = field.height_at(*(xy + layout.cg_to_front_m * forward))
    z_rear = field.height_at(*(xy - layout.cg_to_rear_m * forward))
    pitch = -float(np.arctan2(z_front - z_rear, axle))  # nose up on a climb is negative pitch
    z = float(field.height_at(*xy)) + layout.ride_height_m
    qpos = model.qpos0.copy()
    qpos[:3] = [xy[0], xy[1], z]
    quat = np.empty(4)
    # intrinsic z then y: heading about the world's vertical, then pitch about the car's own y
    mujoco.mju_euler2Quat(quat, np.array([yaw, pitch, 0.0]), "zyx")
    qpos[3:7] = quat
    return qpos


def build_world(track: Track, params: VehicleParams, config: SimConfig = SimConfig(),
                heightfield: Heightfield | FlatGround | None = None) -> World:
    """Compile the terrain of ``track`` (or the given ground) with the vehicle on the start line."""
    field = heightfield if heightfield is not None else build_heightfield(track)
    spec = mujoco.MjSpec()
    spec.modelname = f"{track.name}_{params.name}"
    spec.compiler.degree = False  # every angle here is in radians
    spec.option.timestep = config.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -9.81]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    terrain = field.add_to_spec(spec)
    terrain.rgba = [0.35, 0.45, 0.3, 1.0]
    light = spec.worldbody.add_light()
    light.pos, light.dir = [0.0, 0.0, 500.0], [0.0, 0.0, -1.0]
    light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    layout = add_vehicle(spec, params)
    model = spec.compile()
    world = World(model=model, spec=spec, track=track, heightfield=field, params=params,
                  layout=layout, config=config, start_qpos=np.zeros(model.nq))
    world.start_qpos = world.pose_qpos(0.0)
    return world
