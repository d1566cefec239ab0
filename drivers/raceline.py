"""Minimum-time racing line: a periodic optimal-control problem over a full lap, solved by IPOPT.

Direct collocation (trapezoidal) of the single-track model of ``drivers.ocp_vehicle`` on uniform
stations in s: the lap time is the integral of dt/ds; the car stays inside the track edges less
half its width and a margin, its axles within their friction ellipses and below their slip limit
and its drive within the powertrain's envelope, over the road's grades and crests. The cold start
is the quasi-steady-state speed profile on the centre line. The whole NLP is one station function
(SX) mapped over the stations and called on MX variables: IPOPT gets exact sparse derivatives,
each a map of the station function's own, and the problem builds in half a second where a
station-by-station SX graph takes six for CasADi to differentiate.

A solved line is written as the racing-line CSV of DESIGN.md and cached per track and vehicle
parameter file: the cache key is the hash of both files' contents and of the solve settings.
``resolve_raceline`` is the one way a session gets its line: shipped, cached or solved.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np

from drivers.ocp_vehicle import KN, NU, NX, OcpVehicle, dynamics, scales
from drivers.qss import qss_lap
from tracks.files import cache_root
from tracks.geometry import Track
from tracks.racing_line import (RacelineError, RacingLine, read_meta, read_raceline_csv,
                                shipped_path, write_raceline_csv)
from tracks.tum_csv import tum_csv_text
from vehicles.params import VehicleParams

SOLVER_VERSION = 4  # bump when the formulation changes: cached lines then solve afresh


@dataclass(frozen=True)
class SolveReport:
    """How a solve went.

    Attributes:
      stations: number of collocation stations.
      ds_m: station spacing.
      iterations: IPOPT iterations.
      solve_s: wall time of IPOPT.
      build_s: wall time of building the problem.
      status: IPOPT's return status.
      qss_lap_time_s: the quasi-steady-state lap time along the optimised line.
      cached: True if the line came from the cache.
    """

    stations: int
    ds_m: float
    iterations: int
    solve_s: float
    build_s: float
    status: str
    qss_lap_time_s: float
    cached: bool = False


@dataclass(frozen=True)
class RacelineSettings:
    """Settings of a solve.

    Attributes:
      ds_m: station spacing asked for (the lap is divided into whole stations).
      margin_m: distance kept from the track edges beyond half the car's width.
      steer_rate_weight: penalty on the change of steering between stations (smoothness).
      force_rate_weight: penalty on the change of drive and brake forces.
      max_iter: IPOPT iteration limit.
      grip_scale: friction of the optimiser's tyres relative to the parameter file's. The
        single-track model holds 1.02 g steady state on a 60 m skidpad where the simulated car
        holds 0.93 g (its four tyres' combined slip and load transfer cost more than the axle
        model's), so the line the simulator's car can drive asks for 0.91 of the grip.
      slip_limit: most slip on either axle, in units of the tyre's peak slip. At the peak a
        tyre has no force left to give a correction; 0.85 of it keeps nearly all the force
        (about 98% of the peak) and leaves the car a margin that a driver can use.
    """

    ds_m: float = 2.5
    margin_m: float = 0.3
    steer_rate_weight: float = 20.0
    force_rate_weight: float = 1e-3
    max_iter: int = 3000
    grip_scale: float = 0.91
    slip_limit: float = 0.85


def _line_geometry(track: Track, s: np.ndarray, n: np.ndarray, ds: float):
    xy = track.to_xy(s, n)
    d = (np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)) / (2 * ds)
    dd = (np.roll(xy, -1, axis=0) - 2 * xy + np.roll(xy, 1, axis=0)) / ds ** 2
    psi = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    kappa = (d[:, 0] * dd[:, 1] - d[:, 1] * dd[:, 0]) / np.linalg.norm(d, axis=1) ** 3
    return xy, psi, kappa


def solve_raceline(track: Track, params: VehicleParams,
                   settings: RacelineSettings = RacelineSettings(),
                   verbose: bool = False) -> tuple[RacingLine, SolveReport]:
    """Solve the minimum-time lap of ``track`` for the vehicle ``params`` from a cold start."""
    t_build = time.perf_counter()
    v = OcpVehicle.from_params(params)
    n_st = int(round(track.length_m / settings.ds_m))
    ds = track.length_m / n_st
    s = np.arange(n_st) * ds
    kappa = track.curvature(s)
    road = track.road_profile(s)
    wl, wr = track.widths(s)
    half = v.width_m / 2 + settings.margin_m
    n_max, n_min = wl - half, -(wr - half)
    if np.any(n_max <= n_min):
        k = int(np.argmax(n_min - n_max))
        raise RacelineError(f"{track.name}: track is {wl[k] + wr[k]:.2f} m wide at s = {s[k]:.0f} m,"
                            f" narrower than the car's {2 * half:.2f} m with its margin")

    x_scale, u_scale = scales()
    f = dynamics(v, settings.grip_scale)
    fmap = f.map(n_st)
    X = ca.MX.sym("X", NX, n_st)
    U = ca.MX.sym("U", NU, n_st)
    Xs = X * x_scale[:, None]
    Us = U * u_scale[:, None]
    dx, dt, g = fmap(Xs, Us, kappa[None, :], road.T)
    nxt = np.roll(np.arange(n_st), -1)
    defects = (Xs[:, nxt] - Xs - ds / 2 * (dx + dx[:, nxt])) / x_scale[:, None]
    d_u = Us[:, nxt] - Us
    lap_time = ca.sum2(ds / 2 * (dt + dt[:, nxt]))
    cost = lap_time + settings.steer_rate_weight * ca.sumsqr(d_u[0, :]) + \
        settings.force_rate_weight * ca.sumsqr(d_u[1:, :])
    # drive and brake together waste energy: a small product penalty keeps them apart
    cost += 1e-2 * ca.sum2(Us[1, :] * (-Us[2, :]))
    w = ca.veccat(X, U)
    constraints = ca.veccat(defects, g)
    nlp = {"x": w, "f": cost, "g": constraints}

    # bounds, in scaled units
    lbx_x = np.tile(np.array([2.0, -10.0, -3.0, 0.0, -1.0])[:, None], (1, n_st))
    ubx_x = np.tile(np.array([v.top_speed_mps, 10.0, 3.0, 0.0, 1.0])[:, None], (1, n_st))
    lbx_x[3], ubx_x[3] = n_min, n_max
    lbx_u = np.tile(np.array([-v.max_steer_rad, 0.0, -v.brake_force_n / KN])[:, None], (1, n_st))
    ubx_u = np.tile(np.array([v.max_steer_rad, v.drive_force_n / KN, 0.0])[:, None], (1, n_st))
    lbx = np.concatenate([(lbx_x / x_scale[:, None]).ravel(order="F"),
                          (lbx_u / u_scale[:, None]).ravel(order="F")])
    ubx = np.concatenate([(ubx_x / x_scale[:, None]).ravel(order="F"),
                          (ubx_u / u_scale[:, None]).ravel(order="F")])
    lim = settings.slip_limit
    lbg_path = np.tile(np.array([-np.inf, -np.inf, -np.inf, -lim, -lim]), n_st)
    lbg = np.concatenate([np.zeros(NX * n_st), lbg_path])
    ubg = np.concatenate([np.zeros(NX * n_st), np.tile(np.array([1.0, 1.0, 1.0, lim, lim]), n_st)])

    # cold start: the quasi-steady-state lap on the centre line
    q = qss_lap(v, ds, kappa, settings.grip_scale, road)
    speed = np.clip(q.speed_mps, 3.0, v.top_speed_mps)
    x0 = np.vstack([speed, np.zeros(n_st), speed * kappa, np.zeros(n_st), np.zeros(n_st)])
    force = v.mass_kg * q.ax_mps2 + v.drag_npm2s2 * speed ** 2 + v.rolling_n
    u0 = np.vstack([np.clip(v.wheelbase_m * kappa, -v.max_steer_rad, v.max_steer_rad),
                    np.clip(force, 0.0, None) / KN, np.clip(force, None, 0.0) / KN])
    w0 = np.concatenate([(x0 / x_scale[:, None]).ravel(order="F"),
                         (u0 / u_scale[:, None]).ravel(order="F")])
    w0 = np.clip(w0, lbx, ubx)
    # the barrier falls monotonically from IPOPT's 0.1: from the QSS start this takes fewer
    # iterations than the adaptive rule on six of the seven tracks, to the same lap within
    # 0.02 s (Thunderhill 106 against 301, Brands Hatch 125 against 472, Oschersleben 117
    # against 501, Monza 237 against 488, Spielberg 341 against 457; Norisring 214 against 51)
    solver = ca.nlpsol("raceline", "ipopt", nlp, {
        "ipopt.print_level": 5 if verbose else 0, "print_time": False, "ipopt.max_iter": settings.max_iter,
        "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4, "ipopt.mu_strategy": "monotone",
        "ipopt.linear_solver": "mumps", "ipopt.sb": "yes"})
    build_s = time.perf_counter() - t_build
    t_solve = time.perf_counter()
    sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    solve_s = time.perf_counter() - t_solve
    stats = solver.stats()
    status = stats["return_status"]
    if not stats["success"] and status != "Solved_To_Acceptable_Level":
        raise RacelineError(f"{track.name}: the racing-line solver did not converge ({status}, "
                            f"{stats['iter_count']} iterations)")
    wsol = np.asarray(sol["x"]).ravel()
    xs = wsol[:NX * n_st].reshape(n_st, NX).T * x_scale[:, None]
    us = wsol[NX * n_st:].reshape(n_st, NU).T * u_scale[:, None]
    dt_ds = np.asarray(f.map(n_st)(xs, us, kappa[None, :], road.T)[1]).ravel()
    t = np.concatenate([[0.0], np.cumsum(ds / 2 * (dt_ds + np.roll(dt_ds, -1)))])
    lap = float(t[-1])
    xy, psi, k_line = _line_geometry(track, s, xs[3], ds)
    vx = xs[0]
    ax = (np.roll(vx, -1) - vx) / np.diff(t)
    line = RacingLine(s_m=s, x_m=xy[:, 0], y_m=xy[:, 1], psi_rad=psi, kappa_radpm=k_line,
                      vx_mps=vx, ax_mps2=ax, n_m=xs[3], t_s=t[:-1], delta_rad=us[0],
                      vy_mps=xs[1], r_radps=xs[2], lap_time_s=lap)
    # the independent check: a point mass along the optimised line's own curvature and length
    seg = np.linalg.norm(np.diff(np.vstack([xy, xy[:1]]), axis=0), axis=1)
    check = qss_lap(v, float(seg.mean()), k_line, settings.grip_scale, road)
    report = SolveReport(stations=n_st, ds_m=ds, iterations=int(stats["iter_count"]),
                         solve_s=solve_s, build_s=build_s, status=status,
                         qss_lap_time_s=check.lap_time_s)
    return line, report


def cache_key(track: Track, params: VehicleParams, settings: RacelineSettings) -> str:
    # the parameter values, not the file's bytes: a reworded note does not call for a new line
    blob = json.dumps({"track": tum_csv_text(track), "vehicle": repr(params),
                       "settings": settings.__dict__, "version": SOLVER_VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def resolve_raceline(track: Track, params: VehicleParams,
                     settings: RacelineSettings = RacelineSettings(),
                     on_solve: Callable[[str], None] | None = None) -> tuple[RacingLine, Path]:
    """The racing line of ``track`` for ``params`` and its file, the same for every caller: the
    line shipped in ``assets/racelines`` where it was solved from these very inputs (its key),
    else a line solved earlier into the cache, else a fresh solve written to the cache.
    ``on_solve(message)`` is called before a solve (one takes tens of seconds)."""
    key = cache_key(track, params, settings)
    shipped = shipped_path(track.name, params.name)
    if shipped.exists() and read_meta(shipped).get("key") == key:
        return read_raceline_csv(shipped), shipped
    path = cache_root() / "racelines" / f"{track.name}_{params.name}_{key}.csv"
    if path.exists():
        return read_raceline_csv(path), path
    if on_solve is not None:
        on_solve(f"solving the racing line of {track.name} for {params.name} ...")
    line, _ = solve_raceline(track, params, settings)
    write_raceline_csv(line, path, {"track": track.name, "vehicle": params.name, "key": key})
    return line, path
