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
