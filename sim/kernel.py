"""sim.cars' per-physics-step vehicle maths, compiled: patches, loads, tyres, aero, drive, brakes.

One call of ``apply_forces`` reads a ``mujoco.batch.Batch``'s kinematics for every car, runs the
same maths as the pure numpy functions of ``vehicles/`` (tyre, suspension, powertrain, brakes,
aero, steering) and ``tracks.heightfield`` (the surface under a wheel), operation for operation
in the same order, and writes the applied forces, controls and per-car model fields in place.
Those numpy functions stay the documented reference; tests/sim/test_kernel_equivalence.py holds
the two to each other (they differ in the last bit where libm's and numpy's sin, atan, exp and
tanh do). The loops over cars and wheels run here, in compiled code, because numpy's per-call
overhead on [cars, 4] arrays cost about 35 times a MuJoCo step for one car.

Everything that does not change between steps travels in one record (``CONSTANTS_DTYPE``, made
by ``pack_constants``) and everything a car carries from step to step in one record per car
(``CAR_DTYPE``): numba's call overhead grows by ~75 ns with each array argument."""

from __future__ import annotations

import math

import mujoco
import numba
import numpy as np

from tracks.heightfield import FlatGround, Heightfield
from vehicles import brakes as brakes_ref
from vehicles import powertrain as powertrain_ref
from vehicles import tyre as tyre_ref
from vehicles.params import VehicleParams
from vehicles.powertrain import Powertrain
from vehicles.suspension import SuspensionModel
from vehicles.tyre import TyreModel

# The tyre counts as touching while its centre is within this of a radius above the ground
# (MuJoCo's contact carries it from penetration on; the ramp keeps the load continuous).
CONTACT_RAMP_M = 0.01
SURFACE_BLEND_M = 0.3  # friction blends from track to grass over this much of the edge
TRACTION_SLIP_BAND = 0.05

# error_model="numpy": a division by zero gives inf/nan as in numpy instead of raising (and
# skips the check). No fastmath: the kernel must round as the numpy reference does.
_JIT = dict(cache=True, error_model="numpy")

# What the kernel needs that does not change between steps. The constants of vehicles/*.py
# travel here too rather than as globals: numba freezes globals into the cached machine code
# and checks only this file for staleness, so a constant changed there would not reach it.
CONSTANTS_DTYPE = np.dtype([
    # MuJoCo model: body, joint, dof and actuator ids (corners FL FR RL RR)
    ("chassis", "i8"), ("wheels", "i8", (4,)), ("uprights", "i8", (4,)),
    ("slide_qpos", "i8", (4,)), ("slide_dof", "i8", (4,)), ("spin_dof", "i8", (4,)),
    ("steer_act", "i8", (2,)),
    # columns of qpos, qvel, ctrl, qfrc_applied and xfrc_applied in the batch's state rows
    ("qpos_col", "i8"), ("qvel_col", "i8"), ("ctrl_col", "i8"), ("qfrc_col", "i8"),
    ("xfrc_col", "i8"),
    ("dt_s", "f8"),
    # corners
    ("radius_m", "f8", (4,)), ("unsprung_weight_n", "f8", (4,)),
    ("damping_limit_nspm", "f8", (4,)), ("axle_x_m", "f8", (2,)),
    # suspension
    ("static_load_n", "f8", (4,)), ("spring_npm", "f8", (4,)), ("damper_nspm", "f8", (4,)),
    ("antiroll_npm", "f8", (2,)), ("travel_m", "f8"), ("bump_stop_npm", "f8"),
    # tyres
    ("bx", "f8"), ("cx", "f8"), ("ex", "f8"), ("by", "f8"), ("cy", "f8"), ("ey", "f8"),
    ("mu_x", "f8"), ("mu_y", "f8"), ("kappa_peak", "f8"), ("alpha_peak", "f8"),
    ("nominal_load_n", "f8"), ("load_sensitivity", "f8"), ("relaxation_length_m", "f8"),
    ("rolling_resistance", "f8"), ("low_speed_mps", "f8"), ("rolling_resistance_speed_mps", "f8"),
    # surface friction
    ("mu_track", "f8"), ("mu_offtrack", "f8"),
    # aero: half_rho_area_m2 is 0.5 * density * frontal area, in that order
    ("half_rho_area", "f8"), ("drag_coefficient", "f8"), ("lift_coefficient", "f8"),
    ("front_lift_fraction", "f8"),
    # steering
    ("max_steer_rad", "f8"), ("steer_rate_radps", "f8"), ("ackermann", "f8"),
    ("wheelbase_m", "f8"), ("track_front_m", "f8"),
    # brakes
    ("brake_max_torque_nm", "f8"), ("brake_share", "f8", (4,)), ("abs_slip", "f8"),
    ("abs_release_slip", "f8"), ("abs_min_speed_mps", "f8"),
    # engine, converter, gearbox, differential
    ("idle_rpm", "f8"), ("rev_limit_rpm", "f8"), ("engine_drag_nm", "f8"),
    ("engine_inertia_kgm2", "f8"), ("final_drive", "f8"), ("upshift_rpm", "f8"),
    ("downshift_rpm", "f8"), ("shift_time_s", "f8"), ("efficiency", "f8"), ("lsd_locking", "f8"),
    ("top_speed_mps", "f8"), ("n_gears", "i8"), ("base_armature_kgm2", "f8", (2,)),
    ("rpm_per_radps", "f8"), ("stall_rpm", "f8"), ("stall_torque_ratio", "f8"),
    ("rev_limit_band_rpm", "f8"), ("speed_limit_band_mps", "f8"), ("lsd_preload_nm", "f8"),
    ("lsd_gain_nmsprad", "f8"),
    ("kickdown_pedal", "f8"),
    ("gear_hold_s", "f8"),
    ("kickdown_rpm_fraction", "f8"),
    ("upshift_floor", "f8"),
    ("lift_pedal", "f8"),
    ("braking_pedal", "f8"),
    # ground: flat (z = 0, normal up) or the height field's grid; edge distance where no grid
    ("flat", "i8"), ("x0_m", "f8"), ("y0_m", "f8"), ("cell_m", "f8"), ("edge_default_m", "f8"),
])

