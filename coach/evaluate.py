"""Judging a coach on held-out drivers: teacher-action metrics (torchmetrics), the weighted-random baseline, auxiliary errors.

The teacher-action metrics are those of the paper: Hamming loss and F1 weighted by each class's
support (``MultilabelHammingDistance`` and ``MultilabelF1Score(average="weighted")``), over the
labelled windows of drivers the coach never trained on. The weighted-random baseline says each
instruction with its prevalence among the labelled training windows, independently per window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torchmetrics.classification import MultilabelF1Score, MultilabelHammingDistance

from coach.instructions import CATEGORIES
from coach.model import CoachNet, Normaliser
from coach.train import min_ade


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


@torch.no_grad()
def predict(net: CoachNet, norm: Normaliser, history: np.ndarray, polylines: np.ndarray,
            mask: np.ndarray, batch: int = 4096) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Instruction probabilities [N, 5], trajectories [N, Q, F, 2] (m) and skill [N, 4] of
    windows, in batches."""
    net.eval()
    probs, trajs, skills = [], [], []
    for k in range(0, history.shape[0], batch):
        h = torch.from_numpy(norm.history(history[k:k + batch]))
        p = torch.from_numpy(norm.polylines(polylines[k:k + batch]))
        m = torch.from_numpy(np.asarray(mask[k:k + batch], dtype=bool))
        logits, traj, skill = net(h, p, m)
        probs.append(torch.sigmoid(logits).numpy())
        trajs.append(traj.numpy() * norm.position_scale_m)
        skills.append(norm.skill_back(skill.numpy()))
    return np.concatenate(probs), np.concatenate(trajs), np.concatenate(skills)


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


@dataclass
class Evaluation:
    """A coach on held-out windows, with the baseline beside it."""

    coach: Scores
    baseline: Scores
    min_ade_m: float
    skill_rmse: list[float]
    drivers: list[str]

    def to_dict(self) -> dict:
        return {"coach": self.coach.to_dict(), "weighted_random": self.baseline.to_dict(),
                "min_ade_m": self.min_ade_m, "skill_rmse": self.skill_rmse,
                "drivers": self.drivers}


def evaluate(net: CoachNet, norm: Normaliser, threshold, data, idx: np.ndarray,
             prevalence: np.ndarray, seed: int = 0) -> Evaluation:
    """Score the coach on windows ``idx`` of ``data`` (teacher metrics on the labelled ones, the
    auxiliary errors on all); ``threshold`` one for every category or one per category."""
    labelled = np.asarray(data.labelled, dtype=bool)[idx]
    history, polylines = np.asarray(data.history)[idx], np.asarray(data.map)[idx]
    probs, traj, skill = predict(net, norm, history, polylines, np.asarray(data.map_mask)[idx])
    labels = np.asarray(data.labels)[idx][labelled]
    if labels.shape[0] == 0:
        raise ValueError("evaluation: no labelled windows among the held-out drivers")
    coach = score((probs[labelled] >= np.asarray(threshold)[None]).astype(int), labels)
    base = score(weighted_random(prevalence, labels.shape[0], seed), labels)
    future = torch.from_numpy(np.asarray(data.future)[idx])
    ade = float(min_ade(torch.from_numpy(traj), future).mean())
    rmse = np.sqrt(np.mean((skill - np.asarray(data.skill)[idx]) ** 2, axis=0))
    drivers = sorted(set(np.asarray(data.driver)[idx].tolist()))
    return Evaluation(coach, base, ade, rmse.tolist(), drivers)
