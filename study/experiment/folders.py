"""Output folders claimed by one run: a record file names the run, and a folder of another run, or with outputs of an unknown one, is refused before anything is written.

A data set, a population run and a study each write into a folder that they may have to resume.
The folder is theirs once it holds their record (``manifest.json``, ``population.json``,
``study.json``); run again with the same record it resumes, with another it is refused and left
alone, and a folder that already holds outputs but no record (another tool's, or a run whose
record was lost) is refused too: the run could not tell which of them are its own.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tracks.files import atomic_write_text, read_json


@dataclass(frozen=True)
class Claim:
    """What makes a folder one run's.

    Attributes:
      record: the file (JSON) in the folder that names the run.
      key: the record's field that identifies the run ('' : the whole record).
      outputs: the glob, relative to the folder, of the run's outputs.
      what: the run's kind, as messages name it ("data set", "study").
    """

    record: str
    key: str
    outputs: str
    what: str


def claim_folder(directory: str | Path, claim: Claim, record: dict,
                 error: type[Exception] = ValueError,
                 read: Callable[[Path], dict] | None = None) -> tuple[dict, bool]:
    """Make ``directory`` this run's folder, or check that it is: returns the record it holds
    and whether it was claimed just now (the record written). A folder of another run, an
    unreadable record or outputs without a record raise ``error`` naming the file; ``read``
    reads a held record (and may refuse it with its own error)."""
    directory = Path(directory)
    path = directory / claim.record
    if path.exists():
        held = read(path) if read is not None else read_json(path, error)
        mine = held.get(claim.key) == record.get(claim.key) if claim.key else held == record
        if not mine:
            name = f"{claim.key} {held.get(claim.key)}" if claim.key else held
            raise error(f"{path}: holds another {claim.what} ({name}); use another folder")
        return held, False
    found = sorted(directory.glob(claim.outputs)) if directory.is_dir() else []
    if found:
        raise error(f"{directory}: holds {claim.outputs} of an unknown run ({found[0].name}, "
                    f"no {claim.record}); use another folder")
    atomic_write_text(path, json.dumps(record, indent=1, sort_keys=True) + "\n")
    return record, True