# What each car carries from one step to the next, and the step's results that the simulation
# reports (sim.cars exposes the fields as views).
CAR_DTYPE = np.dtype([
    ("steer_rad", "f8"), ("defl_x_m", "f8", (4,)), ("defl_y_m", "f8", (4,)),
    ("kappa", "f8", (4,)), ("alpha", "f8", (4,)), ("fx_n", "f8", (4,)), ("fy_n", "f8", (4,)),
    ("fz_n", "f8", (4,)), ("patch_m", "f8", (4, 3)), ("engine_rpm", "f8"), ("gear", "i8"),
    ("shift_timer_s", "f8"),
])


def kernel_array(values) -> np.ndarray:
    """``values`` as the kernel takes arrays: float64, C-contiguous, writeable. Numba compiles
    (and caches) one version per dtype, layout and writeability it meets, ~4 s each."""
    a = np.asarray(values)
    if a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.float64)


def ground_arrays(ground: Heightfield | FlatGround) -> tuple[np.ndarray, np.ndarray]:
    """(heights, edge distances) grids the kernel reads; a (0, 0) edge grid means none."""
    if isinstance(ground, FlatGround):
        return np.zeros((2, 2)), np.zeros((0, 0))
    if not isinstance(ground, Heightfield):
        raise TypeError(f"the kernel knows Heightfield and FlatGround, not {type(ground).__name__}")
    ground.validate()  # the kernel indexes the grids without bounds checks
    edge = np.zeros((0, 0)) if ground.edge_distance_m is None else ground.edge_distance_m
    if edge.size and edge.shape != ground.heights_m.shape:
        raise ValueError("heightfield: edge distances need one value per height node")
    return kernel_array(ground.heights_m), kernel_array(edge)


def ground_fields(ground: Heightfield | FlatGround) -> dict[str, float]:
    """The record's ground fields, in the order ``surface_at`` takes them."""
    if isinstance(ground, FlatGround):
        return dict(flat=1, x0_m=0.0, y0_m=0.0, cell_m=1.0, edge_default_m=-np.inf)
    # without an edge field Heightfield.surface_at says +inf (off track everywhere)
    return dict(flat=0, x0_m=ground.x0_m, y0_m=ground.y0_m, cell_m=ground.cell_m,
                edge_default_m=np.inf)


