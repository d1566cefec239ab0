"""Output folders claimed by one run: the same run resumes there, another run's folder or outputs without a record are refused and left alone."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from study.experiment.folders import Claim, claim_folder

CLAIM = Claim(record="run.json", key="digest", outputs="logs/*", what="study")


def test_a_new_folder_is_claimed_and_the_same_run_resumes(tmp_path: Path) -> None:
    folder = tmp_path / "out"
    held, claimed = claim_folder(folder, CLAIM, {"digest": "a", "laps": 3})
    assert claimed and held == {"digest": "a", "laps": 3}
    assert json.loads((folder / "run.json").read_text()) == held
    (folder / "logs").mkdir()
    (folder / "logs" / "subject_000.mcap").write_bytes(b"x")
    again, claimed = claim_folder(folder, CLAIM, {"digest": "a", "laps": 3})
    assert not claimed and again == held


def test_another_runs_folder_is_refused_and_left_alone(tmp_path: Path) -> None:
    claim_folder(tmp_path, CLAIM, {"digest": "a"})
    before = (tmp_path / "run.json").read_bytes()
    with pytest.raises(ValueError, match=r"run.json: holds another study \(digest a\)"):
        claim_folder(tmp_path, CLAIM, {"digest": "b"})
    assert (tmp_path / "run.json").read_bytes() == before
    whole = Claim(record="run.json", key="", outputs="logs/*", what="population run")
    with pytest.raises(KeyError, match="holds another population run"):
        claim_folder(tmp_path, whole, {"digest": "a", "more": 1}, error=KeyError)


def test_outputs_without_a_record_are_refused(tmp_path: Path) -> None:
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "student_000.mcap").write_bytes(b"x")
    with pytest.raises(ValueError, match=r"logs/\* of an unknown run \(student_000.mcap, no "
                                         r"run.json\)"):
        claim_folder(tmp_path, CLAIM, {"digest": "a"})
    assert not (tmp_path / "run.json").exists()


def test_an_unreadable_record_is_named(tmp_path: Path) -> None:
    (tmp_path / "run.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"run.json: unreadable \(JSONDecodeError\)"):
        claim_folder(tmp_path, CLAIM, {"digest": "a"})
