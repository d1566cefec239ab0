"""Shared fixtures: the reference data in ../shared (tests that need it skip when it is absent),
the session's cache of compiled solvers, and folders made once for every test worker."""

from __future__ import annotations

import os
import shutil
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


@pytest.fixture(scope="session", autouse=True)
def compiled_cache(request, tmp_path_factory):
    """One cache of compiled solvers for every run of the tests and the commands they run, in
    pytest's cache folder (``.pytest_cache/d/trackcoach``; a temporary one where pytest's cache
    is off), never the user's own: each solver compiles once, not once a run (nor once a test
    worker: a solver is built under a lock). A solver's key holds its formulation's source, so a
    changed one compiles afresh."""
    cache = getattr(request.config, "cache", None)
    path = cache.mkdir("trackcoach") if cache is not None else \
        tmp_path_factory.mktemp("trackcoach_cache")
    old = os.environ.get("TRACKCOACH_CACHE")
    os.environ["TRACKCOACH_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("TRACKCOACH_CACHE", None)
    else:
        os.environ["TRACKCOACH_CACHE"] = old