def pack_constants(params: VehicleParams, tyre: TyreModel, suspension: SuspensionModel,
                   powertrain: Powertrain, ground: Heightfield | FlatGround, *, mu_track: float,
                   mu_offtrack: float, dt_s: float, radius_m, unsprung_weight_n, axle_x_m,
                   damping_limit_nspm, base_armature_kgm2, ids: dict[str, object],
                   state_cols: dict[str, int]) -> np.ndarray:
    """The one-element ``CONSTANTS_DTYPE`` record for a vehicle on a ground.

    Derived numbers are taken from the reference models (``tyre``, ``suspension``,
    ``powertrain``) or computed with the reference's own expressions, so they round the same.
    ``ids`` holds the MuJoCo ids (keys as the record's), ``state_cols`` the state columns.
    """
    s, a, st, b = suspension, params.aero, params.steering, params.brakes
    e, gb = powertrain.engine, powertrain.gearbox
    values = dict(
        **ids, **state_cols, dt_s=dt_s, radius_m=radius_m, unsprung_weight_n=unsprung_weight_n,
        damping_limit_nspm=damping_limit_nspm, axle_x_m=axle_x_m,
        static_load_n=s.static_load_n, spring_npm=s.spring_npm, damper_nspm=s.damper_nspm,
        antiroll_npm=s.antiroll_npm, travel_m=s.travel_m, bump_stop_npm=s.bump_stop_npm,
        **{name: getattr(tyre, name) for name in (
            "bx", "cx", "ex", "by", "cy", "ey", "mu_x", "mu_y", "kappa_peak", "alpha_peak",
            "nominal_load_n", "load_sensitivity", "relaxation_length_m", "rolling_resistance")},
        low_speed_mps=tyre_ref.LOW_SPEED_MPS,
        rolling_resistance_speed_mps=tyre_ref.ROLLING_RESISTANCE_SPEED_MPS,
        mu_track=mu_track, mu_offtrack=mu_offtrack,
        half_rho_area=0.5 * a.air_density_kgpm3 * a.frontal_area_m2,  # as aero_forces rounds it
        drag_coefficient=a.drag_coefficient, lift_coefficient=a.lift_coefficient,
        front_lift_fraction=a.front_lift_fraction,
        max_steer_rad=st.max_angle_rad, steer_rate_radps=st.rate_limit_radps,
        ackermann=st.ackermann, wheelbase_m=params.chassis.wheelbase_m,
        track_front_m=params.chassis.track_front_m,
        brake_max_torque_nm=b.max_torque_nm, abs_slip=b.abs_slip,
        brake_share=np.array([b.front_bias, b.front_bias, 1.0 - b.front_bias,
                              1.0 - b.front_bias]) / 2.0,  # as brake_torque computes it
        abs_release_slip=brakes_ref.ABS_RELEASE_SLIP,
        abs_min_speed_mps=brakes_ref.ABS_MIN_SPEED_MPS,
        idle_rpm=e.idle_rpm, rev_limit_rpm=e.rev_limit_rpm, engine_drag_nm=e.drag_torque_nm,
        engine_inertia_kgm2=e.inertia_kgm2, final_drive=gb.final_drive,
        upshift_rpm=gb.upshift_rpm, downshift_rpm=gb.downshift_rpm, shift_time_s=gb.shift_time_s,
        efficiency=gb.efficiency, lsd_locking=gb.lsd_locking,
        top_speed_mps=powertrain.top_speed_mps, n_gears=powertrain.n_gears,
        base_armature_kgm2=base_armature_kgm2,
        rpm_per_radps=powertrain_ref.RPM_PER_RADPS, stall_rpm=gb.converter_stall_rpm,
        stall_torque_ratio=gb.converter_torque_ratio,
        rev_limit_band_rpm=powertrain_ref.REV_LIMIT_BAND_RPM,
        speed_limit_band_mps=powertrain_ref.SPEED_LIMIT_BAND_MPS,
        lsd_preload_nm=gb.lsd_preload_nm,
        lsd_gain_nmsprad=powertrain_ref.LSD_GAIN_NMSPRAD,
        kickdown_pedal=powertrain_ref.KICKDOWN_PEDAL,
        gear_hold_s=powertrain_ref.GEAR_HOLD_S,
        kickdown_rpm_fraction=powertrain_ref.KICKDOWN_RPM_FRACTION,
        upshift_floor=powertrain_ref.UPSHIFT_FLOOR, lift_pedal=powertrain_ref.LIFT_PEDAL,
        braking_pedal=powertrain_ref.BRAKING_PEDAL,
        **ground_fields(ground))
    if set(values) != set(CONSTANTS_DTYPE.names):
        raise RuntimeError(f"constants left unset: {set(CONSTANTS_DTYPE.names) ^ set(values)}")
    k = np.zeros(1, CONSTANTS_DTYPE)
    for name, value in values.items():
        k[0][name] = value
    return k


# ---------------------------------------------------------------------------------------------
# scalar building blocks; numpy's maximum/minimum/clip propagate NaN, and so do these, so a
# diverging car still turns into NaN forces (and is caught) rather than into a clamped number

@numba.njit(inline="always", **_JIT)
def _max(a, b):
    return a if (a >= b or a != a) else b


@numba.njit(inline="always", **_JIT)
def _min(a, b):
    return a if (a <= b or a != a) else b


