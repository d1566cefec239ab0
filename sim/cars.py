"""Stepping N cars on mujoco.batch.Batch, with tyres, suspension, powertrain, brakes and aero.

Each physics step reads the batch's kinematics, computes every wheel's contact patch on the
terrain, its normal load, slip and Magic Formula force, the suspension and aero forces and the
drive and brake torques, all as numpy arrays over [cars, wheels], and writes them back as applied
forces before MuJoCo steps. Nothing loops over cars or wheels in Python. One car is a batch of one.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np

from sim.world import World
from vehicles.aero import aero_forces
from vehicles.brakes import brake_torque
from vehicles.mjcf import CORNERS, GRAVITY_MPS2
from vehicles.powertrain import Powertrain, PowertrainState
from vehicles.steering import rate_limited, wheel_angles
from vehicles.suspension import SuspensionModel
from vehicles.tyre import TyreModel, tyre_step

# The tyre counts as touching while its centre is within this of a radius above the ground
# (MuJoCo's contact carries it from penetration on; the ramp keeps the load continuous).
CONTACT_RAMP_M = 0.01
SURFACE_BLEND_M = 0.3  # friction blends from track to grass over this much of the edge
TRACTION_SLIP_BAND = 0.05


@dataclass
class Controls:
    """Driver inputs for every car.

    Attributes:
      steer_rad: [cars] road-wheel angle asked for (left positive); the rate limit applies.
      throttle: [cars] pedal, 0 to 1.
      brake: [cars] pedal, 0 to 1.
    """

    steer_rad: np.ndarray
    throttle: np.ndarray
    brake: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> Controls:
        return cls(np.zeros(n), np.zeros(n), np.zeros(n))

    def validate(self) -> None:
        for name in ("steer_rad", "throttle", "brake"):
            value = getattr(self, name)
            if value.shape != self.steer_rad.shape or not np.all(np.isfinite(value)):
                raise ValueError(f"controls: {name} needs one finite value per car")


@dataclass
class CarState:
    """What the cars are doing, one row per car (SI units, world frame z up, body frame x forward).

    Attributes:
      t: simulation time.
      x, y, z: centre of gravity.
      roll, pitch, yaw: attitude (z-y-x Euler angles, yaw from +x, positive left).
      vx, vy: velocity in the body frame.
      yaw_rate: rotation rate about the body's z axis.
      speed: magnitude of the velocity.
      quat: [cars, 4] orientation (w, x, y, z).
      gear, engine_rpm: gearbox and engine.
      steer: road-wheel angle applied (after the rate limit).
      wheel_load_n: [cars, 4] normal load per tyre, FL FR RL RR.
      kappa, alpha: [cars, 4] slip ratio and lateral slip per tyre.
      fx_n, fy_n: [cars, 4] tyre forces in the tyre frame.
      patch_xy: [cars, 4, 2] contact patch positions.
      omega_radps: [cars, 4] wheel spin.
      valid: [cars] False once a car's run has diverged.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    yaw_rate: np.ndarray
    speed: np.ndarray
    quat: np.ndarray
    gear: np.ndarray
    engine_rpm: np.ndarray
    steer: np.ndarray
    wheel_load_n: np.ndarray
    kappa: np.ndarray
    alpha: np.ndarray
    fx_n: np.ndarray
    fy_n: np.ndarray
    patch_xy: np.ndarray
    omega_radps: np.ndarray
    valid: np.ndarray


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


