"""The expert: a nonlinear MPC that drives the simulator's car along the minimum-time racing line.

Every control period (20 Hz by default) it solves, warm-started from its previous solution, a 2 s
horizon of the single-track model of ``drivers.ocp_vehicle`` in the time domain, tracking the
racing line's lateral offset, heading, speed and yaw rate at the stations the car is predicted to
reach, inside the track's bounds, the axles' friction ellipses and slip limits, the powertrain's
drive envelope and the steering's rate limit. FATROP solves it (a structure-exploiting
interior-point method, through CasADi). The model rides the road's grades and crests as the racing
line's does. The first control of the solution drives the car: road-wheel angle directly, and one
longitudinal force, split smoothly into drive (through the powertrain's full-throttle force in the
engaged gear) or brake (through the brakes' force per pedal), never both, each raised by the share
the rotating parts take. A solve that fails falls back to the previous solution shifted by one
period; every fallback is counted. Below walking pace a pure-pursuit starter drives; well off the
track or turned across it, the car recovers (``drivers.recovery``: it slows, steers back at a
shallow angle and rejoins) until it is back on the road pointing along it (both counted).
"""

from __future__ import annotations

import contextlib
import copy
import functools
import hashlib
import os
import platform
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import filelock
import numpy as np

from drivers import ocp_vehicle, recovery
from drivers.ocp_vehicle import KN, NR, OcpVehicle, dynamics
from sim.cars import Controls
from sim.driver import Driver, Observation
from tracks.files import atomic_output, cache_root
from tracks.geometry import Track
from tracks.racing_line import RacingLine
from vehicles.params import VehicleParams
from vehicles.powertrain import Powertrain

NS = 6  # NMPC state: [s, n, xi, vx, vy, r]
NC = 2  # NMPC control: [road-wheel angle, longitudinal force kN (drive > 0, brake < 0)]
LOST_OFF_TRACK_M = 1.5  # beyond an edge by this much, or
LOST_HEADING_RAD = 0.8  # turned this far from the line's direction: recover, do not plan
SPLIT_KN = 0.05  # smoothing of the drive / brake split of the longitudinal force
REACHABLE_ACCEL_MPS2 = 5.0  # the speed asked for rises from the car's own at most this fast
PREDICT_DT_S = 0.02  # step of ``predicted``'s integration
PREDICT_LOOKUP_M = 0.05  # spacing of ``predicted``'s curvature and road-profile lookups
APPLIED_KEPT = 20  # plans whose controls ``predicted`` can replay
FORMULATION = 5  # bump when the NMPC's problem changes: compiled solvers in the cache rebuild
# the compiled solver's functions are built for the processor they run on: its vector and fused
# multiply-add instructions took the Hessian's evaluations from 0.42 to 0.29 ms a solve on an
# AMD EPYC (FATROP's own timings over a replay of a student's solves; -O3 alone changed
# nothing); a compiler that refuses the flags builds with PORTABLE_FLAGS
JIT_FLAGS = ("-O2", "-march=native")
PORTABLE_FLAGS = ("-O1",)
COLD_BARRIER = 0.1  # FATROP's own first barrier parameter, for a plan from scratch


def _split(fx_kn):
    """(drive, brake) of one longitudinal force, smoothly: drive >= 0 at the rear wheels, brake
    <= 0 through the brakes, never both at once (beyond the smoothing). Two free forces let the
    optimiser brake the front against rear drive, a yaw moment that the real car's powertrain
    and brakes do not deliver."""
    drive = 0.5 * (fx_kn + ca.sqrt(fx_kn * fx_kn + SPLIT_KN ** 2)) - 0.5 * SPLIT_KN
    return drive, fx_kn - drive