@numba.njit(inline="always", **_JIT)
def _clip(x, lo, hi):
    return _min(_max(x, lo), hi)


@numba.njit(inline="always", **_JIT)
def surface_at(heights_m, edge_m, flat, x0_m, y0_m, cell_m, edge_default_m, x_m, y_m):
    """(z, normal x, y, z, edge distance) under (x, y), as ``Heightfield.surface_at`` (or flat)."""
    if flat:
        return 0.0, 0.0, 0.0, 1.0, edge_default_m
    rows, cols = heights_m.shape
    fx = _clip((x_m - x0_m) / cell_m, 0.0, cols - 1 - 1e-9)
    fy = _clip((y_m - y0_m) / cell_m, 0.0, rows - 1 - 1e-9)
    # numpy raises on a NaN index; compiled code would read outside the grid, so a NaN position
    # looks up cell 0 (its forces are NaN all the same, through the height)
    if not fx >= 0.0:
        fx = 0.0
    if not fy >= 0.0:
        fy = 0.0
    # (the bound only bites on grids too large for the 1e-9 to register, where numpy raises)
    j, i = min(int(fx), cols - 2), min(int(fy), rows - 2)
    u, v = fx - j, fy - i
    h00, h10 = heights_m[i, j], heights_m[i, j + 1]
    h01, h11 = heights_m[i + 1, j], heights_m[i + 1, j + 1]
    # each cell is two triangles split along its (0,0)-(1,1) diagonal
    if u >= v:
        z = h00 + u * (h10 - h00) + v * (h11 - h10)
        dzdx, dzdy = (h10 - h00) / cell_m, (h11 - h10) / cell_m
    else:
        z = h00 + v * (h01 - h00) + u * (h11 - h01)
        dzdx, dzdy = (h11 - h01) / cell_m, (h01 - h00) / cell_m
    inv = 1.0 / math.sqrt(1.0 + dzdx * dzdx + dzdy * dzdy)
    if edge_m.shape[0] == 0:
        return z, -dzdx * inv, -dzdy * inv, inv, edge_default_m
    dist = ((1 - u) * (1 - v) * edge_m[i, j] + u * (1 - v) * edge_m[i, j + 1]
            + (1 - u) * v * edge_m[i + 1, j] + u * v * edge_m[i + 1, j + 1])
    return z, -dzdx * inv, -dzdy * inv, inv, dist


@numba.njit(inline="always", **_JIT)
def _magic(x, b, c, d, e):
    bx = b * x
    if e == 0.0:
        # bx - 0 * (bx - atan(bx)) is bx exactly (bx is finite: the slip is clipped), and atan
        # is a third of the tyre's cost
        return d * math.sin(c * math.atan(bx))
    return d * math.sin(c * math.atan(bx - e * (bx - math.atan(bx))))


@numba.njit(inline="always", **_JIT)
def _friction(k, fz_n, mu_surface):
    dfz = (fz_n - k.nominal_load_n) / k.nominal_load_n
    return mu_surface * _clip(1.0 - k.load_sensitivity * dfz, 0.3, 1.5)


@numba.njit(inline="always", **_JIT)
def _relax_factors(rate, dt_s):
    """(decay, phi) of ``vehicles.tyre._relax``: defl' = defl * decay - slip_speed * dt * phi.

    Both directions relax at the same rate, so the exponentials are computed once per wheel.
    """
    x = rate * dt_s
    decay = math.exp(-x)
    phi = -math.expm1(-x) / _max(x, 1e-12) if x > 1e-6 else 1.0 - 0.5 * x
    return decay, phi


