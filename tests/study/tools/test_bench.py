"""The benchmarks: the machine line every figure is quoted with, and the viewer's open time measured in a fresh process."""

from __future__ import annotations

import re

from study.tools.bench import BUDGET_VIEW_OPEN_S, bench_logs, bench_view, machine


def test_the_machine_line_names_the_cores_and_the_speed() -> None:
    line = machine()
    assert line.startswith("machine ") and "cores" in line
    assert re.search(r"empty Python loop of 10\^6 in \d+ ms", line)


def test_bench_view_times_the_command_to_its_address(short_logs) -> None:
    report = bench_view(str(short_logs[0]), repeats=1)
    seconds = float(re.search(r"open\s+([\d.]+) s", report).group(1))
    assert 0.0 < seconds < 60.0
    assert f"budget {BUDGET_VIEW_OPEN_S:.0f} s" in report


def test_bench_logs_sets_a_session_log_beside_its_protobuf_twin(short_logs) -> None:
    from study.cli import main

    report = bench_logs(str(short_logs[0]))
    lines = {line.split()[0]: line for line in report.splitlines()}
    assert lines["machine"] == report.splitlines()[0]
    for encoding in ("json", "protobuf"):
        assert re.search(r"MB a lap \([\d.]+ MB\); read_log of its \d+ states and controls\s+"
                         r"[\d.]+ s; the column reader \(the viewer's fields\)\s+[\d.]+ s",
                         lines[encoding]), lines[encoding]
    share = float(re.search(r"protobuf ([\d.]+) of JSON's bytes", lines["share"]).group(1))
    assert 0.0 < share < 1.0  # a real session's log, smaller in protobuf
    # the lossless floor of the high-rate topics: below the protobuf log, above nothing
    floor = float(re.search(r"([\d.]+) of the JSON log's bytes", lines["floor"]).group(1))
    assert 0.0 < floor < share
    assert main(["bench", "logs", str(short_logs[0].with_name("absent.mcap"))]) == 2
