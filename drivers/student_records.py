"""The records a student driver keeps: what it drives this lap per corner, the words it will act on once its latency has passed, and what it did on each lap (for the analyses, not for the student)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Memory:
    """What each student drives this lap per corner, arrays [cars, corners]: its technique
    (``drivers.learning.Knowledge``) plus its trial.

    Attributes:
      entry_n_m, apex_n_m, exit_n_m: its own lateral offset of its intended line from the
        racing line's shape (positive left) from the braking point to the turn-in, at the apex
        and at the exit.
      grip: share of the line's cornering grip it uses.
      brake_late_m: how much later than its own braking curve it brakes (negative: earlier).
      turn_early_m: how much earlier than the racing line it turns in (negative: later).
      throttle_late_m: how far past the apex it waits before it accelerates.
    """

    entry_n_m: np.ndarray
    apex_n_m: np.ndarray
    exit_n_m: np.ndarray
    grip: np.ndarray
    brake_late_m: np.ndarray
    turn_early_m: np.ndarray
    throttle_late_m: np.ndarray


@dataclass
class Pending:
    """A word a student will act on once its latency has passed (at ``t_s``)."""

    t_s: float
    car: int
    category: str
    heard_s_m: float  # the station where the student heard it
    braking: bool = False  # its foot was on the brake when it heard it


@dataclass
class LapOutcome:
    """What one student did on one lap, per corner (arrays over corners).

    Attributes:
      car: the student.
      lap: the lap just completed (0-based).
      time_lost_s: time in each corner's section beyond the racing line's.
      off_samples: samples with two or more wheels off in each section.
      instructed: instructions acted on in each section.
    """

    car: int
    lap: int
    time_lost_s: np.ndarray
    off_samples: np.ndarray
    instructed: np.ndarray
