"""Shared fixtures: the reference data in ../shared (tests that need it skip when it is absent)."""

from __future__ import annotations

from pathlib import Path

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


@pytest.fixture(scope="session")
def survey_dir() -> Path:
    if not THUNDERHILL_SURVEY.is_dir():
        pytest.skip(f"survey data {THUNDERHILL_SURVEY} is absent (../shared not beside the repo)")
    return THUNDERHILL_SURVEY


@pytest.fixture(scope="session", autouse=True)
def compiled_cache(request, tmp_path_factory):
    """One cache of compiled solvers for every run of the tests and the commands they run, in
    pytest's cache folder (``.pytest_cache/d/trackcoach``; a temporary one where pytest's cache
    is off), never the user's own: each solver compiles once, not once a run. A solver's key
    holds its formulation's source, so a changed one compiles afresh."""
    import os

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
