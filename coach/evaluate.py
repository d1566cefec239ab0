"""Judging a coach on held-out drivers: its teacher-action scores beside the weighted-random baseline's, how well its probabilities are calibrated, and the auxiliary heads' errors.

The scores and the calibration errors (``coach.metrics``) are over the labelled windows of
drivers the coach never trained on; the trajectory and skill errors over all their windows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from coach.instructions import CATEGORIES
from coach.metrics import Scores, calibration_errors, min_ade, score, weighted_random
from coach.model import CoachNet, Normaliser, predict
from coach.targets import target_arrays


@dataclass
class Evaluation:
    """A coach on held-out windows, with the baseline beside it."""

    coach: Scores
    baseline: Scores
    min_ade_m: float
    skill_rmse: list[float]
    drivers: list[str]
    calibration_error: list[float]  # per category (``coach.metrics.calibration_errors``)

    def to_dict(self) -> dict:
        return {"coach": self.coach.to_dict(), "weighted_random": self.baseline.to_dict(),
                "calibration_error": dict(zip(CATEGORIES, self.calibration_error)),
                "min_ade_m": self.min_ade_m, "skill_rmse": self.skill_rmse,
                "drivers": self.drivers}


def evaluate(net: CoachNet, norm: Normaliser, threshold, class_weights, data, idx: np.ndarray,
             prevalence: np.ndarray, seed: int = 0, target: str = "spoken") -> Evaluation:
    """Score the coach on windows ``idx`` of ``data`` (teacher metrics and calibration on those
    with the ``target`` label, ``coach.targets``; the auxiliary errors on all); ``threshold``
    one for every category or one per category, on the probabilities calibrated with
    ``class_weights`` (its training loss's)."""
    all_labels, has = target_arrays(data, target)
    labelled = has[idx]
    history, polylines = np.asarray(data.history)[idx], np.asarray(data.map)[idx]
    probs, traj, skill = predict(net, norm, history, polylines, np.asarray(data.map_mask)[idx],
                                 class_weights)
    labels = all_labels[idx][labelled]
    if labels.shape[0] == 0:
        raise ValueError(f"evaluation: no windows with the {target} label among the held-out "
                         "drivers")
    coach = score((probs[labelled] >= np.asarray(threshold)[None]).astype(int), labels)
    base = score(weighted_random(prevalence, labels.shape[0], seed), labels)
    future = torch.from_numpy(np.asarray(data.future)[idx])
    ade = float(min_ade(torch.from_numpy(traj), future).mean())
    rmse = np.sqrt(np.mean((skill - np.asarray(data.skill)[idx]) ** 2, axis=0))
    drivers = sorted(set(np.asarray(data.driver)[idx].tolist()))
    return Evaluation(coach, base, ade, rmse.tolist(), drivers,
                      calibration_errors(probs[labelled], labels))
