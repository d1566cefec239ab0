"""The coach's speaking rule fitted on replayed sessions: its offsets bring its mix of words to the oracle's at the oracle's rate, and the loop's coach speaks as the replay does."""

from __future__ import annotations

import numpy as np
import pytest

from coach.checkpoint import Checkpoint
from coach.instructions import CATEGORIES
from coach.model import CoachNet, ModelConfig, Normaliser
from coach.online import Coach, coach_rule

from coach.replay import Replay, compare, fit_offsets, fit_rule, speak


def _replay(seed: int, seconds: float = 1500.0) -> Replay:
    """A session whose coach is surest of accelerate at most ticks (each category's log-odds
    normal about its own mean), while the oracle said accelerate half the time, stay_left and
    stay_right a fifth each, turn a tenth."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 0.1)
    logits = rng.normal([-8.0, 0.5, -1.0, -1.0, -1.5], 1.5, size=(t.size, 5))
    probs = 1.0 / (1.0 + np.exp(-logits))
    words = np.arange(2.0, seconds, 4.0)
    cats = rng.choice([1, 2, 3, 4], size=words.size, p=[0.5, 0.2, 0.2, 0.1])
    return Replay(f"d{seed}", t, probs, np.zeros(t.size, bool), words, cats)


def test_the_fitted_offsets_give_the_oracles_mix_at_its_rate() -> None:
    rule = coach_rule()
    fitted_on = [_replay(0), _replay(1)]
    unfitted = compare(fitted_on, np.zeros(5), rule)
    assert unfitted.mix[1] > 0.8  # ranked by probability alone: nearly always accelerate
    offsets, got = fit_offsets(fitted_on, rule)
    assert np.max(np.abs(np.array(got.mix) - np.array(got.oracle_mix))) < 0.02
    assert offsets[2] > offsets[1] and offsets[4] > offsets[1]
    # judged on sessions it was not fitted on, and at the oracle's mean rate
    held_out = compare([_replay(2)], offsets, rule)
    assert np.max(np.abs(np.array(held_out.mix) - np.array(held_out.oracle_mix))) < 0.05
    assert held_out.words == pytest.approx(held_out.oracle_words, rel=0.1)


def test_the_fitted_bar_step_gives_the_oracles_median_interval() -> None:
    # the oracle's words bunched less than the rule at its own step would bunch the coach's
    replays = []
    for seed in (4, 5):
        r = _replay(seed)
        rng = np.random.default_rng(seed)
        words = np.cumsum(rng.uniform(2.0, 6.0, size=400))
        words = words[words < r.t_s[-1]]
        replays.append(Replay(r.driver, r.t_s, r.probabilities, r.quiet, words,
                              rng.choice([1, 2, 3, 4], size=words.size, p=[0.5, 0.2, 0.2, 0.1])))
    at_oracle_step = compare(replays, fit_offsets(replays, coach_rule())[0], coach_rule())
    rule, offsets, got = fit_rule(replays, coach_rule())
    assert abs(got.median_interval_s - got.oracle_median_interval_s) < \
        abs(at_oracle_step.median_interval_s - at_oracle_step.oracle_median_interval_s)
    assert abs(got.median_interval_s - got.oracle_median_interval_s) <= 0.3
    assert rule.bar_step != coach_rule().bar_step
    assert np.max(np.abs(np.array(got.mix) - np.array(got.oracle_mix))) < 0.03


def test_the_loops_coach_speaks_as_the_replay_does() -> None:
    k = 12
    norm = Normaliser(np.zeros(k), np.ones(k), np.zeros(4), np.ones(4), 50.0, 30.0, 10.0)
    offsets = np.array([0.0, -1.2, 0.3, 0.1, 0.5])
    ckpt = Checkpoint(CoachNet(ModelConfig()).eval(), norm, 0.5, {}, np.ones(5),
                      coach_rule(), offsets)
    replay = _replay(3, seconds=300.0)
    coach = Coach(ckpt, n_cars=1)
    said = []
    for i, t in enumerate(replay.t_s):
        said += [(ins.t_s, CATEGORIES.index(ins.category))
                 for ins in coach.choose(replay.probabilities[i:i + 1], float(t))]
    (times, cats), = speak([replay], offsets, coach_rule())
    assert said == list(zip(times.tolist(), cats.tolist())) and len(said) > 30
