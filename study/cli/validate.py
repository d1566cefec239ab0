"""``trackcoach validate``: the vehicle's validation scenarios driven (or their logs re-measured) against the published figures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from study.cli.options import CliError, add_options
from study.experiment.session import Session


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    parser.description = "Validate models against published figures."
    sub = parser.add_subparsers(dest="validate_command", required=True, metavar="WHAT")
    p = sub.add_parser("vehicle", help="run the vehicle scenarios and print the table")
    add_options(p, Session, ["vehicle"])
    p.add_argument("--out", default="out/validate", help="folder for the scenario logs")
    p.add_argument("--from", dest="source",
                   help="measure the logs already in this folder instead of driving")
    p.add_argument("--only", nargs="+", metavar="SCENARIO", help="run only these scenarios")
    p.set_defaults(func=_vehicle)


def _vehicle(args: argparse.Namespace) -> int:
    from study.tools.validate import SCENARIOS, measure_log, run_scenario, table
    from vehicles.params import load_vehicle

    params = load_vehicle(args.vehicle)
    names = args.only or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        raise CliError(f"unknown scenario {unknown[0]!r}; known: {', '.join(SCENARIOS)}")
    figures = []
    for name in names:
        if args.source:
            figures += measure_log(name, Path(args.source) / f"{name}.mcap", params)
        else:
            print(f"running {name} ...", file=sys.stderr, flush=True)
            figures += run_scenario(name, params, Path(args.out))
    print(table(figures))
    return 0 if all(f.passed for f in figures) else 1
