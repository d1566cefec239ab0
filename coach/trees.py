"""Gradient-boosted trees on flattened windows: a plain learner of the teacher-action task, from the past alone or with the future, to set the network between it and the replica ceiling.

One scikit-learn ``HistGradientBoostingClassifier`` per category learns from a window's history
and local map, every other sample of each flattened, and, where ``with_future`` is set, the
future positions the network only predicts. The future is what no coach in the loop sees: a
learner that gains little from it says the label is not limited by what the student does next,
but by what the inputs do not hold (the teacher's own memory of when it last spoke, its bar).
Thresholds are chosen per category on the validation drivers as the network's are
(``coach.metrics.choose_thresholds``), and the test drivers are scored with the same metrics.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from coach.instructions import CATEGORIES
from coach.metrics import Scores, choose_thresholds, score
from coach.targets import target_arrays
from coach.train import split_by_driver

# every other history and future sample (5 Hz) and every fourth map point: the trees' inputs
# stay a few hundred columns, which keeps one category's fit near a minute on one core
HISTORY_STEP, MAP_STEP = 2, 4
# boosting stops once a tenth of the training windows, held aside, stop improving
MAX_ITERATIONS = 200
# a category with fewer positive training windows is not learnt (predicted never)
MIN_POSITIVES = 5


def flat_inputs(data, with_future: bool) -> np.ndarray:
    """The trees' inputs [windows, columns]: history and map, and the future where asked."""
    n = data.history.shape[0]
    parts = [data.history[:, ::HISTORY_STEP].reshape(n, -1),
             data.map[:, :, ::MAP_STEP].reshape(n, -1)]
    if with_future:
        parts.append(data.future[:, ::HISTORY_STEP].reshape(n, -1))
    return np.hstack(parts).astype(np.float32)


@dataclass
class TreesResult:
    """One fit's held-out scores."""

    target: str
    split_seed: int
    with_future: bool
    thresholds: list[float | None]  # None: a category not learnt
    test: Scores
    train_windows: int
    seconds: float

    def to_dict(self) -> dict:
        return {"target": self.target, "split_seed": self.split_seed,
                "with_future": self.with_future, "thresholds": self.thresholds,
                "train_windows": self.train_windows, "seconds": round(self.seconds, 1),
                "coach": self.test.to_dict()}


def fit_trees(data, target: str, split_seed: int, with_future: bool,
              validation_share: float = 0.15, test_share: float = 0.2,
              seed: int = 0, max_iterations: int = MAX_ITERATIONS) -> TreesResult:
    """Fit one classifier per category on the training drivers' windows of ``target``, choose
    thresholds on the validation drivers' and score the test drivers'."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    started = time.time()
    labels, has = target_arrays(data, target)
    split = split_by_driver(np.asarray(data.driver), validation_share, test_share, split_seed)
    train, val, test = (rows[has[rows]] for rows in (split.train, split.validation, split.test))
    if not (train.size and val.size and test.size):
        raise ValueError(f"trees: split {split_seed} leaves a set without {target} labels")
    x = flat_inputs(data, with_future)
    prob = {name: np.zeros((rows.size, len(CATEGORIES))) for name, rows in
            (("val", val), ("test", test))}
    for k in range(len(CATEGORIES)):
        if labels[train, k].sum() < MIN_POSITIVES:
            continue
        trees = HistGradientBoostingClassifier(max_iter=max_iterations, early_stopping=True,
                                               random_state=seed)
        trees.fit(x[train], labels[train, k].astype(int))
        prob["val"][:, k] = trees.predict_proba(x[val])[:, 1]
        prob["test"][:, k] = trees.predict_proba(x[test])[:, 1]
    learnt = labels[train].sum(axis=0) >= MIN_POSITIVES
    # a category never learnt is never said, whatever the grid's lowest threshold
    thresholds = np.where(learnt, choose_thresholds(prob["val"], labels[val]), np.inf)
    scores = score((prob["test"] >= thresholds).astype(int), labels[test])
    return TreesResult(target, split_seed, with_future,
                       [float(t) if ok else None for t, ok in zip(thresholds, learnt)], scores,
                       int(train.size), time.time() - started)
