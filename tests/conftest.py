"""Shared fixtures: the reference data in ../shared (tests that need it skip when it is absent),
the session's cache of compiled solvers, and folders made once for every test worker."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import filelock
import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared"
TUMFTM = SHARED / "tracks" / "tumftm"
THUNDERHILL_SURVEY = SHARED / "tracks" / "thunderhill_west"
TUM_TRACKS = ("BrandsHatch", "Monza", "Norisring", "Oschersleben", "Spielberg", "Zandvoort")


def tum_csv(name: str) -> Path:
    path = TUMFTM / f"{name}.csv"
    if not path.exists():
        pytest.skip(f"reference track {path} is absent (../shared not laid out beside the repo)")
    return path


def made_once(tmp_path_factory, name: str, make: Callable[[Path], None]) -> Path:
    """A folder ``name`` that ``make`` fills, once for the whole run: the suite runs over
    parallel workers (pytest-xdist), each with its own session, and a session fixture that drives
    a study would otherwise be driven once by each. The first worker to ask makes it under a
    lock, in the folder the workers' temporary folders share; the others wait and read it. A
    worker that failed half way leaves no mark, and the next to ask makes it afresh. What the
    folder holds is then read, never changed, by the tests."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:  # one process: a session is the run
        folder = tmp_path_factory.mktemp(name)
        make(folder)
        return folder
    root = tmp_path_factory.getbasetemp().parent
    folder, made = root / name, root / f"{name}.made"
    with filelock.FileLock(f"{folder}.lock"):
        if not made.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            make(folder)
            made.touch()
    return folder


@pytest.fixture(scope="session")
def survey_dir() -> Path:
    if not THUNDERHILL_SURVEY.is_dir():
        pytest.skip(f"survey data {THUNDERHILL_SURVEY} is absent (../shared not beside the repo)")
    return THUNDERHILL_SURVEY


# builds the compiled solvers of an expert planning every PERIOD seconds, run as ``python -c
# _BUILD PERIOD``: the slow tests drive with the expert's (20 Hz) and the students' (10 Hz)
_BUILD = """
import sys
from drivers.expert import ExpertDriver, ExpertSettings
from tracks.catalog import load_track
from tracks.racing_line import read_raceline_csv, shipped_path
from vehicles.params import load_vehicle
ExpertDriver(load_track("thunderhill_west"),
             read_raceline_csv(shipped_path("thunderhill_west", "lc500")), load_vehicle(),
             ExpertSettings(plan_period_s=float(sys.argv[1])))
"""


_BUILDS = pytest.StashKey[list]()  # the build processes pytest_sessionstart started


def _session_cache(config) -> Path | None:
    """The run's cache of compiled solvers (``compiled_cache``), None where pytest's cache is
    off (each worker then has a temporary one of its own)."""
    cache = getattr(config, "cache", None)
    return None if cache is None else Path(cache.mkdir("trackcoach"))


def pytest_sessionstart(session) -> None:
    """On a fresh cache the first test that drives a car compiles its solvers (a minute or two
    each), and the tests behind it wait on it: the run starts both builds at once, beside the
    first tests, and a test that needs one waits on its lock (``drivers.expert``) and loads it.
    Started once for the run, by the process that starts the workers."""
    if hasattr(session.config, "workerinput"):  # a test worker: its controller started them
        return
    path = _session_cache(session.config)
    if path is None:
        return
    from drivers.expert import ExpertSettings
    from drivers.human import PLAN_PERIOD_S

    env = {**os.environ, "TRACKCOACH_CACHE": str(path),
           "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                          os.environ.get("PYTHONPATH", "")])}
    session.config.stash[_BUILDS] = [
        subprocess.Popen([sys.executable, "-c", _BUILD, repr(period_s)], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for period_s in (ExpertSettings().plan_period_s, PLAN_PERIOD_S)]


def pytest_sessionfinish(session) -> None:
    for build in session.config.stash.get(_BUILDS, []):
        if build.poll() is None:  # the run ended first (a narrow selection, an interrupt)
            build.kill()
        build.wait()



@pytest.fixture(scope="session", autouse=True)
def compiled_cache(request, tmp_path_factory):
    """One cache of compiled solvers for every run of the tests and the commands they run, in
    pytest's cache folder (``.pytest_cache/d/trackcoach``; a temporary one where pytest's cache
    is off), never the user's own: each solver compiles once, not once a run (nor once a test
    worker: a solver is built under a lock). A solver's key holds its formulation's source, so a
    changed one compiles afresh."""
    path = _session_cache(request.config) or tmp_path_factory.mktemp("trackcoach_cache")
    old = os.environ.get("TRACKCOACH_CACHE")
    os.environ["TRACKCOACH_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("TRACKCOACH_CACHE", None)
    else:
        os.environ["TRACKCOACH_CACHE"] = old
