"""The coach's metrics: teacher-action scores (torchmetrics), per-category decision thresholds, the weighted-random baseline and the trajectory error.

The teacher-action metrics are those of the paper: Hamming loss and F1 weighted by each class's
support (``MultilabelHammingDistance`` and ``MultilabelF1Score(average="weighted")``). The
weighted-random baseline says each instruction with its prevalence among the labelled training
windows, independently per window. The minimum over modes of the average displacement error is
both the trajectory head's training loss and its held-out error. A coach's probabilities are
judged for calibration per category by the expected calibration error
(``BinaryCalibrationError``: the support-weighted gap between the mean probability and the
share of positives over equal-width bins).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torchmetrics.classification import (BinaryCalibrationError, MultilabelF1Score,
                                         MultilabelHammingDistance)

from coach.instructions import CATEGORIES


@dataclass
class Scores:
    """Teacher-action metrics over a set of windows.

    Attributes:
      windows: windows scored.
      hamming_loss: share of wrong (window, category) decisions.
      weighted_f1: F1 per category weighted by its support.
      per_class_f1: F1 per category (``CATEGORIES``).
    """

    windows: int
    hamming_loss: float
    weighted_f1: float
    per_class_f1: list[float]

    def to_dict(self) -> dict:
        return {"windows": self.windows, "hamming_loss": self.hamming_loss,
                "weighted_f1": self.weighted_f1,
                "per_class_f1": dict(zip(CATEGORIES, self.per_class_f1))}


def score(predicted: np.ndarray, labels: np.ndarray) -> Scores:
    """Metrics of 0/1 predictions [N, 5] against labels [N, 5]."""
    k = len(CATEGORIES)
    p = torch.as_tensor(np.asarray(predicted), dtype=torch.long)
    t = torch.as_tensor(np.asarray(labels), dtype=torch.long)
    hamming = MultilabelHammingDistance(num_labels=k)(p, t)
    weighted = MultilabelF1Score(num_labels=k, average="weighted", zero_division=0)(p, t)
    per_class = MultilabelF1Score(num_labels=k, average="none", zero_division=0)(p, t)
    return Scores(int(p.shape[0]), float(hamming), float(weighted),
                  [float(v) for v in per_class])


CALIBRATION_BINS = 10


def calibration_errors(probabilities: np.ndarray, labels: np.ndarray) -> list[float]:
    """The expected calibration error of each category's probabilities [N, 5] against labels
    [N, 5], over ``CALIBRATION_BINS`` equal-width bins (0: a probability of p comes true a share
    p of the time)."""
    p = torch.as_tensor(np.asarray(probabilities), dtype=torch.float32)
    t = torch.as_tensor(np.asarray(labels), dtype=torch.long)
    return [float(BinaryCalibrationError(n_bins=CALIBRATION_BINS, norm="l1")(p[:, k], t[:, k]))
            for k in range(len(CATEGORIES))]


THRESHOLD_GRID = np.round(np.arange(0.1, 0.91, 0.05), 2)


def choose_thresholds(probabilities: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Per-category decision thresholds [5]: for each category the one of ``THRESHOLD_GRID``
    with the best F1 of that category on these (validation) windows."""
    per_class = np.array([score((probabilities >= th).astype(int), labels).per_class_f1
                          for th in THRESHOLD_GRID])  # [grid, 5]
    return THRESHOLD_GRID[np.argmax(per_class, axis=0)]


def weighted_random(prevalence: np.ndarray, n: int, seed: int) -> np.ndarray:
    """The baseline's predictions [n, 5]: each category with its training prevalence."""
    rng = np.random.default_rng([seed, 19])
    return (rng.uniform(size=(n, prevalence.size)) < prevalence[None, :]).astype(int)


def min_ade(trajectories: torch.Tensor, future: torch.Tensor) -> torch.Tensor:
    """Per-window minimum over modes of the average displacement error; trajectories
    [B, Q, F, 2], future [B, F, 2]."""
    ade = torch.linalg.vector_norm(trajectories - future[:, None], dim=-1).mean(dim=-1)
    return ade.min(dim=1).values