@dataclass(frozen=True)
class ExpertSettings:
    """How the expert plans.

    Attributes:
      horizon_steps: stages of the horizon.
      step_s: time per stage after the first.
      plan_period_s: re-planning period, also the first stage's length (the control it plans is
        the one applied until the next plan).
      substeps: RK4 steps per stage (keeps slow-speed lateral dynamics stable).
      speed_scale: fraction of the racing line's speed asked for (margin for model error).
      w_n, w_xi, w_v: tracking weights on lateral offset (1/m^2), heading (1/rad^2), speed.
      w_r: tracking weight on the line's yaw rate (s^2/rad^2): a plan that follows only the
        path lets the car rotate more or less than the line does at a corner's entry, and pays
        for it at the exit.
      w_steer_rate, w_force_rate: weights on control changes between stages.
      bound_margin_m: how far beyond the racing line's bounds the car may plan (soft edge).
      min_speed_mps: below this the pure-pursuit starter drives (the model's slips are singular
        at standstill).
      grip_scale: the optimiser model's friction scale (as ``RacelineSettings.grip_scale``).
      max_iter: solver iterations per plan (a real-time cap; the warm start carries on).
      tol: solver tolerance.
      barrier_init: the interior-point solver's first barrier parameter for a plan carried on
        from the last, which starts close to its optimum: begun at FATROP's default
        (``COLD_BARRIER``), the barrier took iterations to come down to the tolerance and many
        of the students' solves ran into ``max_iter``; begun at the tolerance, few do, and a
        solve takes less time (``trackcoach bench students``). A plan from scratch, far from
        its optimum, keeps the default: begun low there too, the first plans of a standing
        start came out poor, and a student's car was half as fast two seconds after it set off
        (tests/drivers/test_expert.py).
      slip_limit: most slip planned on either axle, in units of the tyre's peak slip (beyond
        the peak a tyre only loses force; the racing line keeps its own margin below this).
      w_slack: price of the slack that softens the bounds and slip limits (linear; ten times it
        on the square).
      compiled: compile the solver's functions to machine code (cached on disk per vehicle and
        settings: the first build compiles for about 30 s, later ones load in a fraction of a
        second; a solve then takes about a third of the time).
    """

    horizon_steps: int = 15
    step_s: float = 0.12
    plan_period_s: float = 0.05
    substeps: int = 1
    speed_scale: float = 1.0
    w_n: float = 2.0
    w_xi: float = 20.0
    w_v: float = 4.0
    w_r: float = 30.0
    w_steer_rate: float = 50.0
    w_force_rate: float = 0.02
    bound_margin_m: float = 0.2
    min_speed_mps: float = 4.0
    grip_scale: float = 0.91
    max_iter: int = 8
    tol: float = 1e-3
    barrier_init: float = 1e-3
    compiled: bool = True
    slip_limit: float = 0.92
    w_slack: float = 10.0


def _time_model(v: OcpVehicle, substeps: int, dt: float, grip_scale: float) -> ca.Function:
    """Discrete step of the time-domain model, (x, u, kappa, road) -> (x_next, g), from the
    spatial one. Its drive is bounded by the upper envelope: what the engaged gear can give is
    the plant's to cap (at full pedal), not the plan's to refuse."""
    spatial = dynamics(v, grip_scale, peak_drive=True)
    x = ca.SX.sym("x", NS)
    uc = ca.SX.sym("u", NC)
    u = ca.vertcat(uc[0], *_split(uc[1]))
    kappa = ca.SX.sym("kappa")
    road = ca.SX.sym("road", NR)

    def rate(xx):
        dx_ds, dt_ds, _ = spatial(xx[[3, 4, 5, 1, 2]], u, kappa, road)
        s_dot = 1.0 / dt_ds
        d = dx_ds * s_dot  # back to time derivatives of [vx, vy, r, n, xi]
        return ca.vertcat(s_dot, d[3], d[4], d[0], d[1], d[2])

    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = rate(xk)
        k2 = rate(xk + h / 2 * k1)
        k3 = rate(xk + h / 2 * k2)
        k4 = rate(xk + h * k3)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    _, _, g = spatial(x[[3, 4, 5, 1, 2]], u, kappa, road)
    # the limits g and the first rate evaluate the same tyre forces at x: built twice, the
    # solver's Hessian differentiated both (common subexpressions eliminated, the step is a
    # quarter shorter)
    xk, g = ca.cse([xk, g])
    return ca.Function("step", [x, uc, kappa, road], [xk, g])


