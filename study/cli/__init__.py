"""The ``trackcoach`` command line: a dispatcher that imports only the command it runs, one module per command beside it.

Each command's module (``study.cli.dataset`` for ``trackcoach dataset`` and so on) holds its
options, taken from the config dataclass they set (``study.cli.options``), beside its handler.
Building every command's parser would import every stack (the solver, the simulation, torch,
viser): the dispatcher names the commands and their one-line help, and only the chosen command's
module is imported and configured, so ``trackcoach view`` opens a log within its budget.

A user's mistake is one line ``trackcoach: error: ...`` on standard error and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from study.cli.options import EXIT_BAD_INPUT, user_errors

# command -> (its module in study.cli, its line in ``trackcoach --help``)
COMMANDS: dict[str, tuple[str, str]] = {
    "track": ("track", "list, show and build tracks"),
    "raceline": ("raceline", "solve the minimum-time racing line of a track"),
    "drive": ("drive", "drive one session (a scripted manoeuvre, the expert or a student) and "
                       "write an MCAP log"),
    "dataset": ("dataset", "generate a trajectory data set of window shards"),
    "population": ("population", "drive a sampled population of students and summarise "
                                 "their laps (histogram, practice curve)"),
    "train": ("train", "train the coach (multi-task imitation learning)"),
    "evaluate": ("evaluate", "judge a coach on held-out drivers, or run Table 3"),
    "study": ("study", "run a between-subjects coaching study and write its report"),
    "demo": ("study", "the main job: a small coaching study on the default track"),
    "view": ("view", "review logs in a browser: replay, ghost, coach, telemetry"),
    "log": ("log", "a log's topics and encodings; logs converted between encodings"),
    "validate": ("validate", "validate models against published figures"),
    "bench": ("bench", "measure performance budgets"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of ``trackcoach``, with ``command``'s options (every command's when None:
    that imports every command's module)."""
    parser = argparse.ArgumentParser(
        prog="trackcoach",
        description="MuJoCo vehicle-dynamics harness for computational driving coaching.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_line) in COMMANDS.items():
        p = sub.add_parser(name, help=help_line, description=help_line[0].upper() + help_line[1:]
                           + ".")
        if command is None or name == command:
            importlib.import_module(f"study.cli.{module}").configure(name, p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    chosen = argv[0] if argv and argv[0] in COMMANDS else None
    parser = build_parser(chosen or "")  # no command yet: only the list, nothing imported
    args = parser.parse_args(argv)
    args.command_line = argv  # what was asked, for the records that name their command
    try:
        return args.func(args)
    except user_errors() as exc:
        print(f"trackcoach: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # a path that cannot be written or read: the file and the reason
        print(f"trackcoach: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
