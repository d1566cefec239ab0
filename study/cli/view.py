"""``trackcoach view``: logs served in a browser viewer (replay, ghost, coach, telemetry), the first one read while the viewer's stack imports."""

from __future__ import annotations

import argparse
import time

from study.cli.options import CliError, add_options, config_from
from study.review.config import ViewerConfig


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    parser.description = ("Serve a browser viewer of MCAP logs and print its address. The "
                          "first log is replayed; the others can be chosen, or raced as a ghost "
                          "(the second one is, at start). Only the logs named here are served.")
    parser.add_argument("logs", nargs="+", help="MCAP logs (a study's: DIR/logs/*.mcap)")
    add_options(parser, ViewerConfig, ["port", "host"])
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from study.review.replay import ParallelRead, ReplayError, check_logs, session_from

    started_s = time.perf_counter()
    try:
        paths = check_logs(args.logs)
        # the first log's states are read in a second process while this one imports the
        # track, MuJoCo and viser: on two cores that saves a second of the open time
        reading = ParallelRead(paths[0])
        from study.review.viewer import serve

        first = session_from(reading.result())
        serve(paths, config_from(ViewerConfig, args), first=first, started_s=started_s)
    except ReplayError as exc:
        raise CliError(str(exc)) from None
    return 0
