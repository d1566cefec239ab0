"""``trackcoach drive``: one session driven and logged (a scripted manoeuvre, the expert or a student taught by a coach), or a validation scenario measured."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from study.cli.options import CliError, add_options, config_from
from study.experiment.session import (DRIVERS, LAP_ALLOWANCE_S, Session, drive_session,
                                      profile_metadata)

DEFAULT_DURATION_S = 300.0  # a session without a lap count


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    parser.description = ("Drive one car (a scripted manoeuvre, the expert or a human-proxy "
                          "student, coached or not) on a track and write its MCAP log; or drive "
                          "a validation scenario on its own ground and measure it.")
    add_options(parser, Session, ["track", "vehicle", "driver", ("--speed", "speed_mps"),
                                  ("--duration", "duration_s"), "laps", "seed", "coach",
                                  "accuracy"],
                defaults={"driver": "path_follower"},
                help={"driver": f"who drives: {', '.join(DRIVERS)}",
                      "laps": "stop after this many laps",
                      "duration_s": f"longest run, s (default: {LAP_ALLOWANCE_S:g} s a lap "
                                    f"with --laps, else {DEFAULT_DURATION_S:g} s)",
                      "coach": "who teaches the human proxy: none, oracle, mirror (the "
                               "oracle's errors reversed), random (random categories at random "
                               "moments), model:CHECKPOINT or placebo:CHECKPOINT (random "
                               "categories when the model would speak)"})
    parser.add_argument("--scenario", help="drive a validation scenario instead (accel, "
                        "top_speed, skidpad, braking, step_steer, rest, lap), on its own ground, "
                        "and measure it")
    parser.add_argument("--profile", default="intermediate",
                        help="the human proxy's profile (novice, intermediate, advanced)")
    parser.add_argument("--out", required=True, help="MCAP log to write")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from vehicles.params import load_vehicle

    out = Path(args.out)
    if out.is_dir() or not out.parent.is_dir() and out.parent.exists():
        raise CliError(f"{out}: --out must be a file path, not a folder")
    if args.scenario:
        from study.tools.validate import SCENARIOS, measure_log, table

        params = load_vehicle(args.vehicle)
        if args.scenario not in SCENARIOS:
            raise CliError(f"unknown scenario {args.scenario!r}; known: {', '.join(SCENARIOS)}")
        SCENARIOS[args.scenario].run(params, out)
        print(table(measure_log(args.scenario, out, params)))
        print(f"log {out}")
        return 0
    if args.driver not in DRIVERS:
        raise CliError(f"--driver {args.driver!r}: unknown; known: {', '.join(DRIVERS)}")
    if args.duration_s is not None and args.duration_s <= 0:
        raise CliError(f"--duration must be positive, got {args.duration_s:g}")
    load_vehicle(args.vehicle)  # a bad parameter file is named before anything is built
    extra = {}
    if args.driver == "human":
        from drivers.profiles import ProfileError, profile

        try:
            student = profile(args.profile)
        except ProfileError as exc:
            raise CliError(str(exc)) from None
        extra = {"profiles": (student,), "car_metadata": (profile_metadata(student),)}
    elif args.coach != "none":
        raise CliError(f"--coach {args.coach}: only a human proxy hears a coach")
    session = config_from(Session, args, logs=(str(out),), **extra)
    if session.duration_s is None and session.laps is None:
        session = dataclasses.replace(session, duration_s=DEFAULT_DURATION_S)
    # a coach or checkpoint that cannot teach is the user's mistake (study.cli.options)
    driven = drive_session(session, on_solve=lambda m: print(m, file=sys.stderr, flush=True))
    result = driven.result
    if args.driver == "expert":
        stats = driven.driver.stats
        ms = np.array(stats.solve_ms)
        print(f"expert     {ms.size} solves, median {np.median(ms):.1f} ms, 99th percentile "
              f"{np.percentile(ms, 99):.1f} ms, {stats.fallbacks} fallbacks, "
              f"{stats.recoveries} recovery periods")
    for lap in result.laps:
        print(f"lap {lap.lap}: {lap.lap_time:.2f} s, out of bounds {lap.out_of_bounds_fraction:.1%}"
              f"{'' if lap.valid else ' (invalid)'}")
    t_end = float(result.samples["t"][-1, 0])
    print(f"drove {t_end:.1f} s, {'valid' if result.valid[0] else 'DIVERGED'}; log {out}")
    return 0 if result.valid[0] else 1
