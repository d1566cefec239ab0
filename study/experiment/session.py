"""Driving sessions as one frozen description and one function that builds and drives it: every data set, population, study and ``trackcoach drive`` goes through here.

A ``Session`` says what is driven (track, vehicle, the racing line's file), who drives (a batch
of human-proxy students with their profiles and numbers, the expert, or a scripted manoeuvre
driver), who teaches (a coach's name, heard in every lap or only in a study's coached laps),
the seed, how many laps, the phases the ``/lap`` messages name, and what is logged (one MCAP
path per car with the run's and each car's metadata). ``drive_session`` builds the world, the
drivers and the teacher from it and drives it; a session is therefore the same wherever it
runs: in this process, in a worker process or as a Ray task.

Seeds: a student's random streams come from (the session's ``seed``, its number in
``student_ids``), so a population split into batches drives as it would in one. Each caller says
how it derives a session's seed from its own: a population and a study pass their seed and the
students' numbers, a data set's shard ``k`` passes ``seed * 100003 + k`` (its students are
sampled afresh per shard).

The racing line is resolved once (``resolve_line``: shipped, cached or solved), before any
worker starts, and travels as its file's path; a session is cut after ``LAP_ALLOWANCE_S`` of
simulated time per lap (a car that cannot finish a lap in four minutes has stopped).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sim.driver import Driver, LogMessage, Observation
from tracks import DEFAULT_TRACK
from vehicles import DEFAULT_VEHICLE

if TYPE_CHECKING:
    from coach.instructions import Teacher
    from drivers.profiles import DriverProfile
    from sim.cars import Controls
    from sim.run import RunResult
    from tracks.geometry import Track
    from tracks.racing_line import RacingLine
    from vehicles.params import VehicleParams

LAP_ALLOWANCE_S = 240.0  # simulated time allowed per lap before a session is cut
SCRIPTED = ("path_follower", "accel", "braking", "step_steer", "rest")
DRIVERS = (*SCRIPTED, "expert", "human")


class SessionError(ValueError):
    """A session that cannot be built as described; ``str()`` names the field."""


@dataclass(frozen=True)
class Session:
    """One driving session, as data (it pickles to a worker as it is).

    Attributes:
      track: bundled track name or track file.
      vehicle: bundled vehicle name or parameter file.
      line: the racing line's file (``resolve_line``); '' resolves it when the session is built.
      driver: who drives, one of ``DRIVERS``: ``human`` (a student per profile), ``expert`` or
        a scripted manoeuvre driver.
      profiles: the students' profiles, one car each (``human`` only).
      student_ids: each student's number in its population, its random streams' key (empty:
        its place in this batch).
      coach: who teaches the students: ``none``, ``oracle``, ``mirror``, ``random``,
        ``model[:PATH]`` or ``placebo[:PATH]`` (``coach.coaching.teacher_for``).
      gamma: the oracle's (and the mirror's) weight of habit against the moment.
      accuracy: the share of the oracle's categories it keeps (the rest replaced at random).
      teacher_seed: the teacher's random draws (placebos' categories and moments, an oracle's
        replacements), with each student's number.
      coached_laps: the laps [first, end) in which the teacher is heard (None: every lap).
      laps: laps each car drives (None: until ``duration_s``).
      duration_s: the most simulated time (None: ``LAP_ALLOWANCE_S`` per lap).
      seed: the session's seed (the students' noise; the logs name it).
      lap_phases: each lap's study phase, carried by its ``/lap`` message.
      logs: one MCAP log path per car (empty: nothing is logged).
      metadata: the ``trackcoach.run`` metadata of every log (its ``coach`` defaults to
        ``coach``).
      car_metadata: each car's own metadata, one entry per log (empty: none).
      speed_mps: the scripted drivers' speed (path follower cap, braking entry, step steer).
      torch_threads: torch's threads for a model teacher (None: torch's default); a worker
        process takes one, so that workers do not share a core.
      knows_signs: the ablation: the students are handed what the oracle would say, at every
        lap, as knowledge of their errors' signs (``HumanDriver.know``), so that no coach tells
        them anything new.
      sector_times: the sectors of the lap-timer display the students see (0: none).
    """

    track: str = DEFAULT_TRACK
    vehicle: str = DEFAULT_VEHICLE
    line: str = ""
    driver: str = "human"
    profiles: tuple[DriverProfile, ...] = ()
    student_ids: tuple[int, ...] = ()
    coach: str = "none"
    gamma: float = 0.0
    accuracy: float = 1.0
    teacher_seed: int | Sequence[int] = 0
    coached_laps: tuple[int, int] | None = None
    laps: int | None = None
    duration_s: float | None = None
    seed: int = 0
    lap_phases: tuple[str, ...] = ()
    logs: tuple[str, ...] = ()
    metadata: dict[str, str] = field(default_factory=dict)
    car_metadata: tuple[dict[str, str], ...] = ()
    speed_mps: float = 25.0
    torch_threads: int | None = None
    knows_signs: bool = False
    sector_times: int = 0

    __hash__ = None  # it holds dicts: a description to drive, never a key

    @property
    def cars(self) -> int:
        return len(self.profiles) if self.driver == "human" else 1

    def validate(self) -> Session:
        """The session, checked; a field that cannot be driven is a ``SessionError`` naming it."""
        checks = {
            "driver": self.driver in DRIVERS,
            "profiles": (len(self.profiles) >= 1) == (self.driver == "human"),
            "student_ids": not self.student_ids or len(self.student_ids) == len(self.profiles),
            "coach": self.coach == "none" or self.driver == "human",
            "knows_signs": not self.knows_signs or self.driver == "human",
            "sector_times": self.sector_times == 0 or (self.driver == "human"
                                                       and self.sector_times > 0),
            "laps": self.laps is None or self.laps >= 1,
            "duration_s": (self.duration_s is None and self.laps is not None)
            or (self.duration_s is not None and self.duration_s > 0),
            "logs": not self.logs or len(self.logs) == self.cars,
            "car_metadata": not self.car_metadata or len(self.car_metadata) == len(self.logs),
        }
        for name, ok in checks.items():
            if not ok:
                raise SessionError(f"session: {name} = {getattr(self, name)!r} does not fit a "
                                   f"{self.driver!r} session of {self.cars} car(s)")
        return self

def profile_metadata(profile: DriverProfile) -> dict[str, str]:
    """A student's profile as log metadata: its name and every field (JSON)."""
    return {"driver_profile": profile.name,
            "profile": json.dumps(dataclasses.asdict(profile), sort_keys=True)}