@numba.njit(inline="always", **_JIT)
def tyre_step(k, fz_n, vx_mps, vy_mps, omega_radps, radius_m, mu_surface, defl_x_m, defl_y_m,
              damping_limit_nspm):
    """One wheel of ``vehicles.tyre.tyre_step``: (fx, fy, kappa, alpha, defl x, defl y)."""
    sigma = k.relaxation_length_m
    dt = k.dt_s
    speed = abs(vx_mps)
    slip_x = vx_mps - omega_radps * radius_m
    rate = speed / sigma
    decay, phi = _relax_factors(rate, dt)
    ux = defl_x_m * decay - slip_x * dt * phi
    uy = defl_y_m * decay - vy_mps * dt * phi
    limit = 1.5 * sigma
    ux = _clip(ux, -limit, limit)
    uy = _clip(uy, -limit, limit)
    kappa, alpha = ux / sigma, uy / sigma
    # TyreModel.steady_forces
    load = _max(fz_n, 0.0)
    friction = _friction(k, fz_n, mu_surface)
    scale = friction * load
    sx = kappa / k.kappa_peak
    sy = alpha / k.alpha_peak
    rho = math.sqrt(sx * sx + sy * sy)
    safe = _max(rho, 1e-9)
    fx = _magic(rho * k.kappa_peak, k.bx, k.cx, k.mu_x, k.ex) * scale * sx / safe
    fy = _magic(rho * k.alpha_peak, k.by, k.cy, k.mu_y, k.ey) * scale * sy / safe
    # low-speed damping, bounded by the grip available
    low = _clip(1.0 - speed / k.low_speed_mps, 0.0, 1.0)
    kx = k.bx * k.cx * k.mu_x * scale
    ky = k.by * k.cy * k.mu_y * scale
    cx = _min(kx / k.low_speed_mps, damping_limit_nspm)
    cy = ky / k.low_speed_mps
    cap_x = k.mu_x * friction * load
    cap_y = k.mu_y * friction * load
    fx = _clip(fx - low * cx * slip_x, -cap_x, cap_x)
    fy = _clip(fy - low * cy * vy_mps, -cap_y, cap_y)
    fx = fx - k.rolling_resistance * load * math.tanh(vx_mps / k.rolling_resistance_speed_mps)
    return fx, fy, kappa, alpha, ux, uy


@numba.njit(inline="always", **_JIT)
def wheel_angles(k, angle_rad):
    """``vehicles.steering.wheel_angles``: (left, right) road-wheel angles."""
    tan = math.tan(angle_rad)
    if abs(tan) < 1e-9:
        return angle_rad, angle_rad  # parallel at straight ahead (left = right = angle)
    radius = k.wheelbase_m / tan
    left = math.atan(k.wheelbase_m / (radius - k.track_front_m / 2))
    right = math.atan(k.wheelbase_m / (radius + k.track_front_m / 2))
    a = k.ackermann
    return angle_rad + a * (left - angle_rad), angle_rad + a * (right - angle_rad)


@numba.njit(inline="always", **_JIT)
def _interp(x, xp, fp):
    """``np.interp`` for one x, by numpy's own rule (numba's allocates an array per call)."""
    n = xp.shape[0]
    if x != x:
        return x
    if x < xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    j = 0
    while xp[j + 1] <= x:
        j += 1
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    y = slope * (x - xp[j]) + fp[j]
    if y != y:  # numpy's fallback: from the other end of the segment
        y = slope * (x - xp[j + 1]) + fp[j + 1]
        if y != y and fp[j] == fp[j + 1]:
            y = fp[j]
    return y


@numba.njit(inline="always", **_JIT)
def powertrain_step(k, ratios, curve_rpm, curve_nm, gear, shift_timer_s, throttle, omega_rl,
                    omega_rr, speed_mps, torque_scale, brake):
    """One car of ``Powertrain.step``: (gear, shift timer, torque left, right, rpm, coupled)."""
    dt = k.dt_s
    fd = k.final_drive
    wheel_radps = _max((omega_rl + omega_rr) / 2.0, 0.0)
    # Powertrain._shift
    wheel_rpm = wheel_radps * k.rpm_per_radps
    timer = _max(shift_timer_s - dt, -k.gear_hold_s)
    rpm = wheel_rpm * ratios[gear] * fd
    ready = timer <= -k.gear_hold_s or (timer <= 0.0 and rpm > 0.97 * k.rev_limit_rpm)
    pedal = _clip(throttle, 0.0, 1.0)
    braking = _clip(brake, 0.0, 1.0) > k.braking_pedal
    up_rpm = k.upshift_rpm * (k.upshift_floor + (1.0 - k.upshift_floor) * pedal)
    down_rpm = k.downshift_rpm * (0.4 + 0.6 * pedal)
    may_up = not (braking or pedal < k.lift_pedal) or rpm > 0.97 * k.rev_limit_rpm
    up = ready and may_up and rpm > up_rpm and gear < k.n_gears
    lower = max(gear - 1, 1)
    rpm_lower = wheel_rpm * ratios[lower] * fd
    lugging = rpm < down_rpm and rpm_lower < 0.92 * up_rpm
    kickdown = pedal > k.kickdown_pedal and rpm_lower < k.kickdown_rpm_fraction * up_rpm
    exit_rpm = k.kickdown_rpm_fraction * k.upshift_rpm
    braking_down = braking and timer <= 0.0 and rpm_lower < exit_rpm
    down = not up and gear > 1 and ((ready and (lugging or kickdown)) or braking_down)
    if up:
        gear += 1
    if down:
        gear -= 1
    if up or down:
        timer = k.shift_time_s
    # engine, converter, limiters
    ratio = ratios[gear] * fd
    locked_rpm = wheel_radps * ratio * k.rpm_per_radps
    stall_rpm = k.idle_rpm + (k.stall_rpm - k.idle_rpm) * pedal
    coupled = 1.0 if locked_rpm >= stall_rpm else 0.0
    rpm = _max(locked_rpm, stall_rpm)
    converter = 1.0 + (k.stall_torque_ratio - 1.0) * _clip(1.0 - locked_rpm / stall_rpm, 0.0, 1.0)
    limiter = _clip((k.rev_limit_rpm - rpm) / k.rev_limit_band_rpm, 0.0, 1.0)
    limiter = limiter * _clip((k.top_speed_mps - speed_mps) / k.speed_limit_band_mps, 0.0, 1.0)
    full = _interp(rpm, curve_rpm, curve_nm)
    drive = full * pedal * limiter * torque_scale
    drag = k.engine_drag_nm * (1.0 - pedal) * coupled * (1.0 if rpm > k.idle_rpm else 0.0)
    engine_torque = 0.0 if timer > 0.0 else drive - drag
    total = engine_torque * converter * ratio * (k.efficiency if engine_torque > 0 else 1.0)
    # rolling backwards the converter at stall drives forward (vehicles.powertrain)
    bound = k.lsd_locking * 0.5 * abs(total) + k.lsd_preload_nm
    lock = _clip(k.lsd_gain_nmsprad * 0.5 * (omega_rl - omega_rr), -bound, bound)
    return gear, timer, 0.5 * total - lock, 0.5 * total + lock, rpm, coupled


