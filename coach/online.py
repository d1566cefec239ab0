"""The trained coach in the loop: its decision rule, and a teacher that watches the cars at 10 Hz and speaks.

``Coach.decide`` turns one window's inputs into an instruction or none: the categories whose
probability is above the checkpoint's decision threshold (one per category, chosen on the
validation drivers), the most probable of those, and never
within ``min_interval_s`` of the coach's previous instruction to that car. ``ModelTeacher`` keeps
each car's last 4 s at 10 Hz (``coach.features``, the layout the coach was trained on), builds
every car's window and local map at each 10 Hz tick, runs the network once for the whole batch
and applies the same rule per car.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from coach.features import HISTORY_STEPS, RATE_HZ, history_features, line_errors, local_map
from coach.instructions import CATEGORIES, Instruction, Seat, Teacher
from coach.checkpoint import Checkpoint, load_checkpoint

if TYPE_CHECKING:
    from tracks.geometry import Track
    from tracks.racing_line import RacingLine

MIN_INTERVAL_S = 4.0  # the oracle's mean interval: a coach that spoke more would be a different teacher


class Coach:
    """A checkpoint's network with its decision rule, for ``n_cars`` students."""

    def __init__(self, checkpoint: Checkpoint | str, n_cars: int = 1,
                 min_interval_s: float = MIN_INTERVAL_S, threshold: float | None = None) -> None:
        self.ckpt = checkpoint if isinstance(checkpoint, Checkpoint) else \
            load_checkpoint(checkpoint)
        self.threshold = np.asarray(self.ckpt.threshold if threshold is None else threshold,
                                    dtype=float)
        self.min_interval_s = float(min_interval_s)
        self.n = n_cars
        self._last = np.full(n_cars, -np.inf)

    @torch.inference_mode()
    def probabilities(self, history: np.ndarray, polylines: np.ndarray,
                      mask: np.ndarray | None = None) -> np.ndarray:
        """Instruction probabilities [N, 5] of windows [N, H, 10] and maps [N, 4, P, 2]."""
        norm = self.ckpt.norm
        mask = np.ones(polylines.shape[:3], dtype=bool) if mask is None else mask
        logits, _, _ = self.ckpt.net(torch.from_numpy(norm.history(history)),
                                     torch.from_numpy(norm.polylines(polylines)),
                                     torch.from_numpy(np.asarray(mask, dtype=bool)))
        return torch.sigmoid(logits).numpy()

    def choose(self, probabilities: np.ndarray, t_s: float, cars=None) -> list[Instruction]:
        """The rule, over cars: the most probable of the categories above their thresholds, if
        the car's last instruction is ``min_interval_s`` old."""
        out = []
        cars = range(probabilities.shape[0]) if cars is None else cars
        for row, car in zip(probabilities, cars):
            if t_s - self._last[car] < self.min_interval_s - 1e-9:
                continue
            above = row >= self.threshold
            best = int(np.argmax(np.where(above, row, -1.0)))
            if above[best]:
                self._last[car] = t_s
                out.append(Instruction(t_s, int(car), CATEGORIES[best], "model",
                                       tuple(float(p) for p in row)))
        return out

    def decide(self, history: np.ndarray, polylines: np.ndarray, t_s: float = 0.0,
               car: int = 0, mask: np.ndarray | None = None) -> Instruction | None:
        """One window (history [H, 12], map [4, P, 3]) of car ``car`` at time ``t_s``: an
        instruction, or None."""
        probs = self.probabilities(history[None], polylines[None],
                                   None if mask is None else mask[None])
        said = self.choose(probs, t_s, [car])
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
        steady = np.flatnonzero(~self._seat.hands_full(t, st.vx, st.vy, st.yaw_rate))
        return self.coach.choose(probs[steady], t, steady)