def check_world(track: str, vehicle: str) -> None:
    """The track and vehicle load (a ``TrackFileError`` or ``ParameterError`` naming the file
    otherwise): checked before a run claims its folder."""
    from tracks.catalog import load_track
    from vehicles.params import load_vehicle

    load_track(track)
    load_vehicle(vehicle)


def resolve_line(track: str, vehicle: str,
                 on_solve: Callable[[str], None] | None = None) -> Path:
    """The racing-line file sessions on ``track`` with ``vehicle`` drive
    (``drivers.raceline.resolve_raceline``: the shipped line, else a cached one, else a fresh
    solve, which ``on_solve`` announces)."""
    from drivers.raceline import resolve_raceline
    from tracks.catalog import load_track
    from vehicles.params import load_vehicle

    return resolve_raceline(load_track(track), load_vehicle(vehicle), on_solve=on_solve)[1]


@dataclass
class Driven:
    """A driven session: the samples and laps (``sim.run.RunResult``) and the driver that
    drove them (the expert's solve times, the students' memories)."""

    result: RunResult
    driver: Driver


def drive_session(session: Session, on_lap: Callable[[int], None] | None = None,
                  on_solve: Callable[[str], None] | None = None) -> Driven:
    """Build ``session``'s world, drivers and teacher and drive it; ``on_lap(k)`` is called as
    ``k`` more laps complete (a progress bar), ``on_solve`` if its line must be solved."""
    from tracks.catalog import load_track
    from tracks.racing_line import read_raceline_csv
    from vehicles.params import load_vehicle

    session.validate()
    track, params = load_track(session.track), load_vehicle(session.vehicle)
    attachments = {}
    if session.driver in ("human", "expert"):
        path = Path(session.line) if session.line else resolve_line(session.track,
                                                                    session.vehicle, on_solve)
        line = read_raceline_csv(path)
        attachments["raceline.csv"] = ("text/csv", path.read_bytes())
    # the teacher before anything heavy: a coach that cannot teach is named before the world
    # and the students' planner are built (or compiled)
    teacher = _teacher(session, track, line) if session.driver == "human" else None
    from sim.run import drive
    from sim.world import build_world

    world = build_world(track, params)
    if session.driver == "human":
        from coach.coaching import CoachedDriver
        from drivers.human import HumanDriver

        students = HumanDriver(track, line, params, list(session.profiles), seed=session.seed,
                               control_dt_s=world.config.control_dt_s,
                               student_ids=list(session.student_ids) or None,
                               knows_signs=session.knows_signs,
                               sector_times=session.sector_times)
        informant = None
        if session.knows_signs:
            from coach.oracle import OracleTeacher

            informant = OracleTeacher(line, track.length_m, session.cars)
        driver: Driver = CoachedDriver(students, teacher, informant)
    elif session.driver == "expert":
        from drivers.expert import ExpertDriver

        driver = ExpertDriver(track, line, params)
    else:
        driver = _scripted(session.driver, track, params, session.speed_mps)
    duration_s = session.duration_s if session.duration_s is not None else \
        session.laps * LAP_ALLOWANCE_S
    result = drive(world, driver if on_lap is None else _Counting(driver, on_lap), duration_s,
                   n_cars=session.cars, log_paths=[Path(p) for p in session.logs],
                   laps=session.laps, seed=session.seed,
                   metadata={"coach": session.coach, **session.metadata},
                   car_metadata=list(session.car_metadata) or None,
                   attachments=attachments, lap_phases=session.lap_phases)
    return Driven(result, driver)


