"""The instruction vocabulary the coach speaks and the drivers hear, shared by both.

The paper's taxonomy of a professional instructor's vehicle-related utterances at Thunderhill:
brake, accelerate, adjust the lateral position (left, right) and turn. The order of ``CATEGORIES``
is the order of every multi-label vector (data-set labels, model outputs) and is fixed.
"""

from __future__ import annotations

from dataclasses import dataclass

CATEGORIES: tuple[str, ...] = ("brake", "accelerate", "stay_left", "stay_right", "turn")
INDEX: dict[str, int] = {name: i for i, name in enumerate(CATEGORIES)}
SOURCES: tuple[str, ...] = ("oracle", "model", "placebo")


class InstructionError(ValueError):
    """An instruction outside the vocabulary."""


def category_index(category: str) -> int:
    """The position of ``category`` in ``CATEGORIES``; an unknown one is an error naming it."""
    try:
        return INDEX[category]
    except KeyError:
        raise InstructionError(f"unknown instruction {category!r}; the vocabulary is "
                               f"{', '.join(CATEGORIES)}") from None


@dataclass(frozen=True)
class Instruction:
    """One spoken instruction.

    Attributes:
      t_s: simulation time it was spoken.
      car: the car (of a batch) it was spoken to.
      category: one of ``CATEGORIES``.
      source: who spoke (one of ``SOURCES``).
      probabilities: the speaker's probability per category (a rule-based teacher gives 1 for
        the category it chose), in ``CATEGORIES`` order.
    """

    t_s: float
    car: int
    category: str
    source: str
    probabilities: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        category_index(self.category)
        if self.source not in SOURCES:
            raise InstructionError(f"unknown instruction source {self.source!r}; known: "
                                   f"{', '.join(SOURCES)}")
