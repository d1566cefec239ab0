"""Stepping N cars on mujoco.batch.Batch, with tyres, suspension, powertrain, brakes and aero.

Each physics step one call of the compiled kernel (sim.kernel) reads the batch's kinematics,
computes every wheel's contact patch on the terrain, its normal load, slip and Magic Formula
force, the suspension and aero forces and the drive and brake torques, for every car, and writes
them back as applied forces before MuJoCo steps. The maths is that of the numpy functions in
vehicles/ (the reference the kernel is tested against); nothing loops over cars or wheels in
Python. One car is a batch of one.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np

from sim import kernel
from sim.world import World
from vehicles.mjcf import CORNERS, GRAVITY_MPS2
from vehicles.powertrain import Powertrain, PowertrainState
from vehicles.suspension import SuspensionModel
from vehicles.tyre import TyreModel

_STAGE_VEL = mujoco.mjtStage.mjSTAGE_VEL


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

    def validate(self) -> None:
        """Every field has one row per car, of the shape its docstring gives."""
        n = self.t.shape[0]
        trailing = {"quat": (4,), "patch_xy": (4, 2)}
        for name in ("wheel_load_n", "kappa", "alpha", "fx_n", "fy_n", "omega_radps"):
            trailing[name] = (4,)
        for name, value in vars(self).items():
            if value.shape != (n, *trailing.get(name, ())):
                raise ValueError(f"car state: {name} has shape {value.shape} for {n} cars")


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _state_column(state: np.ndarray, view: np.ndarray) -> int:
    """Column of the batch's state rows at which a bound state field (a view of them) starts."""
    offset = view.__array_interface__["data"][0] - state.__array_interface__["data"][0]
    if state.ndim != 2 or not state.flags.c_contiguous or offset % state.itemsize:
        raise RuntimeError("mujoco.batch state rows are not laid out as the kernel expects")
    return offset // state.itemsize


class _CarField:
    """A field of ``Cars._car`` (the kernel's per-car records) as an attribute: a live [cars, ...]
    view; assigning writes into the records, so the kernel sees it."""

    def __init__(self, field: str) -> None:
        self.field = field

    def __get__(self, cars: Cars | None, owner=None):
        return self if cars is None else cars._car[self.field]

    def __set__(self, cars: Cars, value) -> None:
        cars._car[self.field] = value


