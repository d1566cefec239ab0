"""Sessions as data: a description that cannot be driven is named before anything is built, and a driven session's log says what the session was."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from drivers.profiles import profile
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


def test_a_study_chunk_is_one_session_through_every_phase(tmp_path: Path) -> None:
    from study.experiment.protocol import load_study
    from study.experiment.runner import chunks, log_path, session_of

    cfg = load_study("paper")
    chunk = next(c for c in chunks(cfg, 2) if c.condition == "model")
    session = session_of(cfg, chunk, tmp_path, "line.csv").validate()
    assert session.laps == cfg.laps and session.duration_s is None  # the lap allowance
    assert session.lap_phases == tuple(cfg.phase_of_lap())
    assert session.coached_laps == cfg.coached_laps() == (2, 10)
    assert session.coach == f"model:{cfg.group('model').checkpoint}"
    assert session.student_ids == chunk.ids and session.torch_threads == 1
    assert session.logs == tuple(str(log_path(tmp_path, i)) for i in chunk.ids)
    assert [m["subject"] for m in session.car_metadata] == [str(i) for i in chunk.ids]
    assert {m["group"] for m in session.car_metadata} == {"model"}
    assert session.metadata["coach"] == "model" and session.metadata["study_digest"] == \
        cfg.digest()


def test_a_control_group_is_a_session_with_its_teacher(tmp_path: Path) -> None:
    import tomllib

    from study.experiment.protocol import parse_study
    from study.experiment.runner import chunks, session_of

    text = ('[[groups]]\nname = "half"\ncondition = "oracle"\nsubjects = 2\naccuracy = 0.5\n'
            '[[groups]]\nname = "mirror"\ncondition = "mirror"\nsubjects = 2\n'
            '[[groups]]\nname = "random"\ncondition = "random"\nsubjects = 2\n')
    cfg = parse_study(tomllib.loads(text), tmp_path / "controls.toml")
    by_group = {c.group: session_of(cfg, c, tmp_path, "line.csv").validate()
                for c in chunks(cfg, 1)}
    assert (by_group["half"].coach, by_group["half"].accuracy) == ("oracle", 0.5)
    assert by_group["half"].metadata["accuracy"] == "0.5"
    assert (by_group["mirror"].coach, by_group["mirror"].accuracy) == ("mirror", 1.0)
    assert "accuracy" not in by_group["mirror"].metadata
    assert by_group["random"].coach == "random"
    assert by_group["random"].teacher_seed[:2] == (cfg.seed, 23)


def test_a_paired_study_drives_every_subject_under_every_condition_with_the_same_seeds(
        tmp_path: Path) -> None:
    import tomllib

    from study.experiment.protocol import parse_study
    from study.experiment.runner import chunks, pending, session_of

    text = ('design = "paired"\nsubjects = 10\n'
            '[[groups]]\nname = "none"\ncondition = "none"\n'
            '[[groups]]\nname = "oracle"\ncondition = "oracle"\n'
            '[[groups]]\nname = "mirror"\ncondition = "mirror"\n')
    cfg = parse_study(tomllib.loads(text), tmp_path / "twins.toml")
    batches = chunks(cfg, 2)
    assert sorted((c.group, i) for c in batches for i in c.ids) == \
        sorted((g, i) for g in ("none", "oracle", "mirror") for i in range(10))
    sessions = [session_of(cfg, c, tmp_path, "line.csv").validate() for c in batches]
    by_subject = {}
    for c, session in zip(batches, sessions):
        for i, student, log in zip(c.ids, session.profiles, session.logs):
            by_subject.setdefault(i, []).append((student, session.seed, session.teacher_seed,
                                                 Path(log).name))
            assert Path(log).name == f"subject_{i:03d}_{c.group}.mcap"
    for runs in by_subject.values():  # the same student, seeds and teacher's seed in each
        assert len(runs) == 3 and len({(r[0], r[1], r[2]) for r in runs}) == 1
    assert sessions[0].metadata["design"] == "paired"
    assert len(pending(cfg, tmp_path, 2)) == len(batches)


def test_a_population_split_drives_the_same_students(tmp_path: Path) -> None:
    from study.experiment.population import PopulationConfig, session_of

    cfg = PopulationConfig(students=4, laps=3, seed=2, coach="oracle")
    whole = session_of(cfg, [0, 1, 2, 3], tmp_path, "line.csv").validate()
    part = session_of(cfg, [1, 3], tmp_path, "line.csv").validate()
    assert part.profiles == (whole.profiles[1], whole.profiles[3])
    assert part.student_ids == (1, 3) and part.seed == whole.seed == 2
    assert part.coach == "oracle" and part.coached_laps is None
    assert [m["student"] for m in part.car_metadata] == ["1", "3"]