def _prediction_step(step: ca.Function, track: Track) -> ca.Function:
    """One step of ``step`` (x, u, kappa, road) -> x_next with the track's curvature and road
    profile looked up at the state's own station, so that a whole prediction is one call
    (``mapaccum``) rather than a Python loop of calls. The lookups are linear between samples
    ``PREDICT_LOOKUP_M`` apart (over 0.22 s the state differs from the spline's by under 1e-4)."""
    length = track.length_m
    s = np.linspace(0.0, length, int(np.ceil(length / PREDICT_LOOKUP_M)) + 1)
    kappa = ca.interpolant("kappa", "linear", [s], track.curvature(np.mod(s, length)))
    # several outputs: the values flattened with the outputs fastest
    road = ca.interpolant("road", "linear", [s], track.road_profile(np.mod(s, length)).ravel())
    x = ca.MX.sym("x", NS)
    u = ca.MX.sym("u", NC)
    station = ca.fmod(x[0], length)
    station = ca.if_else(station < 0, station + length, station)
    return ca.Function("predict_step", [x, u], [step(x, u, kappa(station), road(station))[0]])


@dataclass
class ExpertStats:
    """Solve statistics.

    Attributes:
      solve_ms: wall time of each solve.
      fallbacks: solves that failed and fell back.
      starter_steps: periods driven by the low-speed starter.
      recoveries: periods driven back toward the line from off the track or a spin.
    """

    solve_ms: list[float] = field(default_factory=list)
    fallbacks: int = 0
    starter_steps: int = 0
    recoveries: int = 0