class Cars:
    """N copies of a world's vehicle, stepped together (MuJoCo threads, compiled vehicle maths)."""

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

        # the kernel's inputs, bound once: it reads and writes these arrays in place every step
        state = b.state
        self._constants = kernel.pack_constants(
            p, self.tyre, self.suspension, self.powertrain, world.heightfield,
            mu_track=world.track.mu_track, mu_offtrack=world.track.mu_offtrack, dt_s=self.dt_s,
            radius_m=self.radius_m, unsprung_weight_n=self.unsprung_weight_n, axle_x_m=axle_x,
            damping_limit_nspm=self._damping_limit, base_armature_kgm2=self.base_armature,
            ids=dict(chassis=self.chassis, wheels=self.wheels, uprights=self.uprights,
                     slide_qpos=self.slide_qpos, slide_dof=self.slide_dof, spin_dof=self.spin_dof,
                     steer_act=self.steer_act),
            state_cols={f"{name}_col": _state_column(state, view) for name, view in (
                ("qpos", self._qpos), ("qvel", self._qvel), ("ctrl", self._ctrl),
                ("qfrc", self._qfrc), ("xfrc", self._xfrc))})
        self._car = np.zeros(n, kernel.CAR_DTYPE)  # per-car kernel state; attributes are views
        heights, edges = kernel.ground_arrays(world.heightfield)
        pt = self.powertrain
        self._kernel_inputs = (self._constants, *map(kernel.kernel_array, (
            pt.ratios, pt.curve_rpm, pt.curve_nm)), heights, edges, state, self._xpos, self._xmat,
            self._xipos, self._cvel, self._com)
        self._kernel_outputs = (self._car, self._armature, self._frictionloss)
        cfg = world.config
        self._divergence_inputs = (state, _state_column(state, self._qpos), m.nq,
                                   _state_column(state, self._qvel), m.nv, self._xmat, self.chassis,
                                   cfg.max_speed_mps, np.cos(cfg.max_tilt_rad), b.warning)
        self._bad = np.zeros(n, dtype=bool)
        self.controls = Controls.zeros(n)
        self.reset()

    # per-car state the kernel carries: live views of its records, assignments write in place
    steer_rad = _CarField("steer_rad")
    defl_x = _CarField("defl_x_m")
    defl_y = _CarField("defl_y_m")
    kappa = _CarField("kappa")
    alpha = _CarField("alpha")
    fx = _CarField("fx_n")
    fy = _CarField("fy_n")
    fz = _CarField("fz_n")
    patch = _CarField("patch_m")
    engine_rpm = _CarField("engine_rpm")

    @property
    def pt_state(self) -> PowertrainState:
        return PowertrainState(gear=self._car["gear"], shift_timer_s=self._car["shift_timer_s"])

    @pt_state.setter
    def pt_state(self, value: PowertrainState) -> None:
        value.validate()
        # the kernel indexes the gear ratios by gear without a bounds check
        if np.any(value.gear > self.powertrain.n_gears):
            raise ValueError(f"powertrain state: gear above {self.powertrain.n_gears}")
        self._car["gear"] = value.gear
        self._car["shift_timer_s"] = value.shift_timer_s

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
        self._car[:] = np.zeros((), kernel.CAR_DTYPE)
        self.pt_state = PowertrainState.initial(n)
        self.valid = np.ones(n, dtype=bool)
        self.active = np.arange(n, dtype=np.int32)
        self._resets = np.zeros(n, dtype=np.int64)  # MuJoCo's bad-state resets seen so far
        self._steps = np.zeros(n, dtype=np.int64)  # physics steps each car has run
        self.batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
        # until the first step computes them, the patches lie under the wheel centres (so track
        # limits hold from the first sample)
        self.patch[:] = self._xpos[:, self.wheels]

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

    def _kernel_args(self) -> tuple:
        """The kernel's arguments for the current controls (once per ``step`` call)."""
        c = self.controls
        inputs = tuple(map(kernel.kernel_array, (c.steer_rad, c.throttle, c.brake)))
        # the kernel reads one value per car without a bounds check
        if any(a.shape != (self.n,) for a in inputs):
            raise ValueError(f"controls need one value per car ({self.n})")
        return self._kernel_inputs + inputs + self._kernel_outputs

    def _apply_forces(self) -> None:
        """One physics step's applied forces, steer controls, armature and brake friction."""
        kernel.apply_forces(*self._kernel_args())

    def step(self, nstep: int | None = None) -> None:
        """Advance every valid car by ``nstep`` physics steps (default: one control period)."""
        nstep = self.world.config.control_period_steps if nstep is None else nstep
        if self.active.size == 0:
            return
        ids = None if self.active.size == self.n else self.active
        args = self._kernel_args()
        apply_forces, batch_step = kernel.apply_forces, self.batch.step
        for _ in range(nstep):
            apply_forces(*args)
            batch_step(ids=ids, stage=_STAGE_VEL)
        # the cars' own clock: MuJoCo restarts the time of a simulation it resets for a bad state
        self._steps[self.active] += nstep
        self._check_divergence()

    def _check_divergence(self) -> None:
        if kernel.find_diverged(*self._divergence_inputs, self._resets, self.valid, self._bad):
            bad = self._bad
            self.valid &= ~bad
            self.active = np.flatnonzero(self.valid).astype(np.int32)
            # park a diverged car where it started so its numbers stay finite for the others' logs
            self._qpos[bad] = self.world.start_qpos
            self._qvel[bad] = 0.0
            self.batch.forward(ids=np.flatnonzero(bad).astype(np.int32), stage=_STAGE_VEL)

    # ----------------------------------------------------------------------------------------
    def state(self) -> CarState:
        rot, pos, v_world, v_body, w_body = self._chassis_frame()
        quat = self._qpos[:, 3:7].copy()
        # z-y-x Euler angles from the rotation matrix
        yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
        pitch = -np.arcsin(np.clip(rot[:, 2, 0], -1.0, 1.0))
        roll = np.arctan2(rot[:, 2, 1], rot[:, 2, 2])
        return CarState(
            t=self._steps * self.dt_s, x=pos[:, 0].copy(), y=pos[:, 1].copy(),
            z=pos[:, 2].copy(), roll=roll, pitch=pitch, yaw=yaw, vx=v_body[:, 0],
            vy=v_body[:, 1], yaw_rate=w_body[:, 2], speed=np.linalg.norm(v_world, axis=1),
            quat=quat, gear=self.pt_state.gear.copy(), engine_rpm=self.engine_rpm.copy(),
            steer=self.steer_rad.copy(), wheel_load_n=self.fz.copy(), kappa=self.kappa.copy(),
            alpha=self.alpha.copy(), fx_n=self.fx.copy(), fy_n=self.fy.copy(),
            patch_xy=self.patch[..., :2].copy(), omega_radps=self._qvel[:, self.spin_dof].copy(),
            valid=self.valid.copy())
