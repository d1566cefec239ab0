"""The placebo teacher: it speaks when the trained coach would, and says a category drawn at random.

A study's sham arm. Yoked to the model (``coach.online.ModelTeacher``), it keeps the model's rate,
its timing and its minimum interval, so a student hears as much, as often and at the same
moments as under the model; only the content is gone: each category is drawn uniformly from
``CATEGORIES``, whatever the model chose. Any difference between the model arm and this one is
what the model said, not that something was said.
"""

from __future__ import annotations

import numpy as np

from coach.instructions import CATEGORIES, Instruction, Teacher, car_stream


class PlaceboTeacher(Teacher):
    """The sham ``Teacher``: the model teacher's moments, categories drawn at random."""

    def __init__(self, model_teacher: Teacher, seed, car_ids=None) -> None:
        """Each car draws from its own stream, keyed by ``seed`` and its number in its
        population (``car_ids``; by default its place in the batch)."""
        self.model = model_teacher
        self.seed, self.car_ids = seed, car_ids
        self._rng: dict[int, np.random.Generator] = {}

    def _stream(self, car: int) -> np.random.Generator:
        if car not in self._rng:
            number = car if self.car_ids is None else int(self.car_ids[car])
            self._rng[car] = car_stream(self.seed, number)
        return self._rng[car]

    def watch(self, obs, throttle, brake) -> list[Instruction]:
        said = self.model.watch(obs, throttle, brake)
        return [Instruction(ins.t_s, ins.car,
                            CATEGORIES[int(self._stream(ins.car).integers(len(CATEGORIES)))],
                            "placebo") for ins in said]