class ExpertDriver(Driver):
    """NMPC driver for one car (the first car of an observation)."""

    name = "expert"

    def __init__(self, track: Track, line: RacingLine, params: VehicleParams,
                 settings: ExpertSettings = ExpertSettings(), margin_m: float = 0.3) -> None:
        self.track, self.line, self.params, self.cfg = track, line, params, settings
        self.vehicle = v = OcpVehicle.from_params(params)
        self.stats = ExpertStats()
        n, dt = settings.horizon_steps, settings.step_s
        step = _time_model(v, settings.substeps, dt, settings.grip_scale)
        first = _time_model(v, settings.substeps, settings.plan_period_s, settings.grip_scale)
        self._predict_step = _prediction_step(_time_model(v, 1, PREDICT_DT_S,
                                                          settings.grip_scale), track)
        self._folds: dict[int, ca.Function] = {}  # prediction over k steps (shared by clones)
        # stage start times: a short first stage (the plan period), then uniform stages
        self._tau = np.concatenate([[0.0], settings.plan_period_s + dt * np.arange(n)])
        half = v.width_m / 2 + margin_m - settings.bound_margin_m

        opti = ca.Opti()
        x0 = opti.parameter(NS)
        u_prev = opti.parameter(NC)
        kap = opti.parameter(n)
        road = opti.parameter(NR, n)
        # the line's n, xi, vx and yaw per distance (r / vx) at the predicted stations
        ref = opti.parameter(4, n + 1)
        n_lo = opti.parameter(n + 1)
        n_hi = opti.parameter(n + 1)
        steer_rate = params.steering.rate_limit_radps
        # FATROP reads the optimal-control structure from the order of declaration: variables
        # x0, u0, x1, u1, ..., then per stage the gap closing x_{k+1} == F(x_k, u_k) and
        # constraints on that stage's (x, u) only. The previous control therefore rides along as
        # state (for the steering rate limit and the control-change costs).
        # Each stage's control ends with a slack that softens the track bounds and the slip
        # limits: a car already beyond them (a slide, a kerb) still gets a plan, the cheapest
        # way back, instead of an infeasible problem.
        X, U = [], []
        for k in range(n):
            X.append(opti.variable(NS + NC))
            U.append(opti.variable(NC + 1))
        X.append(opti.variable(NS + NC))
        cost = 0
        lim = settings.slip_limit
        for k in range(n):
            xk, uk, slack = X[k], U[k][:NC], U[k][NC]
            x_next, g = (first if k == 0 else step)(xk[:NS], uk, kap[k], road[:, k])
            steer_step = steer_rate * (settings.plan_period_s if k == 0 else dt)
            opti.subject_to(X[k + 1] == ca.vertcat(x_next, uk))
            if k == 0:
                opti.subject_to(xk == ca.vertcat(x0, u_prev))
            else:
                opti.subject_to(xk[1] + slack >= n_lo[k])
                opti.subject_to(xk[1] - slack <= n_hi[k])
                opti.subject_to(xk[3] >= 1.0)
            opti.subject_to(slack >= 0.0)
            for j in (3, 4):  # front and rear slip, in units of the peak slip
                opti.subject_to(g[j] - slack <= lim)
                opti.subject_to(g[j] + slack >= -lim)
            cost += settings.w_slack * slack + 10 * settings.w_slack * slack ** 2
            du = uk - xk[NS:]
            opti.subject_to(opti.bounded(-steer_step, du[0], steer_step))
            opti.subject_to(opti.bounded(-v.max_steer_rad, uk[0], v.max_steer_rad))
            opti.subject_to(opti.bounded(-v.brake_force_n / KN, uk[1], v.drive_force_n / KN))
            opti.subject_to(g[0] <= 1.0)
            opti.subject_to(g[1] <= 1.0)
            opti.subject_to(g[2] <= 1.0)
            cost += settings.w_steer_rate * du[0] ** 2 + settings.w_force_rate * ca.sumsqr(du[1:])
        for k in range(1, n + 1):
            xk = X[k]
            cost += settings.w_n * (xk[1] - ref[0, k]) ** 2
            cost += settings.w_xi * (xk[2] - ref[1, k]) ** 2
            cost += settings.w_v * (xk[3] - ref[2, k]) ** 2
            # the line's rotation at the car's own speed: at the line's speed its yaw rate, and
            # a slower car (a standing start, a mistake) is not asked to turn tighter
            cost += settings.w_r * (xk[5] - xk[3] * ref[3, k]) ** 2
        opti.minimize(cost)
        inputs = [x0, u_prev, kap, road, ref, n_lo, n_hi]
        key = _cache_key(params, v, settings, margin_m)
        # a plan carried on from the last starts its barrier low (``barrier_init``); one from
        # scratch (a standing start, back from an off) at FATROP's default
        self._solve = _cached_solver(opti, inputs, X, U, settings, key, settings.barrier_init)
        self._solve_cold = _cached_solver(opti, inputs, X, U, settings, key + "-cold",
                                          COLD_BARRIER)
        self._half = half
        self._n = n
        # racing line as periodic functions of s
        self._s_line = np.append(line.s_m, track.length_m)
        self._n_line = np.append(line.n_m, line.n_m[0])
        self._v_line = np.append(line.vx_mps, line.vx_mps[0]) * settings.speed_scale
        psi_track = np.unwrap(track.heading(line.s_m))
        # the line's heading is its velocity's; the car's body points off it by the sideslip
        # angle (several degrees at the limit), and the plan's heading is the body's
        sideslip = np.arctan2(line.vy_mps, line.vx_mps)
        xi = np.angle(np.exp(1j * (line.psi_rad - psi_track))) - sideslip
        self._xi_line = np.append(xi, xi[0])
        closed = lambda a: np.append(a, a[0])  # noqa: E731
        self._ref_line = np.vstack([self._n_line, self._xi_line, self._v_line,
                                    closed(line.r_radps / line.vx_mps)])
        self._x_guess = None
        self._u_guess = None
        self._u_prev = np.zeros(NC)
        self._applied: list[tuple[float, np.ndarray]] = []  # (time, control) of recent plans
        self._last_plan_t = -np.inf
        self._controls = None
        self._recovering = False  # driving back to the road (drivers.recovery)
        gb, e = params.gearbox, params.engine
        self._ratios = np.array((np.nan,) + gb.ratios) * gb.final_drive * gb.efficiency
        self._curve = (np.array(e.torque_curve_rpm), np.array(e.torque_curve_nm))
        self._radius = params.tyres.radius_rear_m
        self._powertrain = Powertrain(params)

    def follow(self, n_m: np.ndarray, xi_rad: np.ndarray, vx_mps: np.ndarray,
               yaw_per_m: np.ndarray) -> None:
        """Track another reference than the racing line: lateral offset, heading relative to
        the track, speed and rotation per distance at the racing line's stations (a student's
        own line and speed; ``drivers.human``)."""
        closed = lambda a: np.append(a, a[0])  # noqa: E731
        rows = [np.asarray(a, dtype=float) for a in (n_m, xi_rad, vx_mps, yaw_per_m)]
        if any(r.shape != self.line.s_m.shape or not np.all(np.isfinite(r)) for r in rows):
            raise ValueError("expert reference: n, xi, vx and yaw per metre need one finite "
                             "value per racing-line station")
        self._ref_line = np.vstack([closed(r) for r in rows])
        self._n_line, self._xi_line = self._ref_line[0], self._ref_line[1]

    def clone(self) -> ExpertDriver:
        """Another driver on the same compiled solver and reference, with a fresh state and
        statistics (one per car of a batch, without loading the solver again)."""
        other = copy.copy(self)
        other.stats = ExpertStats()
        other._ref_line = self._ref_line.copy()
        other._n_line, other._xi_line = other._ref_line[0], other._ref_line[1]
        other._x_guess = other._u_guess = other._controls = None
        other._u_prev = np.zeros(NC)
        other._applied = []
        other._last_plan_t = -np.inf
        other._recovering = False
        return other

    def _along(self, values: np.ndarray, s: np.ndarray) -> np.ndarray:
        return np.interp(np.mod(s, self.track.length_m), self._s_line, values)

    def _references(self, s_pred: np.ndarray):
        wl, wr = self.track.widths(np.mod(s_pred, self.track.length_m))
        # each stage rides the curvature and road of its middle (its start is half a stage early)
        stages = np.mod((s_pred[:-1] + s_pred[1:]) / 2, self.track.length_m)
        ref = np.vstack([self._along(row, s_pred) for row in self._ref_line])
        return (self.track.curvature(stages), self.track.road_profile(stages).T, ref,
                -(wr - self._half), wl - self._half)

    def _state(self, obs: Observation) -> np.ndarray:
        st, pos = obs.state, obs.position
        s = float(pos.distance[0]) if self._x_guess is None else \
            self._x_guess[0, 0] + _wrap(float(pos.s[0]) - self._x_guess[0, 0], self.track.length_m)
        return np.array([s, pos.n[0], self._heading_error(obs), st.vx[0], st.vy[0],
                         st.yaw_rate[0]])

    def _heading_error(self, obs: Observation) -> float:
        """The car's yaw relative to the track's direction at its station."""
        heading = float(self.track.heading(obs.position.s[:1])[0])
        return float(np.angle(np.exp(1j * (obs.state.yaw[0] - heading))))

    def _to_pedals(self, u: np.ndarray, obs: Observation) -> tuple[float, float]:
        """Pedals for the plan's force at the road: the wheels and engine spin up or down with
        the car, so the powertrain or the brakes give that much more at the wheels."""
        st = obs.state
        gear = int(st.gear[0])
        rpm = float(st.engine_rpm[0])
        full = np.interp(rpm, *self._curve) * self._ratios[gear] / self._radius
        m = self.vehicle.mass_kg
        inertia = (m + float(self._powertrain.rotating_mass_kg(gear, 1.0))) / m
        drive_kn, brake_kn = (float(f) for f in _split(float(u[1])))
        throttle = float(np.clip(inertia * drive_kn * KN / max(full, 1.0), 0.0, 1.0))
        brake = float(np.clip(-inertia * brake_kn * KN / self.vehicle.brake_force_n, 0.0, 1.0))
        return throttle, brake

    def _starter(self, obs: Observation) -> Controls:
        """Pure pursuit of the racing line: full throttle gets the car rolling."""
        st, pos = obs.state, obs.position
        ahead = pos.s + 8.0
        goal = self.track.to_xy(ahead, self._along(self._n_line, ahead))
        dx, dy = goal[:, 0] - st.x, goal[:, 1] - st.y
        lx = np.cos(st.yaw) * dx + np.sin(st.yaw) * dy
        ly = -np.sin(st.yaw) * dx + np.cos(st.yaw) * dy
        steer = np.arctan(self.vehicle.wheelbase_m * 2 * ly / np.maximum(lx * lx + ly * ly, 1))
        steer = np.clip(steer, -self.vehicle.max_steer_rad, self.vehicle.max_steer_rad)
        return Controls(steer, np.ones(1), np.zeros(1))

    def _lost(self, obs: Observation) -> bool:
        """Is the car where the plan cannot start: well off the track or turned across the
        line? (The solver's iterations there are wasted, and its line search can stall.) The
        heading is the line's, not the track's: in a hairpin the line itself crosses the
        track's direction by more than the threshold."""
        pos = obs.position
        wl, wr = self.track.widths(pos.s)
        off_m = max(float(pos.n[0] - wl[0]), float(-wr[0] - pos.n[0]))
        line_xi = float(self._along(self._xi_line, pos.s[:1])[0])
        turned = abs(float(np.angle(np.exp(1j * (self._heading_error(obs) - line_xi)))))
        return off_m > LOST_OFF_TRACK_M or turned > LOST_HEADING_RAD

    def predicted(self, obs: Observation, ahead_s: float) -> np.ndarray:
        """The NMPC state of the car of ``obs`` carried ``ahead_s`` further on by the planning
        model under the control being applied: what a driver who saw the car that long ago
        expects it to be doing now."""
        x = self._state(obs)
        steps = int(round(ahead_s / PREDICT_DT_S))
        if steps == 0:
            return x
        t_now = float(obs.state.t[0])
        times = np.array([t for t, _ in self._applied]) if self._applied else np.zeros(0)
        # the control that was being applied at each step (the plan of that moment)
        t = t_now - ahead_s + np.arange(steps) * PREDICT_DT_S
        j = np.searchsorted(times, t + 1e-9) - 1
        held = np.array([u for _, u in self._applied] + [self._u_prev]).T  # [NC, plans + 1]
        u = held[:, np.where(j >= 0, j, len(self._applied))]
        fold = self._folds.get(steps)
        if fold is None:
            fold = self._folds[steps] = self._predict_step.mapaccum(steps)
        return np.asarray(fold(x, u))[:, -1]

    def replans_at(self, t_s: float) -> bool:
        """Does ``act`` plan at time ``t_s``, or hold its last controls (the simulator samples
        faster than the plan period)?"""
        return self._controls is None or t_s >= self._last_plan_t + self.cfg.plan_period_s - 1e-9

    @property
    def held_controls(self) -> Controls | None:
        """The controls of the last plan, held until the next one."""
        return self._controls

    @property
    def has_plan(self) -> bool:
        """Is there a previous solution to warm-start from (and to predict with)?"""
        return self._x_guess is not None

    def act(self, obs: Observation, state: np.ndarray | None = None) -> Controls:
        """Controls for the car of ``obs``: planned from its state, or from ``state`` (the
        NMPC state, e.g. ``predicted``) where given."""
        t = float(obs.state.t[0])
        if not self.replans_at(t):
            return self._controls  # hold between plans (the simulator samples at 50 Hz)
        self._last_plan_t = t
        lost = self._lost(obs)
        st, pos = obs.state, obs.position
        # once lost, it recovers until it is back on the road pointing along it (not merely
        # until it is no longer lost: it would be lost again a moment later)
        self._recovering = lost or (self._recovering and not bool(
            recovery.rejoined(self.track, pos.s[:1], pos.n[:1], st.yaw[:1])[0]))
        if self._recovering:
            self.stats.recoveries += 1
            self._x_guess = None
            steer, throttle, brake = recovery.controls(
                self.track, pos.s[:1], pos.n[:1], st.x[:1], st.y[:1], st.yaw[:1], st.vx[:1],
                self.vehicle.wheelbase_m, self.vehicle.max_steer_rad)
            self._controls = Controls(steer, throttle, brake)
            self._u_prev = np.array([float(steer[0]), 0.0])
            return self._controls
        if st.vx[0] < self.cfg.min_speed_mps:
            self.stats.starter_steps += 1
            self._x_guess = None
            self._controls = self._starter(obs)
            self._u_prev = np.array([self._controls.steer_rad[0], 0.0])
            return self._controls
        x0 = self._state(obs) if state is None else np.asarray(state, dtype=float)
        n = self._n
        if self._x_guess is None:
            s_pred = x0[0] + np.maximum(x0[3], 1.0) * self._tau
            kap, road, ref, lo, hi = self._references(s_pred)
            xg = np.vstack([s_pred, np.full(n + 1, x0[1]), np.full(n + 1, x0[2]),
                            np.full(n + 1, x0[3]), np.zeros(n + 1), np.zeros(n + 1)])
            ug = np.tile(self._u_prev[:, None], (1, n))
        else:
            # the previous plan, one plan period on: states interpolated in time, controls held
            later = self._tau + self.cfg.plan_period_s
            xg = np.vstack([np.interp(later, self._tau, row) for row in self._x_guess])
            stage = np.minimum(np.searchsorted(self._tau, later[:-1], side="right") - 1, n - 1)
            ug = self._u_guess[:, stage]
            xg[0] += x0[0] - xg[0, 0]
            s_pred = xg[0]
            kap, road, ref, lo, hi = self._references(s_pred)
        # a car well below the line's speed (a standing start) is asked for what it can reach,
        # not to chase the line's speed round the next corner on the line's path
        ref[2] = np.minimum(ref[2], x0[3] + REACHABLE_ACCEL_MPS2 * self._tau)
        xg[:, 0] = x0
        u_rows = np.hstack([self._u_prev[:, None], ug])  # the previous control of each stage
        start = time.perf_counter()
        solve = self._solve_cold if self._x_guess is None else self._solve
        try:
            xs, us = solve(x0, self._u_prev, kap, road, ref, lo, hi,
                           np.vstack([xg, u_rows]), np.vstack([ug, np.zeros((1, n))]))
            xs, us = np.asarray(xs), np.asarray(us)[:NC]  # the slacks are the solver's own
            ok = np.all(np.isfinite(us)) and np.all(np.isfinite(xs))
        except RuntimeError:
            ok = False
        self.stats.solve_ms.append((time.perf_counter() - start) * 1e3)
        if not ok:
            self.stats.fallbacks += 1
            xs, us = xg, ug
        self._x_guess, self._u_guess = xs, us
        u = us[:, 0]
        self._u_prev = u
        self._applied.append((t, u.copy()))
        if len(self._applied) > APPLIED_KEPT:
            self._applied.pop(0)
        throttle, brake = self._to_pedals(u, obs)
        self._controls = Controls(np.array([u[0]]), np.array([throttle]), np.array([brake]))
        return self._controls


