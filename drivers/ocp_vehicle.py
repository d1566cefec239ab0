"""The vehicle for optimisation: a CasADi single-track model with load transfer, in track coordinates.

Built from the same parameter file as the simulator. Tyres are the simulator's Magic Formula
family per axle: the lateral force of an axle is the pure-slip curve at the axle's slip (tan of the
slip angle, as the simulator defines it), and each axle's longitudinal and lateral forces stay
inside a friction ellipse. The road's grade pulls along it and its vertical curvature loads or
unloads the tyres (a crest taken at speed lightens the car). The drive force is bounded by the
powertrain's full-pedal curve over speed (gears, torque curve, converter), less what the rotating
parts take to spin up and, for the lap, less the torque cut of each upshift: a smooth fit that a
derivative-based solver can use (``drive_envelope``). Longitudinal load transfer follows
the longitudinal force, lateral load transfer the lateral force, split between the axles by roll
stiffness; with the tyres' load sensitivity it costs the more loaded axle grip, which is what
makes the real car understeer at the limit. Distance along the track is the independent
variable: d(state)/ds = f / (ds/dt).

State x = [vx, vy, r, n, xi] (body-frame velocities, yaw rate, lateral offset, heading error);
control u = [delta, f_drive_kn, f_brake_kn] (road-wheel angle, rear drive force, total brake force,
forces in kN for scaling).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from vehicles.mjcf import GRAVITY_MPS2, vehicle_layout
from vehicles.params import VehicleParams
from vehicles.powertrain import Powertrain
from vehicles.tyre import TyreModel

KN = 1000.0
NX, NU = 5, 3
NG = 5  # path constraints per station: two ellipses, power, two slips
NR = 2  # road profile per station: grade dz/ds, vertical curvature d2z/ds2
DRIVE_FIT_DEGREE = 8  # of the polynomial in speed fitted to the drive envelope's logarithm
DRIVE_FIT_FROM_MPS = 3.0  # the fit's speed range starts here (below it the envelope is held)


@dataclass(frozen=True)
class OcpVehicle:
    """The single-track model's constants, derived from a vehicle's parameters.

    Attributes:
      mass_kg: whole car.
      yaw_inertia_kgm2: about the vertical axis.
      cg_to_front_m, cg_to_rear_m: axle distances from the centre of gravity.
      cg_height_m: centre-of-gravity height (load transfer).
      roll_share_front: front axle's share of the roll stiffness (lateral load transfer).
      track_front_m, track_rear_m: axle track widths.
      width_m: body width (the racing line keeps half of it inside the edges).
      tyre: Magic Formula coefficients.
      drag_npm2s2: aerodynamic drag force per speed squared.
      lift_front_npm2s2, lift_rear_npm2s2: lift per speed squared at each axle (positive up).
      drive_force_n: most drive force at the rear tyres (first gear, converter at stall).
      drive_lap: coefficients of log(drive force in N) as a polynomial in speed over the top
        speed: the full-pedal envelope a lap gets (rotating parts and shift cuts paid).
      drive_peak: the same for the upper envelope (every gear at its best, no shift cut): what
        a controller may ask of the gear it is in.
      brake_force_n: most braking force the brakes give (before grip).
      brake_front_share: front share of the brake force.
      rolling_n: rolling resistance force.
      max_steer_rad: steering lock.
      top_speed_mps: the speed limiter.
    """

    mass_kg: float
    yaw_inertia_kgm2: float
    cg_to_front_m: float
    cg_to_rear_m: float
    cg_height_m: float
    roll_share_front: float
    track_front_m: float
    track_rear_m: float
    width_m: float
    tyre: TyreModel
    drag_npm2s2: float
    lift_front_npm2s2: float
    lift_rear_npm2s2: float
    drive_force_n: float
    drive_lap: tuple[float, ...]
    drive_peak: tuple[float, ...]
    brake_force_n: float
    brake_front_share: float
    rolling_n: float
    max_steer_rad: float
    top_speed_mps: float

    @classmethod
    def from_params(cls, p: VehicleParams) -> OcpVehicle:
        lay = vehicle_layout(p)
        s, c, a = p.suspension, p.chassis, p.aero
        k_front = s.antiroll_front_nmprad + s.spring_front_npm * c.track_front_m ** 2 / 2
        k_rear = s.antiroll_rear_nmprad + s.spring_rear_npm * c.track_rear_m ** 2 / 2
        q = 0.5 * a.air_density_kgpm3 * a.frontal_area_m2
        radius = p.tyres.radius_rear_m
        return cls(
            mass_kg=c.mass_kg, yaw_inertia_kgm2=c.yaw_inertia_kgm2,
            cg_to_front_m=lay.cg_to_front_m, cg_to_rear_m=lay.cg_to_rear_m,
            cg_height_m=c.cg_height_m, roll_share_front=k_front / (k_front + k_rear),
            track_front_m=c.track_front_m, track_rear_m=c.track_rear_m, width_m=c.width_m,
            tyre=TyreModel.from_params(p.tyres), drag_npm2s2=q * a.drag_coefficient,
            lift_front_npm2s2=q * a.lift_coefficient * a.front_lift_fraction,
            lift_rear_npm2s2=q * a.lift_coefficient * (1 - a.front_lift_fraction),
            **_drive_fits(p, q * a.drag_coefficient),
            brake_force_n=p.brakes.max_torque_nm / radius, brake_front_share=p.brakes.front_bias,
            rolling_n=p.tyres.rolling_resistance * c.mass_kg * GRAVITY_MPS2,
            max_steer_rad=p.steering.max_angle_rad,
            top_speed_mps=p.gearbox.top_speed_limit_kph / 3.6 - 1.0)

    @property
    def wheelbase_m(self) -> float:
        return self.cg_to_front_m + self.cg_to_rear_m

    def drive_envelope(self, speed_mps, peak: bool = False):
        """Most drive force (N) at ``speed_mps``: the lap's envelope, or with ``peak`` the upper
        one. Numbers or CasADi expressions alike."""
        coefficients = self.drive_peak if peak else self.drive_lap
        lo, hi = DRIVE_FIT_FROM_MPS, self.top_speed_mps
        if isinstance(speed_mps, (ca.SX, ca.MX)):
            x = ca.fmin(ca.fmax(speed_mps, lo), hi) / hi
            return ca.exp(ca.polyval(ca.DM(coefficients), x))
        x = np.clip(np.asarray(speed_mps, dtype=float), lo, hi) / hi
        return np.exp(np.polyval(coefficients, x))


def _drive_fits(p: VehicleParams, drag_npm2s2: float) -> dict:
    """The drive envelopes' fits (``drive_lap``, ``drive_peak``) and the most drive force
    (``drive_force_n``, at rest) from the powertrain.

    Along the full-pedal curve the car accelerates as if it carried the rotating parts' mass as
    well: the force at the road is the axle's share, m / (m + m_rot). An upshift cuts drive for
    the shift time; the lap's envelope spreads that over the gear it leaves (the gear's time at
    full pedal t becomes t + the shift time) and, like a driver's ear, averages the saw tooth of
    the gear steps, so a lap at full pedal takes the plant's time. The fit weights speeds by the
    time spent at them.
    """
    pt = Powertrain(p)
    m = p.chassis.mass_kg
    top = p.gearbox.top_speed_limit_kph / 3.6 - 1.0
    speed = np.linspace(DRIVE_FIT_FROM_MPS, top, 3000)
    force, gear, rotating = pt.full_pedal(speed)
    road_force = force * m / (m + rotating)
    resist = drag_npm2s2 * speed ** 2 + p.tyres.rolling_resistance * m * GRAVITY_MPS2
    dv = speed[1] - speed[0]
    dt = dv * (m + rotating) / np.maximum(force - resist, 1.0)  # time at each speed
    lap = road_force.copy()
    for g in np.unique(gear)[:-1]:  # each gear left by an upshift
        here = gear == g
        t_gear = dt[here].sum()
        lap[here] *= t_gear / (t_gear + p.gearbox.shift_time_s)
    x = speed / top
    fit_lap = np.polyfit(x, np.log(lap), DRIVE_FIT_DEGREE, w=np.sqrt(dt))
    # the upper envelope: the saw tooth's fit raised until it touches every tooth, so it is
    # nowhere below what the engaged gear gives
    fit_peak = np.polyfit(x, np.log(road_force), DRIVE_FIT_DEGREE, w=np.sqrt(dt))
    fit_peak[-1] += np.max(np.log(road_force) - np.polyval(fit_peak, x))
    return {"drive_lap": tuple(fit_lap), "drive_peak": tuple(fit_peak),
            "drive_force_n": float(pt.full_pedal(0.0)[0])}


def _axle_grip(v: OcpVehicle, fz_axle, dfz, mu):
    """Sum over an axle's two wheels of peak friction times load, with load sensitivity.

    The wheels carry fz/2 -+ dfz; friction falls linearly with load above nominal, so transfer
    dfz costs the axle 2 eps dfz^2 / Fz0 of grip.
    """
    t = v.tyre
    eps, f0 = t.load_sensitivity, t.nominal_load_n
    total = fz_axle * (1 + eps) - eps / f0 * (fz_axle ** 2 / 2 + 2 * dfz ** 2)
    return mu * total


def _magic(x, b, c, d, e):
    bx = b * x
    return d * ca.sin(c * ca.atan(bx - e * (bx - ca.atan(bx))))


def dynamics(v: OcpVehicle, mu_scale: float = 1.0, peak_drive: bool = False) -> ca.Function:
    """Function (x, u, kappa, road) -> (dx/ds, dt/ds, g), g = [front ellipse, rear ellipse,
    drive, front slip, rear slip]; road = [grade, vertical curvature] (``Track.road_profile``).

    The ellipse entries are <= 1 when the axle's forces are within grip; drive is the drive
    force over the envelope's at the speed (the lap's, or with ``peak_drive`` the upper one);
    the slips are in units of the lateral peak slip, kept within +-1: beyond
    the peak a tyre only loses force, and there the force's slope in the steering vanishes, which
    leaves the optimiser's multipliers undetermined.
    """
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    kappa = ca.SX.sym("kappa")
    road = ca.SX.sym("road", NR)
    vx, vy, r, n, xi = x[0], x[1], x[2], x[3], x[4]
    delta, f_drive, f_brake = u[0], u[1] * KN, u[2] * KN
    m, a, b, h, L = v.mass_kg, v.cg_to_front_m, v.cg_to_rear_m, v.cg_height_m, v.wheelbase_m
    g = GRAVITY_MPS2
    t = v.tyre

    fx_front = v.brake_front_share * f_brake
    fx_rear = f_drive + (1 - v.brake_front_share) * f_brake
    drag = v.drag_npm2s2 * vx * vx
    s_dot = (vx * ca.cos(xi) - vy * ca.sin(xi)) / (1 - n * kappa)
    # the road: gravity along the slope, and the normal acceleration of following its vertical
    # curvature at the car's speed along the lap (small slopes: cos = 1, sin = dz/ds)
    grade_force = m * g * road[0]
    g_normal = g + road[1] * s_dot * s_dot
    # quasi-static load transfer from the longitudinal force (no algebraic loop through ax)
    ax_approx = (fx_front + fx_rear - drag - grade_force) / m
    fz_front = m * g_normal * b / L - m * ax_approx * h / L - v.lift_front_npm2s2 * vx * vx
    fz_rear = m * g_normal * a / L + m * ax_approx * h / L - v.lift_rear_npm2s2 * vx * vx

    # axle slips, signed as the simulator's: positive gives leftward force
    vy_front = vy + a * r
    vx_wf = ca.cos(delta) * vx + ca.sin(delta) * vy_front
    vy_wf = -ca.sin(delta) * vx + ca.cos(delta) * vy_front
    alpha_front = -vy_wf / vx_wf
    alpha_rear = -(vy - b * r) / vx

    mu_y = t.mu_y * mu_scale
    mu_x = t.mu_x * mu_scale
    # lateral load transfer from the lateral acceleration the axles' forces give
    ay_approx = vx * r
    dfz_front = m * ay_approx * h * v.roll_share_front / v.track_front_m
    dfz_rear = m * ay_approx * h * (1 - v.roll_share_front) / v.track_rear_m
    grip_y_front = _axle_grip(v, fz_front, dfz_front, mu_y)
    grip_y_rear = _axle_grip(v, fz_rear, dfz_rear, mu_y)
    grip_x_front = _axle_grip(v, fz_front, dfz_front, mu_x)
    grip_x_rear = _axle_grip(v, fz_rear, dfz_rear, mu_x)
    fy_front = _magic(alpha_front, t.by, t.cy, 1.0, t.ey) * grip_y_front
    fy_rear = _magic(alpha_rear, t.by, t.cy, 1.0, t.ey) * grip_y_rear

    fx_body = (fx_front * ca.cos(delta) - fy_front * ca.sin(delta) + fx_rear - drag
               - v.rolling_n - grade_force * ca.cos(xi))
    fy_body = fx_front * ca.sin(delta) + fy_front * ca.cos(delta) + fy_rear \
        + grade_force * ca.sin(xi)
    mz = a * (fx_front * ca.sin(delta) + fy_front * ca.cos(delta)) - b * fy_rear

    dvx = fx_body / m + vy * r
    dvy = fy_body / m - vx * r
    dr = mz / v.yaw_inertia_kgm2
    dn = vx * ca.sin(xi) + vy * ca.cos(xi)
    dxi = r - kappa * s_dot
    dt_ds = 1 / s_dot
    dx_ds = ca.vertcat(dvx, dvy, dr, dn, dxi) * dt_ds
    ellipse_front = (fx_front / grip_x_front) ** 2 + (fy_front / grip_y_front) ** 2
    ellipse_rear = (fx_rear / grip_x_rear) ** 2 + (fy_rear / grip_y_rear) ** 2
    power = f_drive / v.drive_envelope(vx, peak=peak_drive)
    slips = ca.vertcat(alpha_front, alpha_rear) / t.alpha_peak
    return ca.Function("spatial_dynamics", [x, u, kappa, road],
                       [dx_ds, dt_ds, ca.vertcat(ellipse_front, ellipse_rear, power, slips)],
                       ["x", "u", "kappa", "road"], ["dx_ds", "dt_ds", "g"])


def scales() -> tuple[np.ndarray, np.ndarray]:
    """Typical magnitudes of the state and control, for the optimiser's variable scaling."""
    return np.array([30.0, 1.0, 0.5, 3.0, 0.1]), np.array([0.1, 5.0, 10.0])


