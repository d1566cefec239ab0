"""``trackcoach log``: logs rewritten in another encoding (``convert``)."""

from __future__ import annotations

import argparse


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    from sim.logs.writer import ENCODINGS

    parser.description = "Work on MCAP logs."
    sub = parser.add_subparsers(dest="log_command", required=True, metavar="WHAT")
    convert = sub.add_parser(
        "convert", help="rewrite a log in another encoding, every field kept",
        description="Rewrite a finished log in another encoding: the high-rate topics "
                    "(/vehicle/state, /vehicle/controls, /tf) in protobuf by default, every "
                    "other topic, the metadata and the attachments as they were. NEW must not "
                    "exist; nothing is left under its name if the conversion fails.")
    convert.add_argument("old", help="the log to read (JSON or protobuf)")
    convert.add_argument("new", help="the log to write")
    convert.add_argument("--encoding", choices=ENCODINGS, default="protobuf",
                         help="the new log's encoding of the high-rate topics (default: "
                              "protobuf)")
    convert.set_defaults(func=run_convert)


def run_convert(args: argparse.Namespace) -> int:
    from sim.logs.convert import convert_log

    # a log that cannot be read or converted is a LogFileError: one line, the file named
    written = convert_log(args.old, args.new, args.encoding)
    for topic, (count, encoding) in written.items():
        print(f"{topic:20s} {count:7d} messages  {encoding}")
    print(f"written    {args.new}")
    return 0
