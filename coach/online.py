"""The trained coach in the loop: its decision rule, and a teacher that watches the cars at 10 Hz and speaks.

``Coach.choose`` turns each car's instruction probabilities at a decision into an instruction or
none, as the oracle does with its judged errors: its most probable category (by calibrated
probability, the network's outputs less its training loss's class weights,
``coach.model.calibrated``; its odds weighed per category by offsets fitted on replayed sessions so
that its mix of words is the oracle's, ``coach.replay``) is spoken when that score clears the car's
speaking bar, the oracle's own rule (``coach.speaking``: a bar that falls while silent and rises
after each word, so that it speaks once every 4 s on average, and never within 1.5 s of its last
word). ``ModelTeacher`` keeps each car's last 4 s at 10 Hz (``coach.features``, the layout the
coach was trained on), builds every car's window and local map at each 10 Hz tick, runs the network
once for the whole batch and applies the rule per car.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import torch

from coach.features import HISTORY_STEPS, RATE_HZ, history_features, line_errors, local_map
from coach.instructions import CATEGORIES, Instruction, Seat, Teacher
from coach.checkpoint import Checkpoint, load_checkpoint
from coach.model import calibrated, odds
from coach.oracle import OracleSettings
from coach.speaking import SpeakingBar, SpeakingSettings

if TYPE_CHECKING:
    from tracks.geometry import Track
    from tracks.racing_line import RacingLine

# the coach's scores are odds, unbounded where the oracle's judged errors are about 1: its bar
# ranges wider than the oracle's (odds of 20 are a probability of 0.95, which a confident coach
# passes often: pinned there, its bar would let it speak at every such tick, past its rate)
ODDS_LIMITS = (1e-6, 1e6)


def coach_rule() -> SpeakingSettings:
    """The trained coach's speaking rule by default: the oracle's, over odds."""
    return dataclasses.replace(OracleSettings().speaking, bar_low=ODDS_LIMITS[0],
                               bar_high=ODDS_LIMITS[1])


class Coach:
    """A checkpoint's network with its decision rule, for ``n_cars`` students."""

    def __init__(self, checkpoint: Checkpoint | str, n_cars: int = 1,
                 speaking: SpeakingSettings | None = None) -> None:
        """``speaking``: the rule's settings (by default the checkpoint's, else the oracle's
        over odds, ``coach_rule``); the per-category offsets are the checkpoint's (fitted by
        ``coach.replay.fit_offsets``; none where it has none)."""
        self.ckpt = checkpoint if isinstance(checkpoint, Checkpoint) else \
            load_checkpoint(checkpoint)
        self.n = n_cars
        rule = speaking or self.ckpt.speaking or coach_rule()
        self.speaking = SpeakingBar(n_cars, rule)
        self.offsets = np.zeros(len(CATEGORIES)) if self.ckpt.offsets is None else \
            np.asarray(self.ckpt.offsets, dtype=float)
        self._weigh = np.exp(self.offsets)
        self._last_t = None

    @torch.inference_mode()
    def probabilities(self, history: np.ndarray, polylines: np.ndarray,
                      mask: np.ndarray | None = None) -> np.ndarray:
        """Calibrated instruction probabilities [N, 5] (``coach.model.calibrated``) of windows
        [N, H, 10] and maps [N, 4, P, 2]."""
        norm = self.ckpt.norm
        mask = np.ones(polylines.shape[:3], dtype=bool) if mask is None else mask
        logits, _, _ = self.ckpt.net(torch.from_numpy(norm.history(history)),
                                     torch.from_numpy(norm.polylines(polylines)),
                                     torch.from_numpy(np.asarray(mask, dtype=bool)))
        return calibrated(logits, self.ckpt.class_weights).numpy()

    def choose(self, probabilities: np.ndarray, t_s: float,
               quiet: np.ndarray | None = None) -> list[Instruction]:
        """The rule at one decision of every car (``probabilities`` [cars, 5]; ``quiet`` [cars]
        marks cars no word may go to): each car's category of the highest odds weighed by its
        offset (``coach.replay``), spoken where that score clears the car's bar
        (``coach.speaking``). Odds, not probabilities: near 1 every confident category's
        probability is alike, and the rule would speak whichever weighs most; their odds keep
        their tails apart."""
        probabilities = np.asarray(probabilities, dtype=float)
        if probabilities.shape != (self.n, len(CATEGORIES)):
            raise ValueError(f"coach: probabilities of shape {probabilities.shape}, "
                             f"{(self.n, len(CATEGORIES))} expected")
        dt = 0.0 if self._last_t is None else float(t_s) - self._last_t
        self._last_t = float(t_s)
        scores = odds(probabilities) * self._weigh[None, :]
        best = np.argmax(scores, axis=1)
        p = scores[np.arange(self.n), best]
        return [Instruction(float(t_s), int(car), CATEGORIES[best[car]], "model",
                            tuple(float(x) for x in probabilities[car]))
                for car in self.speaking.speak(float(t_s), dt, p, quiet)]

    def decide(self, history: np.ndarray, polylines: np.ndarray, t_s: float = 0.0,
               mask: np.ndarray | None = None) -> Instruction | None:
        """One window (history [H, 12], map [4, P, 3]) of a coach for one car at time ``t_s``: an
        instruction, or None."""
        if self.n != 1:
            raise ValueError(f"coach.decide: one window, but the coach is for {self.n} cars")
        probs = self.probabilities(history[None], polylines[None],
                                   None if mask is None else mask[None])
        said = self.choose(probs, t_s)
        return said[0] if said else None


