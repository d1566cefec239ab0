"""When a teacher speaks: a bar that falls while it is silent and rises each time it speaks, so that it speaks once every interval on average, never within a minimum gap of its last word.

The oracle and the trained coach share the rule (``SpeakingBar``); each gives it, at every decision
of every car, the score of its most urgent category (the oracle its judged error, about 1 for a
clear one; the coach the odds of its most probable category, weighed, ``coach.online``). A score
above the car's bar is spoken, and the bar rises by ``exp(bar_step)``; over ``interval_s`` of
silence it falls by as much. A teacher that judges errors larger than usual therefore speaks about
the largest, at its own mean rate, whatever the scale of its scores.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BAR_LIMITS = (0.05, 20.0)  # the oracle's bar stays within these scores (its judged errors)


@dataclass(frozen=True)
class SpeakingSettings:
    """How often a teacher speaks.

    Attributes:
      interval_s: the mean interval between instructions it aims for.
      min_gap_s: the shortest interval between two instructions.
      bar_step: how far (log) its bar moves after an instruction; the bar falls by the same
        amount over ``interval_s`` of silence.
      start_bar: the score an instruction needs at first.
      bar_low, bar_high: the bar stays within these scores (a bar that ran away while a car
        is silent for long, or after a burst of large scores, would take many words to
        return).
    """

    interval_s: float = 4.0
    min_gap_s: float = 1.5
    bar_step: float = 0.3
    start_bar: float = 1.0
    bar_low: float = BAR_LIMITS[0]
    bar_high: float = BAR_LIMITS[1]

    def validate(self, what: str = "speaking") -> SpeakingSettings:
        checks = {"interval_s": self.interval_s > 0.0,
                  "min_gap_s": 0.0 <= self.min_gap_s < self.interval_s,
                  "bar_step": self.bar_step > 0.0,
                  "bar_low": 0.0 < self.bar_low < self.bar_high,
                  "start_bar": self.bar_low <= self.start_bar <= self.bar_high}
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"{what} settings: {name} = {getattr(self, name)!r} is out of "
                                 "range")
        return self

    def to_dict(self) -> dict:
        return {"interval_s": self.interval_s, "min_gap_s": self.min_gap_s,
                "bar_step": self.bar_step, "start_bar": self.start_bar,
                "bar_low": self.bar_low, "bar_high": self.bar_high}


class SpeakingBar:
    """The rule for a batch of cars: one bar and one last word per car."""

    def __init__(self, n_cars: int, settings: SpeakingSettings = SpeakingSettings()) -> None:
        self.cfg = settings.validate()
        self.bar = np.full(int(n_cars), self.cfg.start_bar)
        self.last_spoken_s = np.full(int(n_cars), -np.inf)
        self.needed = self.bar.copy()

    def speak(self, t_s: float, dt_s: float, score: np.ndarray, quiet: np.ndarray | None = None
              ) -> np.ndarray:
        """The cars (indices) that speak at time ``t_s``, ``dt_s`` after the last decision, with
        their best category's ``score`` [cars]; ``quiet`` [cars] marks cars no word may go to
        (their bars fall all the same)."""
        self.bar *= np.exp(-self.cfg.bar_step * dt_s / self.cfg.interval_s)
        self.needed = self.bar.copy()  # what a word needed at this decision
        ready = (t_s - self.last_spoken_s >= self.cfg.min_gap_s - 1e-9) & \
            (np.asarray(score, dtype=float) > self.bar)
        if quiet is not None:
            ready &= ~np.asarray(quiet, dtype=bool)
        cars = np.flatnonzero(ready)
        self.last_spoken_s[cars] = t_s
        self.bar[cars] *= np.exp(self.cfg.bar_step)
        np.clip(self.bar, self.cfg.bar_low, self.cfg.bar_high, out=self.bar)
        return cars
