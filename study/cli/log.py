"""``trackcoach log``: what a log holds and how it is encoded (``info``), and logs rewritten in another encoding (``convert``)."""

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
    info = sub.add_parser(
        "info", help="a log's schema version and each topic's messages and encoding",
        description="Read a log (finished, or cut: up to its last complete chunk) and print its "
                    "log schema version and, per topic, its messages, their encoding (json or "
                    "protobuf) and schema.")
    info.add_argument("log", help="the log to read")
    info.set_defaults(func=run_info)


def run_info(args: argparse.Namespace) -> int:
    from sim.logs.reader import read_log

    log = read_log(args.log)  # an unreadable log is a LogFileError: one line, the file named
    state = "cut: read up to its last complete chunk" if log.truncated else "finished"
    print(f"log        {log.path} ({state}; log schema version {log.schema_version})")
    for topic, columns in log.topics.items():
        count = len(columns["log_time_ns"])
        print(f"{topic:20s} {count:7d} messages  {log.encodings[topic]:8s} {log.schemas[topic]}")
    return 0


def run_convert(args: argparse.Namespace) -> int:
    from sim.logs.convert import convert_log

    # a log that cannot be read or converted is a LogFileError: one line, the file named
    written = convert_log(args.old, args.new, args.encoding)
    for topic, (count, encoding) in written.items():
        print(f"{topic:20s} {count:7d} messages  {encoding}")
    print(f"written    {args.new}")
    return 0
