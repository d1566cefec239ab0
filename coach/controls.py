"""Control teachers that prove the mechanism: the mirror, the oracle at a given accuracy, and a placebo at random times.

If coaching helps a student because of what it is told, these must fail in known ways:

- ``MirrorTeacher`` is the oracle (``coach.oracle``) judging every error with its sign reversed:
  ``brake`` where the student is slower than the line, ``accelerate`` where it is faster past
  the apex, ``stay_left`` where it is already left of the line, ``turn`` where it turns more than
  the line does. It speaks as often, in the same places, with the same confidence: only the
  direction is wrong, so it should make students slower.
- ``AccurateOracle`` speaks exactly when the oracle does and replaces each category it says, with
  probability ``1 - accuracy``, by one of the other four drawn at random: the dose of
  information a teacher carries, from 1 (the oracle) down to 0.2 (every category as likely as
  any other, the placebo's content).
- ``RandomPlacebo`` speaks at random moments at the oracle's mean rate and minimum gap, a
  category drawn at random each time: the sound of coaching without its timing or content
  (beside ``coach.placebo``, which keeps the trained coach's timing).

Each draws from one random stream per car of its batch, keyed by the teacher's seed and the
car's number in its population, so a student hears the same whichever batch it is driven in.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from coach.instructions import CATEGORIES, Instruction, Judgement, Seat, Teacher, car_stream
from coach.oracle import OracleSettings, OracleTeacher

if TYPE_CHECKING:
    from sim.driver import Observation
    from tracks.racing_line import RacingLine


class MirrorTeacher(OracleTeacher):
    """The oracle with every error's sign reversed (see the module docstring)."""

    source = "mirror"
    error_sign = -1.0


def _streams(seed, car_ids) -> list[np.random.Generator]:
    return [car_stream(seed, i) for i in car_ids]


class AccurateOracle(Teacher):
    """The oracle whose every category is kept with probability ``accuracy``, else replaced by
    one of the others drawn at random."""

    def __init__(self, line: RacingLine, track_length_m: float, n_cars: int, accuracy: float,
                 seed=0, car_ids=None, settings: OracleSettings = OracleSettings()) -> None:
        """``car_ids`` are the cars' numbers in their population (their random streams' key;
        by default their places in the batch)."""
        if not 0.0 <= accuracy <= 1.0:
            raise ValueError(f"accuracy = {accuracy!r} is outside [0, 1]")
        self.oracle = OracleTeacher(line, track_length_m, n_cars, settings)
        self.accuracy = float(accuracy)
        self._rng = _streams(seed, range(n_cars) if car_ids is None else car_ids)
        self.spoken: list[Instruction] = []
        self._said: dict[tuple[float, int], str] = {}  # what it said in place of the oracle

    def take_judgements(self) -> list[Judgement]:
        """The oracle's judgements, each with the word this teacher said in its place."""
        out = [Judgement(j.t_s, j.car, j.scores, j.bar, self._said.get((j.t_s, j.car)))
               if j.spoke is not None else j for j in self.oracle.take_judgements()]
        self._said = {}
        return out

    def watch(self, obs: Observation, throttle, brake) -> list[Instruction]:
        out = []
        for ins in self.oracle.watch(obs, throttle, brake):
            rng = self._rng[ins.car]
            # both draws every time: whether one instruction is kept does not shift the draws
            # of the next
            keep, other = rng.uniform() < self.accuracy, int(rng.integers(len(CATEGORIES) - 1))
            said = ins.category
            if not keep:
                said = [c for c in CATEGORIES if c != ins.category][other]
            out.append(Instruction(ins.t_s, ins.car, said, "oracle",
                                   tuple(float(c == said) for c in CATEGORIES)))
            self._said[(ins.t_s, ins.car)] = said
        self.spoken.extend(out)
        return out


class RandomPlacebo(Teacher):
    """Instructions at random moments at the oracle's rate, categories drawn at random.

    Each car's gaps are the oracle's minimum gap plus an exponential draw, so they average the
    oracle's ``interval_s``; it considers speaking at the oracle's ``decide_hz``. Like the oracle
    it says nothing to a car off the road (two wheels or more), sliding or at its limit
    (``coach.instructions.Seat``) or crawling, and speaks at the first moment it may once it is
    due.
    """

    source = "random"

    def __init__(self, n_cars: int, seed=0, car_ids=None,
                 settings: OracleSettings = OracleSettings()) -> None:
        self.cfg = settings.validate()
        self.n = int(n_cars)
        self._rng = _streams(seed, range(self.n) if car_ids is None else car_ids)
        self._period_s = 1.0 / self.cfg.decide_hz
        self._next_decision_s = -np.inf
        # the first instruction at a random moment of the first interval
        self._due_s = np.array([r.uniform(0.0, self.cfg.interval_s) for r in self._rng])
        self._seat = Seat()
        self.spoken: list[Instruction] = []

    def _gap(self, car: int) -> float:
        """Car ``car``'s next gap between two instructions: on average the oracle's interval."""
        extra = self.cfg.interval_s - self.cfg.min_gap_s
        return self.cfg.min_gap_s + float(self._rng[car].exponential(extra))

    def watch(self, obs: Observation, throttle, brake) -> list[Instruction]:
        t = float(obs.state.t[0])
        if t < self._next_decision_s - 1e-9:
            return []
        self._next_decision_s = t + self._period_s
        quiet = (np.asarray(obs.position.wheels_off) >= 2) | \
            (np.asarray(obs.state.vx) < self.cfg.silent_speed_mps) | \
            self._seat.hands_full(t, obs.state.vx, obs.state.vy, obs.state.yaw_rate)
        out = []
        for car in np.flatnonzero((t >= self._due_s - 1e-9) & ~quiet):
            rng = self._rng[car]
            said = CATEGORIES[int(rng.integers(len(CATEGORIES)))]
            out.append(Instruction(t, int(car), said, self.source,
                                   tuple(float(c == said) for c in CATEGORIES)))
            self._due_s[car] = t + self._gap(car)
        self.spoken.extend(out)
        return out
