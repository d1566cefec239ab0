"""A coached session: students driving while a teacher watches them and speaks, its instructions logged.

``CoachedDriver`` is what the simulation loop drives with: every sample it shows the teacher what
each car is doing (station, offset, speed, yaw rate and the pedals of the previous sample), passes
what the teacher says to the students, and lets them act; what was said goes to each car's log
on ``/coach/instruction``. With no teacher it is the students alone.
"""

from __future__ import annotations

import numpy as np

from coach.instructions import CATEGORIES
from sim.recording import TOPIC_INSTRUCTION
from sim.run import Observation


class CoachedDriver:
    """Students (``drivers.human.HumanDriver``) with a teacher (``coach.oracle.OracleTeacher``
    or None)."""

    def __init__(self, students, teacher=None) -> None:
        self.students, self.teacher = students, teacher
        self.name = students.name
        self._pedals = None
        self._said: list = []

    def act(self, obs: Observation):
        st, pos = obs.state, obs.position
        if self.teacher is not None:
            throttle, brake = self._pedals if self._pedals is not None else \
                (np.zeros(st.t.size), np.zeros(st.t.size))
            spoken = self.teacher.observe(float(st.t[0]), pos.s, pos.n, st.vx, st.yaw_rate,
                                          throttle, brake)
            if spoken:
                self.students.hear(spoken)
                self._said.extend(spoken)
        controls = self.students.act(obs)
        self._pedals = (controls.throttle.copy(), controls.brake.copy())
        return controls

    def messages(self):
        """The instructions spoken since the last call, as log messages."""
        out = [(ins.car, TOPIC_INSTRUCTION, ins.t_s, {
            "t": ins.t_s, "category": ins.category, "source": ins.source,
            "probabilities": dict(zip(CATEGORIES, ins.probabilities or (0.0,) * len(CATEGORIES)))})
            for ins in self._said]
        self._said = []
        return out