def _wrap(ds: float, length: float) -> float:
    return (ds + length / 2) % length - length / 2


def _cache_key(params: VehicleParams, vehicle: OcpVehicle, settings: ExpertSettings,
               margin_m: float) -> str:
    # the model's constants (its fits too), the formulation's version and its source (this
    # module and the vehicle model's): a cached solver built from other code must not load,
    # even where a change forgot to bump FORMULATION
    blob = repr((params, vehicle, settings, margin_m, FORMULATION, ca.__version__,
                 _processor())).encode()
    for module in (__file__, ocp_vehicle.__file__):
        blob += Path(module).read_bytes()
    return hashlib.sha256(blob).hexdigest()[:16]


@functools.cache
def _load(path: str) -> ca.Function:
    """A cache entry's solver, loaded once a process: every session of a worker builds its
    students' planner again, and loading the two solvers took 0.3 s of a two-lap session's 12
    core-s (the drivers share a solver as a batch's clones do; a failed load is not kept)."""
    return ca.Function.load(path)


@functools.cache
def _processor() -> str:
    """The processor the compiled solver is built for (``JIT_FLAGS`` target it): a cache shared
    by machines of other processors must not hand one of them another's library."""
    try:
        with open("/proc/cpuinfo") as info:
            for line in info:
                if line.startswith("model name"):
                    return f"{platform.machine()} {line.split(':', 1)[1].strip()}"
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()}"


