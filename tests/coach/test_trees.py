"""The trees' baseline learns what its inputs hold, and only with the future what lies there."""

from __future__ import annotations

import numpy as np

from coach.instructions import INDEX
from coach.trees import fit_trees, flat_inputs
from tests.coach.test_model import _synthetic


def _with_a_future_word(seed: int = 0):
    """The synthetic windows plus "turn" said exactly when the car's future bends left, which
    nothing in its past tells."""
    data = _synthetic(n=480, seed=seed)
    rng = np.random.default_rng(seed + 1)
    bend = rng.choice([-1.0, 1.0], size=data.future.shape[0])
    steps = data.future.shape[1]
    data.future[:, :, 1] = bend[:, None] * np.linspace(0.1, 2.0, steps)
    data.labels[:, INDEX["turn"]] = bend > 0
    return data


def test_the_trees_learn_the_past_and_only_with_the_future_what_it_holds() -> None:
    data = _with_a_future_word()
    turn, brake = INDEX["turn"], INDEX["brake"]
    past = fit_trees(data, "spoken", 0, with_future=False, max_iterations=25)
    ahead = fit_trees(data, "spoken", 0, with_future=True, max_iterations=25)
    # brake is in the pedal at t0: both learn it
    assert past.test.per_class_f1[brake] > 0.95 and ahead.test.per_class_f1[brake] > 0.95
    # turn is in the future alone: a coin's F1 from the past, learnt with the future
    assert ahead.test.per_class_f1[turn] > 0.95
    assert past.test.per_class_f1[turn] < 0.8
    assert ahead.test.weighted_f1 > past.test.weighted_f1
    assert flat_inputs(data, True).shape[1] > flat_inputs(data, False).shape[1]
    # "stay_right" never occurs: not learnt, never said, its threshold recorded as none
    assert past.thresholds[INDEX["stay_right"]] is None
    assert past.to_dict()["coach"]["windows"] == past.test.windows
