"""Fixtures of the study tests: a tiny study driven once through the command, whose logs the
study's and the viewer's slow tests read, and 10 s of two students for the quick tier's."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from study.cli import main
from coach.coaching import shipped_coach
from study.experiment.protocol import load_study
from tests.conftest import made_once

GROUPS = """
[[groups]]
name = "placebo"
condition = "placebo"
subjects = 1

[[groups]]
name = "none"
condition = "none"
subjects = 1
"""
TINY = 'name = "tiny"\nseed = 4\n[phases]\npractice = 2\ntraining = 1\nretention = 1\n' + GROUPS


def _file(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    """A placebo subject against an uncoached one, two practice laps (the first from rest) and a
    lap each of training and retention, driven through the command (once for the run: tests
    read its folder, and one that would change it copies it first)."""
    if shipped_coach() is None:
        pytest.skip("no coach checkpoint shipped in assets/coach")

    def make(tmp: Path) -> None:
        path = _file(tmp, TINY)
        assert main(["study", "--config", str(path), "--out", str(tmp / "out"),
                     "--workers", "2"]) == 0

    tmp = made_once(tmp_path_factory, "tiny_study", make)
    return load_study(tmp / "s.toml"), tmp / "out"


@pytest.fixture(scope="session")
def short_logs(tmp_path_factory) -> list[Path]:
    """Two students' first 10 s from a standing start, taught by the oracle: logs as a study
    writes them, short enough for the quick tier."""
    from drivers.profiles import profile
    from study.experiment.session import Session, drive_session, profile_metadata

    students = (profile("novice"), profile("intermediate"))

    def make(out: Path) -> None:
        logs = tuple(str(out / f"student_{k:03d}.mcap") for k in range(len(students)))
        drive_session(Session(profiles=students, coach="oracle", duration_s=10.0, seed=2,
                              logs=logs, car_metadata=tuple(map(profile_metadata, students))))

    out = made_once(tmp_path_factory, "short_logs", make)
    return [out / f"student_{k:03d}.mcap" for k in range(len(students))]


@pytest.fixture(scope="session")
def cluster(tmp_path_factory):
    """A Ray head on 127.0.0.1 with two CPUs, started as a user starts a cluster's head, its
    address; stopped after the session.

    The head runs under ``ray start --block``, whose processes die with it: stopping it stops
    this cluster alone (``ray stop`` would stop every Ray on the machine, a parallel test
    worker's and a user's included).
    """
    pytest.importorskip("ray")
    ray = Path(sys.executable).with_name("ray")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    temp = tmp_path_factory.mktemp("ray")
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    with open(temp / "head.log", "w") as log:
        head = subprocess.Popen(
            [str(ray), "start", "--head", "--block", f"--port={port}",
             "--node-ip-address=127.0.0.1", "--num-cpus=2", "--include-dashboard=false",
             "--disable-usage-stats", f"--temp-dir={temp}"],
            env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        # the head writes its address there once it is up, just before it blocks
        deadline = time.monotonic() + 180.0
        while not (temp / "ray_current_cluster").exists():
            assert head.poll() is None, (temp / "head.log").read_text()[-2000:]
            assert time.monotonic() < deadline, "the Ray head did not start in 180 s"
            time.sleep(0.5)
        yield f"127.0.0.1:{port}"
    finally:
        head.terminate()
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait()
