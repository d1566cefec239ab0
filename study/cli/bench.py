"""``trackcoach bench``: the performance budgets of DESIGN.md measured and printed beside the machine they ran on."""

from __future__ import annotations

import argparse

from study.cli.options import CliError, add_options

# sub-command -> (function of study.tools.bench, its help line, options, their help)
BENCHES = {
    "sim": ("bench_sim", "simulation cost and real-time factors", ["seconds", "batch"],
            {"seconds": "simulated time per measurement, s", "batch": "cars in the batch "
             "measurement"}),
    "raceline": ("bench_raceline", "cold-start racing-line solve time",
                 [("--track", "track_name"), ("--ds", "ds_m")],
                 {"track_name": "bundled track or track file", "ds_m": "station spacing, m"}),
    "coach": ("bench_coach", "online decision latency and batched inference", ["checkpoint"],
              {"checkpoint": "checkpoint (default: the shipped coach, else an untrained network "
               "of the default architecture)"}),
    "expert": ("bench_expert", "closed-loop NMPC solve times",
               [("--track", "track_name"), "seconds"],
               {"track_name": "bundled track or track file (its line shipped, cached or solved)",
                "seconds": "simulated time, s"}),
    "students": ("bench_students", "core-seconds per logged student lap (budget 3)",
                 ["students", "laps", "seed"],
                 {"students": "students driven together", "laps": "laps each",
                  "seed": "the students' population seed"}),
    "view": ("bench_view", "time for the viewer to open a log (budget 3 s for a 12-lap session)",
             ["repeats"], {"repeats": "openings to time"}),
    "logs": ("bench_logs", "a log's bytes a lap and read time, JSON against protobuf",
             [], {}),
    "study": ("bench_study", "the default study end to end (budget 10 minutes)",
              [("--config", "study"), "workers", ("--out", "directory")],
              {"study": "study file or bundled study", "workers": "worker processes",
               "directory": "keep the study's folder here (default: a temporary one)"}),
}


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    from study.tools import bench

    parser.description = "Measure the performance budgets of DESIGN.md."
    sub = parser.add_subparsers(dest="bench_command", required=True, metavar="WHAT")
    for what, (function, help_line, options, helps) in BENCHES.items():
        p = sub.add_parser(what, help=help_line, description=help_line[0].upper() +
                           help_line[1:] + ".")
        if what in ("view", "logs"):
            p.add_argument("log", help="the MCAP log to open (a study's subject log has 12 laps)")
        fn = getattr(bench, function)
        dests = add_options(p, fn, options, help=helps)
        if what in ("view", "logs"):
            dests = ["log", *dests]
        p.set_defaults(func=lambda args, fn=fn, dests=dests: _run(fn, dests, args))


def _run(fn, dests: list[str], args: argparse.Namespace) -> int:
    from study.experiment.protocol import StudyError
    from study.review.replay import ReplayError

    try:
        print(fn(**{d: getattr(args, d) for d in dests}))
    except (StudyError, ReplayError) as exc:
        raise CliError(str(exc)) from None
    return 0
