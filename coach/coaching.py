"""Coaching in the loop: students driving while a teacher watches them and speaks, the teacher a coach's name stands for, and a teacher heard only in the coached laps.

``CoachedDriver`` is what the simulation loop drives with: every sample the students act, the
teacher sees the sample (the cars' state and the pedals just applied) and what it says is passed
to the students; what was said goes to each car's log on ``/coach/instruction``. With no teacher
it is the students alone. ``teacher_for`` turns a coach's name (``none``, ``oracle``,
``mirror``, ``random``, ``model:PATH``, ``placebo:PATH``) into its ``Teacher``; ``PhaseGate``
keeps a teacher quiet outside a study's coached laps.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from coach.instructions import (CATEGORIES, Instruction, Judgement, Student, Teacher,
                                take_judgements)
from sim.driver import Driver, LogMessage, Observation
from sim.logs.schema import TOPIC_INSTRUCTION, TOPIC_SCORES

if TYPE_CHECKING:
    from sim.cars import Controls
    from tracks.geometry import Track
    from tracks.racing_line import RacingLine


class CoachError(ValueError):
    """A coach's name that stands for no teacher; ``str()`` names it."""


class CoachedDriver(Driver):
    """Students (a ``Student``, one per car) with a ``Teacher`` (or None: the students alone)."""

    def __init__(self, students: Student, teacher: Teacher | None = None,
                 informant: Teacher | None = None) -> None:
        """``informant``: the ablation's source of what a coach would say, handed to the
        students as knowledge of their errors' signs (their ``know``), never spoken nor
        logged."""
        self.students, self.teacher, self.informant = students, teacher, informant
        self.name = students.name
        self._said: list = []

    def act(self, obs: Observation) -> Controls:
        controls = self.students.act(obs)
        if self.informant is not None:
            known = self.informant.watch(obs, controls.throttle, controls.brake)
            take_judgements(self.informant)  # never logged: kept, they would pile up
            if known:
                self.students.know(known)
        if self.teacher is not None:
            # the teacher sees the sample as the log holds it (state and the pedals applied with
            # it), so the online coach's windows are the offline ones; what it says is heard now
            # and acted on after each student's latency
            spoken = self.teacher.watch(obs, controls.throttle, controls.brake)
            if spoken:
                self.students.hear(spoken)
                self._said.extend(spoken)
        return controls

    def messages(self) -> list[LogMessage]:
        """The instructions spoken since the last call, and the teacher's judgements (a
        rule-based teacher's scores at each decision), as log messages."""
        out = [(ins.car, TOPIC_INSTRUCTION, ins.t_s, {
            "t": ins.t_s, "category": ins.category, "source": ins.source,
            "probabilities": dict(zip(CATEGORIES, ins.probabilities or (0.0,) * len(CATEGORIES)))})
            for ins in self._said]
        self._said = []
        if self.teacher is not None:
            out.extend((j.car, TOPIC_SCORES, j.t_s, {"t": j.t_s, "scores": list(j.scores),
                                                     "bar": j.bar, "spoke": j.spoke})
                       for j in take_judgements(self.teacher))
        return out


def shipped_coach() -> Path | None:
    """The coach checkpoint shipped in ``assets/coach`` (trained by ``trackcoach train``), if
    there is one."""
    import assets

    path = Path(assets.__file__).parent / "coach"
    return path if (path / "config.json").exists() else None


def teacher_for(spec: str, track: Track, line: RacingLine, n_cars: int, gamma: float = 0.0,
                seed=0, accuracy: float = 1.0, car_ids=None) -> Teacher | None:
    """The teacher a coach name stands for: ``none`` (None), ``oracle`` (at ``accuracy``: each
    category kept with that probability, else another drawn), ``mirror`` (the oracle's errors
    reversed), ``random`` (a placebo at random moments at the oracle's rate), ``model:PATH`` (a
    checkpoint; ``model`` alone: the shipped one) or ``placebo:PATH`` (yoked to that model's
    timing). ``seed`` and ``car_ids`` (the cars' numbers in their population) key the random
    draws. An unknown name or an accuracy outside [0, 1] is a ``CoachError`` naming it, a bad
    checkpoint a ``CheckpointError``."""
    from coach.controls import AccurateOracle, MirrorTeacher, RandomPlacebo
    from coach.oracle import OracleSettings, OracleTeacher

    if not 0.0 <= accuracy <= 1.0:
        raise CoachError(f"coach {spec}: accuracy = {accuracy!r} is outside [0, 1]")
    if accuracy < 1.0 and spec != "oracle":
        raise CoachError(f"coach {spec}: only the oracle speaks at an accuracy "
                         f"(accuracy = {accuracy!r})")
    settings = OracleSettings(gamma=gamma)
    if spec == "none":
        return None
    if spec == "oracle":
        if accuracy < 1.0:
            return AccurateOracle(line, track.length_m, n_cars, accuracy, seed, car_ids, settings)
        return OracleTeacher(line, track.length_m, n_cars, settings)
    if spec == "mirror":
        return MirrorTeacher(line, track.length_m, n_cars, settings)
    if spec == "random":
        return RandomPlacebo(n_cars, seed, car_ids, settings)
    for kind in ("model", "placebo"):
        if spec == kind or spec.startswith(kind + ":"):
            from coach.online import Coach, ModelTeacher

            path = spec[len(kind) + 1:] if spec.startswith(kind + ":") else shipped_coach()
            if not path:
                raise CoachError(f"coach {kind}: no checkpoint given and none shipped "
                                 f"({kind}:PATH)")
            teacher = ModelTeacher(Coach(path, n_cars), track, line)
            if kind == "placebo":
                from coach.placebo import PlaceboTeacher

                teacher = PlaceboTeacher(teacher, seed, car_ids)
            return teacher
    raise CoachError(f"unknown coach {spec!r}; known: {', '.join(TEACHERS)}")


TEACHERS = ("none", "oracle", "mirror", "random", "model:PATH", "placebo:PATH")


class PhaseGate(Teacher):
    """A teacher heard only in the coached laps [``first_lap``, ``end_lap``): it watches every
    sample (its history stays whole), and what it says to a car outside that car's coached laps
    is dropped."""

    def __init__(self, teacher: Teacher, first_lap: int, end_lap: int) -> None:
        self.teacher, self.first, self.end = teacher, first_lap, end_lap
        self._judged: list[Judgement] = []

    def watch(self, obs: Observation, throttle, brake) -> list[Instruction]:
        said = self.teacher.watch(obs, throttle, brake)
        lap = obs.position.lap
        # its judgements of the cars in their coached laps (the others hear nothing)
        self._judged.extend(j for j in take_judgements(self.teacher)
                            if self.first <= int(lap[j.car]) < self.end)
        return [ins for ins in said if self.first <= int(lap[ins.car]) < self.end]

    def take_judgements(self) -> list[Judgement]:
        out, self._judged = self._judged, []
        return out