def steady_skidpad_g(v: OcpVehicle, radius_m: float, mu_scale: float = 1.0) -> float:
    """Highest steady lateral acceleration (g) of the model on a circle of ``radius_m``.

    The steady state holds speed, slip and yaw rate constant on the circle (n = 0, heading error
    0) within the friction ellipses and the engine's power: the calibration figure against the
    simulator's skidpad.
    """
    f = dynamics(v, mu_scale)
    x = ca.MX.sym("x", NX)
    u = ca.MX.sym("u", NU)
    dx, _, g = f(x, u, 1.0 / radius_m, ca.DM.zeros(NR))
    solver = ca.nlpsol("skidpad", "ipopt", {"x": ca.vertcat(x, u), "f": -x[0],
                                             "g": ca.vertcat(dx, g[:3])},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    lbx = [5.0, -5.0, -2.0, 0.0, -0.5, -v.max_steer_rad, 0.0, 0.0]
    ubx = [v.top_speed_mps, 5.0, 2.0, 0.0, 0.5, v.max_steer_rad, v.drive_force_n / KN, 0.0]
    sol = solver(x0=[20.0, 0.0, 0.3, 0.0, 0.0, 0.05, 0.5, 0.0], lbx=lbx, ubx=ubx,
                 lbg=[0.0] * NX + [-np.inf] * 3, ubg=[0.0] * NX + [1.0] * 3)
    speed = float(np.asarray(sol["x"]).ravel()[0])
    return speed ** 2 / radius_m / GRAVITY_MPS2