# ---------------------------------------------------------------------------------------------

@numba.njit(**_JIT)
def apply_forces(constants, ratios, curve_rpm, curve_nm, heights_m, edge_m, state, xpos, xmat,
                 xipos, cvel, com, steer_cmd_rad, throttle, brake, car, armature, frictionloss):
    """One physics step of vehicle maths for every car of a batch, written in place.

    Args:
      constants: the one-element ``CONSTANTS_DTYPE`` record.
      ratios: gear ratios indexed by 1-based gear (``Powertrain.ratios``).
      curve_rpm, curve_nm: the engine's full-load curve.
      heights_m, edge_m: the ground's grids (``ground_arrays``).
      state: the batch's state rows (qpos, qvel, ctrl, qfrc_applied, xfrc_applied are read and
        written at the record's columns).
      xpos, xmat, xipos, cvel, com: the batch's bound kinematics (subtree_com for ``com``).
      steer_cmd_rad, throttle, brake: [cars] driver inputs.
      car: [cars] ``CAR_DTYPE`` records, advanced by one step.
      armature, frictionloss: the batch's per-car dof_armature and dof_frictionloss.
    """
    k = constants[0]
    dt = k.dt_s
    ch = k.chassis
    qpos, qvel, ctrl, qfrc = k.qpos_col, k.qvel_col, k.ctrl_col, k.qfrc_col
    # scalars and direct indexing only: an array view in this loop costs a reference count
    for i in range(car.shape[0]):
        c = car[i]
        # chassis frame: world velocity of the chassis origin, and its forward component
        r0, r3, r6 = xmat[i, ch, 0], xmat[i, ch, 3], xmat[i, ch, 6]  # body x axis
        r2, r5, r8 = xmat[i, ch, 2], xmat[i, ch, 5], xmat[i, ch, 8]  # body z axis
        wx, wy, wz = cvel[i, ch, 0], cvel[i, ch, 1], cvel[i, ch, 2]
        cmx, cmy, cmz = com[i, ch, 0], com[i, ch, 1], com[i, ch, 2]
        px, py, pz = xpos[i, ch, 0], xpos[i, ch, 1], xpos[i, ch, 2]
        rx, ry, rz = px - cmx, py - cmy, pz - cmz
        vwx = cvel[i, ch, 3] + (wy * rz - wz * ry)
        vwy = cvel[i, ch, 4] + (wz * rx - wx * rz)
        vwz = cvel[i, ch, 5] + (wx * ry - wy * rx)
        vx = r0 * vwx + r3 * vwy + r6 * vwz

        # wheels: contact patch, suspension and load, tyre forces, brakes
        for w in range(4):
            body, upright = k.wheels[w], k.uprights[w]
            ox, oy, oz = xpos[i, body, 0], xpos[i, body, 1], xpos[i, body, 2]
            # the upright's y axis: the axle
            ax, ay, az = xmat[i, upright, 1], xmat[i, upright, 4], xmat[i, upright, 7]
            ground_z, nx, ny, nz, edge = surface_at(heights_m, edge_m, k.flat, k.x0_m, k.y0_m,
                                                    k.cell_m, k.edge_default_m, ox, oy)
            height = (oz - ground_z) * nz
            qx, qy, qz = ox - nx * height, oy - ny * height, oz - nz * height
            # tyre frame on the ground: e_x = unit(axle x normal), e_y = normal x e_x
            ex, ey, ez = ay * nz - az * ny, az * nx - ax * nz, ax * ny - ay * nx
            norm = math.sqrt(ex * ex + ey * ey + ez * ez)
            ex, ey, ez = ex / norm, ey / norm, ez / norm
            lx, ly, lz = ny * ez - nz * ey, nz * ex - nx * ez, nx * ey - ny * ex
            # velocity of the patch point moving with the upright
            uwx, uwy, uwz = cvel[i, upright, 0], cvel[i, upright, 1], cvel[i, upright, 2]
            dx, dy, dz = qx - cmx, qy - cmy, qz - cmz
            vpx = cvel[i, upright, 3] + (uwy * dz - uwz * dy)
            vpy = cvel[i, upright, 4] + (uwz * dx - uwx * dz)
            vpz = cvel[i, upright, 5] + (uwx * dy - uwy * dx)
            vx_t = vpx * ex + vpy * ey + vpz * ez
            vy_t = vpx * lx + vpy * ly + vpz * lz

            # SuspensionModel.force: spring, damper, anti-roll bar (left minus right), bump stop
            travel = state[i, qpos + k.slide_qpos[w]]
            travel_l = state[i, qpos + k.slide_qpos[w & 2]]
            travel_r = state[i, qpos + k.slide_qpos[w | 1]]
            bar = k.antiroll_npm[w >> 1] * (travel_l - travel_r) * (1.0 if w % 2 == 0 else -1.0)
            beyond = abs(travel) - k.travel_m
            sign = 1.0 if travel > 0.0 else (-1.0 if travel < 0.0 else travel)  # np.sign
            stop = k.bump_stop_npm * _max(beyond, 0.0) * sign
            spring = (k.static_load_n[w] + k.spring_npm[w] * travel
                      + k.damper_nspm[w] * state[i, qvel + k.slide_dof[w]] + bar + stop)
            touching = _clip((k.radius_m[w] + CONTACT_RAMP_M - height) / CONTACT_RAMP_M, 0.0, 1.0)
            fz = _max(spring + k.unsprung_weight_n[w] * nz, 0.0) * touching

            mu_surface = k.mu_track + (k.mu_offtrack - k.mu_track) * _clip(
                edge / SURFACE_BLEND_M + 0.5, 0.0, 1.0)
            omega = state[i, qvel + k.spin_dof[w]]
            radius = _min(height, k.radius_m[w])
            fx, fy, kappa, alpha, ux, uy = tyre_step(k, fz, vx_t, vy_t, omega, radius, mu_surface,
                                                      c.defl_x_m[w], c.defl_y_m[w],
                                                      k.damping_limit_nspm[w])
            c.defl_x_m[w], c.defl_y_m[w] = ux, uy
            c.kappa[w], c.alpha[w], c.fx_n[w], c.fy_n[w], c.fz_n[w] = kappa, alpha, fx, fy, fz
            c.patch_m[w, 0], c.patch_m[w, 1], c.patch_m[w, 2] = qx, qy, qz
            # the tyre force at the patch, as a force and torque about the wheel's centre of mass
            force_x = fx * ex + fy * lx
            force_y = fx * ey + fy * ly
            force_z = fx * ez + fy * lz
            f = k.xfrc_col + 6 * body
            bx, by, bz = qx - xipos[i, body, 0], qy - xipos[i, body, 1], qz - xipos[i, body, 2]
            state[i, f], state[i, f + 1], state[i, f + 2] = force_x, force_y, force_z
            state[i, f + 3] = by * force_z - bz * force_y
            state[i, f + 4] = bz * force_x - bx * force_z
            state[i, f + 5] = bx * force_y - by * force_x
            state[i, qfrc + k.slide_dof[w]] = -spring

            # vehicles.brakes.brake_torque: pedal split, anti-lock release above walking pace
            demand = k.brake_max_torque_nm * _clip(brake[i], 0.0, 1.0) * k.brake_share[w]
            excess = _max(-kappa - k.abs_slip, 0.0)
            release = _clip(1.0 - excess / k.abs_release_slip, 0.0, 1.0)
            frictionloss[i, k.spin_dof[w]] = demand * (release if vx > k.abs_min_speed_mps else 1.0)

        # aero (vehicles.aero.aero_forces): drag through the centre of gravity, lift at the axles
        q = k.half_rho_area * vx * abs(vx)
        drag = -k.drag_coefficient * q
        lift = k.lift_coefficient * abs(q)
        lift_f, lift_r = lift * k.front_lift_fraction, lift * (1.0 - k.front_lift_fraction)
        f = k.xfrc_col + 6 * ch
        state[i, f] = r0 * drag + (lift_f * r2 + lift_r * r2)
        state[i, f + 1] = r3 * drag + (lift_f * r5 + lift_r * r5)
        state[i, f + 2] = r6 * drag + (lift_f * r8 + lift_r * r8)
        gx, gy, gz = xipos[i, ch, 0], xipos[i, ch, 1], xipos[i, ch, 2]
        torque_x = 0.0
        torque_y = 0.0
        torque_z = 0.0
        for axle in range(2):
            ax_m = k.axle_x_m[axle]
            lf = lift_f if axle == 0 else lift_r
            mx, my, mz = r0 * ax_m + px - gx, r3 * ax_m + py - gy, r6 * ax_m + pz - gz
            lvx, lvy, lvz = lf * r2, lf * r5, lf * r8
            torque_x += my * lvz - mz * lvy
            torque_y += mz * lvx - mx * lvz
            torque_z += mx * lvy - my * lvx
        state[i, f + 3], state[i, f + 4], state[i, f + 5] = torque_x, torque_y, torque_z

        # steering (vehicles.steering): rate limit, then Ackermann angles to the steer actuators
        target = _clip(steer_cmd_rad[i], -k.max_steer_rad, k.max_steer_rad)
        step = k.steer_rate_radps * dt
        c.steer_rad = c.steer_rad + _clip(target - c.steer_rad, -step, step)
        left, right = wheel_angles(k, c.steer_rad)
        state[i, ctrl + k.steer_act[0]] = left
        state[i, ctrl + k.steer_act[1]] = right

        # drive: traction control cuts engine torque past the anti-lock slip on the rear tyres
        rear_slip = _max(c.kappa[2], c.kappa[3])
        traction = _clip(1.0 - (rear_slip - k.abs_slip) / TRACTION_SLIP_BAND, 0.0, 1.0)
        gear, timer, torque_l, torque_r, rpm, coupled = powertrain_step(
            k, ratios, curve_rpm, curve_nm, c.gear, c.shift_timer_s, throttle[i],
            state[i, qvel + k.spin_dof[2]], state[i, qvel + k.spin_dof[3]], vx, traction,
            brake[i])
        c.gear, c.shift_timer_s, c.engine_rpm = gear, timer, rpm
        state[i, qfrc + k.spin_dof[2]] = torque_l
        state[i, qfrc + k.spin_dof[3]] = torque_r
        # the engine's inertia at the rear wheels once the converter couples
        g = ratios[gear] * k.final_drive
        reflected = 0.5 * k.engine_inertia_kgm2 * g * g * coupled
        armature[i, k.spin_dof[2]] = k.base_armature_kgm2[0] + reflected
        armature[i, k.spin_dof[3]] = k.base_armature_kgm2[1] + reflected


