"""The placebo teacher: it speaks when the trained coach would, and says a category drawn at random.

A study's sham arm. Yoked to the model (``coach.online.ModelTeacher``), it keeps the model's rate,
its timing and its minimum interval, so a student hears as much, as often and at the same
moments as under the model; only the content is gone: each category is drawn uniformly from
``CATEGORIES``, whatever the model chose. Any difference between the model arm and this one is
what the model said, not that something was said.
"""

from __future__ import annotations

import numpy as np

from coach.instructions import CATEGORIES, Instruction, Teacher


class PlaceboTeacher(Teacher):
    """The sham ``Teacher``: the model teacher's moments, categories drawn at random."""

    def __init__(self, model_teacher: Teacher, seed) -> None:
        self.model = model_teacher
        self.rng = np.random.default_rng(seed)

    def watch(self, obs, throttle, brake) -> list[Instruction]:
        said = self.model.watch(obs, throttle, brake)
        return [Instruction(ins.t_s, ins.car, CATEGORIES[int(self.rng.integers(len(CATEGORIES)))],
                            "placebo") for ins in said]
