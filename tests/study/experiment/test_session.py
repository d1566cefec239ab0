"""Sessions as data: a description that cannot be driven is named before anything is built, and a driven session's log says what the session was."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from drivers.human import profile
from sim.logs.reader import read_log
from sim.logs.schema import TOPIC_LAP
from study.experiment.session import (LAP_ALLOWANCE_S, Session, SessionError, drive_session,
                                      profile_metadata)


@pytest.mark.parametrize("fields, name", [
    ({"driver": "human"}, "profiles"),
    ({"driver": "rest", "profiles": (profile("novice"),)}, "profiles"),
    ({"driver": "juggler"}, "driver"),
    ({"driver": "rest", "coach": "oracle", "duration_s": 1.0}, "coach"),
    ({"driver": "rest"}, "duration_s"),
    ({"driver": "rest", "duration_s": 1.0, "logs": ("a.mcap", "b.mcap")}, "logs"),
    ({"driver": "human", "profiles": (profile("novice"),) * 2, "student_ids": (4,), "laps": 1},
     "student_ids"),
])
def test_a_session_that_cannot_be_driven_is_named(fields: dict, name: str) -> None:
    with pytest.raises(SessionError, match=f"session: {name} = "):
        Session(**fields).validate()


def test_a_session_travels_to_a_worker_as_it_is() -> None:
    session = Session(profiles=(profile("novice"), profile("advanced")), student_ids=(3, 9),
                      coach="oracle", laps=2, coached_laps=(1, 2), lap_phases=("a", "b"))
    assert pickle.loads(pickle.dumps(session)) == session.validate()
    assert session.cars == 2


def test_a_driven_session_logs_what_it_was(tmp_path: Path) -> None:
    log = tmp_path / "rest.mcap"
    student = profile("novice")
    driven = drive_session(Session(driver="rest", duration_s=1.0, seed=5, logs=(str(log),),
                                   metadata={"study": "tiny"},
                                   car_metadata=(profile_metadata(student),)))
    assert driven.driver.name == "rest" and bool(driven.result.valid[0])
    meta = read_log(log).metadata
    assert meta["driver"] == "rest" and meta["coach"] == "none" and meta["seed"] == "5"
    assert meta["study"] == "tiny" and meta["driver_profile"] == "novice"
    assert '"compliance"' in meta["profile"]
    assert TOPIC_LAP not in read_log(log).topics  # a second at rest completes no lap
    assert LAP_ALLOWANCE_S == 240.0
