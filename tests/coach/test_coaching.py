"""Coaching in the loop: the placebo speaks when the model would and says anything; a gated teacher is heard only in the coached laps."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from coach.coaching import PhaseGate
from coach.instructions import CATEGORIES, Instruction
from coach.placebo import PlaceboTeacher


def test_the_placebo_speaks_when_the_model_would_and_says_anything() -> None:
    class Yoke:
        def __init__(self):
            self.k = 0

        def watch(self, obs, throttle, brake):
            self.k += 1
            return [Instruction(0.1 * self.k, self.k % 3, "brake", "model", (0.9,) * 5)]

    placebo = PlaceboTeacher(Yoke(), seed=0)
    said = [placebo.watch(None, None, None)[0] for _ in range(2000)]
    assert [i.t_s for i in said] == pytest.approx([0.1 * k for k in range(1, 2001)])
    assert [i.car for i in said] == [k % 3 for k in range(1, 2001)]
    assert {i.source for i in said} == {"placebo"}
    counts = np.array([sum(i.category == c for i in said) for c in CATEGORIES])
    assert np.all(np.abs(counts - 400) < 4 * math.sqrt(400 * 0.8))  # uniform, whatever the model said


def test_the_coach_is_heard_only_in_the_coached_laps() -> None:
    class Everyone:
        def watch(self, obs, throttle, brake):
            return [Instruction(1.0, car, "turn", "oracle") for car in range(4)]

    gate = PhaseGate(Everyone(), 2, 5)
    obs = SimpleNamespace(position=SimpleNamespace(lap=np.array([0, 2, 4, 5])))
    assert [i.car for i in gate.watch(obs, None, None)] == [1, 2]


def test_the_ablations_informant_is_known_never_heard_nor_logged() -> None:
    """What the informant judges goes to the students' ``know`` each sample, what the teacher
    says to their ``hear``; only the teacher's words are logged."""
    from coach.coaching import CoachedDriver
    from sim.cars import Controls

    class Students:
        name = "human"

        def __init__(self):
            self.heard, self.known = [], []

        def act(self, obs):
            return Controls(np.zeros(1), np.zeros(1), np.zeros(1))

        def hear(self, instructions):
            self.heard += instructions

        def know(self, judgements):
            self.known += judgements

    class Says:
        def __init__(self, category, source):
            self.category, self.source = category, source

        def watch(self, obs, throttle, brake):
            return [Instruction(0.0, 0, self.category, self.source)]

    students = Students()
    driver = CoachedDriver(students, Says("brake", "oracle"), Says("turn", "oracle"))
    for _ in range(3):
        driver.act(None)
    assert [i.category for i in students.heard] == ["brake"] * 3
    assert [i.category for i in students.known] == ["turn"] * 3
    assert [m[3]["category"] for m in driver.messages()] == ["brake"] * 3