def cache_dir() -> Path:
    """Where compiled solvers are kept (``tracks.files.cache_root``; absolute, as loading runs
    in its scratch folder)."""
    return cache_root() / "expert"


def _cached_solver(opti: ca.Opti, inputs: list, X: list, U: list, settings: ExpertSettings,
                   key: str, barrier: float) -> ca.Function:
    """The NMPC as one CasADi Function (its interior-point barrier starting at ``barrier``),
    compiled and cached on disk when ``settings.compiled``.

    The cache holds the solver's description (``expert_nmpc_KEY.casadi``) and the shared library
    of its compiled functions (in ``jit/KEY-*/``), which the description links to by path:
    loading only reads, so processes starting side by side can share one entry. An entry is built
    under a lock of its own: a process that asks for it while another builds it waits and loads
    it, rather than compiling the same solver beside it (a study's workers on a fresh cache).
    """
    path = cache_dir() / f"expert_nmpc_{key}.casadi"
    if not settings.compiled:
        return _build_solver(opti, inputs, X, U, settings, key, barrier, path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with filelock.FileLock(f"{path}.lock"):
        if path.exists():
            try:
                return _load(str(path))
            except RuntimeError:
                path.unlink(missing_ok=True)  # a damaged entry or a library gone: build afresh
        return _build_solver(opti, inputs, X, U, settings, key, barrier, path)


def _build_solver(opti: ca.Opti, inputs: list, X: list, U: list, settings: ExpertSettings,
                  key: str, barrier: float, path: Path) -> ca.Function:
    """``_cached_solver``'s build: the solver made afresh and, compiled, saved at ``path``."""
    options = {"expand": True, "structure_detection": "auto", "debug": False,
               "print_time": False, "fatrop.print_level": 0, "fatrop.max_iter": settings.max_iter,
               "fatrop.tol": settings.tol, "fatrop.mu_init": barrier}
    x_all, u_all = ca.horzcat(*X), ca.horzcat(*U)
    root = cache_dir() / "jit"
    root.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix=f"{key}-", dir=root)) if settings.compiled else None
    if settings.compiled:
        options.update({"jit": True, "compiler": "shell", "jit_serialize": "link",
                        "jit_options": {"verbose": False, "cleanup": False,
                                        "directory": str(folder) + os.sep}})

    def build(flags: tuple[str, ...]) -> ca.Function:
        if settings.compiled:
            options["jit_options"]["flags"] = list(flags)
        opti.solver("fatrop", options)
        # CasADi writes the generated source to the working directory whatever the compiler's
        # folder: build in the entry's folder, not the user's
        with contextlib.chdir(folder or Path.cwd()):
            return opti.to_function("expert_nmpc", inputs + [x_all, u_all],
                                    [x_all[:NS, :], u_all],
                                    ["x0", "u_prev", "kappa", "road", "ref", "n_lo", "n_hi",
                                     "x_guess", "u_guess"], ["x", "u"])

    try:
        solve = build(JIT_FLAGS)
    except RuntimeError:
        if not settings.compiled:
            raise
        solve = build(PORTABLE_FLAGS)
    if settings.compiled:
        for leftover in folder.glob("*.o"):  # the library stays (the source is CasADi's to go)
            leftover.unlink(missing_ok=True)
        with atomic_output(path) as tmp:  # never a half-written cache entry
            solve.save(str(tmp))
    return solve
