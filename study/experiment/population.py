"""Sampled student populations: their sessions driven and logged, one MCAP log per student.

A population run samples ``students`` proxies (``drivers.profiles.sample_population``) with a seed,
drives them on one track for ``laps`` laps from a standing start, taught by the oracle or by
nobody, and logs each student's session as its own MCAP file (``logs/student_NNN.mcap``, its
``trackcoach.run`` metadata naming the student and its profile). The students are split over
worker processes; each student's random streams come from (seed, its number), so the split does
not change what anyone drives. ``study.analysis.population_summary`` reads the logs back.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

from study.experiment.folders import Claim, claim_folder
from study.experiment.session import (Session, check_world, drive_session, profile_metadata,
                                      resolve_line)
from tracks import DEFAULT_TRACK
from vehicles import DEFAULT_VEHICLE

LOGS = "logs"
CONFIG = "population.json"


class PopulationError(ValueError):
    """A population configuration or folder that cannot be used; ``str()`` names it."""


@dataclass(frozen=True)
class PopulationConfig:
    """A population run.

    Attributes:
      track: bundled track name or track file.
      vehicle: bundled vehicle name or parameter file.
      students: how many students are sampled.
      laps: laps each drives, the first from a standing start.
      seed: the population's seed (who the students are, and their noise).
      coach: ``none``, ``oracle``, ``mirror`` or ``random`` (``coach.coaching.teacher_for``).
      gamma: the oracle's weight of habit against the moment.
      accuracy: the share of the oracle's categories kept (the rest replaced at random).
      skill_low, skill_high: the range of skills sampled (0 novice, 1 intermediate).
    """

    track: str = DEFAULT_TRACK
    vehicle: str = DEFAULT_VEHICLE
    students: int = 8
    laps: int = 13
    seed: int = 0
    coach: str = "none"
    gamma: float = 0.0
    accuracy: float = 1.0
    skill_low: float = 0.0
    skill_high: float = 1.0

    def validate(self) -> PopulationConfig:
        checks = {"students": 1 <= self.students <= 256, "laps": 2 <= self.laps <= 50,
                  "coach": self.coach in ("none", "oracle", "mirror", "random"),
                  "gamma": 0.0 <= self.gamma <= 1.0,
                  "accuracy": 0.0 <= self.accuracy <= 1.0
                  and (self.accuracy == 1.0 or self.coach == "oracle"),
                  "skill_low": 0.0 <= self.skill_low <= self.skill_high,
                  "skill_high": self.skill_low <= self.skill_high <= 1.0}
        for name, ok in checks.items():
            if not ok:
                raise PopulationError(f"population: {name} = {getattr(self, name)!r} is out of "
                                      "range")
        return self


def log_path(directory: str | Path, student: int) -> Path:
    return Path(directory) / LOGS / f"student_{student:03d}.mcap"


POPULATION_CLAIM = Claim(record=CONFIG, key="", outputs=f"{LOGS}/*", what="population run")


def session_of(cfg: PopulationConfig, ids: list[int], directory: str | Path, line: str) -> Session:
    """The session of students ``ids`` of the population, driven together, each logged with its
    number and profile."""
    from drivers.profiles import sample_population

    everyone = sample_population(cfg.students, cfg.seed, (cfg.skill_low, cfg.skill_high))
    profiles = [everyone[i] for i in ids]
    return Session(
        track=cfg.track, vehicle=cfg.vehicle, line=line, driver="human",
        profiles=tuple(profiles), student_ids=tuple(ids), coach=cfg.coach, gamma=cfg.gamma,
        accuracy=cfg.accuracy, teacher_seed=(cfg.seed, 23), laps=cfg.laps, seed=cfg.seed,
        logs=tuple(str(log_path(directory, i)) for i in ids),
        metadata={"population_seed": str(cfg.seed)},
        car_metadata=tuple({"student": str(i), **profile_metadata(p)}
                           for i, p in zip(ids, profiles)))


def _drive_chunk(job, queue=None) -> tuple[int, ...]:
    """Drive one session of the population (a job of ``study.experiment.parallel``)."""
    drive_session(job, on_lap=None if queue is None else queue.put)
    return job.student_ids


def prepare(cfg: PopulationConfig, directory: str | Path) -> bool:
    """Make ``directory`` this run's folder, or check that it is (a folder of another run is a
    ``PopulationError`` naming it); whether the run was driven there already."""
    cfg.validate()
    check_world(cfg.track, cfg.vehicle)  # a bad track or vehicle claims no folder
    _, claimed = claim_folder(directory, POPULATION_CLAIM, asdict(cfg), PopulationError)
    return not claimed and all(log_path(directory, i).exists() for i in range(cfg.students))


def drive_population(cfg: PopulationConfig, directory: str | Path, workers: int | None = None,
                     progress=None, on_solve=None, line: str | Path = "") -> list[Path]:
    """Drive the population (over ``workers`` processes, the cores by default) into
    ``directory`` and return its logs; ``progress(k)`` is called as laps complete, ``k`` at a
    time; ``line`` the racing line's file (resolved here when not given). A folder of another
    run is a ``PopulationError``; a run driven there already is kept."""
    from study.experiment.parallel import run_jobs

    logs = [log_path(directory, i) for i in range(cfg.students)]
    if prepare(cfg, directory):
        return logs  # driven already: its finished logs are kept, not driven again
    line = str(line or resolve_line(cfg.track, cfg.vehicle, on_solve))
    workers = max(1, min(workers or os.cpu_count() or 1, cfg.students))
    jobs = [session_of(cfg, list(range(cfg.students))[k::workers], directory, line)
            for k in range(workers)]
    for _ in run_jobs(_drive_chunk, jobs, workers, progress=progress):
        pass
    return logs