# MuJoCo's warnings that it met a non-finite or huge state and reset the simulation's data
_RESET_WARNINGS = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
                   int(mujoco.mjtWarning.mjWARN_BADQACC))


@numba.njit(**_JIT)
def find_diverged(state, qpos_col, nq, qvel_col, nv, xmat, chassis, max_speed_mps, min_up_z,
                  warning, resets, valid, bad) -> int:
    """Mark in ``bad`` each valid car that has diverged; return how many.

    Diverged: a non-finite state, overspeed, tilt past ``min_up_z`` (the chassis z axis's world
    z), or a MuJoCo reset since the last check (its bad-state warning counts in ``warning``,
    the batch's [cars, warnings, (last info, count)], rose above ``resets``, updated here): MuJoCo
    puts such a car back at the model's origin, so its state alone looks finite.
    """
    count = 0
    for i in range(state.shape[0]):
        finite = True
        for j in range(nq):
            finite &= math.isfinite(state[i, qpos_col + j])
        for j in range(nv):
            finite &= math.isfinite(state[i, qvel_col + j])
        v0, v1, v2 = state[i, qvel_col], state[i, qvel_col + 1], state[i, qvel_col + 2]
        speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        n_resets = 0
        for w in _RESET_WARNINGS:
            n_resets += warning[i, w, 1]
        reset = n_resets > resets[i]
        resets[i] = n_resets
        b = (not finite) or speed > max_speed_mps or xmat[i, chassis, 8] < min_up_z or reset
        bad[i] = b and valid[i]
        count += bad[i]
    return count
