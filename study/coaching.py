"""A coached session: students driving while a teacher watches them and speaks, its instructions logged.

``CoachedDriver`` is what the simulation loop drives with: every sample the students act, the
teacher sees the sample (the cars' state and the pedals just applied) and what it says is passed
to the students; what was said goes to each car's log on ``/coach/instruction``. With no teacher
it is the students alone.
"""

from __future__ import annotations

from pathlib import Path

from coach.instructions import CATEGORIES
from sim.logs.schema import TOPIC_INSTRUCTION
from sim.driver import Observation


class CoachedDriver:
    """Students (``drivers.human.HumanDriver``) with a teacher (``coach.oracle.OracleTeacher``,
    ``coach.online.ModelTeacher`` or None: anything with ``watch(obs, throttle, brake)``)."""

    def __init__(self, students, teacher=None) -> None:
        self.students, self.teacher = students, teacher
        self.name = students.name
        self._said: list = []

    def act(self, obs: Observation):
        controls = self.students.act(obs)
        if self.teacher is not None:
            # the teacher sees the sample as the log holds it (state and the pedals applied with
            # it), so the online coach's windows are the offline ones; what it says is heard now
            # and acted on after each student's latency
            spoken = self.teacher.watch(obs, controls.throttle, controls.brake)
            if spoken:
                self.students.hear(spoken)
                self._said.extend(spoken)
        return controls

    def messages(self):
        """The instructions spoken since the last call, as log messages."""
        out = [(ins.car, TOPIC_INSTRUCTION, ins.t_s, {
            "t": ins.t_s, "category": ins.category, "source": ins.source,
            "probabilities": dict(zip(CATEGORIES, ins.probabilities or (0.0,) * len(CATEGORIES)))})
            for ins in self._said]
        self._said = []
        return out


def shipped_coach() -> Path | None:
    """The coach checkpoint shipped in ``assets/coach`` (trained by ``trackcoach train``), if
    there is one."""
    import assets

    path = Path(assets.__file__).parent / "coach"
    return path if (path / "config.json").exists() else None


def teacher_for(spec: str, track, line, n_cars: int, gamma: float = 0.0, seed=0):
    """The teacher a coach name stands for: ``none`` (None), ``oracle``, ``model:PATH`` (a
    checkpoint; ``model`` alone: the shipped one) or ``placebo:PATH`` (yoked to that model's
    timing, categories drawn with ``seed``). An unknown name or a bad checkpoint is a
    ``ValueError`` naming it."""
    from coach.oracle import OracleSettings, OracleTeacher

    if spec == "none":
        return None
    if spec == "oracle":
        return OracleTeacher(line, track.length_m, n_cars, OracleSettings(gamma=gamma))
    for kind in ("model", "placebo"):
        if spec == kind or spec.startswith(kind + ":"):
            from coach.online import Coach, ModelTeacher

            path = spec[len(kind) + 1:] if spec.startswith(kind + ":") else shipped_coach()
            if not path:
                raise ValueError(f"coach {kind}: no checkpoint given and none shipped "
                                 f"({kind}:PATH)")
            teacher = ModelTeacher(Coach(path, n_cars), track, line)
            if kind == "placebo":
                from coach.placebo import PlaceboTeacher

                teacher = PlaceboTeacher(teacher, seed)
            return teacher
    raise ValueError(f"unknown coach {spec!r}; known: none, oracle, model:PATH, placebo:PATH")
