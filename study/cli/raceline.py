"""``trackcoach raceline``: the minimum-time racing line of a track solved from a cold start, written as the racing-line CSV and a figure by speed."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from study.cli.options import CliError, add_options
from study.experiment.session import Session


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    from drivers.raceline import RacelineSettings

    parser.description = ("Solve the minimum-time lap (CasADi, IPOPT) from a cold start; write "
                          "the racing-line CSV and a PNG by speed.")
    add_options(parser, Session, ["track", "vehicle"])
    add_options(parser, RacelineSettings, [("--ds", "ds_m")])
    parser.add_argument("--out", help="racing-line CSV (default: out/TRACK_VEHICLE.csv)")
    parser.add_argument("--png", help="figure (default: beside the CSV)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from drivers.raceline import RacelineSettings, cache_key, solve_raceline
    from study.analysis.figures import raceline_view
    from tracks.catalog import load_track
    from tracks.racing_line import write_raceline_csv
    from vehicles.params import load_vehicle

    track = load_track(args.track)
    params = load_vehicle(args.vehicle)
    if not 0.5 <= args.ds_m <= 20.0:
        raise CliError(f"--ds must be between 0.5 and 20 m, got {args.ds_m:g}")
    settings = RacelineSettings(ds_m=args.ds_m)
    print(f"solving    {track.name}, {params.name}, stations every {args.ds_m:g} m ...",
          file=sys.stderr, flush=True)
    line, report = solve_raceline(track, params, settings)
    out = Path(args.out) if args.out else Path("out") / f"{track.name}_{params.name}.csv"
    png = Path(args.png) if args.png else out.with_suffix(".png")
    write_raceline_csv(line, out, {"track": track.name, "vehicle": params.name,
                                   "key": cache_key(track, params, settings)})
    raceline_view(track, line, png)
    gap = report.qss_lap_time_s / line.lap_time_s - 1.0
    print(f"lap time   {line.lap_time_s:.2f} s (top speed {line.vx_mps.max() * 3.6:.0f} km/h)")
    print(f"solve      {report.solve_s:.1f} s in {report.iterations} iterations "
          f"({report.status}); model built in {report.build_s:.1f} s; {report.stations} "
          f"stations of {report.ds_m:.2f} m")
    print(f"cross-check quasi-steady-state lap along the line {report.qss_lap_time_s:.2f} s "
          f"({gap:+.1%})")
    print(f"written    {out}, {png}")
    return 0
