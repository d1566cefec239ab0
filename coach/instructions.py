"""The instruction vocabulary the coach speaks and the drivers hear, and the contracts of who speaks (``Teacher``) and who hears (``Student``).

The paper's taxonomy of a professional instructor's vehicle-related utterances at Thunderhill:
brake, accelerate, adjust the lateral position (left, right) and turn. The vocabulary is defined
with the log schemas (``sim.logs.schema``, whose ``/coach/instruction`` topic names it) and
re-exported here; the order of ``CATEGORIES`` is the order of every multi-label vector (data-set
labels, model outputs) and is fixed.

This is the one module of ``coach`` that ``drivers`` may read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from sim.driver import Driver
from sim.logs.schema import INSTRUCTION_CATEGORIES, INSTRUCTION_SOURCES

if TYPE_CHECKING:
    from sim.driver import Observation

# No teacher speaks to a car that slides this much (its sideslip, the lateral over the forward
# speed; a road car's sideslip at its cornering limit is a few degrees, this is about 8.5): a word
# takes the central stage of attention whatever it says (``drivers.human.ATTENTION_DELAY_S``), and
# a driver catching a slide needs every glance. `trackcoach study --config mechanism_oracle`
# driven at d48b5c6, before this rule (its report written at 2ccbc4b, whose table "Spins in
# training and the words before them" files each word by what its student was doing), has 6 of
# the oracle's 21 words to a sliding car followed by a spin within 3 s, against 18 of 784 heard
# on the brake and 3 of 2462 heard neither. Every teacher keeps the rule, the controls as the
# oracle, so that no arm is spared a cost another pays. (A teacher silent on the brake as well
# never says "brake later", the oracle's "accelerate" to a student braking early; tried, its
# students did not spin less in all.)
SLIDING_RAD = 0.15
# Nor does any teacher speak to a car at its limit: its combined acceleration, what an instructor
# in the passenger seat feels (``Seat``), at or above the lower end of the LC500's plausible
# steady-state grip (shared/reference/lc500.md: 0.90 to 1.05 g). A word there costs its driver
# the glance it needs most, as in a slide: `trackcoach study --config mechanism` driven at
# 50c2b7f, before this rule (its report written at 93928b8, which files words heard at the limit
# apart), has 15 of the oracle's 753 training words heard at the limit followed by a spin within
# 3 s, against 4 of 503 heard on the brake below it and none of 2005 heard neither (its students
# spun 19 times in training, the uncoached 11). The controls keep the rule as well.
AT_LIMIT_MPS2 = 0.90 * 9.81

CATEGORIES: tuple[str, ...] = INSTRUCTION_CATEGORIES
INDEX: dict[str, int] = {name: i for i, name in enumerate(CATEGORIES)}
SOURCES: tuple[str, ...] = INSTRUCTION_SOURCES


class InstructionError(ValueError):
    """An instruction outside the vocabulary."""


def sliding(vx_mps, vy_mps) -> np.ndarray:
    """Which cars slide (``SLIDING_RAD``), from their forward and lateral speeds (arrays)."""
    vx, vy = np.asarray(vx_mps, dtype=float), np.asarray(vy_mps, dtype=float)
    return np.abs(vy) >= SLIDING_RAD * np.maximum(np.abs(vx), 1.0)


def at_limit(accel_mps2) -> np.ndarray:
    """Which cars are at their limit (``AT_LIMIT_MPS2``), from their combined accelerations."""
    return np.asarray(accel_mps2, dtype=float) >= AT_LIMIT_MPS2


class Seat:
    """What an instructor in the passenger seat of each car of a batch feels: its combined
    acceleration, longitudinal from the change of its forward speed since it last felt it (a
    teacher feels at each of its decisions) and lateral from its speed and yaw rate; and
    whether its driver's hands are full (``sliding`` or ``at_limit``), when no teacher speaks."""

    def __init__(self) -> None:
        self._t_s: float | None = None
        self._vx: np.ndarray | None = None

    def accel_mps2(self, t_s: float, vx_mps, yaw_rate_radps) -> np.ndarray:
        """The cars' combined accelerations now (the longitudinal part 0 at the first feel)."""
        vx = np.asarray(vx_mps, dtype=float)
        lateral = vx * np.asarray(yaw_rate_radps, dtype=float)
        longitudinal = np.zeros_like(vx)
        if self._t_s is not None and t_s > self._t_s + 1e-9:
            longitudinal = (vx - self._vx) / (t_s - self._t_s)
        self._t_s, self._vx = float(t_s), vx.copy()
        return np.hypot(longitudinal, lateral)

    def hands_full(self, t_s: float, vx_mps, vy_mps, yaw_rate_radps) -> np.ndarray:
        """Which cars slide or are at their limit now (``vy_mps`` None: none slides)."""
        full = at_limit(self.accel_mps2(t_s, vx_mps, yaw_rate_radps))
        return full if vy_mps is None else full | sliding(vx_mps, vy_mps)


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


@dataclass(frozen=True)
class Judgement:
    """A rule-based teacher's decision about one car, spoken or not (what ``/coach/scores``
    logs).

    Attributes:
      t_s: simulation time of the decision.
      car: the car (of a batch) judged.
      scores: the teacher's weighted score per category (about 1 for a clear error), in
        ``CATEGORIES`` order.
      bar: the score a word needed then.
      spoke: the category spoken at this decision, or None.
    """

    t_s: float
    car: int
    scores: tuple[float, ...]
    bar: float
    spoke: str | None = None


def car_stream(seed, number: int):
    """A teacher's random stream for one car, keyed by the teacher's ``seed`` (an int or a
    sequence of them) and the car's number in its population, so that a student hears the same
    whichever batch it is driven in."""
    import numpy as np

    return np.random.default_rng([*np.atleast_1d(seed).astype(int).tolist(), int(number)])


class Teacher(Protocol):
    """Who watches a batch of cars and speaks (the oracle, the trained coach, the placebo):
    ``watch`` sees every sample, the cars' state with the pedals applied at it, and returns the
    instructions it speaks now (none, mostly)."""

    def watch(self, obs: Observation, throttle: np.ndarray, brake: np.ndarray
              ) -> list[Instruction]: ...


def take_judgements(teacher) -> list[Judgement]:
    """The judgements a teacher made since it was last asked (a rule-based teacher keeps them,
    ``take_judgements``; any other has none)."""
    take = getattr(teacher, "take_judgements", None)
    return take() if take is not None else []


class Student(Driver, Protocol):
    """A driver that hears: ``hear`` passes it the instructions just spoken to its cars, each
    naming the car it was spoken to."""

    def hear(self, instructions: list[Instruction]) -> None: ...