def _teacher(session: Session, track: Track, line: RacingLine) -> Teacher | None:
    """The teacher the session's coach names, heard in its coached laps only where it has
    them."""
    from coach.coaching import PhaseGate, teacher_for

    if session.torch_threads is not None and session.coach.split(":")[0] in ("model",
                                                                             "placebo"):
        import torch

        torch.set_num_threads(session.torch_threads)
    teacher = teacher_for(session.coach, track, line, session.cars, gamma=session.gamma,
                          seed=session.teacher_seed, accuracy=session.accuracy,
                          car_ids=list(session.student_ids) or None)
    if teacher is not None and session.coached_laps is not None:
        teacher = PhaseGate(teacher, *session.coached_laps)
    return teacher


def _scripted(name: str, track: Track, params: VehicleParams, speed_mps: float) -> Driver:
    """A scripted manoeuvre driver of the vehicle tests."""
    from drivers.scripted import BrakeFromSpeed, PathFollower, PedalSchedule, StepSteer

    if name == "path_follower":
        return PathFollower(track, speed_mps=speed_mps, lateral_g=0.6,
                            wheelbase_m=params.chassis.wheelbase_m)
    if name == "accel":
        return PedalSchedule(lambda t: 1.0 + 0.0 * t, name="accel")
    if name == "braking":
        return BrakeFromSpeed(entry_mps=speed_mps)
    if name == "step_steer":
        return StepSteer(speed_mps, 0.03, 5.0)
    return PedalSchedule(lambda t: 0.0 * t, lambda t: 0.3 + 0.0 * t, name="rest")


class _Counting(Driver):
    """A driver that reports each completed lap (for a progress bar) and passes its messages
    on."""

    def __init__(self, driver: Driver, on_lap: Callable[[int], None]) -> None:
        self.driver, self.on_lap = driver, on_lap
        self.name = driver.name
        self._lap: np.ndarray | None = None

    def act(self, obs: Observation) -> Controls:
        lap = obs.position.lap
        if self._lap is not None:
            done = int(np.sum(np.maximum(lap - self._lap, 0)))
            if done:
                self.on_lap(done)
        self._lap = lap.copy()
        return self.driver.act(obs)

    def messages(self) -> list[LogMessage]:
        return self.driver.messages()