class ModelTeacher(Teacher):
    """The trained coach watching a batch of cars and speaking (a ``Teacher``)."""

    def __init__(self, coach: Coach, track: Track, line: RacingLine) -> None:
        self.coach, self.track, self.line = coach, track, line
        self.n = coach.n
        self._buffer = np.zeros((HISTORY_STEPS, 11, self.n))
        self._count = 0
        self._next_t = 0.0
        self._yaw_prev = None
        self._yaw_turns = np.zeros(self.n)
        self._seat = Seat()
        self.last_window: tuple[float, np.ndarray, np.ndarray] | None = None

    def watch(self, obs, throttle, brake) -> list[Instruction]:
        """One sample of every car, with the pedals applied at it; speaks on the 10 Hz
        ticks once 4 s have been seen."""
        st, pos = obs.state, obs.position
        t = float(st.t[0])
        if t < self._next_t - 1e-9:
            return []
        self._next_t = t + 1.0 / RATE_HZ
        yaw = np.asarray(st.yaw, dtype=float)
        if self._yaw_prev is not None:  # unwrap over the ticks (a car turns under pi in 0.1 s)
            self._yaw_turns += np.round((self._yaw_prev - yaw) / (2 * np.pi))
        self._yaw_prev = yaw
        offset, speed_over = line_errors(self.line, self.track.length_m, pos.s, pos.n, st.vx)
        row = np.vstack([st.x, st.y, yaw + 2 * np.pi * self._yaw_turns, st.vx, st.vy,
                         st.yaw_rate, st.steer, throttle, brake, offset, speed_over])
        self._buffer = np.roll(self._buffer, -1, axis=0)
        self._buffer[-1] = row
        self._count += 1
        if self._count < HISTORY_STEPS:
            return []
        b = self._buffer.transpose(1, 2, 0)  # [11, cars, H]
        history = history_features(*b)
        polylines, mask = local_map(self.track, self.line, pos.s, st.x, st.y,
                                    b[2][:, -1])
        self.last_window = (t, history, polylines)  # what the coach saw (for review and tests)
        probs = self.coach.probabilities(history, polylines, mask)
        # no word to a car that slides or is at its limit, as from no teacher
        # (``coach.instructions.Seat``)
        return self.coach.choose(probs, t, self._seat.hands_full(t, st.vx, st.vy, st.yaw_rate))