class Cars:
    """N copies of a world's vehicle, stepped together (MuJoCo threads, numpy vehicle maths)."""

    def __init__(self, world: World, n: int, nthread: int = 1) -> None:
        self.world, self.n = world, n
        m, lay, p = world.model, world.layout, world.params
        self.dt_s = m.opt.timestep
        self.batch = mujoco.batch.Batch(m, n, nthread=nthread, persistent=True)
        b = self.batch
        self._qpos, self._qvel = b.bind("qpos"), b.bind("qvel")
        self._ctrl, self._xfrc, self._qfrc = b.bind("ctrl"), b.bind("xfrc_applied"), b.bind("qfrc_applied")
        self._xpos, self._xmat, self._xipos = b.bind("xpos"), b.bind("xmat"), b.bind("xipos")
        self._cvel, self._com = b.bind("cvel"), b.bind("subtree_com")
        self._time = b.bind("time")
        self._frictionloss = b.expand("dof_frictionloss")
        self._armature = b.expand("dof_armature")

        def body(name):
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)

        def joint(name):
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

        self.chassis = body(lay.element("chassis"))
        self.uprights = np.array([body(lay.element("upright", c)) for c in CORNERS])
        self.wheels = np.array([body(lay.element("wheel", c)) for c in CORNERS])
        slides = [joint(lay.element("suspension", c)) for c in CORNERS]
        spins = [joint(lay.element("spin", c)) for c in CORNERS]
        self.slide_qpos = m.jnt_qposadr[slides]
        self.slide_dof = m.jnt_dofadr[slides]
        self.spin_dof = m.jnt_dofadr[spins]
        self.steer_act = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR,
                                                     lay.element("steer", c)) for c in ("fl", "fr")])
        self.base_armature = self._armature[0, self.spin_dof[2:]].copy()

        self.tyre = TyreModel.from_params(p.tyres)
        self.suspension = SuspensionModel(p.suspension, p.chassis.track_front_m,
                                          p.chassis.track_rear_m, lay.static_spring_load_n)
        self.powertrain = Powertrain(p)
        self.radius_m = lay.wheel_radius_m
        self.unsprung_weight_n = lay.unsprung_mass_kg * GRAVITY_MPS2
        axle_x = np.array([lay.cg_to_front_m, -lay.cg_to_rear_m])
        self._axle_points = np.stack([axle_x, np.zeros(2), np.zeros(2)], axis=-1)  # chassis frame
        # explicit low-speed tyre damping must stay within what the spin integration takes
        self._damping_limit = 0.5 * p.tyres.wheel_inertia_kgm2 / (self.radius_m ** 2 * self.dt_s)
        self.controls = Controls.zeros(n)
        self.reset()

    # ----------------------------------------------------------------------------------------
    def reset(self, qpos: np.ndarray | None = None, speed_mps: np.ndarray | float = 0.0) -> None:
        """All cars at ``qpos`` (one row, or one per car; default: the start line), rolling
        forward at ``speed_mps`` with wheels turning to match."""
        n = self.n
        self.batch.reset()
        q = self.world.start_qpos if qpos is None else np.asarray(qpos, dtype=float)
        self._qpos[:] = np.broadcast_to(q, (n, self.world.model.nq))
        speed = np.broadcast_to(np.asarray(speed_mps, dtype=float), (n,))
        self._qvel[:] = 0.0
        if np.any(speed != 0.0):
            rot = np.empty((n, 9))
            for i in range(n):  # once per reset, not on the hot path
                mujoco.mju_quat2Mat(rot[i], self._qpos[i, 3:7])
            forward = rot.reshape(n, 3, 3)[:, :, 0]
            self._qvel[:, 0:3] = forward * speed[:, None]
            self._qvel[:, self.spin_dof] = speed[:, None] / self.radius_m
        self._xfrc[:] = 0.0
        self._qfrc[:] = 0.0
        self.pt_state = PowertrainState.initial(n)
        self.steer_rad = np.zeros(n)
        self.defl_x = np.zeros((n, 4))
        self.defl_y = np.zeros((n, 4))
        self.kappa = np.zeros((n, 4))
        self.alpha = np.zeros((n, 4))
        self.fx = np.zeros((n, 4))
        self.fy = np.zeros((n, 4))
        self.fz = np.zeros((n, 4))
        self.patch = np.zeros((n, 4, 3))
        self.engine_rpm = np.zeros(n)
        self.valid = np.ones(n, dtype=bool)
        self.active = np.arange(n)
        self.batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)

    def set_controls(self, controls: Controls) -> None:
        controls.validate()
        if controls.steer_rad.shape != (self.n,):
            raise ValueError(f"controls for {controls.steer_rad.shape} cars, batch has {self.n}")
        self.controls = controls

    # ----------------------------------------------------------------------------------------
    def _chassis_frame(self):
        rot = self._xmat[:, self.chassis].reshape(self.n, 3, 3)
        cv = self._cvel[:, self.chassis]
        com = self._com[:, self.chassis]
        pos = self._xpos[:, self.chassis]
        v_world = cv[:, 3:] + _cross(cv[:, :3], pos - com)
        v_body = np.einsum("nji,nj->ni", rot, v_world)
        w_body = np.einsum("nji,nj->ni", rot, cv[:, :3])
        return rot, pos, v_world, v_body, w_body

    def _apply_forces(self) -> None:
        n, dt = self.n, self.dt_s
        p = self.world.params
        rot, pos, _, v_body, _ = self._chassis_frame()
        vx = v_body[:, 0]

        # contact patches on the terrain
        centre = self._xpos[:, self.wheels]
        upright = self._xmat[:, self.uprights].reshape(n, 4, 3, 3)
        axle = upright[..., :, 1]
        ground_z, normal, edge = self.world.heightfield.surface_at(centre[..., 0], centre[..., 1])
        height = (centre[..., 2] - ground_z) * normal[..., 2]
        patch = centre - normal * height[..., None]
        e_x = _unit(_cross(axle, normal))
        e_y = _cross(normal, e_x)
        cv = self._cvel[:, self.uprights]
        com = self._com[:, self.chassis][:, None, :]
        v_patch = cv[..., 3:] + _cross(cv[..., :3], patch - com)
        vx_t = np.einsum("nwk,nwk->nw", v_patch, e_x)
        vy_t = np.einsum("nwk,nwk->nw", v_patch, e_y)

        # suspension and normal load
        travel = self._qpos[:, self.slide_qpos]
        travel_v = self._qvel[:, self.slide_dof]
        spring = self.suspension.force(travel, travel_v)
        touching = np.clip((self.radius_m + CONTACT_RAMP_M - height) / CONTACT_RAMP_M, 0.0, 1.0)
        fz = np.maximum(spring + self.unsprung_weight_n * normal[..., 2], 0.0) * touching

        mu_surface = self.world.track.mu_track + (
            self.world.track.mu_offtrack - self.world.track.mu_track) * np.clip(
            edge / SURFACE_BLEND_M + 0.5, 0.0, 1.0)
        omega = self._qvel[:, self.spin_dof]
        radius = np.minimum(height, self.radius_m)
        out = tyre_step(self.tyre, fz, vx_t, vy_t, omega, radius, mu_surface, self.defl_x,
                        self.defl_y, dt, self._damping_limit)
        self.defl_x, self.defl_y = out.deflection_x_m, out.deflection_y_m
        self.kappa, self.alpha, self.fx, self.fy, self.fz = out.kappa, out.alpha, out.fx_n, out.fy_n, fz
        self.patch = patch
        force = out.fx_n[..., None] * e_x + out.fy_n[..., None] * e_y
        self._xfrc[:, self.wheels, :3] = force
        self._xfrc[:, self.wheels, 3:] = _cross(patch - self._xipos[:, self.wheels], force)

        # aero: drag through the centre of gravity, lift at the axles
        drag, lift_f, lift_r = aero_forces(p.aero, vx)
        up = rot[:, :, 2]
        axle_world = np.einsum("nij,aj->nai", rot, self._axle_points)
        lift = np.stack([lift_f, lift_r], axis=-1)[..., None] * up[:, None, :]
        arm = axle_world + pos[:, None, :] - self._xipos[:, self.chassis][:, None, :]
        self._xfrc[:, self.chassis, :3] = rot[:, :, 0] * drag[:, None] + lift.sum(axis=1)
        self._xfrc[:, self.chassis, 3:] = _cross(arm, lift).sum(axis=1)

        # steering, drive and brakes
        c = self.controls
        self.steer_rad = rate_limited(p.steering, self.steer_rad, c.steer_rad, dt)
        self._ctrl[:, self.steer_act] = wheel_angles(p.steering, self.steer_rad,
                                                     p.chassis.wheelbase_m, p.chassis.track_front_m)
        rear_slip = self.kappa[:, 2:].max(axis=1)
        traction = np.clip(1.0 - (rear_slip - p.brakes.abs_slip) / TRACTION_SLIP_BAND, 0.0, 1.0)
        self.pt_state, drive = self.powertrain.step(self.pt_state, c.throttle, omega[:, 2:], vx, dt,
                                                    torque_scale=traction)
        self.engine_rpm = drive.engine_rpm
        self._qfrc[:, self.spin_dof[2:]] = drive.wheel_torque_nm
        self._qfrc[:, self.slide_dof] = -spring
        self._armature[:, self.spin_dof[2:]] = self.base_armature + \
            self.powertrain.reflected_inertia_kgm2(self.pt_state.gear, drive.coupled)[:, None]
        self._frictionloss[:, self.spin_dof] = brake_torque(p.brakes, c.brake, self.kappa, vx)

    def step(self, nstep: int | None = None) -> None:
        """Advance every valid car by ``nstep`` physics steps (default: one control period)."""
        nstep = self.world.config.control_period_steps if nstep is None else nstep
        ids = None if self.active.size == self.n else self.active
        if self.active.size == 0:
            return
        for _ in range(nstep):
            self._apply_forces()
            self.batch.step(ids=ids, stage=mujoco.mjtStage.mjSTAGE_VEL)
        self._check_divergence()

    def _check_divergence(self) -> None:
        cfg = self.world.config
        speed = np.linalg.norm(self._qvel[:, :3], axis=1)
        up_z = self._xmat[:, self.chassis, 8]
        bad = (~np.all(np.isfinite(self._qpos), axis=1) | ~np.all(np.isfinite(self._qvel), axis=1)
               | (speed > cfg.max_speed_mps) | (up_z < np.cos(cfg.max_tilt_rad)))
        bad &= self.valid
        if np.any(bad):
            self.valid &= ~bad
            self.active = np.flatnonzero(self.valid)
            # park a diverged car where it started so its numbers stay finite for the others' logs
            self._qpos[bad] = self.world.start_qpos
            self._qvel[bad] = 0.0

    # ----------------------------------------------------------------------------------------
    def state(self) -> CarState:
        rot, pos, v_world, v_body, w_body = self._chassis_frame()
        quat = self._qpos[:, 3:7].copy()
        # z-y-x Euler angles from the rotation matrix
        yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
        pitch = -np.arcsin(np.clip(rot[:, 2, 0], -1.0, 1.0))
        roll = np.arctan2(rot[:, 2, 1], rot[:, 2, 2])
        return CarState(
            t=self._time.copy().reshape(self.n), x=pos[:, 0].copy(), y=pos[:, 1].copy(),
            z=pos[:, 2].copy(), roll=roll, pitch=pitch, yaw=yaw, vx=v_body[:, 0],
            vy=v_body[:, 1], yaw_rate=w_body[:, 2], speed=np.linalg.norm(v_world, axis=1),
            quat=quat, gear=self.pt_state.gear.copy(), engine_rpm=self.engine_rpm.copy(),
            steer=self.steer_rad.copy(), wheel_load_n=self.fz.copy(), kappa=self.kappa.copy(),
            alpha=self.alpha.copy(), fx_n=self.fx.copy(), fy_n=self.fy.copy(),
            patch_xy=self.patch[..., :2].copy(), omega_radps=self._qvel[:, self.spin_dof].copy(),
            valid=self.valid.copy())
